"""kinds/arm.py's problem of a file without a solve: the nominal frames a file's
``[parameters.<block>]`` xyz/rpy give (scipy's URDF rotation ``Rz(yaw) Ry(pitch) Rx(roll)``),
when the solve needs the URDF's tool frame, the weak thresholds ``[options]`` gives the
calibration, the example problem file the simulator writes (read back with tomllib), and
the one-line refusals of bad files (their texts)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.errors import SpecError
from casadi_calib.kinds import arm
from casadi_calib.pipeline import load_problem
from casadi_calib.robot.model import bundled_urdf, load_urdf

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
HEAD = ('kind = "arm"\n[data]\nbags = ["a.bag"]\njoints_topic = "/joint_states"\n'
        'tool_topic = "/vicon/tool/tool"\n[robot]\nurdf = "bundled:mobile_ur10"\n'
        'arm_base = "arm_base"\nee = "ee"\n')


def _spec(tmp_path: Path, extra: str, name: str = "arm.toml") -> Any:
    (tmp_path / "a.bag").write_bytes(b"")  # never read: no solve
    path = tmp_path / name
    path.write_text(HEAD + extra)
    return load_problem(path)


def test_the_file_s_xyz_and_rpy_set_the_nominal_frames(tmp_path: Path) -> None:
    """T_ba from xyz and rpy (scipy's extrinsic x-y-z Euler angles, URDF's convention); T_et
    from xyz alone keeps the URDF's rotation of tool in ee (to rounding, 1e-12)."""
    spec = _spec(tmp_path, "[parameters.T_ba]\nxyz = [0.1, 0.2, 0.3]\nrpy = [0.1, -0.2, 0.3]\n"
                 "[parameters.T_et]\nxyz = [0.01, -0.02, 0.15]\n")
    model = load_urdf(bundled_urdf("mobile_ur10"))
    urdf_et = arm.frame_blocks(_spec(tmp_path, "", "plain.toml"), model)[1].nominal
    T_ba, T_et = (b.nominal for b in arm.frame_blocks(spec, model))
    want = np.eye(4)
    want[:3, :3] = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix()
    want[:3, 3] = [0.1, 0.2, 0.3]
    np.testing.assert_allclose(T_ba, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(T_et[:3, :3], urdf_et[:3, :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(T_et[:3, 3], [0.01, -0.02, 0.15], rtol=0, atol=1e-15)


def test_the_solve_needs_the_urdf_s_tool_frame_only_where_it_informs(tmp_path: Path) -> None:
    """Not with the closed-form start of an estimated T_et without prior, bound or fixed
    component, nor when the file gives T_et; with a prior on T_et, with mode "T_ba" (T_et
    held) or with the start "nominal"."""
    needs = {extra: arm._needs_tool_nominal(_spec(tmp_path, extra, f"f{k}.toml"))
             for k, extra in enumerate((
                 "", "[parameters.T_et]\nprior_sigma = { x = 0.05 }\n",
                 '[options]\nmode = "T_ba"\n', '[options]\nstart = "nominal"\n',
                 '[options]\nstart = "nominal"\n[parameters.T_et]\nxyz = [0.0, 0.0, 0.1]\n'))}
    assert list(needs.values()) == [False, True, True, True, False]


def test_the_file_s_weak_thresholds_reach_the_calibration(tmp_path: Path) -> None:
    """``[options] weak_position``, ``weak_rotation`` (not the defaults 10 mm and 1 deg) are
    the thresholds on each component of T_ba and T_et."""
    spec = _spec(tmp_path, "[options]\nweak_position = 0.02\nweak_rotation = 0.05\n")
    weak = arm.arm_calibrator(spec).weak
    want = dict.fromkeys(("x", "y", "z"), 0.02) | dict.fromkeys(("rx", "ry", "rz"), 0.05)
    assert weak == {"T_ba": want, "T_et": want}


def test_the_example_file_holds_the_mount_height_of_the_truth() -> None:
    """The simulator's example: the constraint on T_ba.z at the truth's height (rounded to
    1e-9 m), the base problem it uses, its topics and bags."""
    truth = {"T_ba": [[1, 0, 0, 0.3], [0, 1, 0, 0.0], [0, 0, 1, 0.5540000833326292],
                      [0, 0, 0, 1]]}
    text = arm._example({"bags": ["recordings/arm.bag"]}, truth, "bundled:mobile_ur10")
    doc = tomllib.loads(text)
    assert doc["kind"] == "arm" and doc["uses"] == {"base": "base.toml"}
    assert doc["constraints"] == [{"target": "T_ba.z", "equals": 0.554000083}]
    assert doc["robot"] == {"urdf": "bundled:mobile_ur10", "arm_base": "arm_base", "ee": "ee"}
    assert doc["parameters"] == {"T_et": {"prior_sigma": {"x": 0.05, "y": 0.05, "z": 0.05}}}
    assert doc["data"]["bags"] == ["recordings/arm.bag"]
    assert doc["data"]["time_offset"] == "estimate"


POINT = '[options]\nmeasurement = "point"\n'


@pytest.mark.parametrize(("data", "robot", "rest", "message"), [
    ('tool_topic = "/tf"', "", "", r"data.tool_topic: /tf is the TF tree, not a pose topic: "
     r'use tool_tf = \{ frame = "...", reference = "world" \}'),
    ('tool_tf = { frame = "tool", reference = "world" }', "", POINT,
     r'data.tool_tf: measurement = "point" reads a point topic: give tool_topic'),
    ('tool_topic = "/m"\ntool_pose = "inverse"', "", POINT,
     r'data.tool_pose: measurement = "point" reads a point, not a pose to invert'),
    ('tool_topic = "/m"', "", POINT + '[[constraints]]\ntarget = "T_et.x"\nequals = 0.0\n',
     r'parameters.T_et: measurement = "point" has no T_et \(the marker is a point r_e_me in '
     r"\{e\}\)"),
    ('tool_topic = "/m"\ntool_marker = "a"\ntool_markers = ["a", "b"]', "", POINT,
     r"data.tool_markers: give tool_marker \(one\) or tool_markers, not both"),
    ('tool_topic = "/m"\ntool_topics = ["/a", "/b"]', "", POINT,
     r"data.tool_topics: give tool_topic or tool_topics, not both"),
    ('tool_topic = "/v"', 'ee = "nope"', "",
     r"robot.ee: frame 'nope' is not in mobile_ur10.urdf \(its frames, nearest first: "),
    ('tool_topic = "/v"', 'ee = "ee"\nbase_frame = "nope"', "",
     r"robot.base_frame: frame 'nope' is not in mobile_ur10.urdf: it would give T_ba an "
     r"identity nominal \(leave base_frame out, or set \[parameters.T_ba\] xyz/rpy; its "
     r"frames, nearest first: "),
    ('tool_topic = "/v"', 'ee = "ee"\ntool_frame = "arm_base"', "",
     r"robot.ee: joint '\w+' of mobile_ur10.urdf moves between ee 'ee' and tool_frame "
     r"'arm_base': T_et is a fixed transform \(name the link 'arm_base' is fixed to\)"),
    ('tool_topic = "/v"', 'ee = "ee"', '[options]\njoint_offsets = true\n'
     'kinematics = "placements"\n',
     r'options.joint_offsets: is the old spelling of kinematics = "offsets"; with '
     r'kinematics = "placements" leave it out'),
    ('tool_topic = "/v"', 'ee = "ee"', '[options]\nbase = "still"\n[[constraints]]\n'
     'target = "T_ba.z"\nequals = 0.5\n',
     r'options.base: "still" needs every component of T_ba free; this file has a constraint '
     r'on T_ba: use base = "per_window"'),
])
def test_a_bad_arm_file_is_one_line_naming_its_key(tmp_path: Path, data: str, robot: str,
                                                   rest: str, message: str) -> None:
    """Each refusal of the arm kind's checks names the file, its section.key and why, in one
    line (the texts users read)."""
    (tmp_path / "a.bag").write_bytes(b"")
    path = tmp_path / "bad.toml"
    robot = robot or 'ee = "ee"'
    path.write_text(f'kind = "arm"\n[data]\nbags = ["a.bag"]\njoints_topic = "/joint_states"\n'
                    f'{data}\n[robot]\nurdf = "bundled:mobile_ur10"\narm_base = "arm_base"\n'
                    f'{robot}\n{rest}')
    with pytest.raises(SpecError, match=r"bad.toml(:\d+)?: " + message) as err:
        load_problem(path)
    assert "\n" not in str(err.value)


def test_joint_states_are_needed_and_the_bundled_arm_file_loads(tmp_path: Path) -> None:
    """Without joints_topic (and no flange poses): refused naming it; the bundled arm.toml,
    which uses the base problem with its base_topic, loads."""
    (tmp_path / "a.bag").write_bytes(b"")
    path = tmp_path / "bad.toml"
    path.write_text(HEAD.replace('joints_topic = "/joint_states"\n', ""))
    with pytest.raises(SpecError, match=r"bad.toml(:\d+)?: data.joints_topic: missing: the "
                       r"joint states \(sensor_msgs/JointState\), or the flange poses"):
        load_problem(path)
    spec = load_problem(PROBLEMS / "arm.toml")
    assert "base" in spec.uses and "base_topic" in spec.topics


def test_a_point_file_s_markers_offsets_and_held_joints_are_its_problem(tmp_path: Path) -> None:
    """``measurement = "point"`` with two markers, ``kinematics = "offsets"`` and the elbow's
    offset fixed: the problem estimates T_ba, each marker's offset r_e_<name> and the offsets
    of the joints the file leaves free (shoulder_pan and wrist_3 are the gauge's, the elbow
    the file's held one)."""
    (tmp_path / "a.bag").write_bytes(b"")
    path = tmp_path / "point.toml"
    path.write_text(HEAD.replace('tool_topic = "/vicon/tool/tool"\n',
                                 'tool_topic = "/m"\ntool_markers = ["a", "b"]\n')
                    + '[options]\nmeasurement = "point"\nkinematics = "offsets"\n'
                    '[parameters.joints.elbow_joint]\nfixed = ["dq"]\n')
    labels = arm.point_calibrator(load_problem(path)).problem.labels
    xyz = ("x", "y", "z")
    assert list(labels) == [*(f"T_ba.{c}" for c in (*xyz, "rx", "ry", "rz")),
                            *(f"r_e_{m}.{c}" for m in "ab" for c in xyz),
                            "dq.shoulder_lift_joint", "dq.wrist_1_joint", "dq.wrist_2_joint"]


def test_verify_compares_the_frames_and_every_marker_of_either_result() -> None:
    """T_ba, T_et, r_e_me, then each other marker offset of the old and the new result once,
    in the order they come; other estimates not."""
    old = {"T_ba": 1, "r_e_b": 1, "r_e_me": 1, "theta_vb": 1}
    assert arm.KIND.verified_in(old, {"r_e_a": 1, "r_e_b": 1}) == (
        "T_ba", "T_et", "r_e_me", "r_e_b", "r_e_a")


def test_a_plan_of_flange_poses_is_refused(tmp_path: Path) -> None:
    (tmp_path / "a.bag").write_bytes(b"")
    path = tmp_path / "flange.toml"
    path.write_text('kind = "arm"\n[data]\nbags = ["a.bag"]\nee_topic = "/ee"\n'
                    'tool_topic = "/v"\n[plan]\nposes = 4\nhome = [0.0]\nspan = 0.5\n')
    with pytest.raises(SpecError, match=r"flange.toml:\d+: plan.poses: a plan needs the robot "
                       r"model: not with the flange poses \(ee_topic or ee_tf\)$"):
        load_problem(path)


def test_flange_poses_need_no_robot_model(tmp_path: Path) -> None:
    """A file of flange poses (ee_topic) and no URDF: the problem of T_ba and T_et alone,
    without a model."""
    (tmp_path / "a.bag").write_bytes(b"")
    path = tmp_path / "flange.toml"
    path.write_text('kind = "arm"\n[data]\nbags = ["a.bag"]\nee_topic = "/ee"\n'
                    'tool_topic = "/v"\n')
    calibrator = arm.arm_calibrator(load_problem(path))
    assert calibrator.model is None
    assert list(calibrator.problem.labels) == [f"{b}.{c}" for b in ("T_ba", "T_et")
                                               for c in ("x", "y", "z", "rx", "ry", "rz")]

"""Real recordings' layouts (simulate/layouts.py, simulate/markers.py) through problem files:
TF-only with continuous motion and finger joints, one unlabelled marker, snapshot JointState
bags, repaired stamps, and the shared real JointState bag in ``messages`` mode."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.batch import result_document
from casadi_calib.cli import main
from casadi_calib.errors import CalibError, DataError, SpecError
from casadi_calib.io import JointTopic, Recording
from casadi_calib.io.sampling import message_samples
from casadi_calib.io.streams import PoseStream
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.simulate.layouts import write_layout
from casadi_calib.simulate.markers import SIGMA_MARKER

REAL_BAG = Path("/work/shared/data/robot_calibration/ubr1_calibration_poses.bag")


@pytest.fixture(scope="module")
def layouts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("layouts")
    for name in ("tf", "vicon", "snapshot", "repair", "markers"):
        write_layout(name, out)
    return out


def _errors(result: Any, truth: dict[str, Any], name: str) -> tuple[float, float]:
    """Position (mm) and rotation (deg) error of an estimated transform against the truth."""
    xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                @ np.asarray(result[name].value))).ravel()
    return 1e3 * float(np.linalg.norm(xi[:3])), float(np.degrees(np.linalg.norm(xi[3:])))


def _rewrite(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text
    dst.write_text(text.replace(old, new))
    return dst


@pytest.mark.parametrize("offset", ["0", '"estimate"'])
def test_tf_only_recording_calibrates_back_to_the_urdf(layouts: Path, offset: str) -> None:
    path = _rewrite(layouts / "tf.toml", layouts / f"tf_{len(offset)}.toml",
                    "time_offset = 0", f"time_offset = {offset}")
    solved = solve_problem(load_problem(path))
    truth = json.loads((layouts / "tf.truth.json").read_text())
    for name in ("T_ba", "T_et"):
        mm, deg = _errors(solved.results["arm"], truth, name)
        assert mm < 0.01 and deg < 0.001, (name, mm, deg)
    sampling = solved.sampling["arm"]
    assert sampling["mode"] == "motion"
    assert sampling["messages_per_source"]["base"] == 1  # /tf_static, held throughout
    assert sampling["samples"] > 1000
    if offset != "0":
        assert abs(sampling["time_offset_s"]) < 1e-5
        assert sampling["time_offset_std_s"] is not None and sampling["time_offset_std_s"] < 1e-4


def test_continuously_moving_arm_seen_by_vicon(layouts: Path) -> None:
    """Motion sampling with Vicon noise and a clock offset: the offset from the turning speed,
    refined by the fit (calibrations/clock.py) to a sigma below the speeds' correlation's, within
    4 of its sigmas, and result.json's time_offsets the same; the transforms within 5 of theirs,
    chi2 in its range."""
    solved = solve_problem(load_problem(layouts / "vicon.toml"))
    truth = json.loads((layouts / "vicon.truth.json").read_text())
    sampling = solved.sampling["arm"]
    std = sampling["time_offset_std_s"]
    assert std is not None and std < 1e-3
    assert sampling["time_offset_method"].startswith("fit")
    assert std < sampling["time_offset_from_speeds_std_s"]
    assert abs(sampling["time_offset_s"] - truth["time_offset_s"]) < 4 * std
    assert solved.time_offsets["arm"]["value"] == pytest.approx(sampling["time_offset_s"],
                                                                abs=1e-15)
    result = solved.results["arm"]
    assert result.status == "ok"
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        assert np.all(np.abs(xi) < 5 * np.asarray(result[name].std)), (name, xi)


def test_tf_layout_needs_the_fingers_held(layouts: Path, tmp_path: Path) -> None:
    text = (layouts / "tf.toml").read_text()
    no_fingers = re.sub(r"fixed_joints = .*\n", "", text)
    path = tmp_path / "tf.toml"
    path.write_text(no_fingers)
    (tmp_path / "tf.bag").symlink_to(layouts / "tf.bag")
    (tmp_path / "panda.urdf").symlink_to(layouts / "panda.urdf")
    with pytest.raises(SpecError, match=r"tf.toml:\d+: robot.joints: expected 9 names.*"
                                        r"fixed_joints = \{ panda_finger_joint1 = \.\.\. \}"):
        load_problem(path)
    path.write_text(text.replace("panda_finger_joint2 = 0.04", "panda_thumb = 0.04"))
    with pytest.raises(SpecError, match=r"robot.fixed_joints: 'panda_thumb' is not a coordinate"):
        load_problem(path)
    path.write_text(text.replace('tool_tf = { frame = "panda_hand", reference = "world" }',
                                 'tool_topic = "/tf"'))
    with pytest.raises(SpecError, match=r"data.tool_topic: /tf is the TF tree.*use tool_tf"):
        load_problem(path)


def test_markers_only_recording_fits_at_the_marker_noise(layouts: Path) -> None:
    solved = solve_problem(load_problem(layouts / "markers.toml"))
    result = solved.results["arm"]
    truth = json.loads((layouts / "markers.truth.json").read_text())
    figures = result_document(solved, [])["solves"]["arm"]
    # the 3-D residual's RMS norm at sqrt(3) sigma (minus the few fitted directions)
    expected = 1e3 * np.sqrt(3) * SIGMA_MARKER
    assert abs(figures["residual_rms_mm"] - expected) < 0.05 * expected
    # translation only: T_ba's rotation is determined, its translation trades with r_e_me
    C = np.asarray(result["T_ba"].value)[:3, :3].T @ np.asarray(truth["T_ba"])[:3, :3]
    assert np.degrees(np.linalg.norm(np.asarray(lie.so3_log(C)))) < 0.05
    text = " ".join(solved.warnings)
    for pair in (("r_e_me.z", "T_ba.z"), ("r_e_me.x", "T_ba.y"), ("r_e_me.y", "T_ba.x")):
        assert all(p in text for p in pair)
    assert "determined by the prior only" in text
    assert solved.sampling["arm"]["mode"] == "motion"


def test_snapshot_bag_in_messages_mode(layouts: Path) -> None:
    solved = solve_problem(load_problem(layouts / "snapshot.toml"))
    result = solved.results["arm"]
    truth = json.loads((layouts / "snapshot.truth.json").read_text())
    assert solved.sampling["arm"]["samples"] == 12
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        std = np.asarray(result[name].std)
        assert np.all(np.abs(xi) < 5 * std + 1e-9), (name, xi, std)


def test_repaired_stamps_are_counted_and_strict_refuses(layouts: Path, tmp_path: Path) -> None:
    solved = solve_problem(load_problem(layouts / "repair.toml"))
    (note,) = [w for w in solved.warnings if "stamps repaired" in w]
    assert re.search(r"topic /vicon/tool/tool: message 50 .*dropped 62 of 6000 messages "
                     r"\(31 duplicate, 31 decreasing", note)
    strict = _rewrite(layouts / "repair.toml", layouts / "strict.toml", 'stamps = "repair"', "")
    with pytest.raises(DataError, match=r"repair.bag: topic /vicon/tool/tool: message 50 .*"
                                        r"duplicate stamp .*\(62 such messages\)") as err:
        solve_problem(load_problem(strict))
    assert "\n" not in str(err.value)


def test_cli_writes_and_solves_a_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    assert main(["simulate", "--layout", "snapshot", "--out", str(tmp_path)]) == 0
    assert main(["solve", str(tmp_path / "snapshot.toml"), "--out", str(tmp_path / "r")]) == 0
    doc = json.loads((tmp_path / "r" / "snapshot" / "result.json").read_text())
    assert doc["sampling"]["arm"]["mode"] == "messages"
    assert doc["solves"]["arm"]["residual_rms_mm"] > 0
    assert doc["solves"]["arm"]["residual_rms_deg"] > 0
    with pytest.raises(SystemExit):
        main(["simulate", "--out", str(tmp_path)])
    assert main(["simulate", "--layout", "nope", "--out", str(tmp_path)]) == 1
    assert "unknown layout 'nope'" in capsys.readouterr().err


@pytest.mark.skipif(not REAL_BAG.exists(), reason="the shared real bag is not here")
def test_real_jointstate_bag_in_messages_mode() -> None:
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
             "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"]
    with Recording(REAL_BAG) as rec:
        joints = rec.read({"q": JointTopic("calibration_joint_states", names)})["q"]
    assert len(joints) == 61 and joints.names == tuple(names)
    # a still tool pose seen at 100 Hz for 2 s about each message, minutes apart
    rng = np.random.default_rng(0)
    t = np.concatenate([np.arange(-100, 101) * 10_000_000 + s for s in joints.t_ns])
    xyz = np.repeat(joints.position[:, :3], 201, axis=0) + rng.normal(0, 2e-4, (t.size, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    tool = PoseStream(t.astype(np.int64), xyz, quat, "world", "tool", "/vicon/tool/tool", "sim")
    samples = message_samples(joints, tool, None, 0)
    assert len(samples.q_a) == 61
    assert np.array_equal(samples.q_a, joints.position)
    assert np.allclose(samples.T_wt[:, :3, 3], joints.position[:, :3], atol=1e-4)
    assert "61 of 61 joint-state messages" in samples.summary


def test_bad_marker_input_is_one_line(layouts: Path, tmp_path: Path) -> None:
    path = _rewrite(layouts / "markers.toml", layouts / "named.toml", 'sampling = "motion"',
                    'sampling = "motion"\ntool_marker = "tip"')
    with pytest.raises(CalibError, match=r"markers.bag: topic /vicon/markers: no message with "
                                         r"marker 'tip'") as err:
        solve_problem(load_problem(path))
    assert "\n" not in str(err.value)
    wrong = _rewrite(layouts / "markers.toml", layouts / "wrong.toml", 'measurement = "point"',
                     'measurement = "pose"')
    with pytest.raises(CalibError, match=r"topic /vicon/markers has type "
                                         r"vicon_bridge/msg/Markers; expected"):
        solve_problem(load_problem(wrong))


@pytest.mark.parametrize(("old", "new", "message"), [
    ('tool_tf = { frame = "panda_hand", reference = "world" }', 'tool_tf = { reference = "w" }',
     r"tf.toml:7: data.tool_tf.frame: missing: a TF frame name"),
    ('reference = "world" }', 'reference = "world", topic = "/tf" }',
     r"tf.toml:7: data.tool_tf.topic: unknown key; known keys: frame, reference, topics"),
    ("panda_finger_joint1 = 0.04", 'panda_finger_joint1 = "open"',
     r"tf.toml:\d+: robot.fixed_joints.panda_finger_joint1: expected a number, got 'open'"),
    ('sampling = "motion"', 'sampling = "moving"',
     r"tf.toml:\d+: data.sampling: expected one of static, motion, messages, got 'moving'"),
    ('sampling = "motion"', 'sampling = "motion"\ntool_topic = "/vicon/x"',
     r"tf.toml:\d+: data.tool_tf: give tool_topic or tool_tf, not both"),
    ("[noise]", '[options]\nmeasurement = "point"\n[noise]',
     r"tf.toml:\d+: data.tool_tf: measurement = \"point\" reads a point topic"),
])
def test_bad_new_keys_are_one_line_with_file_line_key(
    layouts: Path, tmp_path: Path, old: str, new: str, message: str
) -> None:
    for name in ("tf.bag", "panda.urdf"):
        (tmp_path / name).symlink_to(layouts / name)
    path = _rewrite(layouts / "tf.toml", tmp_path / "tf.toml", old, new)
    with pytest.raises(SpecError, match=message) as err:
        load_problem(path)
    assert "\n" not in str(err.value)


REPO = Path(__file__).resolve().parents[1]
FRANKA = REPO / "tests" / "data" / "franka_tf.toml"
FRANKA_BAG = REPO.parent / "shared" / "data" / "franka_tf" / "rosbagFrankaPanda.bag"


@pytest.mark.skipif(not FRANKA_BAG.exists(),
                    reason=f"the real Franka TF bag is not at {FRANKA_BAG} (../shared/data "
                    "beside the repository)")
def test_real_franka_tf_bag_solves_from_its_problem_file_with_the_default_outputs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 27: a real Panda TF bag (its /tf is the robot's own FK, noise-free) solved from
    tests/data/franka_tf.toml with the default outputs: exit 0, T_ba = I and T_et = the URDF's
    panda_link7 -> panda_hand (Pinocchio, at zero motion: fixed joints only) within 0.01 mm and
    0.001 deg, every default file written, and Pinocchio's FK of robot_calibrated.urdf from
    its new root equal to T_ba T_ae(q) T_et within 1e-9."""
    from casadi_calib.kinds import kind_named
    from casadi_calib.kinematics import pinocchio_pose
    from casadi_calib.robot import load_urdf

    assert main(["check", str(FRANKA)]) == 0, capsys.readouterr().err
    code = main(["solve", str(FRANKA), "--out", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "Traceback" not in out.err + out.out
    folder = tmp_path / "franka_tf"
    doc = json.loads((folder / "result.json").read_text())
    assert doc["status"] == "ok" and doc["outputs_not_written"] == {}
    assert sorted(doc["outputs"]) == sorted(kind_named("arm").outputs)
    urdf = FRANKA.parent / "panda_description" / "panda.urdf"
    model = load_urdf(urdf)
    q0 = np.zeros(model.nv)
    truth = {"T_ba": np.eye(4),
             "T_et": np.asarray(pinocchio_pose(model, "panda_hand", q0, base="panda_link7"))}
    assert np.allclose(truth["T_et"][:3, 3], [0, 0, 0.107], atol=1e-12)  # the bag's README
    for name, T in truth.items():
        T_est = np.asarray(doc["estimates"][name]["matrix"])
        xi = np.asarray(lie.se3_log(np.linalg.inv(T) @ T_est)).ravel()
        mm, deg = 1e3 * np.linalg.norm(xi[:3]), np.degrees(np.linalg.norm(xi[3:]))
        assert mm < 0.01 and deg < 0.001, (name, mm, deg)
    calibrated = load_urdf(folder / "robot_calibrated.urdf")
    assert calibrated.frames[1].name == "calibration_base"
    # the launch files publish T_ba from the same new root: never panda_link0 -> panda_link0
    launch = ET.parse(folder / "static_transforms.launch").getroot()
    (node,) = [n for n in launch.iter("node") if "T_ba" in n.get("name", "")]
    assert node.get("args", "").split()[-2:] == ["calibration_base", "panda_link0"]
    T_ba, T_et = (np.asarray(doc["estimates"][n]["matrix"]) for n in ("T_ba", "T_et"))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, model.nv)
        expected = T_ba @ pinocchio_pose(model, "panda_link7", q, base="panda_link0") @ T_et
        got = pinocchio_pose(calibrated, "panda_hand", q, base="calibration_base")
        assert np.abs(got - expected).max() < 1e-9

"""``[options] kinematics`` from a problem file: a simulated recording of an arm whose joint
origins and encoders are off their URDF values, solved as a user runs it.

Checks the plumbing of issue 17 end to end against the noise model: with the arm's geometry
estimated the fit passes its chi2 test and its held-out errors are those the noise model
predicts, while the frames alone, on the same samples and folds, miss by several times that
(so the comparison in ``validation.frames_only`` shows what the extra parameters bought); the
base-parameter reduction keeps 4R + 6 = 30 parameters for the 6R arm; the calibrated URDF
carries the new joint origins, and the problem file's mistakes are one line each.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.pipeline import load_problem
from casadi_calib.simulate import SimConfig, simulate
from casadi_calib.simulate.scenarios import MOTION, SMALL, joint_error_truth

PLACED = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
PROBLEM = """kind = "arm"
[data]
bags = ["{bag}"]
joints_topic = "/joint_states"
tool_topic = "/vicon/tool/tool"
time_offset = "estimate"
[robot]
urdf = "bundled:mobile_ur10"
arm_base = "arm_base"
ee = "ee"
[options]
kinematics = "placements"
{extra}
[outputs]
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kinematics")
    config = SimConfig(seed=5, poses=40, motion=MOTION, sensors=SMALL,
                       truth=joint_error_truth(5))
    sim = simulate("arm", out / "recordings", config=config)
    return sim.bag


def _problem(tmp_path: Path, bag: Path, extra: str = "") -> Path:
    path = tmp_path / "arm.toml"
    path.write_text(PROBLEM.format(bag=bag, extra=extra))
    return path


def test_placements_from_a_problem_file(recording: Path, tmp_path: Path) -> None:
    from casadi_calib.batch import run_batch

    path = _problem(tmp_path, recording)
    outcomes = run_batch([path], tmp_path / "results")
    assert [o.status for o in outcomes] == ["ok"], [o.message for o in outcomes]
    folder = tmp_path / "results" / "arm"
    doc = json.loads((folder / "result.json").read_text())
    reduction = doc["estimates"]["reduction"]
    assert len(reduction["retained"]) == 30           # 4R + 2P + 6 for the 6R UR10
    assert not reduction["undetermined_by_data"]
    assert set(doc["estimates"]["placements"]) == set(PLACED)
    v = doc["validation"]
    # with the geometry: the held-out errors are what the noise model predicts (the
    # validation's own warning is at 2x); the frames alone cannot follow the joint errors:
    # their held-out errors are larger, and (issue 28) their own unmodelled error, estimated
    # with their fit, is in their prediction, so their ratio is honest too, not above 2
    assert v["position_ratio"] < 2.0 and v["rotation_ratio"] < 2.0, v
    assert v["frames_only"]["position_ratio"] < 2.0, v["frames_only"]
    assert v["frames_only"]["position_rms_mm"] > 2.0 * v["position_rms_mm"]
    assert (v["frames_only"]["position_predicted_rms_mm"]
            > 2.0 * v["position_predicted_rms_mm"])
    _yaml_origins_match_the_urdf(folder)


def _yaml_origins_match_the_urdf(folder: Path) -> None:
    """calibration.yaml's joint_origins (offsets not folded in) against the calibrated URDF's
    <origin> elements, read with ElementTree and scipy (URDF rpy: R = Rz Ry Rx, extrinsic
    x-y-z), the offsets folded in after the origin, P Rot(axis, dq): the same translation, and
    rotations that differ by Rot(z, dq) with the YAML's offset."""
    import xml.etree.ElementTree as ET

    import numpy as np
    import yaml
    from scipy.spatial.transform import Rotation

    doc = yaml.safe_load((folder / "calibration.yaml").read_text())
    joints = {j.get("name"): j for j in ET.parse(folder / "robot_calibrated.urdf").iter("joint")}
    assert set(doc["joint_origins"]) == set(PLACED)
    for joint in PLACED:
        P = np.asarray(doc["joint_origins"][joint]["matrix"])
        dq = doc["joint_offsets"][joint]["offset"]
        origin = joints[joint].find("origin")
        assert origin is not None and joints[joint].find("axis").get("xyz") == "0 0 1"
        xyz = [float(v) for v in origin.get("xyz", "").split()]
        R = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy", "").split()])
        assert np.allclose(xyz, P[:3, 3], rtol=0, atol=1e-12)
        turn = Rotation.from_matrix(P[:3, :3].T @ R.as_matrix()).as_rotvec()
        assert np.allclose(turn, [0.0, 0.0, dq], rtol=0, atol=1e-12)


@pytest.mark.parametrize("extra, key, words", [
    ('[parameters.joints.arm_mount]\nfixed = ["x"]', "parameters.joints.arm_mount",
     "not a moving joint"),
    ('[parameters.joints.elbow_joint]\nfixed = ["q"]', "parameters.joints.elbow_joint.fixed",
     "unknown component 'q'"),
    ('[parameters.joints.elbow_joint]\nfixed = ["x"]\nprior_sigma = { x = 0.001 }',
     "parameters.joints.elbow_joint.prior_sigma", "fixed and given a prior"),
])
def test_joint_table_mistakes_are_one_line(recording: Path, tmp_path: Path, extra: str,
                                           key: str, words: str) -> None:
    path = _problem(tmp_path, recording, extra)
    with pytest.raises(SpecError) as err:
        load_problem(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and key in message and words in message


def test_origin_components_need_placements(recording: Path, tmp_path: Path) -> None:
    path = _problem(tmp_path, recording, '[parameters.joints.elbow_joint]\nfixed = ["x"]')
    path.write_text(path.read_text().replace('"placements"', '"offsets"'))
    with pytest.raises(SpecError, match='kinematics = "placements" only'):
        load_problem(path)
    path.write_text(path.read_text().replace('kinematics = "offsets"', "joint_offsets = true")
                    .replace('fixed = ["x"]', 'fixed = ["dq"]'))
    assert load_problem(path).joints["elbow_joint"].fixed == ("dq",)


def test_plan_covers_the_kinematic_parameters(recording: Path, tmp_path: Path) -> None:
    """``casadi-calib plan`` uses the problem's information, joint geometry included: every
    retained parameter gets a finite predicted sigma, and more poses never predict worse."""
    import numpy as np

    from casadi_calib.plan.arm import plan_arm

    plan = ('[plan]\nposes = 36\nhome = [0.0, -1.2, 1.2, -1.5, -1.5, 0.0]\nspan = 1.2\n'
            'candidates = 300\n')
    path = _problem(tmp_path, recording, "")
    path.write_text(path.read_text() + plan)
    result = plan_arm(load_problem(path))
    placed = [c for c in result.labels if c.startswith("P_")]
    assert len(result.labels) == 30 and len(placed) == 30 - 12 - 2   # frames 12, offsets 2
    assert np.all(np.isfinite(result.std)) and result.q.shape == (36, 6)
    sizes = sorted(k for k in result.curve if k >= 36)
    worst = [float(np.max(result.curve[k])) for k in sizes]
    assert all(b <= a * (1 + 1e-12) for a, b in itertools.pairwise(worst))

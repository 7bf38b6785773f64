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
from typing import Any

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.pipeline import load_problem
from casadi_calib.simulate import SimConfig, simulate
from casadi_calib.simulate.scenarios import MOTION, SMALL, joint_error_truth
from tests.kinds.arm_problem import write_arm_problem

PLACED = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")

@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kinematics")
    config = SimConfig(seed=5, poses=40, motion=MOTION, sensors=SMALL,
                       truth=joint_error_truth(5))
    sim = simulate("arm", out / "recordings", config=config)
    return sim.bag


def _problem(tmp_path: Path, bag: Path, extra: str = "") -> Path:
    return write_arm_problem(tmp_path, bag, options=f'kinematics = "placements"\n{extra}')


def test_placements_from_a_problem_file(recording: Path, tmp_path: Path) -> None:
    from casadi_calib.batch import run_batch

    path = _problem(tmp_path, recording)
    outcomes = run_batch([path], tmp_path / "results")
    assert [o.status for o in outcomes] == ["ok"], [o.error for o in outcomes]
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
    _perturbations_from_the_urdf(doc)


def _perturbations_from_the_urdf(doc: dict[str, Any]) -> None:
    """result.json's ``perturbation`` of each joint origin is the right perturbation from the
    bundled URDF's origin, ``log(P_urdf^-1 P)``: the URDF's <origin> read with ElementTree and
    scipy (R = Rz Ry Rx), the SE(3) log by hand (scipy's rotation vector w, the translation
    ``V(w)^-1 R_urdf^T (t - t_urdf)``); straight arithmetic, to 1e-12 (at theta < 1e-6 the
    series' next terms are below 1e-13 of it)."""
    import xml.etree.ElementTree as ET

    import numpy as np
    from scipy.spatial.transform import Rotation

    from casadi_calib.robot.model import bundled_urdf

    joints = {j.get("name"): j for j in ET.parse(bundled_urdf("mobile_ur10")).iter("joint")}
    for joint in PLACED:
        origin = joints[joint].find("origin")
        assert origin is not None
        t0 = np.array([float(v) for v in origin.get("xyz", "").split()])
        R0 = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy", "").split()])
        placement = doc["estimates"]["placements"][joint]
        P = np.asarray(placement["matrix"])
        w = (R0.inv() * Rotation.from_matrix(P[:3, :3])).as_rotvec()
        theta = float(np.linalg.norm(w))
        W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        # (a held joint's origin is the URDF's: theta = 0, V = I + W/2 + W^2/6 to O(theta^3))
        a, b = ((1 - np.cos(theta)) / theta**2, (theta - np.sin(theta)) / theta**3) \
            if theta > 1e-6 else (0.5, 1 / 6)
        V = np.eye(3) + a * W + b * W @ W
        v = np.linalg.solve(V, R0.as_matrix().T @ (P[:3, 3] - t0))
        got = [placement["perturbation"][c] for c in ("x", "y", "z", "rx", "ry", "rz")]
        np.testing.assert_allclose(got, np.r_[v, w], rtol=0, atol=1e-12)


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


def test_plan_covers_the_kinematic_parameters(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``casadi-calib plan`` uses the problem's information, joint geometry included: every
    retained parameter gets a finite predicted sigma, and more poses never predict worse."""
    # CasADi's virtual machine: compiling this test's own functions to C would be most of its
    # time; the compiled path is tested against the VM to 1e-12 (tests/engine/native/)
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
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


def _panda_recording(out: Path, stops: int, joint3: float = 0.002) -> Path:
    """Issue 34's case as a lab records it: the simulated Panda (``simulate/flange.py``, its
    joint states and panda.urdf) at ``stops`` postures in which joint 3 moves +-``joint3``
    rad only (the others +-0.6 rad), read with ``kinematics = "placements"``."""
    from casadi_calib.simulate.flange import write_flange

    write_flange(out, joints=True, dwell_s=3.0, stops=stops,
                 spread=(0.6, 0.6, joint3, 0.6, 0.6, 0.6, 0.6))
    path = out / "flange_joints.toml"
    path.write_text(path.read_text() + '\n[options]\nkinematics = "placements"\n')
    return path


def _urdf_origins(path: Path) -> dict[str, Any]:
    """Each joint's ``<origin>`` of the URDF as a 4x4, by ElementTree and scipy (URDF rpy:
    extrinsic x-y-z)."""
    import xml.etree.ElementTree as ET

    import numpy as np
    from scipy.spatial.transform import Rotation

    out = {}
    for joint in ET.parse(path).iter("joint"):
        origin = joint.find("origin")
        assert origin is not None
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler(
            "xyz", [float(v) for v in origin.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        out[joint.get("name")] = T
    return out


@pytest.mark.slow  # 10-20 s: the solve, its 13 held-out folds and the frames-only comparison
def test_the_13_posture_panda_says_what_it_held(tmp_path: Path) -> None:
    """13 postures, joint 3 barely moving: never `ok` with a sigma beyond the limits. What is
    held is named in result.json, the summary table and the report; each placement is printed
    as its perturbation from the URDF's origin (against Pinocchio's log6 of the URDF's origin,
    read by ElementTree, to the estimated origin) with its own sigma, in the joint frame."""
    import re

    import numpy as np
    import pinocchio as pin

    from casadi_calib.batch import run_batch

    path = _panda_recording(tmp_path, 13)
    [outcome] = run_batch([path], tmp_path / "results")
    assert outcome.status == "ok", outcome.warnings
    folder = tmp_path / "results" / "flange_joints"
    doc = json.loads((folder / "result.json").read_text())
    reduction = doc["estimates"]["reduction"]
    limits = {"m": 1e-3, "rad": float(np.radians(0.1))}
    held = reduction["held_uncertain"]
    assert held, reduction
    for label, sigma in held.items():
        assert sigma > limits["m" if label.split(".")[1] in ("x", "y", "z") else "rad"], label
        assert label in reduction["held"] and label not in reduction["retained"]
    assert any(all(c in w for c in held) and "exceeded their limit" in w
               for w in doc["warnings"])
    assert doc["weak"] == []
    # what is estimated is within the limits
    for joint, est in doc["estimates"]["placements"].items():
        for c, s in est["std"].items():
            assert s is not None and s <= limits["m" if c in ("x", "y", "z") else "rad"], (
                joint, c, s)
    origins = _urdf_origins(tmp_path / "panda.urdf")
    lines = {line.split(":")[0].strip(): line for line in outcome.estimates}
    for joint, est in doc["estimates"]["placements"].items():
        xi = np.asarray(pin.log6(pin.SE3(np.linalg.inv(origins[joint])
                                         @ np.asarray(est["matrix"]))).vector)
        got = np.array([est["perturbation"][c] for c in ("x", "y", "z", "rx", "ry", "rz")])
        np.testing.assert_allclose(got, xi, rtol=0, atol=1e-12)
        line = lines.get(f"arm.P_{joint}")
        if line is None:  # wholly held (the first joint: T_ba absorbs it)
            continue
        printed = dict(re.findall(r"(\b(?:x|y|z|rx|ry|rz)) ([+-][0-9.]+) ± ", line))
        for k, c in enumerate(("x", "y", "z", "rx", "ry", "rz")):
            if f"P_{joint}.{c}" in held:
                assert f"{c} held" in line, line
            if c in printed:
                scale = 1e3 if k < 3 else float(np.degrees(1.0))
                assert abs(float(printed[c]) - scale * xi[k]) <= 5.1e-5, (line, c)
    page = (folder / "report.html").read_text()
    for label in held:
        assert re.search(re.escape(label) + r"</td><td[^>]*>held at nominal \(its 1-sigma "
                         r"[0-9.e+-]+ (mm|deg) exceeded its limit\)", page), label
    assert "perturbation (joint frame)" in page
    top = page[:page.index("<h2>Estimates</h2>")]  # named near the status too
    assert "Held at the URDF" in top and all(label in top for label in held)


def test_too_few_postures_for_the_placements_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """11 postures for the Panda's 4R + 6 = 34 parameters: 66 residuals, 32 left, fewer than
    34 (6 N - p >= p needs 12): one line before the solve, exit 1, no result on disk."""
    from casadi_calib.cli import main

    path = _panda_recording(tmp_path, 11, joint3=0.6)  # every joint moves: 34 retained
    out = tmp_path / "results"
    assert main(["solve", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    [line] = [w for w in err.splitlines() if "retained parameters" in w]
    assert ("11 samples give 66 residuals for 34 retained parameters" in line
            and "record at least 12 postures" in line and 'kinematics = "offsets"' in line), line
    assert not (out / "flange_joints" / "result.json").exists()

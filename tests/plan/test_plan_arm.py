"""plan/arm.py's pieces without a plan's search: the samples a compliant calibration reads
(Pinocchio's kinematics and generalized gravity with the payload added as a point mass), the
summary per block in mm and deg (by hand), the table of the curve (its numbers parsed back),
and a file without a [plan] table."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.errors import SpecError
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.pipeline import load_problem
from casadi_calib.plan.arm import Plan, arm_samples, describe, plan_arm, summary_rows
from casadi_calib.robot.gravity import Payload
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import bundled_urdf, load_urdf

Q = np.array([[0.0, -1.57, 1.57, -1.57, -1.57, 0.0], [0.3, -1.0, 1.2, -1.0, -1.5, 0.4]])


def test_a_compliant_calibration_s_samples_carry_the_gravity_torques() -> None:
    """``[T_wb = I, q, T_wt, tau]`` (column-major 4x4s): T_wt the tool in {b} at the nominal
    frames (identity here: Pinocchio's ee in arm_base), tau the torque gravity exerts on each
    joint with 5 kg at 0.1 m along the flange's z, which is minus Pinocchio's generalized
    gravity of the model with that point mass added to the flange's link (1e-9 N m: the same
    arithmetic in another order)."""
    model = load_urdf(bundled_urdf("mobile_ur10"))
    cal = ArmCalibrator(model, compliance=True, payload=Payload(5.0, (0.0, 0.0, 0.1)))
    got = arm_samples(cal, Q)
    assert got.shape == (2, 32 + 12)
    loaded = model.copy()
    frame = loaded.frames[loaded.getFrameId("ee")]
    loaded.inertias[frame.parentJoint] = loaded.inertias[frame.parentJoint] + pin.Inertia(
        5.0, frame.placement.act(np.array([0.0, 0.0, 0.1])), np.zeros((3, 3)))
    data = loaded.createData()
    for row, q in zip(got, Q, strict=True):
        np.testing.assert_array_equal(row[:16], np.eye(4).T.ravel())
        np.testing.assert_array_equal(row[16:22], q)
        pin.framesForwardKinematics(loaded, data, q)
        T_ae = (data.oMf[loaded.getFrameId("arm_base")].inverse()
                * data.oMf[loaded.getFrameId("ee")]).homogeneous
        np.testing.assert_allclose(row[22:38].reshape(4, 4).T, T_ae, rtol=0, atol=1e-12)
        tau = -pin.computeGeneralizedGravity(loaded, data, q)
        np.testing.assert_allclose(row[38:], tau, rtol=0, atol=1e-9)
        assert np.abs(tau).max() > 10.0  # the payload's torques are there


LABELS = ("T_ba.x", "T_ba.y", "T_ba.z", "T_ba.rx", "dq.elbow_joint")
UNITS = ("m", "m", "m", "rad", "rad")


def test_the_summary_is_each_block_s_rms_in_mm_and_deg() -> None:
    """1, 2, 2 mm: sqrt(9 / 3) = sqrt(3) mm; a rotation of 0.5 deg; a joint offset of 0.1 deg
    (relative 1e-12: unit conversions)."""
    std = np.array([1e-3, 2e-3, 2e-3, math.radians(0.5), math.radians(0.1)])
    got = summary_rows(LABELS, UNITS, std)
    assert list(got) == ["T_ba xyz", "T_ba rot", "dq dq"]
    assert got == pytest.approx({"T_ba xyz": math.sqrt(3.0), "T_ba rot": 0.5, "dq dq": 0.1},
                                rel=1e-12)


def test_the_curve_s_table_marks_the_planned_count() -> None:
    """The heads with their units, one row per number of poses, its summary's numbers
    (parsed back: 4 significant digits), and the planned count (2 poses) marked alone."""
    one = np.array([4e-3, 4e-3, 4e-3, math.radians(1.0), math.radians(0.2)])
    plan = Plan(joints=("a",), home=np.zeros(1), q=np.zeros((2, 1)), labels=LABELS,
                units=UNITS, std=one / 2, curve={1: one, 2: one / 2, 3: one / 3},
                criterion="A", candidates=10, path_length=0.0, time_s=0.0)
    lines = describe(plan).split("\n")
    assert lines[0].split() == ["poses", "T_ba", "xyz", "mm", "T_ba", "rot", "deg", "dq", "dq",
                                "deg"]
    assert len(lines) == 4
    for k, line in zip((1, 2, 3), lines[1:], strict=True):
        planned = line.endswith(" <- planned")
        assert planned == (k == 2), line
        cells = line.removesuffix(" <- planned").split()
        assert int(cells[0]) == k
        np.testing.assert_allclose([float(c) for c in cells[1:]],
                                   [4.0 / k, 1.0 / k, 0.2 / k], rtol=5e-4)


def test_a_file_without_a_plan_table_names_the_plan_key(tmp_path: Path) -> None:
    path = tmp_path / "arm.toml"
    path.write_text('kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n[plan]\nposes = 4\n'
                    'home = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]\nspan = 0.5\n')
    spec = load_problem(path)
    with pytest.raises(SpecError, match=r"plan: missing: a \[plan\] table") as err:
        plan_arm(dataclasses.replace(spec, plan=None))
    assert err.value.key == "plan" and err.value.path == spec.path


HOME = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]


def _file(tmp_path: Path, plan: str) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text('kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n[noise]\n'
                    "sigma_position = 0.0005\nsigma_rotation = 0.001\n[plan]\n"
                    f"home = {HOME}\nspan = 0.5\n{plan}")
    return path


def test_a_box_no_candidate_reaches_says_where_they_reach(tmp_path: Path) -> None:
    """The candidates as documented (``home + span U(-1, 1)``, numpy's generator of seed 0),
    their tool positions in {b} by Pinocchio at the nominal frames: the message gives each
    axis' range (parsed back: printed to 1e-3 m)."""
    spec = load_problem(_file(tmp_path, "poses = 4\ncandidates = 50\n"
                              "tool_box = { min = [10.0, 10.0, 10.0], max = [11.0, 11.0, 11.0] }"
                              "\n"))
    cal = arm_calibrator(spec)
    T_ba, T_et = cal.blocks[0].nominal, cal.blocks[1].nominal
    q = np.array(HOME) + 0.5 * np.random.default_rng(0).uniform(-1.0, 1.0, (50, 6))
    r = np.array([(T_ba @ pinocchio_pose(cal.model, "ee", qi, base="arm_base") @ T_et)[:3, 3]
                  for qi in q])
    with pytest.raises(SpecError, match=r"plan.tool_box: no candidate puts the tool inside the "
                       r"box \(the candidates reach x \S+, y \S+, z \S+ m in \{b\}\)") as err:
        plan_arm(spec, cal)
    found = re.findall(r"([xyz]) (-?\d+\.\d+)\.\.(-?\d+\.\d+)", str(err.value))
    assert [a for a, _, _ in found] == ["x", "y", "z"]
    got = np.array([[float(lo), float(hi)] for _, lo, hi in found])
    np.testing.assert_allclose(got, np.stack([r.min(axis=0), r.max(axis=0)], axis=1),
                               rtol=0, atol=5e-4 + 1e-12)


def test_as_many_candidates_as_poses_plan_and_fewer_are_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """10 candidates (the fewest a file may ask for) for 10 poses: all of them, each once; for
    11 poses: refused naming the candidates."""
    # CasADi's VM: the test is about the count, not the compiled Jacobians (seconds of compiler)
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    plan = plan_arm(load_problem(_file(tmp_path, "poses = 10\ncandidates = 10\n")))
    q = np.array(HOME) + 0.5 * np.random.default_rng(0).uniform(-1.0, 1.0, (10, 6))
    assert plan.candidates == 10 and plan.q.shape == (10, 6)
    assert sorted(map(tuple, plan.q)) == sorted(map(tuple, q))
    with pytest.raises(SpecError, match=r"plan.candidates: only 10 candidates for 11 poses$"):
        plan_arm(load_problem(_file(tmp_path, "poses = 11\ncandidates = 10\n")))


def test_candidates_that_cannot_determine_the_frames_name_the_span(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Only the wrist_3 joint moves (a span of that joint alone): the rotations about its axis
    leave directions of T_ba and T_et undetermined, refused naming plan.span and what to do."""
    # CasADi's VM: the test is about the refusal, not the compiled Jacobians
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    path = _file(tmp_path, "poses = 4\ncandidates = 10\n")
    path.write_text(path.read_text().replace("span = 0.5", "span = { wrist_3_joint = 0.5 }"))
    with pytest.raises(SpecError, match=r"plan.span: the candidates cannot determine .*: "
                       r"widen the span or the box, or add priors or constraints$"):
        plan_arm(load_problem(path))

"""plan/arm.py's pieces without a plan's search: the samples a compliant calibration reads
(Pinocchio's kinematics and generalized gravity with the payload added as a point mass), the
summary per block in mm and deg (by hand), the table of the curve (its numbers parsed back),
and a file without a [plan] table."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.errors import SpecError
from casadi_calib.pipeline import load_problem
from casadi_calib.plan.arm import Plan, arm_samples, describe, plan_arm, summary_rows
from casadi_calib.robot.gravity import Payload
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

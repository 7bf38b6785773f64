"""The simulated procedures against the module doc's formulas, computed here by hand.

Each expectation is written out from the procedure's description (the arm's limits and home,
the base's turn, the hanging mass's timing and swing, the robot's own error, the tracked
models' poses), not read from the simulator's other outputs.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.simulate import MotionProfile, RobotTruth, SensorModel, SimConfig, simulate
from casadi_calib.simulate.procedures import Arm

QUICK = MotionProfile(hold_s=3.0, move_s=1.0)


def _arm(lower: tuple[float, float] = (-2.0, -2.0),
         upper: tuple[float, float] = (2.0, 2.0)) -> pin.Model:
    """Joint j1 about z at (0.1, 0, 0.2), j2 about y 0.4 above it, frame ee 0.3 above j2;
    frame arm_base at the root (identity), no base_link or tool frame."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.1, 0, 0.2])), "j1")
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0, 0, 0.4])), "j2")
    model.lowerPositionLimit[:] = lower
    model.upperPositionLimit[:] = upper
    model.addFrame(pin.Frame("arm_base", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    model.addFrame(
        pin.Frame("ee", j2, 0, pin.SE3(np.eye(3), np.array([0, 0, 0.3])), pin.FrameType.OP_FRAME)
    )
    return model


def _yaw(T: list[list[float]]) -> float:
    return float(np.arctan2(T[1][0], T[0][0]))


def test_the_arm_takes_the_model_s_limits_and_pi_for_an_unlimited_joint() -> None:
    arm = Arm.of(_arm(lower=(-2.0, -np.inf), upper=(1.5, np.inf)), (0.0, 0.0, 0.0))
    assert arm.names == ("j1", "j2")
    np.testing.assert_array_equal(arm.lower, [-2.0, -np.pi])
    np.testing.assert_array_equal(arm.upper, [1.5, np.pi])


def test_the_deflection_is_the_compliance_times_the_payload_s_torque() -> None:
    """By hand: the flange 0.3 m from j2 along R_z(q1) R_y(q2) z, the weight ``W = m g`` along
    -z; j1's axis is z, parallel to the weight (no torque); j2's is ``R_z(q1) y``, and
    ``y' . (r x F) = 0.3 W sin(q2)``."""
    arm = Arm.of(_arm(), (0.0, 0.0, 0.0))
    q = np.random.default_rng(3).uniform(-1.5, 1.5, (5, 2))
    c, m, g = 2e-4, 3.0, 9.81
    expected = np.column_stack([np.zeros(5), c * 0.3 * m * g * np.sin(q[:, 1])])
    np.testing.assert_allclose(arm.deflection(q, c, m, g), expected, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(arm.deflection(q, 0.0, m, g), np.zeros((5, 2)))


def test_the_arm_holds_its_home_given_or_within_its_limits(tmp_path: Path) -> None:
    """The base procedures hold the arm at ``arm_home``; without one, at 0 where 0 is within a
    joint's limits (a limit at 0 included) and at the middle of the limits where it is not."""
    given = simulate("base_rotation", tmp_path / "a", model=_arm(),
                     config=SimConfig(poses=2, motion=QUICK, arm_home=(0.3, -0.2)))
    for hold in given.truth["static_poses"]:
        assert (hold["joints"]["j1"], hold["joints"]["j2"]) == pytest.approx((0.3, -0.2), abs=1e-12)
    default = simulate("base_rotation", tmp_path / "b", model=_arm((0.5, -2.0), (1.5, 0.0)),
                       config=SimConfig(poses=2, motion=QUICK))
    for hold in default.truth["static_poses"]:
        assert (hold["joints"]["j1"], hold["joints"]["j2"]) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_the_base_turns_counter_clockwise_a_quarter_turn_a_stop_and_vicon_sees_T_wb_T_bv(
    tmp_path: Path,
) -> None:
    sim = simulate("base_rotation", tmp_path, config=SimConfig(poses=4, motion=QUICK))
    holds = sim.truth["static_poses"]
    turns = np.diff([_yaw(h["T_wb"]) for h in holds])
    np.testing.assert_allclose(np.mod(turns, 2 * np.pi), np.pi / 2, atol=1e-12)
    T_bv = np.array(sim.truth["T_bv"])
    for hold in holds:
        np.testing.assert_allclose(np.array(hold["T_wv"]), np.array(hold["T_wb"]) @ T_bv,
                                   atol=1e-12)


def test_a_hung_mass_takes_0_6_s_then_swings_as_the_motion_doc_says(tmp_path: Path) -> None:
    """The load ``l(t)`` after a hang (0 -> 1) ``t'`` into the hold is ``1 + 0.15 exp(-t'/0.3)
    sin(2 pi 1.5 t')`` (:mod:`.motion`); the force at a hold's middle is ``m l C_bf^T g``."""
    hold_s = 3.0
    sim = simulate("force", tmp_path, config=SimConfig(poses=2, motion=QUICK))
    holds, truth = sim.truth["static_poses"], sim.truth
    assert [h["loaded"] for h in holds] == [False, True, False, True, False]
    gaps = [(b["start_ns"] - a["stop_ns"]) / 1e9 for a, b in itertools.pairwise(holds)]
    np.testing.assert_allclose(gaps, 0.6, atol=2e-9)
    weight = truth["mass_kg"] * np.array(truth["C_bf"]).T @ np.array(truth["gravity"])
    for i, hold in enumerate(holds[1:-1], start=1):
        since = 0.5 * hold_s  # a hold's middle, its start the move's end
        step = 1.0 if hold["loaded"] else -1.0
        load = float(hold["loaded"]) + 0.15 * step * np.exp(-since / 0.3) * np.sin(
            2 * np.pi * 1.5 * since)
        np.testing.assert_allclose(hold["f_f"], load * weight, rtol=1e-9, atol=1e-12,
                                   err_msg=f"hold {i}")


def test_the_robot_s_own_error_is_a_pose_error_per_posture_of_its_sigma(tmp_path: Path) -> None:
    """``T_wt = T_wb T_ba T_ae(q) T_et exp(xi_k)`` at the k-th posture (``T_ae`` by Pinocchio
    here), ``xi_k ~ N(0, diag(s_p^2 I, s_r^2 I))``: the whitened sum of squares of the postures'
    ``xi`` is chi2 with 6 K degrees of freedom (two-sided 99.9 %)."""
    s_p, s_r = 1e-3, 2e-3
    model = _arm()
    sim = simulate("arm", tmp_path, model=model,
                   config=SimConfig(poses=6, motion=QUICK,
                                    truth=RobotTruth(posture_error=(s_p, s_r))))
    truth = sim.truth
    xi = np.array(truth["posture_xi"])
    assert xi.shape == (6, 6) and truth["posture_error"] == [s_p, s_r]
    whitened = float(np.sum((xi[:, :3] / s_p) ** 2) + np.sum((xi[:, 3:] / s_r) ** 2))
    dof = xi.size
    assert stats.chi2.ppf(5e-4, dof) < whitened < stats.chi2.ppf(1 - 5e-4, dof)
    data = model.createData()
    T_ba, T_et = np.array(truth["T_ba"]), np.array(truth["T_et"])
    for k, hold in enumerate(truth["static_poses"]):
        q = np.array([hold["joints"]["j1"], hold["joints"]["j2"]])
        pin.framesForwardKinematics(model, data, q)
        T_ae = data.oMf[model.getFrameId("ee")].homogeneous
        expected = np.array(hold["T_wb"]) @ T_ba @ T_ae @ T_et @ lie.se3_exp(xi[k])
        np.testing.assert_allclose(np.array(hold["T_wt"]), expected, atol=1e-12)


def test_an_occlusion_given_is_in_the_truth(tmp_path: Path) -> None:
    sensors = SensorModel(occlusions_per_minute=0.0, extra_occlusions=(("tool", 5.0, 5.4),))
    sim = simulate("arm", tmp_path, config=SimConfig(poses=2, motion=QUICK, sensors=sensors))
    assert sim.truth["occlusions_s"] == {"base": [], "tool": [[5.0, 5.4]]}

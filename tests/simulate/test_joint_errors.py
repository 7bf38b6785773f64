"""The simulated true robot's joint geometry: placement errors and encoder offsets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.io import JointTopic, Recording
from casadi_calib.simulate import (
    RobotTruth,
    SimConfig,
    default_model,
    random_joint_errors,
    simulate,
)
from casadi_calib.simulate.joint_errors import perturbed_model
from tests.simulate.test_simulate import QUICK, small_arm
from tests.stats import variance_ratio_band

XI = {
    "j1": (4e-4, -2e-4, 3e-4, 6e-4, -5e-4, 2e-4),
    "j2": (-3e-4, 5e-4, 1e-4, -4e-4, 3e-4, 7e-4),
}
DQ = {"j1": 0.02, "j2": -0.015}


def _translation(x: float, y: float, z: float) -> np.ndarray:
    return np.asarray(lie.transform(np.eye(3), np.array([x, y, z])))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return np.asarray(lie.transform(lie.so3_exp(axis * angle), np.zeros(3)))


def _small_arm_T_ae(q_true: np.ndarray) -> np.ndarray:
    """small_arm's flange pose written out by hand, each origin right-perturbed:
    P1 exp(xi1) Rz(q1) P2 exp(xi2) Ry(q2) T_2e."""
    z, y = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    return np.asarray(
        _translation(0.1, 0.0, 0.2) @ lie.se3_exp(np.array(XI["j1"])) @ _rotation(z, q_true[0])
        @ _translation(0.0, 0.0, 0.4) @ lie.se3_exp(np.array(XI["j2"])) @ _rotation(y, q_true[1])
        @ _translation(0.0, 0.0, 0.3)
    )


def test_tool_poses_are_the_true_robots_kinematics_at_the_read_angles_plus_offsets(
    tmp_path: Path,
) -> None:
    truth_cfg = RobotTruth(
        joint_placement_xi=tuple(XI.items()), joint_offsets=tuple(DQ.items())
    )
    model = small_arm()
    sim = simulate("arm", tmp_path, model=model,
                   config=SimConfig(poses=3, motion=QUICK, truth=truth_cfg))
    truth = sim.truth
    assert json.loads(sim.truth_path.read_text()) == truth
    assert truth["joint_placement_xi"] == {k: list(v) for k, v in XI.items()}
    assert truth["joint_offsets"] == DQ
    T_ba, T_et = np.array(truth["T_ba"]), np.array(truth["T_et"])
    nominal = small_arm()
    data = nominal.createData()

    with Recording(sim.bag) as rec:
        q_stream = rec.read({"q": JointTopic("/joint_states")})["q"]
    for hold in truth["static_poses"]:
        q_meas = np.array([hold["joints"]["j1"], hold["joints"]["j2"]])
        q_true = q_meas + np.array([DQ["j1"], DQ["j2"]])
        T_wt = np.array(hold["T_wb"]) @ T_ba @ _small_arm_T_ae(q_true) @ T_et
        np.testing.assert_allclose(np.array(hold["T_wt"]), T_wt, atol=1e-12)
        # the model's own kinematics at the read angles miss it by the errors' size
        pin.framesForwardKinematics(nominal, data, q_meas)
        T_ae_model = data.oMf[nominal.getFrameId("ee")].homogeneous
        miss = np.array(hold["T_wb"]) @ T_ba @ T_ae_model @ T_et
        assert np.linalg.norm(miss[:3, 3] - T_wt[:3, 3]) > 5e-3
        # the encoders published q_true - dq (1e-5 rad noise, averaged over the hold)
        inside = (q_stream.t_ns > hold["start_ns"] + 5e8) & (q_stream.t_ns < hold["stop_ns"])
        order = [list(q_stream.names).index(n) for n in ("j1", "j2")]
        read = q_stream.position[inside][:, order].mean(axis=0)
        np.testing.assert_allclose(read, q_meas, atol=2e-5)


def test_errors_on_other_joints_are_refused(tmp_path: Path) -> None:
    for truth_cfg, word in (
        (RobotTruth(joint_offsets=(("front_left_wheel", 0.1),)), "front_left_wheel"),
        (RobotTruth(joint_placement_xi=(("nope", (0.0,) * 6),)), "nope"),
        (RobotTruth(joint_offsets=(("j1", 0.1), ("j1", 0.2))), "twice"),
    ):
        with pytest.raises(InputError, match=word):
            simulate("arm", tmp_path, model=small_arm(),
                     config=SimConfig(poses=2, motion=QUICK, truth=truth_cfg))
    with pytest.raises(InputError, match="6 finite"):
        perturbed_model(small_arm(), (("j1", (0.0, 1.0)),), ("j1", "j2"))  # type: ignore[arg-type]


def test_random_errors_have_the_asked_sizes() -> None:
    model = default_model()
    arm = [n for n in model.names[1:] if model.joints[model.getJointId(n)].nq == 1][:6]
    rng = np.random.default_rng(3)
    xi, dq = [], []
    for _ in range(100):
        placements, offsets = random_joint_errors(model, arm, rng, 3e-4, 5e-4, 1e-3)
        assert [n for n, _ in placements] == arm == [n for n, _ in offsets]
        xi += [v for _, v in placements]
        dq += [d for _, d in offsets]
    X, D = np.array(xi), np.array(dq)
    for values, sigma in ((X[:, :3], 3e-4), (X[:, 3:], 5e-4), (D, 1e-3)):
        lo, hi = variance_ratio_band(values.size, 1e-4)  # zero mean known: dof = size
        ratio = float(np.mean(np.square(values))) / sigma**2
        assert lo < ratio < hi, (sigma, ratio)
    with pytest.raises(InputError, match="no joint 'nope'"):
        random_joint_errors(model, ["nope"], rng)


def test_cli_simulate_with_joint_errors_writes_them_into_the_truth(tmp_path: Path) -> None:
    from casadi_calib.cli import main
    from casadi_calib.simulate.scenarios import joint_error_truth

    assert main(["simulate", "arm", "--out", str(tmp_path), "--seed", "2", "--joint-errors"]) == 0
    truth = json.loads((tmp_path / "recordings" / "arm.truth.json").read_text())
    expected = joint_error_truth(2)
    assert truth["joint_offsets"] == dict(expected.joint_offsets)
    assert truth["joint_placement_xi"] == {n: list(v) for n, v in expected.joint_placement_xi}
    assert set(truth["joint_offsets"]) == set(truth["arm_joints"])
    # the same robot in every recording of the example (the base's too)
    base = json.loads((tmp_path / "recordings" / "base_rotation.truth.json").read_text())
    assert base["joint_offsets"] == truth["joint_offsets"]
    assert joint_error_truth(3).joint_offsets != expected.joint_offsets
    with pytest.raises(SystemExit):
        main(["simulate", "--layout", "tf", "--out", str(tmp_path / "x"), "--joint-errors"])


def test_the_refusals_name_the_key_the_joint_and_the_arm_s_joints(tmp_path: Path) -> None:
    with pytest.raises(InputError) as raised:
        perturbed_model(small_arm(), (("j9", (0.0,) * 6), ("j8", (0.0,) * 6)), ("j1", "j2"))
    assert str(raised.value) == (
        "joint_placement_xi: 'j9', 'j8' not a moving arm joint (j1, j2)")
    with pytest.raises(InputError) as raised:
        simulate("arm", tmp_path / "out", model=small_arm(), config=SimConfig(
            poses=2, motion=QUICK, truth=RobotTruth(joint_offsets=(("j1", float("nan")),))))
    assert str(raised.value) == "joint_offsets of 'j1': a finite number, got nan"
    assert not (tmp_path / "out").exists()  # a refused request writes nothing


def test_the_default_errors_are_0_3_mm_0_5_mrad_and_1_mrad_or_0_6_mm_for_a_slide() -> None:
    """The defaults the doc gives (a few tenths of a mm and mrad): ``v ~ N(0, (3e-4 m)^2 I)``,
    ``w ~ N(0, (5e-4 rad)^2 I)``, ``dq ~ N(0, (1e-3 rad)^2)``, a prismatic joint's ``dq`` scaled
    by ``3e-4 / 5e-4`` (so ``(6e-4 m)^2``); each mean square against its sigma^2 in the
    chi2 band of its count (zero mean known)."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "turn")
    model.addJoint(j1, pin.JointModelPZ(), pin.SE3.Identity(), "slide")
    rng = np.random.default_rng(5)
    draws = [random_joint_errors(model, ["turn", "slide"], rng) for _ in range(300)]
    xi = np.array([v for placements, _ in draws for _, v in placements])
    dq = np.array([[d for _, d in offsets] for _, offsets in draws])
    for values, sigma in ((xi[:, :3], 3e-4), (xi[:, 3:], 5e-4), (dq[:, 0], 1e-3),
                          (dq[:, 1], 1e-3 * 3e-4 / 5e-4)):
        lo, hi = variance_ratio_band(values.size, 1e-4)
        ratio = float(np.mean(np.square(values))) / sigma**2
        assert lo < ratio < hi, (sigma, ratio)

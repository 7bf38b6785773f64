"""Arm mount and tool calibration on a simulated UR10 on a planar base, with known truth."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.arm import (
    FLANGE_COORDINATES,
    ArmCalibrator,
    calibrate_arm,
    flange_coordinates,
)
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.calibrations.hand_eye import project_rotation, solve_ax_yb
from casadi_calib.engine import variance
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block
from casadi_calib.errors import (
    ChainWarning,
    DataError,
    FitQualityWarning,
    GaugeWarning,
    IdentifiabilityWarning,
    InputError,
    ProblemError,
    WeakParameterWarning,
)
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf, random_q
from tests.stats import variance_ratio_band

SP, SR = 5e-4, 1e-3  # mocap noise per sample: m, rad
T_BA = lie.transform(
    lie.rpy_to_rotation(np.array([0.01, -0.02, 1.6])), np.array([0.31, -0.04, 0.72])
)
T_ET = lie.transform(lie.rpy_to_rotation(np.array([0.1, 0.05, -0.3])), np.array([0.01, 0.03, 0.17]))
MIDDLE = ["shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint"]


@pytest.fixture(scope="module")
def model() -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"))


@pytest.fixture(scope="module")
def calibrator(model: Any) -> ArmCalibrator:
    return ArmCalibrator(model)


def simulate(
    rng: np.random.Generator,
    cal: ArmCalibrator,
    n: int = 100,
    q: np.ndarray | None = None,
    dq: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q (N, 6), q_b (N, 3), measured T_wt (N, 4, 4) with the mocap noise."""
    if q is None:
        q = np.stack([random_q(cal.model, rng) for _ in range(n)])
    n = len(q)
    q_b = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    T_wb = planar_base(q_b)
    offsets = np.zeros(6) if dq is None else dq
    T_ae = cal.fk_poses(q + offsets)
    noise = lie.transform(lie.so3_exp(SR * rng.normal(size=(n, 3))), SP * rng.normal(size=(n, 3)))
    return q, q_b, T_wb @ T_BA @ T_ae @ T_ET @ noise


def within(result: Any, name: str, truth: np.ndarray, k: float = 4.0) -> np.ndarray:
    z = lie.pose_error(result[name].value, truth) / result[name].std
    assert np.all(np.abs(z) < k), (name, z)
    return z


def test_closed_form_start_needs_no_prior(calibrator: ArmCalibrator) -> None:
    rng = np.random.default_rng(70)
    q, q_b, T_wt = simulate(rng, calibrator)
    T_wb = planar_base(q_b)
    start = calibrator.closed_form(q, T_wt, T_wb)
    # The linear start is already within a few mm / mrad of the truth.
    assert np.all(np.abs(lie.pose_error(start["T_ba"], T_BA)) < 0.01)
    assert np.all(np.abs(lie.pose_error(start["T_et"], T_ET)) < 0.01)
    res = calibrator.solve(q, T_wt, q_b=q_b)
    within(res.result, "T_ba", T_BA)
    within(res.result, "T_et", T_ET)
    assert res.result.identifiability.determined
    # The measured base poses give the same answer as the planar coordinates.
    by_pose = calibrator.solve(q, T_wt, T_wb=T_wb)
    np.testing.assert_allclose(by_pose.T_ba, res.T_ba, atol=1e-9)
    # Exact data: the linear solution is exact.
    A = calibrator.fk_poses(q)
    X, Y = solve_ax_yb(A, T_BA @ A @ T_ET)
    np.testing.assert_allclose(X, T_ET, atol=1e-9)
    np.testing.assert_allclose(Y, lie.se3_inverse(T_BA), atol=1e-9)


def test_default_solve_passes_over_the_samples(
    calibrator: ArmCalibrator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The default path (closed-form start) prepares the samples once and then makes one
    Gauss-Newton pass per point of IPOPT (the start and each iterate); the residual reports
    before and after come with the first and the last pass, the covariance with the last."""
    from casadi_calib.engine.evaluation import Chunked, Evaluator
    from casadi_calib.engine.problem import Problem

    called: list[str] = []
    original = Chunked.__call__

    def spy(self: Chunked, *args: Any, **kwargs: Any) -> Any:
        called.append(self.function.name().split("_")[1])
        return original(self, *args, **kwargs)

    made: list[Evaluator] = []
    evaluator = Problem.evaluator

    def keep(self: Problem, sampled: Any) -> Evaluator:
        made.append(evaluator(self, sampled))
        return made[-1]

    monkeypatch.setattr(Chunked, "__call__", spy)
    monkeypatch.setattr(Problem, "evaluator", keep)
    q, q_b, T_wt = simulate(np.random.default_rng(71), calibrator)
    result = calibrator.solve(q, T_wt, q_b=q_b).result
    assert result.iterations >= 1
    assert called == ["prepare"] + ["gauss"] * (result.iterations + 1)
    assert {id(e) for e in made} == {id(made[0])}  # the start's evaluator is the solve's
    assert made[0].passes == result.iterations + 1


def test_reported_sigma_matches_monte_carlo(calibrator: ArmCalibrator) -> None:
    rng = np.random.default_rng(5)
    errors, stds = [], []
    runs = 150
    for _ in range(runs):
        q, q_b, T_wt = simulate(rng, calibrator, n=30)
        res = calibrator.solve(q, T_wt, q_b=q_b).result
        errors.append(
            np.r_[lie.pose_error(res["T_ba"].value, T_BA), lie.pose_error(res["T_et"].value, T_ET)]
        )
        stds.append(np.r_[res["T_ba"].std, res["T_et"].std])
    # Each run has its own configurations and sigmas: the errors in units of their own reported
    # sigma must have unit spread. 150 draws estimate it to 1/sqrt(300) = 5.8 % (1 sigma); for
    # 12 components allow 3.5 sigma.
    z = np.array(errors) / np.array(stds)
    np.testing.assert_allclose(np.std(z, axis=0, ddof=1), 1.0, rtol=0.2)
    assert np.all(np.abs(z.mean(axis=0)) < 4 / np.sqrt(runs))  # unbiased


@pytest.mark.parametrize("seed", [72, 73])
def test_converges_from_starts_far_off(calibrator: ArmCalibrator, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q, q_b, T_wt = simulate(rng, calibrator)

    def off(T: np.ndarray) -> np.ndarray:
        axis = rng.normal(size=3)
        direction = rng.normal(size=3)
        step = lie.transform(
            lie.so3_exp(np.radians(45) * axis / np.linalg.norm(axis)),
            0.25 * direction / np.linalg.norm(direction),
        )
        return np.asarray(T @ step)

    initial = {"T_ba": off(T_BA), "T_et": off(T_ET)}
    res = calibrator.solve(q, T_wt, q_b=q_b, initial=initial)
    within(res.result, "T_ba", T_BA)
    within(res.result, "T_et", T_ET)
    reference = calibrator.solve(q, T_wt, q_b=q_b)
    np.testing.assert_allclose(res.T_et, reference.T_et, atol=1e-8)


def test_known_height_holds_and_pulls_consistently(model: Any) -> None:
    rng = np.random.default_rng(74)
    free = ArmCalibrator(model)
    q, q_b, T_wt = simulate(rng, free)
    unconstrained = free.solve(q, T_wt, q_b=q_b).result
    sigma_z = float(np.sqrt(unconstrained["T_ba"].covariance[:3, :3][2] @ T_BA[2, :3] ** 2))
    z_known = float(T_BA[2, 3] + 3 * sigma_z)
    fixed = ArmCalibrator(model, constraints=[Constraint.named("T_ba.z", equals=z_known)])
    constrained = fixed.solve(q, T_wt, q_b=q_b).result
    assert abs(constrained["T_ba"].xyz[2] - z_known) < 1e-9
    # Linear prediction: the constrained estimate moves by -Sigma g (g^T Sigma g)^-1 dz.
    Sigma = unconstrained.covariance
    g = np.zeros(12)
    g[:3] = unconstrained["T_ba"].value[2, :3]  # dz / dxi_v for T = T_hat exp(xi)
    dz = unconstrained["T_ba"].xyz[2] - z_known
    predicted = -Sigma @ g * dz / (g @ Sigma @ g)
    moved = np.r_[
        lie.pose_error(unconstrained["T_ba"].value, constrained["T_ba"].value),
        lie.pose_error(unconstrained["T_et"].value, constrained["T_et"].value),
    ]
    std = np.sqrt(np.diag(Sigma))
    np.testing.assert_allclose(moved / std, predicted / std, atol=0.05)
    # The constrained covariance has no variance left along the constraint.
    g[:3] = constrained["T_ba"].value[2, :3]
    assert g @ constrained.covariance @ g < 1e-12 * (g @ Sigma @ g)


def test_single_transform_modes(model: Any) -> None:
    rng = np.random.default_rng(75)
    both = ArmCalibrator(model)
    q, q_b, T_wt = simulate(rng, both)
    ref = both.solve(q, T_wt, q_b=q_b).result
    tool_only = ArmCalibrator(model, mode="T_et", T_ba=T_BA).solve(q, T_wt, q_b=q_b)
    within(tool_only.result, "T_et", T_ET)
    np.testing.assert_array_equal(tool_only.T_ba, T_BA)
    assert np.all(tool_only.result["T_et"].std <= ref["T_et"].std * (1 + 1e-9))
    mount_only = ArmCalibrator(model, mode="T_ba", T_et=T_ET).solve(q, T_wt, q_b=q_b)
    within(mount_only.result, "T_ba", T_BA)
    assert mount_only.result.labels == (
        "T_ba.x",
        "T_ba.y",
        "T_ba.z",
        "T_ba.rx",
        "T_ba.ry",
        "T_ba.rz",
    )
    with pytest.raises(InputError, match="T_ba is known"):
        ArmCalibrator(model, mode="T_et")


def test_prior_and_bounds_through_the_engine(model: Any) -> None:
    rng = np.random.default_rng(76)
    block = SE3Block("T_ba", T_BA, prior=Prior(sigma=[1e-4] * 3 + [1e-4] * 3))
    cal = ArmCalibrator(model, T_ba=block)
    q, q_b, T_wt = simulate(rng, cal, n=30)
    res = cal.solve(q, T_wt, q_b=q_b)
    within(res.result, "T_ba", T_BA)
    within(res.result, "T_et", T_ET)
    assert np.all(res.result["T_ba"].std < 1e-4)
    bounded = SE3Block("T_ba", T_BA, lower={"z": -1e-4}, upper={"z": 1e-4})
    res = ArmCalibrator(model, T_ba=bounded).solve(q, T_wt, q_b=q_b)
    assert abs(lie.pose_error(T_BA, res.T_ba)[2]) <= 1e-4 + 1e-12


def test_joint_offsets_identifiability(model: Any) -> None:
    rng = np.random.default_rng(77)
    dq = np.array([0.0, 0.004, -0.003, 0.002, 0.005, 0.0])
    cal = ArmCalibrator(model, joint_offsets=MIDDLE)
    q, q_b, T_wt = simulate(rng, cal, n=150, dq=dq)
    res = cal.solve(q, T_wt, q_b=q_b)
    est = res.result["dq"]
    assert res.joint_offsets is not None
    assert np.all(np.abs(res.joint_offsets - dq)[1:5] < 4 * est.std[1:5])
    assert est.std[0] == 0 and est.std[5] == 0
    within(res.result, "T_ba", T_BA)
    ungauged = ArmCalibrator(model, joint_offsets=True, hold_gauge=False)
    with pytest.warns(IdentifiabilityWarning) as record:
        ungauged.solve(q, T_wt, q_b=q_b)
    text = " ".join(str(w.message) for w in record)
    assert "dq.shoulder_pan_joint" in text and "dq.wrist_3_joint" in text
    assert "dq.elbow_joint" not in text


def test_joint_offsets_that_the_frames_absorb_are_held(model: Any) -> None:
    """All offsets asked for: the first and last, which T_ba.rz and T_et absorb, are found from
    the Jacobian's null space and held; the rest, T_ba and T_et are determined."""
    rng = np.random.default_rng(77)
    dq = np.array([0.0, 0.004, -0.003, 0.002, 0.005, 0.0])
    every = ArmCalibrator(model, joint_offsets=True)
    assert every.held_offsets == ("shoulder_pan_joint", "wrist_3_joint")
    q, q_b, T_wt = simulate(rng, every, n=150, dq=dq)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = every.solve(q, T_wt, q_b=q_b)
    assert [type(w.message) for w in caught] == [GaugeWarning], [str(w.message) for w in caught]
    assert "dq.shoulder_pan_joint, dq.wrist_3_joint" in str(caught[0].message)
    assert res.held_offsets == every.held_offsets and res.result.status == "ok"
    assert res.result.identifiability.determined and not res.result.identifiability.null_directions
    est = res.result["dq"]
    assert est.std[0] == 0 and est.std[5] == 0 and np.all(est.std[1:5] < 1e-3)
    assert np.all(np.abs(res.joint_offsets - dq)[1:5] < 4 * est.std[1:5])  # type: ignore[operator]
    within(res.result, "T_ba", T_BA)
    within(res.result, "T_et", T_ET)
    assert np.all(res.result["T_et"].std[3:] < np.radians(0.1))
    # With T_ba known only the last offset is a gauge.
    tool_only = ArmCalibrator(model, mode="T_et", T_ba=T_BA, joint_offsets=True)
    assert tool_only.held_offsets == ("wrist_3_joint",)


def test_joints_off_the_chain_are_named_once_not_as_a_gauge() -> None:
    """Issue 27: a Panda with its two finger joints (below the hand, off panda_link0 ->
    panda_link8): "offsets" estimates the 7 arm joints' offsets, holds the two a frame absorbs
    (joint1, joint7: a gauge) and names the fingers once as not on the chain, not as gauge."""
    from casadi_calib.robot.model import load_urdf_string
    from casadi_calib.simulate.layouts import panda_urdf

    panda = load_urdf_string(panda_urdf())
    cal = ArmCalibrator(panda, arm_base="panda_link0", ee="panda_link8", kinematics="offsets")
    assert cal.off_chain == ("panda_finger_joint1", "panda_finger_joint2")
    assert cal.held_offsets == ("panda_joint1", "panda_joint7")
    rng = np.random.default_rng(81)
    q = np.stack([random_q(panda, rng) for _ in range(60)])
    noise = lie.transform(lie.so3_exp(SR * rng.normal(size=(60, 3))),
                          SP * rng.normal(size=(60, 3)))
    T_wt = T_BA @ cal.fk_poses(q) @ T_ET @ noise
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = cal.solve(q, T_wt)
    chain = [str(w.message) for w in caught if issubclass(w.category, ChainWarning)]
    gauge = [str(w.message) for w in caught if issubclass(w.category, GaugeWarning)]
    assert len(chain) == 1 and "not on the chain panda_link0 -> panda_link8" in chain[0]
    assert chain[0].endswith(": panda_finger_joint1, panda_finger_joint2")
    assert len(gauge) == 1 and "dq.panda_joint1, dq.panda_joint7;" in gauge[0]
    assert "finger" not in gauge[0]
    assert res.held_offsets == ("panda_joint1", "panda_joint7")
    est = res.result["dq"]
    std = dict(zip(est.components, est.std, strict=True))
    value = dict(zip(est.components, np.ravel(est.value), strict=True))
    for name in ("panda_joint1", "panda_joint7", *cal.off_chain):
        assert std[name] == 0 and value[name] == 0, name
    for name in (f"panda_joint{i}" for i in range(2, 7)):  # the truth: no offset
        assert 0 < std[name] < 1e-2 and abs(value[name]) < 4 * std[name], name
    within(res.result, "T_ba", T_BA)


def test_joints_in_the_wrong_order_are_suspect(calibrator: ArmCalibrator) -> None:
    rng = np.random.default_rng(80)
    q, q_b, T_wt = simulate(rng, calibrator, n=40)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert calibrator.solve(q, T_wt, q_b=q_b).result.status == "ok"
    swapped = q[:, [0, 1, 3, 2, 4, 5]]  # elbow and wrist 1 listed the other way round
    with pytest.warns(FitQualityWarning, match="joints listed in the wrong order"):
        res = calibrator.solve(swapped, T_wt, q_b=q_b)
    assert res.result.status == "suspect" and res.result.chi2 > 100 * res.result.dof


def test_weak_components_are_named(model: Any) -> None:
    """Four samples, 50 mm of noise: T_et's components are weaker than the useful scale."""
    rng = np.random.default_rng(81)
    s = 5e-2  # m, rad
    cal = ArmCalibrator(model, sigma_position=s, sigma_rotation=s)
    q = np.stack([random_q(model, rng) for _ in range(4)])
    q_b = np.zeros((4, 3))
    noise = lie.transform(lie.so3_exp(s * rng.normal(size=(4, 3))), s * rng.normal(size=(4, 3)))
    T_wt = T_BA @ cal.fk_poses(q) @ T_ET @ noise
    with pytest.warns(WeakParameterWarning, match=r"T_et\.x 1-sigma [\d.]+ mm \(> 10 mm\)"):
        res = cal.solve(q, T_wt, q_b=q_b, initial={"T_ba": T_BA, "T_et": T_ET})
    assert "T_et.x" in res.result.weak
    quiet = ArmCalibrator(model, sigma_position=s, sigma_rotation=s, weak=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error", WeakParameterWarning)
        quiet.solve(q, T_wt, q_b=q_b, initial={"T_ba": T_BA, "T_et": T_ET})


def test_wrist_that_never_rotates_is_flagged(calibrator: ArmCalibrator) -> None:
    """Lift, elbow and wrist 1 turn about parallel axes; keeping their sum constant and the other
    joints still, the tool translates without ever changing its orientation."""
    rng = np.random.default_rng(78)
    q = np.zeros((40, 6))
    q[:, 0] = 0.3
    q[:, 1] = rng.uniform(-1.5, -0.5, 40)
    q[:, 2] = rng.uniform(0.5, 1.5, 40)
    q[:, 3] = -1.0 - q[:, 1] - q[:, 2]
    q[:, 4] = 0.7
    _, q_b, T_wt = simulate(rng, calibrator, q=q)
    with pytest.raises(DataError, match="closed-form start"):
        calibrator.solve(q, T_wt, q_b=q_b)
    with pytest.warns(IdentifiabilityWarning, match="not determined"):
        res = calibrator.solve(q, T_wt, q_b=q_b, initial={"T_ba": T_BA, "T_et": T_ET})
    assert not res.result.identifiability.determined


def test_closed_form_start_does_not_scale_with_the_given_sigma(model: Any) -> None:
    """Issue 27: with a given sigma_rotation of 0.1 rad the excitation test asked for 1 rad RMS
    and refused samples turning 0.56 rad. The test is on the noise-free kinematics: the start
    comes out whatever the sigma (and within 10 mrad / 10 mm of the truth, as with the default
    sigma), while a motion about one axis (and a few mrad about another) is refused even with
    a tiny sigma."""
    from casadi_calib.calibrations.hand_eye import weakest_rotation_axis

    rng = np.random.default_rng(81)
    loose = ArmCalibrator(model, sigma_position=0.05, sigma_rotation=0.1)
    q, q_b, T_wt = simulate(rng, loose, n=20)
    _, rms = weakest_rotation_axis(loose.fk_poses(q)[:, :3, :3])
    assert 0.1 < rms < 1.0  # below the former 10 sigma = 1 rad
    start = loose.closed_form(q, T_wt, planar_base(q_b))
    assert np.all(np.abs(lie.pose_error(start["T_ba"], T_BA)) < 0.01)
    assert np.all(np.abs(lie.pose_error(start["T_et"], T_ET)) < 0.01)
    tight = ArmCalibrator(model, sigma_position=1e-6, sigma_rotation=1e-6)
    q1 = np.zeros((20, 6))
    q1[:, 0] = 0.3
    q1[:, 1] = rng.uniform(-1.5, -0.5, 20)
    q1[:, 2] = rng.uniform(0.5, 1.5, 20)
    q1[:, 3] = -1.0 - q1[:, 1] - q1[:, 2]
    q1[:, 4] = 0.7 + rng.uniform(-0.5, 0.5, 20)  # the wrist turns about one axis,
    q1[:, 5] = rng.uniform(-0.004, 0.004, 20)  # and by a few mrad about another
    _, q1_b, T1_wt = simulate(rng, tight, q=q1)
    _, rms = weakest_rotation_axis(tight.fk_poses(q1)[:, :3, :3])
    assert 1e-4 < rms < 0.01  # above the former 10 sigma = 1e-5 rad, below 10 mrad
    with pytest.raises(DataError, match="samples barely rotate"):
        tight.closed_form(q1, T1_wt, planar_base(q1_b))


def test_bad_input(model: Any, calibrator: ArmCalibrator) -> None:
    rng = np.random.default_rng(79)
    q, q_b, T_wt = simulate(rng, calibrator, n=10)
    with pytest.raises(InputError, match=r"\(N, 6\)"):
        calibrator.solve(q[:, :5], T_wt)
    with pytest.raises(InputError, match="T_wt"):
        calibrator.solve(q, T_wt[:5])
    with pytest.raises(InputError, match="not both"):
        calibrator.solve(q, T_wt, q_b=q_b, T_wb=planar_base(q_b))
    with pytest.raises(InputError, match="mode"):
        ArmCalibrator(model, mode="tool")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="unknown coordinates"):
        ArmCalibrator(model, joint_offsets=["nope"])
    with pytest.raises(ProblemError, match="fixed"):
        ArmCalibrator(
            model, mode="T_et", T_ba=T_BA, constraints=[Constraint.named("T_ba.z", equals=0.7)]
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = calibrate_arm(model, q, T_wt, q_b=q_b)
    within(res.result, "T_et", T_ET)


def test_arm_base_and_ee_swapped_is_suspect(model: Any, calibrator: ArmCalibrator) -> None:
    rng = np.random.default_rng(82)
    q, q_b, T_wt = simulate(rng, calibrator, n=40)
    swapped = ArmCalibrator(model, arm_base="ee", ee="arm_base")
    with pytest.warns(FitQualityWarning, match="frames swapped"):
        res = swapped.solve(q, T_wt, q_b=q_b)
    assert res.result.status == "suspect"


def test_chain_covariance_matches_monte_carlo(model: Any, calibrator: ArmCalibrator) -> None:
    """Window means of the tool and of the base (standing 1.6 m from the world origin, the arm
    reaching ~1 m): each with the covariance of a mean of ~100 messages. The reported
    covariance of T_ba and T_et against the Monte Carlo spread, through the mean of
    e^T Sigma^-1 e / 12 over the draws (chi-square, 12 x draws dof); the base's rotation
    noise at the lever arm dominates the tool residual."""
    rng = np.random.default_rng(60)
    windows, draws = 10, 150
    q = np.stack([random_q(model, rng) for _ in range(windows)])
    T_wb = np.broadcast_to(planar_base(np.array([[1.5, -0.6, 0.4]])), (windows, 4, 4))
    T_wt = T_wb @ T_BA @ calibrator.fk_poses(q) @ T_ET
    per_message = np.diag([3e-4, 3e-4, 4e-4, 1e-3, 1e-3, 1.5e-3]) ** 2
    cov_t = np.stack([per_message / n for n in rng.uniform(60, 140, windows)])
    cov_b = np.stack([per_message / n for n in rng.uniform(60, 140, windows)])

    def perturbed(T: np.ndarray, cov: np.ndarray) -> np.ndarray:
        xi = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(len(T), 6)))
        return np.asarray(T @ np.asarray(lie.se3_exp(xi)).reshape(-1, 4, 4))

    z2 = []
    for _ in range(draws):
        cal = calibrator.solve(
            q, perturbed(T_wt, cov_t), T_wb=perturbed(T_wb, cov_b), cov_T_wt=cov_t, cov_T_wb=cov_b
        )
        e = np.r_[lie.pose_error(T_BA, cal.T_ba), lie.pose_error(T_ET, cal.T_et)]
        z2.append(e @ np.linalg.solve(cal.result.covariance, e))
    lo, hi = variance_ratio_band(12 * draws)
    assert lo < np.mean(z2) / 12 < hi, np.mean(z2) / 12
    with pytest.raises(InputError, match="cov_T_wb needs"):
        calibrator.solve(q, T_wt, cov_T_wb=cov_b)
    with pytest.raises(InputError, match="cov_T_wt must be"):
        calibrator.solve(q, T_wt, T_wb=T_wb, cov_T_wt=np.eye(5))


def _solve_ax_yb_stacked(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The former implementation of :func:`solve_ax_yb`: K stacked sample by sample (9N x 18),
    its SVD, then the translations by lstsq on the stacked 3N x 6 system."""
    n = len(A)
    K = np.zeros((9 * n, 18))
    M = np.zeros((3 * n, 6))
    for i in range(n):
        K[9 * i : 9 * i + 9, :9] = np.kron(np.eye(3), A[i, :3, :3])
        K[9 * i : 9 * i + 9, 9:] = -np.kron(B[i, :3, :3].T, np.eye(3))
    v = np.linalg.svd(K, full_matrices=False)[2][-1]
    R_X, R_Y = v[:9].reshape(3, 3, order="F"), v[9:].reshape(3, 3, order="F")
    det = np.linalg.det(R_X)
    scale = np.sign(det) * abs(det) ** (1.0 / 3.0)
    R_X, R_Y = project_rotation(R_X / scale), project_rotation(R_Y / scale)
    rhs = np.zeros(3 * n)
    for i in range(n):
        M[3 * i : 3 * i + 3, :3] = A[i, :3, :3]
        M[3 * i : 3 * i + 3, 3:] = -np.eye(3)
        rhs[3 * i : 3 * i + 3] = R_Y @ B[i, :3, 3] - A[i, :3, 3]
    t = np.linalg.lstsq(M, rhs, rcond=None)[0]
    return np.asarray(lie.transform(R_X, t[:3])), np.asarray(lie.transform(R_Y, t[3:]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_form_normal_equations_match_the_stacked_system(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for n, noise in ((3, 0.0), (40, 1e-3), (1500, 0.05)):
        X = lie.se3_exp(rng.normal(size=6))
        Y = lie.se3_exp(rng.normal(size=6))
        A = lie.se3_exp(2.0 * rng.normal(size=(n, 6)))
        B = lie.se3_inverse(Y) @ A @ X @ lie.se3_exp(noise * rng.normal(size=(n, 6)))
        for new, old in zip(solve_ax_yb(A, B), _solve_ax_yb_stacked(A, B), strict=True):
            np.testing.assert_allclose(new, old, atol=1e-9)


def test_closed_form_summed_in_the_prepare_pass_is_the_closed_form(
    calibrator: ArmCalibrator,
) -> None:
    """The default start reads the closed form's sums off the compiled prepare pass (padding
    excluded: 1300 samples are 3 chunks, the last short): the same start as the closed form on
    the (N, 4, 4) poses, to the rounding of another order of summation."""
    rng = np.random.default_rng(71)
    q, q_b, T_wt = simulate(rng, calibrator, n=1300)
    expected = calibrator.closed_form(q, T_wt, planar_base(q_b))
    cal = calibrator.solve(q, T_wt, q_b=q_b)
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(cal.start[name], expected[name], rtol=0, atol=1e-12)
    # measured base poses: the same
    cal_wb = calibrator.solve(q, T_wt, T_wb=planar_base(q_b))
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(cal_wb.start[name], expected[name], rtol=0, atol=1e-12)


def test_a_pose_that_is_not_rigid_is_named_after_the_prepare_pass(
    calibrator: ArmCalibrator,
) -> None:
    """The poses' rigidity is summed in the compiled prepare pass; a sum above the tolerance
    has every matrix checked, naming the first bad one; near the tolerance but within it (each
    entry within 1e-6, the sum above 1e-12) none is refused."""
    rng = np.random.default_rng(72)
    q, q_b, T_wt = simulate(rng, calibrator, n=700)
    T_wb = planar_base(q_b)
    cases = []
    bad = T_wt.copy()
    bad[417, :3, :3] *= 1 + 1e-4
    cases.append((bad, T_wb, r"T_wt: matrix at index 417 is not a rotation"))
    bad = T_wt.copy()
    bad[5, 3, 3] = 2.0
    cases.append((bad, T_wb, r"T_wt: matrix at index 5 is not homogeneous"))
    bad = T_wt.copy()
    bad[650, :3, :3] = bad[650, :3, :3] @ np.diag([1.0, 1.0, -1.0])  # a reflection
    cases.append((bad, T_wb, r"T_wt: matrix at index 650 is not a rotation .*det = -1"))
    bad_b = T_wb.copy()
    bad_b[33, :3, :3] *= 1.01
    cases.append((T_wt, bad_b, r"T_wb: matrix at index 33 is not a rotation"))
    for T_meas, base, message in cases:
        with pytest.raises(InputError, match=message):
            calibrator.solve(q, T_meas, T_wb=base)
    # each rotation scaled by 1 + 4e-7: |C^T C - I| entries 8e-7 (within 1e-6), their summed
    # squares 3 x 700 x 6.4e-13 = 1.3e-9 above 1e-12: checked one by one, and accepted
    near = T_wt.copy()
    near[:, :3, :3] *= 1 + 4e-7
    cal = calibrator.solve(q, near, T_wb=T_wb)
    assert cal.result.status == "ok"


MP, MR = 2e-3, np.radians(0.2)  # an unmodelled error per sample: m, rad


def simulate_model_error(rng: np.random.Generator, cal: ArmCalibrator, n: int,
                         mp: float = MP, mr: float = MR
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`simulate`, with a random pose error per sample (mp, mr per axis) on top of
    the mocap noise, both on the tool's right."""
    q = np.stack([random_q(cal.model, rng) for _ in range(n)])
    q_b = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    sp, sr = np.hypot(SP, mp), np.hypot(SR, mr)
    error = lie.transform(lie.so3_exp(sr * rng.normal(size=(n, 3))), sp * rng.normal(size=(n, 3)))
    return q, q_b, planar_base(q_b) @ T_BA @ cal.fk_poses(q) @ T_ET @ error


def _nees(c: Any) -> float:
    z = np.concatenate([lie.pose_error(c.result["T_ba"].value, T_BA),
                        lie.pose_error(c.result["T_et"].value, T_ET)])
    return float(z @ np.linalg.solve(c.result.covariance, z))


@pytest.mark.slow  # 80 recordings, each solved 4-6 times by the REML iteration: 4-13 s
def test_an_unmodelled_error_is_estimated_and_in_every_sigma(
    calibrator: ArmCalibrator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 28: a per-sample pose error the sensors' noise does not carry (2 mm / 0.2 deg per
    axis, 4x / 3.5x the mocap's) is estimated by REML within its Monte Carlo error, and the
    1-sigma include it: NEES of T_ba and T_et over 80 seeded recordings of 30 samples inside
    chi-square(12 x 80)'s two-sided 99.9 % band (the weights alone, model_error None, put it
    at about 17x)."""
    # CasADi's virtual machine: compiling this test's own functions to C would be most of its
    # time; the compiled path is tested against the VM to 1e-12 (tests/engine/native/)
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    draws, n = 80, 30
    sigmas, nees = [], 0.0
    for seed in range(draws):
        q, q_b, T = simulate_model_error(np.random.default_rng(seed), calibrator, n)
        c = calibrator.solve(q, T, q_b=q_b, model_error="estimate")
        assert c.model_error is not None and c.model_error.converged
        assert c.result.model_error["tool"] is c.model_error
        sigmas.append(c.model_error.sigma)
        nees += _nees(c)
    s = np.array(sigmas)
    # per draw the variance is estimated from about 3 n - 6 squares: its Monte Carlo mean has a
    # relative 1-sigma of sqrt(2 / (3 n - 6)) / sqrt(draws); 4 of them allowed
    rel = 4 * np.sqrt(2 / (3 * n - 6)) / np.sqrt(draws)
    for got, want in ((np.mean(s[:, 0] ** 2), np.hypot(SP, MP) ** 2 - SP**2),
                      (np.mean(s[:, 1] ** 2), np.hypot(SR, MR) ** 2 - SR**2)):
        assert abs(got / want - 1) < rel, (got, want, rel)
    lo, hi = variance_ratio_band(12 * draws)
    assert lo < nees / (12 * draws) < hi, (nees / (12 * draws), lo, hi)


def test_noise_alone_gives_an_unmodelled_error_consistent_with_zero(
        calibrator: ArmCalibrator) -> None:
    """Issue 28: with the mocap noise alone the estimate is consistent with zero (its variance
    within two of its 1-sigma of 0 in at least 90 % of 40 seeded recordings: about 97.7 %
    expected), the status stays ok, and the 1-sigma stay honest (NEES in its band)."""
    draws, zero, nees = 40, 0, 0.0
    for seed in range(draws):
        q, q_b, T = simulate(np.random.default_rng(100 + seed), calibrator, n=40)
        c = calibrator.solve(q, T, q_b=q_b, model_error="estimate")
        assert c.model_error is not None and c.result.status == "ok", c.result.messages
        zero += int(np.all(c.model_error.consistent_with_zero()))
        nees += _nees(c)
    assert zero >= 0.9 * draws, zero
    lo, hi = variance_ratio_band(12 * draws)
    assert lo < nees / (12 * draws) < hi, (nees / (12 * draws), lo, hi)


def test_a_given_unmodelled_error_weights_the_samples(calibrator: ArmCalibrator) -> None:
    """A given model error is added to every sample's covariance: with the hand sigmas the
    whitened residual is raw / sqrt(sigma^2 + m^2), component by component."""
    q, q_b, T = simulate_model_error(np.random.default_rng(7), calibrator, 30)
    c = calibrator.solve(q, T, q_b=q_b, model_error=(MP, MR))
    assert c.model_error is not None and c.model_error.source == "given"
    r = c.result.residuals["tool"]
    expected = np.array([np.hypot(SP, MP)] * 3 + [np.hypot(SR, MR)] * 3)
    np.testing.assert_allclose(r.raw_after / r.whitened_after, np.broadcast_to(
        expected, r.raw_after.shape), rtol=1e-9)
    with pytest.raises(InputError, match="model_error"):
        calibrator.solve(q, T, q_b=q_b, model_error=(MP,))  # type: ignore[arg-type]


def test_the_estimated_errors_own_uncertainty_widens_every_sigma(
        calibrator: ArmCalibrator) -> None:
    """Issue 28: on 8 samples the unmodelled error's variances rest on few degrees of freedom,
    and every 1-sigma carries their uncertainty: each variance of the estimate-solve is that
    of the same fit with the error given at the estimate (the same weights) times ``f_k`` of
    the t factor (T), with the split ``theta_j dV_k / dtheta_j`` taken here by central
    differences of the given-solves' covariances (engine/variance.py's own tests check (T)
    against scipy); the factor's range is in the record and its text."""
    q, q_b, T = simulate_model_error(np.random.default_rng(3), calibrator, 8)
    c = calibrator.solve(q, T, q_b=q_b, model_error="estimate")
    found = c.model_error
    assert found is not None and np.all(found.sigma > 0) and found.sigma_factor is not None

    def variances(sigma: np.ndarray) -> np.ndarray:
        given = calibrator.solve(q, T, q_b=q_b, model_error=(float(sigma[0]), float(sigma[1])),
                                 initial={"T_ba": c.T_ba, "T_et": c.T_et})
        return np.diag(given.result.covariance)

    theta = found.sigma**2
    V = variances(found.sigma)
    # the fit's own covariance (what the joints' score test and the gains use) is unwidened
    np.testing.assert_allclose(np.diag(c.result.fit_covariance), V, rtol=2e-3)
    D = np.empty((len(V), 2))
    for j in range(2):
        h = np.zeros(2)
        h[j] = 1e-4 * theta[j]
        D[:, j] = theta[j] * (variances(np.sqrt(theta + h)) - variances(np.sqrt(theta - h))) / (
            2 * h[j])
    f = np.array([variance.student_factor(1 - D[k].sum() / V[k], D[k] / V[k], found.dof)
                  for k in range(len(V))])
    assert np.all(f > 1.01), f  # nu 14 and 17 here: 48 residuals, 12 parameters
    np.testing.assert_allclose(np.diag(c.result.covariance), f * V, rtol=2e-3)
    np.testing.assert_allclose(found.sigma_factor, (np.sqrt(f).min(), np.sqrt(f).max()),
                               rtol=2e-3)
    assert "its own uncertainty widens the parameters' 1-sigma x1." in found.describe()
    assert found.as_dict()["sigma_factor"]["max"] == pytest.approx(np.sqrt(f).max(), rel=2e-3)


@pytest.mark.parametrize("joint", [1, 2, 3, 4])
def test_a_joint_offset_left_out_is_suspect_with_the_error_estimated(
        calibrator: ArmCalibrator, joint: int) -> None:
    """Issue 28: a 0.01 rad offset on one of the middle joints with kinematics "none" is
    absorbed by the unmodelled error (1-5 mm, plausible), but the residuals follow that
    joint: the score test of left-out offsets makes it suspect and names it (8 samples, as
    the bundled recording; the first and last joints' offsets are absorbed exactly by T_ba
    and T_et, which is no error)."""
    dq = np.zeros(6)
    dq[joint] = 0.01
    q, q_b, T = simulate(np.random.default_rng(joint), calibrator, n=8, dq=dq)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c = calibrator.solve(q, T, q_b=q_b, model_error="estimate")
    assert c.model_error is not None and not c.model_error.implausible()
    assert c.result.status == "suspect"
    name = coordinate_names(calibrator.model)[joint]
    (message,) = [m for m in c.result.messages if "follow the joint angles" in m]
    assert f"largest dq.{name} " in message
    assert any(issubclass(w.category, FitQualityWarning) for w in caught)


def test_a_mount_height_one_centimetre_off_is_suspect(model: Any) -> None:
    """Issue 28: a known height 1 cm against the data: the unmodelled error takes the misfit
    (a plausible few mm), the score test of the active constraint does not (suspect, the
    constraint named); the true height stays ok."""
    cal = ArmCalibrator(model, constraints=[Constraint.named("T_ba.z", equals=T_BA[2, 3] + 0.01)])
    true = ArmCalibrator(model, constraints=[Constraint.named("T_ba.z", equals=T_BA[2, 3])])
    q, q_b, T = simulate(np.random.default_rng(3), cal, n=30)
    c = cal.solve(q, T, q_b=q_b, model_error="estimate")
    assert c.model_error is not None and not c.model_error.implausible()
    assert c.result.status == "suspect"
    (message,) = [m for m in c.result.messages if "against the data" in m]
    assert "T_ba.z" in message
    assert true.solve(q, T, q_b=q_b, model_error="estimate").result.status == "ok"


def test_an_implausible_unmodelled_error_is_suspect(calibrator: ArmCalibrator) -> None:
    """Joints listed in the wrong order: the estimate (hundreds of mm) is above
    max_model_error, the status suspect and the test text says which side failed."""
    q, q_b, T = simulate(np.random.default_rng(5), calibrator, n=30)
    c = calibrator.solve(q[:, [0, 1, 3, 2, 4, 5]], T, q_b=q_b, model_error="estimate")
    assert c.model_error is not None and c.model_error.implausible()
    assert c.result.status == "suspect"
    test = c.model_error.test()
    assert test is not None and "above 10 mm" in test and test.endswith("implausible")


def test_the_gate_s_mis_specified_setups_stay_suspect_with_the_error_estimated(
        model: Any, calibrator: ArmCalibrator) -> None:
    """Issue 28: the setups the gate's tests flag with the sensors' noise alone (joints in the
    wrong order, arm base and end effector swapped) stay suspect when the unmodelled error is
    estimated: it comes out implausible (above max_model_error), and says so."""
    q, q_b, T_wt = simulate(np.random.default_rng(80), calibrator, n=40)
    swapped = ArmCalibrator(model, arm_base="ee", ee="arm_base")
    for cal, q_used in ((calibrator, q[:, [0, 1, 3, 2, 4, 5]]), (swapped, q)):
        with pytest.warns(FitQualityWarning, match="unmodelled error per sample"):
            res = cal.solve(q_used, T_wt, q_b=q_b, model_error="estimate")
        assert res.result.status == "suspect"
        assert res.model_error is not None and res.model_error.implausible()
    ok = calibrator.solve(q, T_wt, q_b=q_b, model_error="estimate")
    assert ok.result.status == "ok"


def test_measured_flange_poses_solve_as_the_model_s_kinematics(
    calibrator: ArmCalibrator,
) -> None:
    """Without a robot model the samples are the flange poses T_ae: given the model's own
    forward kinematics (Pinocchio, through fk_poses) they are the same samples, so the same
    solution to the solver's precision, and the same 1-sigma."""
    rng = np.random.default_rng(71)
    q, q_b, T_wt = simulate(rng, calibrator, n=40)
    joints = calibrator.solve(q, T_wt, q_b=q_b)
    flange = ArmCalibrator(None)
    assert flange.coordinates == FLANGE_COORDINATES
    T_ae = calibrator.fk_poses(q)
    q_e = flange_coordinates(T_ae)
    np.testing.assert_allclose(flange.fk_poses(q_e), T_ae, rtol=0, atol=1e-15)
    measured = flange.solve(q_e, T_wt, q_b=q_b)
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(lie.pose_error(measured.result[name].value,
                                                  joints.result[name].value), 0, atol=1e-9)
        np.testing.assert_allclose(measured.result[name].std, joints.result[name].std,
                                   rtol=1e-6)
    within(measured.result, "T_ba", T_BA)
    within(measured.result, "T_et", T_ET)


def test_measured_flange_poses_refuse_kinematics_and_bad_poses() -> None:
    with pytest.raises(InputError, match="kinematics need a robot model"):
        ArmCalibrator(None, kinematics="offsets")
    flange = ArmCalibrator(None)
    T = np.broadcast_to(np.eye(4), (5, 4, 4)).copy()
    q_e = flange_coordinates(T)
    q_e[2, 0] = 1.5  # not a rotation
    with pytest.raises(InputError, match="T_ae"):
        flange.solve(q_e, T)


@pytest.mark.slow  # 200 solves: about 10 s
def test_flange_noise_sigma_matches_monte_carlo(calibrator: ArmCalibrator) -> None:
    """Measured flange poses with their own noise (0.3 mm, 1 mrad per sample, about the
    tracker's): weighted by the tracker's covariance plus the flange's carried to the residual
    at a first solve's T_et (kinds/arm_flange.calibrate), the errors in units of their
    reported sigma have unit spread; weighted by the tracker's alone they do not."""
    from casadi_calib.kinds.arm_flange import with_flange_noise

    rng = np.random.default_rng(9)
    flange = ArmCalibrator(None)
    S_t = np.diag([SP**2] * 3 + [SR**2] * 3)
    S_e = np.diag([3e-4**2] * 3 + [1e-3**2] * 3)
    runs, n = 100, 30
    z_both, z_tool = [], []
    for _ in range(runs):
        q, q_b, T_wt = simulate(rng, calibrator, n=n)
        n_e = rng.multivariate_normal(np.zeros(6), S_e, n)
        T_ae = calibrator.fk_poses(q) @ np.asarray(lie.se3_exp(n_e)).reshape(n, 4, 4)
        q_e = flange_coordinates(T_ae)
        tool = np.broadcast_to(S_t, (n, 6, 6))
        first = flange.solve(q_e, T_wt, q_b=q_b, cov_T_wt=tool, gate="off")
        cov = with_flange_noise(tool, S_e, first.T_et)
        res = flange.solve(q_e, T_wt, q_b=q_b, cov_T_wt=cov, gate="off",
                           initial={"T_ba": first.T_ba, "T_et": first.T_et}).result
        for out, r in ((z_both, res), (z_tool, first.result)):
            out.append(np.r_[lie.pose_error(r["T_ba"].value, T_BA),
                             lie.pose_error(r["T_et"].value, T_ET)]
                       / np.r_[r["T_ba"].std, r["T_et"].std])
    # 100 draws estimate each spread to 1/sqrt(200) = 7.1 % (1 sigma): 0.25 is 3.5 sigma
    spread = np.std(np.array(z_both), axis=0, ddof=1)
    np.testing.assert_allclose(spread, 1.0, rtol=0.25)
    assert np.all(np.abs(np.array(z_both).mean(axis=0)) < 4 / np.sqrt(runs))
    assert np.std(np.array(z_tool), axis=0, ddof=1).max() > 1.3  # the flange noise ignored

"""Kinematic calibration (joint placements and offsets) against theory and a simulated robot:
the base-parameter count 4R + 2P + 6 (Everett & Hollerbach), the closed-form Jacobian against
AD, recovery of the retained combinations within their sigma, and sigma against a Monte Carlo."""

from __future__ import annotations

import warnings
from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations import ArmCalibrator, JointFreedom
from casadi_calib.calibrations.arm_kinematics import placement_block
from casadi_calib.calibrations.identifiable import pivoted_qr, reduce
from casadi_calib.calibrations.validation import arm_errors
from casadi_calib.errors import IdentifiabilityWarning, InputError, ModelError
from casadi_calib.robot.kinematics import fk_expression, joint_origin, pinocchio_pose
from casadi_calib.robot.model import bundled_urdf, load_urdf, load_urdf_string, random_q
from casadi_calib.simulate.layouts import panda_urdf
from tests.stats import chi2_quantile, variance_ratio_band

SP, SR = 5e-4, 1e-3  # mocap noise per pose: m, rad
T_BA = lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 1.6])),
                     np.array([0.31, -0.04, 0.72]))
T_ET = lie.transform(lie.rpy_to_rotation(np.array([0.1, 0.05, -0.3])),
                     np.array([0.01, 0.03, 0.17]))


@pytest.fixture(scope="module")
def ur10() -> Any:
    return load_urdf(bundled_urdf("ur10"))


@pytest.fixture(scope="module")
def placements(ur10: Any) -> ArmCalibrator:
    return ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics="placements",
                         T_ba=T_BA, T_et=T_ET, backend="vm")


@pytest.mark.parametrize(("model", "base", "ee", "revolute", "prismatic"), [
    ("ur10", "base_link", "ee", 6, 0),
    ("panda", "panda_link0", "panda_link8", 7, 0),
    # arm7_prismatic: joints 1-7 revolute (3 and 6 about oblique axes, 4 and 6 continuous),
    # then the prismatic finger_right (oblique axis) up to its finger.
    ("arm7_prismatic", "base_link", "finger_right", 7, 1),
])
def test_base_parameter_count_is_4r_2p_6(model: str, base: str, ee: str, revolute: int,
                                        prismatic: int) -> None:
    m = load_urdf_string(panda_urdf()) if model == "panda" else load_urdf(bundled_urdf(model))
    cal = ArmCalibrator(m, arm_base=base, ee=ee, kinematics="placements", backend="vm")
    red = cal.reduction
    assert len(red.retained) == 4 * revolute + 2 * prismatic + 6
    n = revolute + prismatic
    assert len(red.retained) + len(red.held) == 12 + 7 * n
    assert all(c in red.retained for c in cal.reduction.retained if c.startswith("T_"))
    assert sum(c.startswith("T_") for c in red.retained) == 12  # frames kept first
    # Every held column is a combination of the retained ones; the first joint's whole
    # placement is T_ba's.
    assert {f"{placement_block(cal.placed[0])}.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")} \
        <= set(red.held)
    for h in red.held:
        assert any(h in combo for combo in red.combinations.values()), h


def test_offsets_alone_hold_what_the_frames_absorb(ur10: Any) -> None:
    cal = ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics="offsets", backend="vm")
    assert cal.held_offsets == ("shoulder_pan_joint", "wrist_3_joint")
    assert cal.reduction.combinations["T_ba.rz"] == pytest.approx({"dq.shoulder_pan_joint": 1.0})
    assert cal.reduction.combinations["T_et.rz"] == pytest.approx({"dq.wrist_3_joint": 1.0})


def test_a_prior_is_never_held(ur10: Any) -> None:
    joints = {"shoulder_pan_joint": JointFreedom(prior_sigma={"dq": 1e-3, "x": 2e-4}),
              "elbow_joint": JointFreedom(fixed=("rx", "ry"))}
    cal = ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics="placements",
                        joints=joints, backend="vm")
    red = cal.reduction
    assert "dq.shoulder_pan_joint" in red.retained
    assert "P_shoulder_pan_joint.x" in red.retained
    assert "P_elbow_joint.rx" not in red.retained + red.held  # fixed by the user, no candidate
    with pytest.raises(InputError, match=r"joints\.elbow_joint"):
        ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics="placements",
                      joints={"elbow_joint": JointFreedom(fixed=("roll",))}, backend="vm")
    arm7 = load_urdf(bundled_urdf("arm7_prismatic"))
    with pytest.raises(ModelError, match="one path of joints"):
        ArmCalibrator(arm7, arm_base="finger_left", ee="finger_right", kinematics="placements",
                      backend="vm")
    with pytest.raises(InputError, match="joint_offsets"):
        ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics="placements",
                      joint_offsets=True, backend="vm")


def test_pivoted_qr_takes_first_columns_and_breaks_ties_by_rank() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3))
    J = np.column_stack([A, A[:, 0] + A[:, 1], 2 * A[:, 2], 3 * A[:, 2]])
    taken, pivots = pivoted_qr(J, first=[3], rank=[1, 1, 1, 1, 1, 0])
    assert taken[0] == 3 and 5 in taken and 4 not in taken and 2 not in taken
    assert len(taken) == 3 and np.all(pivots > 1e-6)
    red = reduce(J, list("abcdef"), first=["d"], rank={"f": 0, "e": 1, "c": 1})
    assert red.held == ("b", "c", "e") or red.held == ("a", "c", "e")
    assert red.combinations["f"]["e"] == pytest.approx(2 / 3)


@pytest.mark.parametrize(("model", "ee"), [("ur10", "ee"), ("arm7_prismatic", "finger_right")])
def test_closed_form_jacobian_equals_ad(model: str, ee: str) -> None:
    """At random q, random parameters (frames, offsets, placements) and a random measured pose
    (a large error e, so Jl^-1(e) matters), the residual's closed-form Jacobian equals CasADi's."""
    m = load_urdf(bundled_urdf(model))
    cal = ArmCalibrator(m, arm_base="base_link", ee=ee, kinematics="placements",
                        hold_gauge=False, backend="vm")
    term = cal.problem.residuals[0]
    assert term.jacobian is not None
    rng = np.random.default_rng(3)
    widths = [b.tangent_dim for b in cal.blocks]
    delta = ca.SX.sym("delta", sum(widths))
    values: dict[str, Any] = {}
    stepped: dict[str, Any] = {}
    offset = 0
    for b, w in zip(cal.blocks, widths, strict=True):
        if b.name == "dq":
            values[b.name] = ca.DM(rng.normal(0, 0.05, b.dim))
        else:
            values[b.name] = ca.DM(b.nominal @ lie.se3_exp(rng.normal(0, 0.3, 6)))
        stepped[b.name] = b.step(values[b.name], delta[offset:offset + w])
        offset += w
    d = ca.SX.sym("d", 12 + m.nv)
    ad = ca.substitute(ca.jacobian(term.function(stepped, d), delta), delta,
                       ca.DM.zeros(delta.shape[0]))
    both = ca.Function("both", [d], [ad, term.jacobian(values, d)])
    for _ in range(10):
        A = lie.transform(lie.so3_exp(rng.normal(size=3)), rng.normal(size=3))
        J_ad, J_cf = (np.asarray(x) for x in both(np.concatenate([A[:3].T.ravel(),
                                                                   random_q(m, rng)])))
        assert np.abs(J_ad - J_cf).max() < 1e-9


def test_joint_origin_is_the_urdf_origin(ur10: Any) -> None:
    origin = joint_origin(ur10, "shoulder_lift_joint")
    assert origin == pytest.approx(lie.transform(lie.rpy_to_rotation(np.array([np.pi / 2, 0, 0])),
                                                 np.array([0, 0, 0.1273])), abs=1e-15)
    q = random_q(ur10, np.random.default_rng(1))
    nominal = {j: joint_origin(ur10, j) for j in ("elbow_joint", "wrist_2_joint")}
    T = fk_expression(ur10, "ee", ca.SX(q), base="base_link", placements=nominal)
    assert np.asarray(ca.DM(T)) == pytest.approx(pinocchio_pose(ur10, "ee", q, base="base_link"),
                                                 abs=1e-12)


class Robot:
    """The true UR10: its URDF with placement errors (0.3 mm / 0.3 mrad per component) and
    joint offsets (1 mrad), seen by mocap with 0.5 mm / 1 mrad pose noise."""

    def __init__(self, model: Any, joints: list[str], rng: np.random.Generator) -> None:
        self.model = model
        self.xi = {j: rng.normal(0, 3e-4, 6) for j in joints}
        self.dq = rng.normal(0, 1e-3, model.nv)
        true = {j: joint_origin(model, j) @ lie.se3_exp(self.xi[j]) for j in joints}
        q = ca.SX.sym("q", model.nv)
        self.fk = ca.Function("fk", [q], [fk_expression(model, "ee", q, base="base_link",
                                                        placements=true, backend="casadi")])

    def poses(self, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        T = np.asarray(self.fk.map(len(q))((q + self.dq).T)).reshape(4, len(q), 4)
        n = len(q)
        noise = lie.transform(lie.so3_exp(SR * rng.normal(size=(n, 3))),
                              SP * rng.normal(size=(n, 3)))
        return T_BA @ T.transpose(1, 0, 2) @ T_ET @ noise

    def truth(self, label: str) -> float:
        """theta of a label relative to the calibrator's nominal (frames nominal = true)."""
        block, comp = label.split(".")
        if block in ("T_ba", "T_et"):
            return 0.0
        names = ("x", "y", "z", "rx", "ry", "rz")
        if block == "dq":
            from casadi_calib.robot.model import coordinate_names
            return float(self.dq[coordinate_names(self.model).index(comp)])
        joint = next(j for j in self.xi if placement_block(j) == block)
        return float(self.xi[joint][names.index(comp)])


def _estimate(cal: ArmCalibrator, res: Any, labels: tuple[str, ...]) -> np.ndarray:
    """theta of the retained labels relative to the calibrator's nominal values."""
    out = []
    nominal = {b.name: b.nominal for b in cal.blocks}
    nominal["T_ba"], nominal["T_et"] = T_BA, T_ET
    for label in labels:
        block, comp = label.split(".")
        est = res.result[block]
        if block == "dq":
            out.append(float(np.asarray(est.value)[list(est.components).index(comp)]))
        else:
            xi = lie.pose_error(nominal[block], np.asarray(est.value))
            out.append(float(xi[("x", "y", "z", "rx", "ry", "rz").index(comp)]))
    return np.array(out)


def _beta(cal: ArmCalibrator, robot: Robot) -> np.ndarray:
    red = cal.reduction
    return np.array([robot.truth(r) + sum(c * robot.truth(h)
                                          for h, c in red.combinations.get(r, {}).items())
                     for r in red.retained])


def _solve(cal: ArmCalibrator, q: np.ndarray, T: np.ndarray) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        return cal.solve(q, T)


def test_placements_fit_to_the_noise_and_recover_the_base_parameters(
        ur10: Any, placements: ArmCalibrator) -> None:
    rng = np.random.default_rng(5)
    robot = Robot(ur10, placements.placed, rng)
    q = np.stack([random_q(ur10, rng) for _ in range(300)])
    res = _solve(placements, q, robot.poses(q, rng))
    r = res.result
    assert len(r.labels) == 30 and res.reduction.poor == ()
    assert chi2_quantile(5e-4, r.degrees_of_freedom) < r.chi2 < chi2_quantile(1 - 5e-4,
                                                                             r.degrees_of_freedom)
    # Held-out poses: at the noise with placements, far above it with the frames only.
    q_out = np.stack([random_q(ur10, rng) for _ in range(200)])
    T_out = robot.poses(q_out, rng)
    e = lie.pose_error(placements.tool_poses(res, q_out), T_out)
    # The held-out validation reads the calibrated placements too.
    T_wb = np.broadcast_to(np.eye(4), (len(q_out), 4, 4))
    noise = np.tile([SP**2] * 3 + [SR**2] * 3, (len(q_out), 1))
    assert np.allclose(arm_errors(res, placements, q_out, T_out, T_wb, noise)[0], e,
                       rtol=0, atol=1e-12)
    frames = ArmCalibrator(ur10, arm_base="base_link", ee="ee", T_ba=T_BA, T_et=T_ET,
                           backend="vm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        only = frames.solve(q, robot.poses(q, rng))
    e0 = lie.pose_error(frames.tool_poses(only, q_out), T_out)
    lo, hi = variance_ratio_band(e[:, :3].size)
    # The fitted parameters add their own variance, about p / N = 10 % of the noise's.
    assert lo < np.mean(e[:, :3] ** 2) / SP**2 < 1.1 * hi
    assert lo < np.mean(e[:, 3:] ** 2) / SR**2 < 1.1 * hi
    assert np.sqrt(np.mean(e0[:, :3] ** 2)) > 2 * SP
    # The retained parameters are the combinations beta, each within 4.5 sigma.
    labels = res.reduction.retained
    sigma = np.array([r[c.split(".")[0]].std[list(r[c.split(".")[0]].components)
                                             .index(c.split(".")[1])] for c in labels])
    z = (_estimate(placements, res, labels) - _beta(placements, robot)) / sigma
    assert np.all(np.abs(z) < 4.5), dict(zip(labels, np.round(z, 1), strict=True))
    assert res.placements.keys() == set(placements.placed)
    held = [c for c in res.reduction.held if c.startswith("P_wrist_3_joint.")]
    assert held and all(np.asarray(r["P_wrist_3_joint"].std)[
        ("x", "y", "z", "rx", "ry", "rz").index(c.split(".")[1])] == 0 for c in held)


def test_sigma_matches_the_monte_carlo_spread(ur10: Any, placements: ArmCalibrator) -> None:
    """Same configurations, fresh noise: the whitened error of the 30 retained parameters,
    (est - beta)^T C^-1 (est - beta), is chi2(30) per draw; over 30 draws the mean of it / 30
    is within its band (chi2(900) / 900; MC standard error 4.7 %)."""
    rng = np.random.default_rng(11)
    robot = Robot(ur10, placements.placed, rng)
    q = np.stack([random_q(ur10, rng) for _ in range(100)])
    beta = _beta(placements, robot)
    draws = 30
    total = 0.0
    for _ in range(draws):
        res = _solve(placements, q, robot.poses(q, rng))
        labels = res.reduction.retained
        index = [list(res.result.labels).index(c) for c in labels]
        C = res.result.covariance[np.ix_(index, index)]
        d = _estimate(placements, res, labels) - beta
        total += float(d @ np.linalg.solve(C, d))
    lo, hi = variance_ratio_band(draws * len(beta))
    assert lo < total / (draws * len(beta)) < hi


def test_configurations_that_leave_a_parameter_undetermined_are_named(
        ur10: Any, placements: ArmCalibrator) -> None:
    rng = np.random.default_rng(2)
    robot = Robot(ur10, placements.placed, rng)
    q = np.stack([random_q(ur10, rng) for _ in range(100)])
    q[:, 3] = 0.3  # wrist 1 never moves
    with pytest.warns(IdentifiabilityWarning, match="casadi-calib plan") as record:
        res = placements.solve(q, robot.poses(q, rng))
    # issue 28: what the recording cannot determine is held at the URDF's values and said,
    # not estimated from a prior alone: not among the result's labels, out of the retained
    held = res.reduction.held_by_data
    assert held and all(c.startswith("P_wrist_1_joint.") for c in held), held
    assert not set(held) & set(res.result.labels) and not set(held) & set(res.reduction.retained)
    assert set(held) <= set(res.reduction.held)
    assert any(", ".join(held) in str(w.message) and "held at the URDF's values"
               in str(w.message) for w in record)
    assert not res.reduction.poor  # what is left, the recording determines
    # The same check from the configurations alone (what a plan can call before recording).
    assert placements.poorly_determined(q)
    q_good = np.stack([random_q(ur10, rng) for _ in range(100)])
    assert placements.poorly_determined(q_good) == ()


PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


class Panda:
    """Issue 34's case in the simulator: the Panda of ``simulate/panda.py`` with placement
    errors and offsets of a few tenths of a mm and mrad (``random_joint_errors``), 13
    postures about home in which joint 3 moves +-0.02 rad only, tracked with 0.5 mm / 1 mrad
    pose noise; the true forward kinematics are Pinocchio's on the perturbed model."""

    def __init__(self, postures: int = 13, joint3: float = 0.02, seed: int = 1) -> None:
        import pinocchio as pin

        from casadi_calib.simulate.joint_errors import perturbed_model, random_joint_errors
        from casadi_calib.simulate.panda import PANDA_HOME

        rng = np.random.default_rng(seed)
        self.model = load_urdf_string(panda_urdf())
        placements, offsets = random_joint_errors(self.model, PANDA_JOINTS, rng)
        true = perturbed_model(self.model, placements, PANDA_JOINTS)
        self.q = np.tile(np.r_[PANDA_HOME, 0.0, 0.0], (postures, 1))
        self.q[:, :7] += rng.uniform(-0.8, 0.8, (postures, 7))
        self.q[:, 2] = PANDA_HOME[2] + rng.uniform(-joint3, joint3, postures)
        dq = np.r_[[v for _, v in offsets], 0.0, 0.0]
        data, frame = true.createData(), true.getFrameId("panda_link8")
        poses = []
        for q in self.q:
            pin.framesForwardKinematics(true, data, q + dq)
            noise = np.r_[rng.normal(0, SP, 3), rng.normal(0, SR, 3)]
            poses.append(T_BA @ data.oMf[frame].homogeneous @ T_ET
                         @ pin.exp6(pin.Motion(noise)).homogeneous)
        self.T_wt = np.array(poses)

    def calibrator(self, **options: Any) -> ArmCalibrator:
        return ArmCalibrator(self.model, arm_base="panda_link0", ee="panda_link8",
                             kinematics="placements", T_ba=T_BA, T_et=T_ET, **options)


def _kinematic_sigmas(res: Any) -> dict[str, float]:
    """1-sigma (m or rad) of each free kinematic component of the solve."""
    std = np.sqrt(np.diag(res.result.covariance))
    return {c: float(s) for c, s in zip(res.result.labels, std, strict=True)
            if not c.startswith(("T_ba.", "T_et."))}


def _limit(label: str) -> float:
    """Issue 34's limits, by hand: 1 mm for an origin's x, y, z, 0.1 deg for its rotations and
    for a revolute joint's offset."""
    return 1e-3 if label.split(".")[1] in ("x", "y", "z") else float(np.radians(0.1))


@pytest.fixture(scope="module")
def panda13() -> Panda:
    return Panda()


def test_the_13_posture_panda_holds_what_it_cannot_determine(panda13: Panda) -> None:
    # the symptom without the limits: status ok, 34 retained, centimetre and degree
    # sigmas on the joints beside joint 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bare = panda13.calibrator(limits=None).solve(panda13.q, panda13.T_wt)
    assert bare.result.status == "ok" and len(bare.reduction.retained) == 34
    assert max(_kinematic_sigmas(bare).values()) > 0.01
    with pytest.warns(IdentifiabilityWarning, match="exceeded their limit") as record:
        res = panda13.calibrator().solve(panda13.q, panda13.T_wt)
    held = res.reduction.held_uncertain
    assert held and res.result.status == "ok" and not res.result.weakness
    # the held ones are those about joint 3's axis, each above its limit when held
    assert all(c.split(".")[0] in ("P_panda_joint2", "P_panda_joint3", "P_panda_joint4",
                                   "P_panda_joint5") for c in held), held
    assert all(s > _limit(c) for c, s in held.items()), held
    assert not set(held) & set(res.result.labels) and not set(held) & set(res.reduction.retained)
    assert set(held) <= set(res.reduction.held)
    assert len(res.reduction.retained) == 34 - len(held)
    assert any(all(c in str(w.message) for c in held) for w in record)
    # what is left is within the limits, and the frames still agree with the truth
    assert all(s <= _limit(c) for c, s in _kinematic_sigmas(res).items())
    for name, truth in (("T_ba", T_BA), ("T_et", T_ET)):
        xi = lie.pose_error(truth, res.result[name].value)
        C = res.result[name].covariance
        assert float(xi @ np.linalg.solve(C, xi)) < chi2_quantile(0.999, 6), name


def test_a_component_with_a_prior_above_its_limit_makes_the_result_weak(
        panda13: Panda) -> None:
    from casadi_calib.errors import WeakParameterWarning

    # a prior is the user's word that the component is estimated: never held, but named; with
    # priors on both joints beside joint 3 nothing there is left to hold
    prior = JointFreedom(prior_sigma=dict.fromkeys(("x", "y", "z", "rx", "ry", "rz"), 0.05))
    cal = panda13.calibrator(joints={"panda_joint3": prior, "panda_joint4": prior})
    with pytest.warns(WeakParameterWarning, match="above their limits") as record:
        res = cal.solve(panda13.q, panda13.T_wt)
    sigmas = _kinematic_sigmas(res)
    over = {c for c, s in sigmas.items() if s > _limit(c)}
    assert over and set(res.result.weak) >= over, (over, res.result.weak)
    assert all(c.startswith(("P_panda_joint3.", "P_panda_joint4.")) for c in over), over
    assert all(sigmas[c] <= 0.05 for c in over)  # the prior bounds them
    assert not over & set(res.reduction.held)
    assert all(any(c in w for w in res.result.weakness) for c in over)
    assert any(all(c in str(w.message) for c in over) for w in record)


def test_fewer_samples_than_the_parameters_need_is_an_error_before_the_solve(
        panda13: Panda, monkeypatch: pytest.MonkeyPatch) -> None:
    from casadi_calib.engine.problem import Problem
    from casadi_calib.errors import DataError

    def no_solve(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("solved")

    cal = panda13.calibrator()
    monkeypatch.setattr(Problem, "solve", no_solve)
    # 4 R + 6 = 34 parameters for the 7R Panda: 6 N - 34 >= 34 needs N >= 12
    with pytest.raises(DataError, match=r"11 samples give 66 residuals for 34 retained "
                       r"parameters .*32 left.*record at least 12 postures.*\"offsets\""):
        cal.solve(panda13.q[:11], panda13.T_wt[:11])
    with pytest.raises(AssertionError, match="solved"):  # 12 are enough to reach the solve
        cal.solve(panda13.q[:12], panda13.T_wt[:12])


def test_offsets_above_their_limit_are_held_too(panda13: Panda) -> None:
    """``kinematics = "offsets"`` on the 13 postures: the offsets' sigmas are 0.036-0.066 deg
    (all within the default 0.1 deg); at a limit of 0.05 deg those above it are held, the
    furthest first, until every offset left is within it."""
    from casadi_calib.calibrations.arm_kinematics import KinematicLimits

    limit = float(np.radians(0.05))
    options = {"arm_base": "panda_link0", "ee": "panda_link8", "kinematics": "offsets",
               "T_ba": T_BA, "T_et": T_ET}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        free = ArmCalibrator(panda13.model, **options).solve(panda13.q, panda13.T_wt)
        res = ArmCalibrator(panda13.model, limits=KinematicLimits(offset=limit),
                            **options).solve(panda13.q, panda13.T_wt)
    before = _kinematic_sigmas(free)
    assert not free.reduction.held_uncertain and max(before.values()) < np.radians(0.1)
    held = res.reduction.held_uncertain
    worst = max(before, key=lambda c: before[c])
    assert before[worst] > limit and next(iter(held)) == worst
    assert held[worst] == pytest.approx(before[worst], rel=1e-6)
    assert all(s <= limit for s in _kinematic_sigmas(res).values())
    assert all(f"dq.{c}" not in res.reduction.held_uncertain or v == 0.0 for c, v in zip(
        res.result["dq"].components, res.joint_offsets, strict=True))


C_TRUE = {"shoulder_lift_joint": 2e-5, "elbow_joint": 1e-5, "wrist_1_joint": 3e-5,
          "wrist_2_joint": 2e-5}
"""rad/(N m): each joint's compliance, with 5 kg at the flange up to ~2 mrad of deflection."""


def _deflection(model: Any, q: np.ndarray, compliance: dict[str, float]) -> np.ndarray:
    """The simulator's gravity deflection (its own formula, ``c J_p^T m g`` of 5 kg at the
    flange) scaled per joint: per-joint compliances from a scalar one."""
    from casadi_calib.robot.model import coordinate_names
    from casadi_calib.simulate.procedures import Arm
    arm = Arm.of(model, (0.0, 0.0, 0.1), base="base_link", arm_base="base_link", ee="ee")
    unit = arm.deflection(q[:, list(arm.q_index)], 1.0, 5.0, 9.81)  # rad per rad/(N m)
    names = coordinate_names(model)
    out = np.zeros_like(q)
    for k, i in enumerate(arm.q_index):
        out[:, i] = compliance.get(names[i], 0.0) * unit[:, k]
    return out


def _compliance_draws(ur10: Any, kinematics: str, compliance: dict[str, float], draws: int,
                      seed: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(estimate - truth, reported sigma) (draws, retained compliances) of seeded recordings of
    30 random configurations, the truth deflected by the simulator and, with ``offsets``,
    offset by 1 mrad per joint."""
    from casadi_calib.robot.gravity import Payload
    cal = ArmCalibrator(ur10, arm_base="base_link", ee="ee", kinematics=kinematics,
                        compliance=True, payload=Payload(5.0), T_ba=T_BA, T_et=T_ET,
                        sigma_position=SP, sigma_rotation=SR, backend="vm")
    names = [c.split(".", 1)[1] for c in cal.reduction.retained if c.startswith("c.")]
    q_fk = ca.SX.sym("q", ur10.nv)
    fk = ca.Function("fk", [q_fk], [fk_expression(ur10, "ee", q_fk, base="base_link")])
    errors, sigmas = [], []
    for i in range(draws):
        rng = np.random.default_rng([seed, i])
        q = np.stack([random_q(ur10, rng, angle=2.0) for _ in range(30)])
        dq = rng.normal(0, 1e-3, ur10.nv) if kinematics == "offsets" else np.zeros(ur10.nv)
        q_true = q + dq + _deflection(ur10, q, compliance)
        T = np.asarray(fk.map(len(q))(q_true.T)).reshape(4, len(q), 4).transpose(1, 0, 2)
        noise = lie.transform(lie.so3_exp(SR * rng.normal(size=(len(q), 3))),
                              SP * rng.normal(size=(len(q), 3)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the gauge's notices, not under test here
            res = cal.solve(q, T_BA @ T @ T_ET @ noise)
        c = res.result["c"]
        k = [list(c.components).index(n) for n in names]
        errors.append(np.asarray(c.value)[k] - [compliance.get(n, 0.0) for n in names])
        sigmas.append(np.asarray(c.std)[k])
    return np.array(errors), np.array(sigmas), names


def test_the_compliance_is_recovered_within_its_cramer_rao_sigma(ur10: Any) -> None:
    """With offsets estimated too: the z-scores of 40 seeded draws (4 compliances each) are
    unbiased (mean within 3.3 / sqrt(160)) and of unit variance (the chi2 band of 160 dof)."""
    errors, sigmas, names = _compliance_draws(ur10, "offsets", C_TRUE, 40, 2800)
    assert names == list(C_TRUE)  # the base joint (axis along gravity) and wrist 3 held
    z = errors / sigmas
    assert abs(z.mean()) < 3.3 / np.sqrt(z.size)
    lo, hi = variance_ratio_band(z.size)
    assert lo < np.mean(z**2) < hi
    # the sigma is the bound's: each joint's Monte Carlo spread over its mean reported sigma
    for k in range(len(names)):
        lo, hi = variance_ratio_band(len(z))
        assert lo < np.mean(errors[:, k] ** 2) / np.mean(sigmas[:, k] ** 2) < hi


def test_without_compliance_in_the_truth_the_estimate_is_consistent_with_zero(ur10: Any
                                                                             ) -> None:
    """kinematics "none": sum of z^2 over 30 draws x 4 compliances inside chi2(120)'s 99.9 %."""
    errors, sigmas, _ = _compliance_draws(ur10, "none", {}, 30, 2801)
    chi2 = float(np.sum((errors / sigmas) ** 2))
    assert chi2_quantile(5e-4, errors.size) < chi2 < chi2_quantile(1 - 5e-4, errors.size)


def test_a_compliance_whose_deflection_is_known_worse_than_an_offset_is_held(ur10: Any
                                                                            ) -> None:
    """The limit of ``c_j`` is the offsets' divided by the recording's largest ``|tau_j|``
    (the simulator's ``J_p^T m g``): with it between the largest and the second largest
    deflection 1-sigma, that one compliance alone is held, and said."""
    from casadi_calib.calibrations.arm_kinematics import KinematicLimits
    from casadi_calib.errors import IdentifiabilityWarning
    from casadi_calib.robot.gravity import Payload
    from casadi_calib.robot.model import coordinate_names

    rng = np.random.default_rng(2802)
    q = np.stack([random_q(ur10, rng, angle=2.0) for _ in range(12)])
    q_fk = ca.SX.sym("q", ur10.nv)
    fk = ca.Function("fk", [q_fk], [fk_expression(ur10, "ee", q_fk, base="base_link")])
    q_true = q + _deflection(ur10, q, C_TRUE)
    T = np.asarray(fk.map(len(q))(q_true.T)).reshape(4, len(q), 4).transpose(1, 0, 2)
    noise = lie.transform(lie.so3_exp(SR * rng.normal(size=(len(q), 3))),
                          SP * rng.normal(size=(len(q), 3)))
    T = T_BA @ T @ T_ET @ noise
    options = dict(arm_base="base_link", ee="ee", compliance=True, payload=Payload(5.0),
                   T_ba=T_BA, T_et=T_ET, sigma_position=SP, sigma_rotation=SR, backend="vm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        free = ArmCalibrator(ur10, limits=None, **options).solve(q, T)
    names = coordinate_names(ur10)
    largest = np.abs(_deflection(ur10, q, dict.fromkeys(names, 1.0))).max(axis=0)
    c = free.result["c"]
    deflection = {f"c.{n}": float(c.std[k]) * largest[k] for k, n in enumerate(names)
                  if n in C_TRUE}
    first, second = sorted(deflection.values())[-1:-3:-1]
    limit = 0.5 * (first + second)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        held = ArmCalibrator(ur10, limits=KinematicLimits(offset=limit), **options).solve(q, T)
    worst = max(deflection, key=lambda k: deflection[k])
    assert set(held.reduction.held_uncertain) == {worst}
    assert held.compliance is not None and held.compliance[names.index(worst[2:])] == 0.0
    said = [str(w.message) for w in seen if issubclass(w.category, IdentifiabilityWarning)]
    assert any(worst in s and "a deflection of" in s for s in said), said


def test_too_few_postures_for_the_compliances_say_so(ur10: Any) -> None:
    """12 frame components and 4 compliances need 6 N - 16 >= 16: 5 postures are refused, on
    one line that names the compliances' own way out."""
    from casadi_calib.errors import DataError
    from casadi_calib.robot.gravity import Payload

    cal = ArmCalibrator(ur10, arm_base="base_link", ee="ee", compliance=True,
                        payload=Payload(5.0), T_ba=T_BA, T_et=T_ET, backend="vm")
    rng = np.random.default_rng(2803)
    q = np.stack([random_q(ur10, rng) for _ in range(5)])
    T = T_BA @ np.stack([pinocchio_pose(ur10, "ee", qi, base="base_link") for qi in q]) @ T_ET
    with pytest.raises(DataError, match=r'16 retained parameters.*compliance = "none"'):
        cal.solve(q, T)

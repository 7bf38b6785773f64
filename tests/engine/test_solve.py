"""The calibration engine on synthetic problems whose answer is known."""

from __future__ import annotations

import dataclasses
import warnings

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block, SO3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Observations, Residual, cauchy, huber
from casadi_calib.engine.solve import cost_at
from casadi_calib.errors import (
    CalibError,
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
    ProblemError,
    SolveFailed,
)
from tests.engine.pose_fit import SIGMA, flat, noisy, pose_fit_problem


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    return lie.se3_exp(np.r_[scale * rng.normal(size=3), rng.uniform(-2, 2, size=3)])


def test_pose_fit_within_four_sigma_and_chi2_at_truth() -> None:
    rng = np.random.default_rng(10)
    T_true = random_pose(rng)
    n = 40
    data = {"pose": flat(noisy(rng, T_true, n))}
    problem = pose_fit_problem()
    result = problem.solve(data)
    err = lie.pose_error(result["T"].value, T_true)
    assert np.all(np.abs(err) < 4 * result["T"].std)
    # Reported sigma of a mean of n samples.
    np.testing.assert_allclose(result["T"].std, SIGMA / np.sqrt(n), rtol=1e-3)
    dof = 6 * n
    chi2 = 2 * cost_at(problem, data, {"T": T_true})
    assert abs(chi2 - dof) < 4 * np.sqrt(2 * dof)
    assert abs(2 * result.cost - (dof - 6)) < 4 * np.sqrt(2 * dof)
    assert result.solver_status == "Solve_Succeeded" and result.status == "ok"
    assert result.residuals["pose"].raw_after.shape == (n, 6)
    np.testing.assert_allclose(
        result.residuals["pose"].whitened_after, result.residuals["pose"].raw_after / SIGMA
    )


def chain_problem(n: int, rng: np.random.Generator) -> tuple[Problem, dict, dict]:
    """T_wt,i = T_wb,i T_ba T_ae,i T_et with known T_wb,i and T_ae,i: estimate T_ba, T_et."""
    T_ba, T_et = random_pose(rng, 0.5), random_pose(rng, 0.1)
    T_wb = np.stack([random_pose(rng) for _ in range(n)])
    T_ae = np.stack([random_pose(rng, 0.5) for _ in range(n)])
    T_wt = np.stack(
        [
            T_wb[i] @ T_ba @ T_ae[i] @ T_et @ lie.se3_exp(SIGMA * rng.normal(size=6))
            for i in range(n)
        ]
    )

    def residual(v: dict, d: ca.SX) -> ca.SX:
        wb, ae, wt = (ca.reshape(d[16 * k : 16 * (k + 1)], 4, 4) for k in range(3))
        return lie.pose_error(ca.mtimes([wb, v["T_ba"], ae, v["T_et"]]), wt)

    term = Residual("tool", ("T_ba", "T_et"), 48, 6, residual, Noise(sigma=SIGMA))
    problem = Problem([SE3Block("T_ba"), SE3Block("T_et")], [term])
    data = {"tool": np.hstack([flat(T_wb), flat(T_ae), flat(T_wt)])}
    return problem, data, {"T_ba": T_ba, "T_et": T_et}


def test_two_transform_chain() -> None:
    rng = np.random.default_rng(11)
    problem, data, truth = chain_problem(60, rng)
    result = problem.solve(data, initial={"T_ba": truth["T_ba"] @ lie.se3_exp(0.3 * np.ones(6))})
    for name in ("T_ba", "T_et"):
        err = lie.pose_error(result[name].value, truth[name])
        assert np.all(np.abs(err) < 4 * result[name].std), (name, err / result[name].std)
    dof = 6 * 60
    assert abs(2 * cost_at(problem, data, truth) - dof) < 4 * np.sqrt(2 * dof)
    assert result.identifiability.rank == 12 and result.identifiability.determined


def test_linear_gaussian_matches_closed_form() -> None:
    """r_i = A_i x - b_i with sigma, and a prior x ~ N(mu, P): x* and Cov from normal equations."""
    rng = np.random.default_rng(12)
    n, sigma = 30, 0.2
    A = rng.normal(size=(n, 2, 3))
    b = A @ np.array([1.0, -2.0, 0.5]) + sigma * rng.normal(size=(n, 2))
    mu = np.array([0.9, -1.5, 0.0])
    P = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.05], [0.0, 0.05, 0.2]])
    term = Residual(
        "lin",
        ("x",),
        8,
        2,
        lambda v, d: ca.mtimes(ca.reshape(d[:6], 3, 2).T, v["x"]) - d[6:8],
        Noise(sigma=[sigma, sigma]),
    )
    block = VectorBlock("x", np.zeros(3), names=("a", "b", "c"), prior=Prior(covariance=P, mean=mu))
    data = np.hstack([A.reshape(n, 6), b])
    result = Problem([block], [term]).solve({"lin": data})
    info = sum(Ai.T @ Ai for Ai in A) / sigma**2 + np.linalg.inv(P)
    x_star = np.linalg.solve(
        info,
        sum(Ai.T @ bi for Ai, bi in zip(A, b, strict=True)) / sigma**2 + np.linalg.solve(P, mu),
    )
    np.testing.assert_allclose(result["x"].value, x_star, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result["x"].covariance, np.linalg.inv(info), rtol=0, atol=1e-9)


def test_a_block_shared_by_several_terms_is_one_parameter_with_their_joint_covariance() -> None:
    """Two recordings (terms) share the block s; each has its own block (u, w). Linear:
    term a r = y - s0 - s1 t - u, term b (2 rows) r = z - [s0 + w; s1 t], each sigma its own.
    The shared block is one parameter (nx = 4, not one copy per sample or term); estimate and
    covariance against numpy's weighted linear least squares on the stacked rows."""
    rng = np.random.default_rng(31)
    n_a, n_b, sig_a, sig_b = 25, 40, 0.05, np.array([0.02, 0.1])
    truth = np.array([0.7, -1.3, 0.4, -0.25])  # s0, s1, u, w
    t_a, t_b = rng.uniform(-2, 2, n_a), rng.uniform(-2, 2, n_b)
    y = truth[0] + truth[1] * t_a + truth[2] + sig_a * rng.normal(size=n_a)
    z = np.column_stack([np.full(n_b, truth[0] + truth[3]), truth[1] * t_b])
    z += sig_b * rng.normal(size=(n_b, 2))
    a = Residual("a", ("s", "u"), 2, 1,
                 lambda v, d: d[1] - v["s"][0] - v["s"][1] * d[0] - v["u"][0],
                 Noise(sigma=[sig_a]))
    b = Residual("b", ("s", "w"), 3, 2,
                 lambda v, d: ca.vertcat(d[1] - v["s"][0] - v["w"][0], d[2] - v["s"][1] * d[0]),
                 Noise(sigma=sig_b))
    blocks = [VectorBlock("s", np.zeros(2), names=("s0", "s1")),
              VectorBlock("u", np.zeros(1), names=("u",)),
              VectorBlock("w", np.zeros(1), names=("w",))]
    problem = Problem(blocks, [a, b], [Constraint.named("u.u", equals=truth[2])])
    assert problem.layout.nx == 4 and problem.labels == ["s.s0", "s.s1", "u.u", "w.w"]
    result = problem.solve({"a": np.column_stack([t_a, y]), "b": np.column_stack([t_b, z])})
    # numpy: rows whitened, u known (the equality constraint: u's column removed, its value
    # moved to the right-hand side); unknowns s0, s1, w
    J = np.vstack([np.column_stack([np.ones(n_a), t_a, np.zeros(n_a)]) / sig_a,
                   np.column_stack([np.ones(n_b), np.zeros(n_b), np.ones(n_b)]) / sig_b[0],
                   np.column_stack([np.zeros(n_b), t_b, np.zeros(n_b)]) / sig_b[1]])
    rhs = np.r_[(y - truth[2]) / sig_a, z[:, 0] / sig_b[0], z[:, 1] / sig_b[1]]
    x_star = np.linalg.lstsq(J, rhs, rcond=None)[0]
    cov = np.linalg.inv(J.T @ J)
    got = np.r_[result["s"].value, result["w"].value]
    np.testing.assert_allclose(got, x_star, rtol=0, atol=1e-9)
    P = result.covariance[np.ix_([0, 1, 3], [0, 1, 3])]
    np.testing.assert_allclose(P, cov, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(result.covariance[2], 0.0, rtol=0, atol=1e-12)  # u held
    # term b's rows inform s0 through w only: s0's variance is that of term a with u known
    # and s1 shared, less than term a alone gives
    alone = Problem(blocks[:2], [a], [Constraint.named("u.u", equals=truth[2])]).solve(
        {"a": np.column_stack([t_a, y])})
    assert result["s"].std[1] < alone["s"].std[1]


def test_bounds_and_equality_constraints_hold() -> None:
    rng = np.random.default_rng(13)
    T_true = random_pose(rng)
    data = {"pose": flat(noisy(rng, T_true, 20))}
    # Bound: the x perturbation from a nominal 5 mm off (along its own x) may move at most 2 mm.
    nominal = T_true @ lie.se3_exp(np.r_[0.005, 0, 0, 0, 0, 0])
    fit = pose_fit_problem().residuals[0]
    block = SE3Block("T", nominal, lower={"x": -0.002}, upper={"x": 0.002})
    result = Problem([block], [fit]).solve(data)
    xi = lie.pose_error(nominal, result["T"].value)
    assert xi[0] >= -0.002 - 1e-9 and abs(xi[0] + 0.002) < 1e-9  # active at the lower bound
    # Equality on a value: known height z, and an inequality on yaw.
    z_known = T_true[2, 3] + 0.003
    yaw_max = lie.rotation_to_rpy(T_true[:3, :3])[2] - 0.01
    constraints = [
        Constraint.named("T.z", equals=z_known),
        Constraint.named("T.yaw", upper=yaw_max),
    ]
    result = Problem([SE3Block("T", np.eye(4))], [fit], constraints).solve(data)
    assert abs(result["T"].xyz[2] - z_known) < 1e-9
    assert result["T"].rpy[2] <= yaw_max + 1e-9 and abs(result["T"].rpy[2] - yaw_max) < 1e-6
    # Exact Hessian and Gauss-Newton reach the same constrained optimum.
    exact = Problem([SE3Block("T", np.eye(4))], [fit], constraints).solve(data, exact_hessian=True)
    np.testing.assert_allclose(exact["T"].value, result["T"].value, atol=1e-8)


def test_reported_sigma_matches_monte_carlo_spread() -> None:
    rng = np.random.default_rng(14)
    T_true = random_pose(rng)
    problem = pose_fit_problem()
    solver = problem.gauss_newton_solver()
    errors, stds = [], []
    for _ in range(200):
        result = problem.solve({"pose": flat(noisy(rng, T_true, 10))})
        errors.append(lie.pose_error(result["T"].value, T_true))
        stds.append(result["T"].std)
    spread = np.std(np.array(errors), axis=0, ddof=1)
    reported = np.mean(stds, axis=0)
    # 200 draws estimate a standard deviation to about 1/sqrt(2 * 200) = 5% (1 sigma).
    np.testing.assert_allclose(spread, reported, rtol=0.15)
    # solved 200 times on new data with one IPOPT instance
    assert problem.gauss_newton_solver() is solver and not problem._exact
    assert solver.callbacks[0].evaluator is None  # the samples are let go after each solve


def test_unobservable_direction_is_named() -> None:
    """A yaw offset of the world and the yaw of T_ba are indistinguishable from T_meas = Rz T_ba."""
    rng = np.random.default_rng(15)
    T_true = np.eye(4)  # at the origin, the world's yaw is T_ba's rz exactly
    data = {"pose": flat(noisy(rng, T_true, 20))}

    def residual(v: dict, d: ca.SX) -> ca.SX:
        Rz = lie.transform(lie.rpy_to_rotation(ca.vertcat(0, 0, v["yaw"][0])), ca.DM.zeros(3))
        return lie.pose_error(ca.mtimes(Rz, v["T_ba"]), ca.reshape(d, 4, 4))

    term = Residual("pose", ("yaw", "T_ba"), 16, 6, residual, Noise(sigma=SIGMA))
    blocks = [
        VectorBlock("yaw", [0.0], names=("offset",), units=("rad",)),
        SE3Block("T_ba", T_true),
    ]
    problem = Problem(blocks, [term])
    with pytest.warns(IdentifiabilityWarning, match=r"yaw\.offset"):
        result = problem.solve(data)
    report = result.identifiability
    assert report.rank == 6 and report.free_directions == 7
    (direction,) = report.null_directions
    names = dict(direction.components)
    assert set(names) == {"yaw.offset", "T_ba.rz"}
    # Opposite and equal, up to the estimate's distance from the origin (about 1e-3 rad).
    assert names["yaw.offset"] == pytest.approx(-names["T_ba.rz"], abs=1e-3)
    assert "move together" in direction.describe()
    assert not direction.prior_only
    assert np.isinf(result["yaw"].std[0])
    with pytest.raises(IdentifiabilityError, match=r"yaw\.offset"):
        problem.solve(data, strict=True)
    # A prior on the offset makes it determined, by the prior only: a warning, unless the
    # prior is there on purpose.
    blocks[0] = VectorBlock("yaw", [0.0], names=("offset",), prior=Prior(sigma=[0.01]))
    with pytest.warns(IdentifiabilityWarning, match=r"only a prior determines.*yaw\.offset"
                      r".*; record data that move it, or mark the prior "
                      r"Prior\(\.\.\., intended=True\) when that is on purpose$"):
        Problem(blocks, [term]).solve(data)
    # issue 30: the caller's words for marking it (a problem file's key), or none to offer
    for mark, advice in (("set [t] intended = true",
                          ", or set [t] intended = true when that is on purpose"), (None, "")):
        blocks[0] = VectorBlock("yaw", [0.0], names=("offset",),
                                prior=Prior(sigma=[0.01], mark=mark))
        with pytest.warns(IdentifiabilityWarning) as caught:
            Problem(blocks, [term]).solve(data)
        (message,) = [str(w.message) for w in caught if "only a prior" in str(w.message)]
        assert message.endswith("; record data that move it" + advice), message
    blocks[0] = VectorBlock(
        "yaw", [0.0], names=("offset",), prior=Prior(sigma=[0.01], intended=True)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        result = Problem(blocks, [term]).solve(data)
    assert result.identifiability.null_directions[0].prior_only
    assert np.isfinite(result["yaw"].std[0]) and abs(result["yaw"].std[0] - 0.01) < 1e-3


@pytest.mark.parametrize("loss", [huber(), cauchy()])
def test_robust_loss_resists_outliers(loss: object) -> None:
    """10% gross outliers: the robust solve stays within 2x of the clean error, plain does not.

    Errors are RMS whitened pose errors over 15 trials (each trial: 50 samples)."""
    rng = np.random.default_rng(16)
    plain, robust = pose_fit_problem(), pose_fit_problem(loss)
    e_clean, e_plain, e_robust = [], [], []
    scale = SIGMA / np.sqrt(50)
    for _ in range(15):
        T_true = random_pose(rng)
        clean = noisy(rng, T_true, 50)
        dirty = clean.copy()
        for i in rng.choice(50, size=5, replace=False):
            dirty[i] = dirty[i] @ lie.se3_exp(np.r_[rng.normal(size=3) * 0.05, rng.normal(size=3)])
        for problem, samples, out in (
            (plain, clean, e_clean),
            (plain, dirty, e_plain),
            (robust, dirty, e_robust),
        ):
            T_hat = problem.solve({"pose": flat(samples)}, nominal={"T": T_true})["T"].value
            out.append(lie.pose_error(T_hat, T_true) / scale)
    rms = {
        k: float(np.sqrt(np.mean(np.square(v))))
        for k, v in (("clean", e_clean), ("plain", e_plain), ("robust", e_robust))
    }
    assert rms["robust"] < 2 * rms["clean"], rms
    assert rms["plain"] > 2 * rms["clean"], rms


def test_mask_and_per_sample_noise() -> None:
    rng = np.random.default_rng(17)
    T_true = random_pose(rng)
    samples = noisy(rng, T_true, 20)
    bad = samples.copy()
    bad[3] = bad[3] @ lie.se3_exp(np.ones(6))
    mask = np.ones(20, dtype=bool)
    mask[3] = False
    problem = pose_fit_problem()
    masked = problem.solve({"pose": Observations(flat(bad), mask=mask)})
    dropped = problem.solve({"pose": flat(np.delete(samples, 3, axis=0))})
    np.testing.assert_allclose(masked["T"].value, dropped["T"].value, atol=1e-9)
    sigma = np.tile(SIGMA, (20, 1))
    sigma[:10] *= 2
    weighted = problem.solve({"pose": Observations(flat(samples), sigma=sigma)})
    assert np.all(weighted["T"].std > masked["T"].std * 0.9)


def test_fixed_components_and_restricted_so3() -> None:
    """Force-sensor style: C = exp(w) C_nominal with w about x and y only."""
    rng = np.random.default_rng(18)
    C_true = lie.so3_exp(np.array([0.02, -0.03, 0.0]))
    g = np.array([0.0, 0.0, -9.81 * 2.0])
    forces = np.stack([C_true.T @ g + 0.05 * rng.normal(size=3) for _ in range(100)])
    term = Residual(
        "force",
        ("C_bf",),
        3,
        3,
        lambda v, d: ca.mtimes(v["C_bf"], d) - ca.DM(g),
        Noise(sigma=[0.05] * 3),
    )
    block = SO3Block("C_bf", np.eye(3), axes=("rx", "ry"), side="left")
    result = Problem([block], [term]).solve({"force": forces})
    assert result["C_bf"].components == ("rx", "ry")
    err = lie.so3_log(result["C_bf"].value @ C_true.T)[:2]
    assert np.all(np.abs(err) < 4 * result["C_bf"].std)
    fixed = Problem(
        [SE3Block("T", np.eye(4), fixed=("z", "rz"))], [pose_fit_problem().residuals[0]]
    )
    res = fixed.solve({"pose": flat(noisy(rng, lie.se3_exp(np.r_[0.1, 0.2, 0, 0.1, 0.2, 0]), 10))})
    assert (
        res["T"].std[2] == 0
        and res["T"].std[5] == 0
        and res.labels == ("T.x", "T.y", "T.rx", "T.ry")
    )


def test_non_convergence_raises_with_statistics() -> None:
    rng = np.random.default_rng(19)
    problem = Problem(
        [SE3Block("T")], [pose_fit_problem().residuals[0]], ipopt_options={"max_iter": 1}
    )
    with pytest.raises(SolveFailed, match="Maximum_Iterations_Exceeded") as info:
        problem.solve({"pose": flat(noisy(rng, random_pose(rng), 10))})
    assert info.value.stats["iter_count"] == 1


def _bad_inputs() -> list[tuple[object, type[CalibError], str]]:
    fit = pose_fit_problem().residuals[0]
    good = flat(np.stack([np.eye(4)] * 5))
    nan_data = good.copy()
    nan_data[2, 5] = np.nan
    return [
        (lambda: Noise(sigma=[1, 1, 0, 1, 1, 1]).sqrt_information(6, "r"), InputError, "> 0"),
        (
            lambda: Residual("r", ("T",), 16, 6, fit.function, Noise(sigma=[-1.0] * 6)),
            InputError,
            "> 0",
        ),
        (lambda: SE3Block("T", prior=Prior(sigma=[0.1] * 5)), InputError, "5 entries, expected 6"),
        (lambda: SE3Block("T", prior=Prior(covariance=np.eye(3))), InputError, "shape"),
        (
            lambda: Problem(
                [SE3Block("T", fixed=("x", "y", "z"))], [fit], [Constraint.named("T.z", equals=1.0)]
            ),
            ProblemError,
            "fixed",
        ),
        (
            lambda: Problem([SE3Block("T", fixed=("x", "y", "z", "rx", "ry", "rz"))], [fit]).solve(
                {"pose": good}
            ),
            ProblemError,
            "nothing to estimate",
        ),
        (lambda: pose_fit_problem().solve({"pose": nan_data}), InputError, "sample 2"),
        (lambda: pose_fit_problem().solve({"pose": good[:0]}), InputError, "no samples"),
        (
            lambda: Problem(
                [SE3Block("T")],
                [
                    Residual(
                        "p", ("T",), 16, 1, lambda v, d: v["T"][0, 3] - d[12], Noise(sigma=[1.0])
                    )
                ],
            ).solve({"p": good}),
            ProblemError,
            "too few samples",
        ),
        (lambda: pose_fit_problem().solve({"pose": good[:, :15]}), InputError, "shape"),
        (lambda: pose_fit_problem().solve({"posed": good}), InputError, "unknown"),
        (lambda: SE3Block("T", fixed=("q",)), InputError, "unknown fixed"),
        (lambda: SE3Block("T", np.ones((4, 4))), InputError, "not homogeneous"),
        (lambda: SE3Block("T", np.diag([1.0, 2.0, 1.0, 1.0])), InputError, "not a rotation"),
        (lambda: Constraint.named("Tz", equals=1.0), InputError, "block.component"),
        (
            lambda: Problem([SE3Block("T")], [fit], [Constraint.named("T.w", equals=1.0)]),
            InputError,
            "components",
        ),
        (
            lambda: Residual("r", ("T",), 16, 5, fit.function, Noise(sigma=SIGMA)),
            InputError,
            "6 entries",
        ),
    ]


def test_weak_thresholds_are_checked_before_the_solve() -> None:
    """``weak=`` naming a component the block does not have, or a threshold not above 0, is
    refused with the block's components or the value named (before any sample is read)."""
    good = {"pose": flat(np.stack([np.eye(4)] * 5))}
    with pytest.raises(InputError) as info:
        pose_fit_problem().solve(good, weak={"T": {"q": 1.0}})
    assert str(info.value) == ("weak: block T has components ['x', 'y', 'z', 'rx', 'ry', "
                               "'rz'], not 'q'")
    with pytest.raises(InputError, match=r"weak: T\.x threshold must be > 0, got 0"):
        pose_fit_problem().solve(good, weak={"T": {"x": 0.0}})


@pytest.mark.parametrize(("call", "kind", "message"), _bad_inputs())
def test_bad_input_raises_one_clear_error(call: object, kind: type, message: str) -> None:
    with pytest.raises(kind, match=message):
        call()  # type: ignore[operator]


def test_noise_free_samples_decide_identifiability() -> None:
    """A full sensor rotation from forces at ONE orientation: the rotation about gravity is not
    determined, but the measured forces' noise makes it look determined unless the engine judges
    on the noise-free samples that Residual.ideal gives."""
    rng = np.random.default_rng(20)
    C_true = lie.so3_exp(np.array([0.02, -0.03, 0.4]))
    g = np.array([0.0, 0.0, -9.81 * 2.0])
    forces = np.stack([C_true.T @ g + 0.05 * rng.normal(size=3) for _ in range(200)])

    def residual(v: dict, d: ca.SX) -> ca.SX:
        return ca.mtimes(v["C_bf"], d) - ca.DM(g)

    def ideal(v: dict, d: ca.SX) -> ca.SX:
        return ca.mtimes(v["C_bf"].T, ca.DM(g))  # the force the model predicts in {f}

    block = SO3Block("C_bf", side="left")
    noisy_only = Problem(
        [block], [Residual("f", ("C_bf",), 3, 3, residual, Noise(sigma=[0.05] * 3))]
    )
    judged = Problem(
        [block], [Residual("f", ("C_bf",), 3, 3, residual, Noise(sigma=[0.05] * 3), ideal=ideal)]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        fooled = noisy_only.solve({"f": forces})  # noise alone "determines" the yaw
    assert np.isfinite(fooled["C_bf"].std[2])
    with pytest.warns(IdentifiabilityWarning, match=r"C_bf\.rz"):
        result = judged.solve({"f": forces})
    (direction,) = result.identifiability.null_directions
    assert [name for name, _ in direction.components] == ["C_bf.rz"]
    assert np.isinf(result["C_bf"].std[2])
    # The tilt keeps its uncertainty: sigma / (m g sqrt(N)) per axis.
    np.testing.assert_allclose(result["C_bf"].std[:2], 0.05 / (9.81 * 2 * np.sqrt(200)), rtol=0.05)


def test_closed_form_jacobian_matches_automatic_differentiation() -> None:
    """Residual.jacobian (here -Jl^-1(e) [Ad(X^-1), I] of the chain's pose error) gives the same
    Gauss-Newton matrix and the same solve as differentiating the residual."""
    rng = np.random.default_rng(21)
    problem, data, truth = chain_problem(40, rng)
    term = problem.residuals[0]

    def jacobian(v: dict, d: ca.SX) -> ca.SX:
        wb, ae, wt = (ca.reshape(d[16 * k : 16 * (k + 1)], 4, 4) for k in range(3))
        X = ca.mtimes(ae, v["T_et"])
        e = lie.pose_error(ca.mtimes([wb, v["T_ba"], X]), wt)
        J_inv = -lie.se3_left_jacobian_inverse(e)
        return ca.horzcat(ca.mtimes(J_inv, lie.se3_adjoint(lie.se3_inverse(X))), J_inv)

    closed = Problem(problem.layout.blocks, [dataclasses.replace(term, jacobian=jacobian)])
    # the functions that take W whole (the default noise here is diagonal)
    ad, cf = problem._term("tool", False).gauss_newton, closed._term("tool", False).gauss_newton
    assert cf.n_instructions() < ad.n_instructions()
    for _ in range(5):
        V = np.concatenate([random_pose(rng).ravel(order="F") for _ in range(2)])
        d = data["tool"][int(rng.integers(40))]
        W = np.diag(1 / SIGMA)
        # (cost, gradient, J^T J): all three agree
        for out_ad, out_cf in zip(ad(V, d, W, 1.0), cf(V, d, W, 1.0), strict=True):
            a_, c_ = np.asarray(out_ad), np.asarray(out_cf)
            np.testing.assert_allclose(c_, a_, rtol=0, atol=1e-9 * np.abs(a_).max())
    start = {"T_ba": truth["T_ba"] @ lie.se3_exp(0.1 * np.ones(6))}
    a, b = problem.solve(data, initial=start), closed.solve(data, initial=start)
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(b[name].value, a[name].value, atol=1e-9)
        np.testing.assert_allclose(b[name].std, a[name].std, rtol=1e-6)
    wrong = dataclasses.replace(term, jacobian=lambda v, d: ca.SX.zeros(6, 6))
    with pytest.raises(ProblemError, match="expected 6x12"):
        Problem(problem.layout.blocks, [wrong])


def test_retract_gives_the_numbers_of_the_expression_built_anew() -> None:
    """Block.retract reuses the symbolic exponential of its block; the numbers are those of
    value() built with the nominal as constants, bit for bit, on every kind and side."""
    from casadi_calib.engine.parameters import SO3Block, VectorBlock

    rng = np.random.default_rng(12)
    blocks = [
        SE3Block("a"),
        SE3Block("b", side="left"),
        SO3Block("c"),
        SO3Block("d", axes=("rx", "rz"), side="left"),
        VectorBlock("e", np.zeros(3)),
    ]
    for block in blocks:
        for scale in (1e-9, 1e-3, 1.0, 3.0):
            nominal = np.asarray(
                block.retract(np.asarray(block.nominal), rng.normal(size=block.dim))
            )
            xi = scale * rng.normal(size=block.dim)
            xs = ca.SX.sym("xi", block.dim)
            anew = ca.Function("anew", [xs], [block.value(ca.DM(nominal), xs)])
            expected = np.asarray(anew(xi)).reshape(nominal.shape)
            got = block.retract(nominal, xi)
            assert np.array_equal(got, expected) and np.array_equal(
                np.signbit(got), np.signbit(expected)
            )


def test_many_columns_give_the_same_gauss_newton_sums_through_the_looped_product(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Beyond UNROLLED_GRAM tangent columns J^T J is one dense product instead of an expression
    per entry: the same cost, gradient and J^T J (robust weights and masks included)."""
    from casadi_calib.engine import terms

    rng = np.random.default_rng(4)
    blocks = [SE3Block(f"T{k}", lie.se3_exp(rng.normal(0, 0.3, 6))) for k in range(7)]

    def chain(v: dict, d: object) -> object:
        T = ca.DM.eye(4)
        for b in blocks:
            T = ca.mtimes(T, v[b.name])
        return lie.pose_error(T, ca.reshape(d, 4, 4))

    term = Residual("pose", tuple(b.name for b in blocks), 16, 6, chain,
                    Noise(sigma=[1e-3] * 3 + [1e-2] * 3), huber(1.0))
    assert 6 * len(blocks) > terms.UNROLLED_GRAM
    looped = Problem(blocks, [term], backend="vm")._terms["pose"].gauss_newton
    monkeypatch.setattr(terms, "UNROLLED_GRAM", 10_000)
    unrolled = Problem(blocks, [term], backend="vm")._terms["pose"].gauss_newton
    assert looped.is_a("MXFunction") and not unrolled.is_a("MXFunction")
    V = np.concatenate([b.flatten(b.retract(b.nominal, rng.normal(0, 0.1, 6))) for b in blocks])
    for mask in (0.0, 1.0):
        d = lie.se3_exp(rng.normal(0, 0.5, 6)).T.ravel()
        W = np.array([1e3] * 3 + [1e2] * 3)
        for i, (a, b) in enumerate(zip(looped(V, d, W, mask), unrolled(V, d, W, mask),
                                       strict=True)):
            a, b = np.asarray(a), np.asarray(b)
            if i == 2:  # J^T J: the unrolled function gives its upper triangle
                a, b = np.triu(a), np.triu(b)
                assert unrolled.sparsity_out(2).is_triu()
            assert np.allclose(a, b, rtol=1e-12, atol=1e-9)


def test_a_stalled_ipopt_counts_as_converged_only_at_the_optimum() -> None:
    """IPOPT's "search direction too small" is accepted (solve.py ``_stalled_at_optimum``) where
    the constraints hold to 1e-8 (1 + |bound|) and the Gauss-Newton step within the active
    constraints predicts a decrease 1/2 g^T Z (Z^T H Z)^+ Z^T g below 1e-9, Z the null space
    of their Jacobian. Hand cases on p = (a, b), g(p) = a = 1000 (so |bound| = 1000 and the
    constraint holds to 1.0001e-5), H = I: a gradient the constraint holds (along a) predicts
    nothing; along b it predicts g_b^2 / 2; a second active row of relative size 1e-15 is
    numerically no constraint (relative rank tolerance 1e-12)."""
    from casadi_calib.engine.solve import _stalled_at_optimum

    term = Residual("lin", ("p",), 2, 2, lambda v, d: v["p"] - d, Noise(sigma=[1.0, 1.0]))
    problem = Problem([VectorBlock("p", np.zeros(2), names=("a", "b"))], [term],
                      [Constraint.named("p.a", equals=1000.0)], backend="vm")
    stalled = "Search_Direction_Becomes_Too_Small"
    H, G, nominal = np.eye(2), np.array([[1.0, 0.0]]), np.zeros(2)

    def accepted(a: float, grad: list[float], G: np.ndarray = G, status: str = stalled) -> bool:
        return _stalled_at_optimum(status, np.array(grad), H, G, problem,
                                   np.array([a, 0.0]), nominal)

    assert accepted(1000.0 + 1e-6, [5.0, 0.0])  # within 1e-8 (1 + 1000) of the bound
    assert not accepted(1000.0 + 1e-4, [5.0, 0.0])  # the constraint does not hold
    assert not accepted(1000.0, [5.0, 0.0], status="Maximum_Iterations_Exceeded")
    assert accepted(1000.0, [5.0, 1e-5])  # decrease 5e-11
    assert not accepted(1000.0, [5.0, 1e-4])  # decrease 5e-9
    weak = np.array([[1e6, 0.0], [0.0, 1e-9]])  # singular values 1e6 and 1e-9: rank 1
    assert not accepted(1000.0, [0.0, 1.0], weak)  # decrease 1/2 along b


def test_the_robust_curvature_is_kept_where_the_priors_make_it_positive_definite() -> None:
    """solve.py ``_robust_sandwich``'s rule (its doc): A = H_data + curvature unless A plus the
    priors' H is not positive definite, where the robust-weighted J^T J (H_data) stands for
    it; B = H_data + the outer products. Hand cases with diagonal 2 x 2 pieces: curvature
    -1/2 I is kept with a prior of 2 I (A + H_prior = 2.5 I), replaced without one at
    curvature -2 I (A = -I). Exact arithmetic on small integers and halves."""
    from casadi_calib.engine.solve import _robust_sandwich

    class Pieces:
        def __init__(self, curvature: np.ndarray) -> None:
            self.curvature = curvature

        def sandwich(self, x: object, nominal: object, inflation: object
                     ) -> tuple[np.ndarray, np.ndarray]:
            return self.curvature, 3.0 * np.eye(2)

    H, x = np.eye(2), np.zeros(2)
    A, B = _robust_sandwich(Pieces(-0.5 * np.eye(2)), x, x, H, 2.0 * np.eye(2))  # type: ignore[arg-type]
    np.testing.assert_array_equal(A, 0.5 * np.eye(2))
    np.testing.assert_array_equal(B, 4.0 * np.eye(2))
    A, _ = _robust_sandwich(Pieces(-2.0 * np.eye(2)), x, x, H, np.zeros((2, 2)))  # type: ignore[arg-type]
    np.testing.assert_array_equal(A, H)


def test_a_stamped_term_gets_its_residuals_autocorrelation(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """Samples with stamps (every 10 ms) get the autocorrelation of their residuals in the
    result (:mod:`.correlation`), at lags of the stamps' period, rho[0] = 1. The period is the
    stamps' spacing: 1e-9 relative (differences of multiples of 0.01). On CasADi's VM: the
    test is about the result's record, not the backend (no compile)."""
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    rng = np.random.default_rng(40)
    n = 30
    data = flat(noisy(rng, random_pose(rng), n))
    result = pose_fit_problem().solve({"pose": Observations(data, stamps=0.01 * np.arange(n))},
                                      gate="off")
    found = result.correlation["pose"]
    assert found.period_s == pytest.approx(0.01, rel=1e-9)
    assert found.rho[0] == 1.0

"""The fit-quality gate: chi-square functions against scipy, false alarms on clean data,
alarms on the silent failures (a constraint or a fixed component against the data)."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.engine.chi2 import chi2_cdf, chi2_interval, chi2_quantile, chi2_sf
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual, huber
from casadi_calib.engine.solve import se3_thresholds
from casadi_calib.errors import CalibError, CalibWarning, FitQualityWarning, WeakParameterWarning

SIGMA = np.array([1e-3, 1e-3, 1e-3, 5e-3, 5e-3, 5e-3])  # m, rad


def flat(T: np.ndarray) -> np.ndarray:
    return np.asarray(T).transpose(0, 2, 1).reshape(len(T), 16)


def noisy(rng: np.random.Generator, T: np.ndarray, n: int) -> np.ndarray:
    return np.stack([T @ lie.se3_exp(SIGMA * rng.normal(size=6)) for _ in range(n)])


def problem(loss: object = None, constraints: tuple = (), **block: object) -> Problem:
    fit = Residual(
        "pose",
        ("T",),
        16,
        6,
        lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
        Noise(sigma=SIGMA),
        components=("x", "y", "z", "rx", "ry", "rz"),
        units=("m",) * 3 + ("rad",) * 3,
        **({"loss": loss} if loss is not None else {}),
    )
    return Problem([SE3Block("T", np.eye(4), **block)], [fit], constraints)  # type: ignore[arg-type]


@pytest.mark.parametrize("k", [0.5, 1, 2, 3, 7, 44, 445, 1e4, 3e5, 5e6])
def test_chi2_functions_match_scipy(k: float) -> None:
    for p in (1e-6, 5e-4, 0.05, 0.5, 0.95, 1 - 5e-4, 1 - 1e-6):
        x = stats.chi2.ppf(p, k)
        assert chi2_quantile(p, k) == pytest.approx(x, rel=1e-9 if k <= 1e6 else 2e-6)
        if k <= 1e6:
            assert chi2_cdf(x, k) == pytest.approx(p, rel=1e-9)
            assert chi2_sf(x, k) == pytest.approx(1 - p, rel=1e-9)
    lo, hi = chi2_interval(k)
    assert (lo, hi) == pytest.approx(stats.chi2.ppf([5e-4, 1 - 5e-4], k), rel=2e-6)


def test_chi2_quantiles_are_kept_per_probability_and_dof() -> None:
    """A second solve with as many residuals asks the same quantiles: answered from the cache,
    the number computed the first time; a bad dof is refused every time."""
    chi2_quantile.cache_clear()
    first = chi2_interval(59988)
    assert chi2_quantile.cache_info().misses == 2 and chi2_quantile.cache_info().hits == 0
    assert chi2_interval(59988) == first
    assert chi2_quantile.cache_info().hits == 2
    assert first == (chi2_quantile.__wrapped__(5e-4, 59988), chi2_quantile.__wrapped__(
        1 - 5e-4, 59988))
    for _ in range(2):
        with pytest.raises(CalibError, match="degrees of freedom"):
            chi2_quantile(0.5, 0)


def test_chi2_of_a_correctly_weighted_fit_lies_in_range_with_mean_dof() -> None:
    """Clean data, a prior drawn around the truth and an equality at the truth: the gate stays
    quiet on every seed, and the mean chi2 is the dof (the dof counts what was fitted)."""
    rng = np.random.default_rng(3)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    prior_sigma = np.array([2e-3, 2e-3, 2e-3, 1e-2, 1e-2, 1e-2])
    chi2 = []
    for _ in range(40):
        mean = T_true @ lie.se3_exp(prior_sigma * rng.normal(size=6))
        p = problem(
            constraints=(Constraint.named("T.z", equals=float(T_true[2, 3])),),
            prior=Prior(sigma=prior_sigma, mean=mean),
        )
        with warnings.catch_warnings():
            warnings.simplefilter("error", CalibWarning)
            result = p.solve({"pose": flat(noisy(rng, T_true, 12))}, nominal={"T": mean})
        # 72 residuals + 6 prior rows - 5 directions fitted (one held by the constraint)
        assert result.dof == 73 and result.status == "ok" and not result.messages
        assert result.chi2_range is not None
        assert result.chi2_range[0] < result.chi2 < result.chi2_range[1]
        chi2.append(result.chi2)
    # the mean of 40 chi2(73) draws: 73 +- sqrt(2 * 73 / 40) = 1.9 (1 sigma)
    assert abs(np.mean(chi2) - 73) < 4 * np.sqrt(2 * 73 / 40)


def test_a_constraint_against_the_truth_is_suspect() -> None:
    rng = np.random.default_rng(4)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    data = {"pose": flat(noisy(rng, T_true, 20))}
    wrong = Constraint.named("T.z", equals=float(T_true[2, 3]) + 0.01)  # 10 sigma / sqrt(20) off
    with pytest.warns(FitQualityWarning, match=r"above its 99.9 % range.*pose sample \d+ \("):
        result = problem(constraints=(wrong,)).solve(data)
    assert result.status == "suspect" and result.solver_status == "Solve_Succeeded"
    assert result.chi2 > result.chi2_range[1]  # type: ignore[index]
    assert "active at the solution (check them against the data): T.z" in result.messages[0]
    worst = result.worst_samples[0]
    assert worst.term == "pose" and worst.whitened_norm > 3
    r = dict(worst.residual)
    assert np.linalg.norm([r["x"], r["y"], r["z"]]) > 3e-3 and worst.units[0] == "m"
    assert "mm" in worst.describe() and "suspect" in result.summary()
    assert result.as_dict()["status"] == "suspect"


def test_a_component_fixed_at_a_wrong_nominal_is_suspect() -> None:
    rng = np.random.default_rng(5)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    data = {"pose": flat(noisy(rng, T_true, 20))}
    nominal = T_true @ lie.se3_exp(np.r_[0, 0, 0, 0, 0, 0.02])  # rz 4 sigma off, fixed
    with pytest.warns(FitQualityWarning):
        result = problem(fixed=("rz",)).solve(data, nominal={"T": nominal})
    assert result.status == "suspect"
    # the same nominal free: ok
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        assert problem().solve(data, nominal={"T": nominal}).status == "ok"


def test_noise_overstated_is_a_warning_below_and_scaled_std_rescales() -> None:
    """Issue 28: a low chi2 says the 1-sigma are pessimistic, not that the estimate is in
    doubt: a warning with the scale, the status stays ok."""
    rng = np.random.default_rng(6)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    quiet = np.stack([T_true @ lie.se3_exp(0.1 * SIGMA * rng.normal(size=6)) for _ in range(30)])
    with pytest.warns(FitQualityWarning, match="below its 99.9 % range.*pessimistic.*overstated"):
        result = problem().solve({"pose": flat(quiet)})
    assert result.status == "ok"
    (message,) = [m for m in result.messages if "below" in m]
    assert f"x{np.sqrt(result.chi2_per_dof):.3g}" in message
    np.testing.assert_allclose(result.scaled_std["T"], 0.1 * result["T"].std, rtol=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        assert problem().solve({"pose": flat(quiet)}, gate="upper").status == "ok"


def test_robust_loss_gate_uses_the_inliers() -> None:
    rng = np.random.default_rng(7)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    T = noisy(rng, T_true, 60)
    T[:4] = T[:4] @ lie.se3_exp(np.r_[0.05, 0, 0, 0, 0.3, 0])  # four gross outliers
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        result = problem(loss=huber()).solve({"pose": flat(T)})
    assert result.status == "ok" and result.outliers == 4 and result.dof == 56 * 6 - 6
    assert {w.index for w in result.worst_samples[:4]} == {0, 1, 2, 3}
    with pytest.warns(FitQualityWarning):
        assert problem().solve({"pose": flat(T)}).status == "suspect"


def test_weak_components_are_named() -> None:
    rng = np.random.default_rng(8)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    data = {"pose": flat(noisy(rng, T_true, 4))}  # 1-sigma 0.5 mm, 0.14 deg
    with pytest.warns(WeakParameterWarning, match=r"T\.x 1-sigma 0\.\d+ mm \(> 0\.1 mm\)"):
        result = problem().solve(data, weak={"T": se3_thresholds(1e-4, np.radians(1))})
    assert result.weak == ("T.x", "T.y", "T.z")
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        problem().solve(data, weak={"T": se3_thresholds(1e-2, np.radians(1))})


def test_a_wrong_local_minimum_is_suspect() -> None:
    """A frequency fit y_i = sin(w t_i) has a local minimum at every other w: started far off,
    IPOPT converges (Solve_Succeeded) to one, and only the gate tells."""
    from casadi_calib.engine.parameters import VectorBlock

    rng = np.random.default_rng(9)
    t = np.linspace(0.0, 10.0, 200)
    y = np.sin(1.0 * t) + 0.05 * rng.normal(size=t.size)
    term = Residual(
        "y", ("w",), 2, 1, lambda v, d: d[1] - ca.sin(v["w"][0] * d[0]), Noise(sigma=[0.05])
    )
    p = Problem([VectorBlock("w", [0.0], names=("w",))], [term])
    data = {"y": np.column_stack([t, y])}
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        assert p.solve(data, nominal={"w": [1.02]}).status == "ok"
    with pytest.warns(FitQualityWarning, match="wrong local minimum"):
        wrong = p.solve(data, nominal={"w": [2.5]})
    assert wrong.solver_status == "Solve_Succeeded" and wrong.status == "suspect"
    assert abs(wrong["w"].value[0] - 1.0) > 0.5


def test_worst_samples_are_those_of_a_full_sort_ties_included() -> None:
    """The gate picks its worst samples from the few that can be among them; over random
    norms with ties (rounded) and several terms, the same as sorting every sample."""
    from casadi_calib.engine.quality import WORST_SAMPLES, _top_candidates

    rng = np.random.default_rng(5)
    for trial in range(200):
        terms = {
            name: np.round(rng.exponential(size=int(rng.integers(1, 40))), int(rng.integers(0, 3)))
            for name in ("a", "b", "c")[: 1 + trial % 3]
        }
        full = sorted(
            ((float(v), name, i) for name, s in terms.items() for i, v in enumerate(s)),
            reverse=True,
        )[:WORST_SAMPLES]
        kept = []
        for name, s in terms.items():
            top = _top_candidates(s)
            kept.extend((float(v), name, int(i)) for v, i in zip(s[top], top, strict=True))
        assert sorted(kept, reverse=True)[:WORST_SAMPLES] == full

"""The fit-quality gate: false alarms on clean data, alarms on the silent failures (a
constraint or a fixed component against the data)."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual, huber
from casadi_calib.engine.solve import se3_thresholds
from casadi_calib.errors import CalibWarning, FitQualityWarning, WeakParameterWarning
from tests.engine.pose_fit import SIGMA, flat, noisy, pose_fit_problem


def test_chi2_of_a_correctly_weighted_fit_lies_in_range_with_mean_dof() -> None:
    """Clean data, a prior drawn around the truth and an equality at the truth: the gate stays
    quiet on every seed, and the mean chi2 is the dof (the dof counts what was fitted)."""
    rng = np.random.default_rng(3)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    prior_sigma = np.array([2e-3, 2e-3, 2e-3, 1e-2, 1e-2, 1e-2])
    chi2 = []
    for _ in range(40):
        mean = T_true @ lie.se3_exp(prior_sigma * rng.normal(size=6))
        p = pose_fit_problem(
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
        result = pose_fit_problem(constraints=(wrong,)).solve(data)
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
        result = pose_fit_problem(fixed=("rz",)).solve(data, nominal={"T": nominal})
    assert result.status == "suspect"
    # the same nominal free: ok
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        assert pose_fit_problem().solve(data, nominal={"T": nominal}).status == "ok"


def test_noise_overstated_is_a_warning_below_and_scaled_std_rescales() -> None:
    """Issue 28: a low chi2 says the 1-sigma are pessimistic, not that the estimate is in
    doubt: a warning with the scale, the status stays ok."""
    rng = np.random.default_rng(6)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    quiet = np.stack([T_true @ lie.se3_exp(0.1 * SIGMA * rng.normal(size=6)) for _ in range(30)])
    with pytest.warns(FitQualityWarning, match="below its 99.9 % range.*pessimistic.*overstated"):
        result = pose_fit_problem().solve({"pose": flat(quiet)})
    assert result.status == "ok"
    (message,) = [m for m in result.messages if "below" in m]
    assert f"x{np.sqrt(result.chi2_per_dof):.3g}" in message
    np.testing.assert_allclose(result.scaled_std["T"], 0.1 * result["T"].std, rtol=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        assert pose_fit_problem().solve({"pose": flat(quiet)}, gate="upper").status == "ok"


def test_robust_loss_gate_uses_the_inliers() -> None:
    rng = np.random.default_rng(7)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    T = noisy(rng, T_true, 60)
    T[:4] = T[:4] @ lie.se3_exp(np.r_[0.05, 0, 0, 0, 0.3, 0])  # four gross outliers
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        result = pose_fit_problem(loss=huber()).solve({"pose": flat(T)})
    assert result.status == "ok" and result.outliers == 4 and result.dof == 56 * 6 - 6
    assert {w.index for w in result.worst_samples[:4]} == {0, 1, 2, 3}
    with pytest.warns(FitQualityWarning):
        assert pose_fit_problem().solve({"pose": flat(T)}).status == "suspect"


def test_weak_components_are_named() -> None:
    rng = np.random.default_rng(8)
    T_true = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    data = {"pose": flat(noisy(rng, T_true, 4))}  # 1-sigma 0.5 mm, 0.14 deg
    with pytest.warns(WeakParameterWarning, match=r"T\.x 1-sigma 0\.\d+ mm \(> 0\.1 mm\)"):
        result = pose_fit_problem().solve(data, weak={"T": se3_thresholds(1e-4, np.radians(1))})
    assert result.weak == ("T.x", "T.y", "T.z")
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        pose_fit_problem().solve(data, weak={"T": se3_thresholds(1e-2, np.radians(1))})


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


def test_robust_loss_outlier_cut_is_bonferroni_over_the_samples() -> None:
    """A robust term's sample is an outlier when its squared whitened norm exceeds scipy's
    chi-square(6) quantile at ``1 - 0.001 / N`` (N = 200: 34.67; without the ``/ N`` it would be
    22.46): norms^2 of 30 and 34 stay in, 36 and 60 are cut, and chi2 and dof count the rest."""
    from casadi_calib.engine.quality import COVERAGE, TermSamples, assess

    n, size = 200, 6
    cut = stats.chi2.ppf(1 - (1 - COVERAGE) / n, size)
    assert stats.chi2.ppf(COVERAGE, size) < 30 < 34 < cut < 36
    rng = np.random.default_rng(21)
    w = rng.normal(size=(n, size)) * 0.5  # squared norms far below either cut
    for i, s2 in zip((3, 50, 120, 199), (30.0, 34.0, 36.0, 60.0), strict=True):
        w[i] *= np.sqrt(s2 / np.sum(w[i] ** 2))
    fit = pose_fit_problem(loss=huber()).residuals[0]
    term = TermSamples(fit, w * SIGMA, w, np.ones(n, dtype=bool))
    q = assess({"pose": term}, np.zeros(0), 6)
    s2 = np.sum(w**2, axis=1)
    keep = s2 <= cut
    assert q.outliers == 2 and not keep[120] and not keep[199]
    assert q.chi2 == pytest.approx(float(np.sum(s2[keep])), rel=1e-12)
    assert q.dof == int(keep.sum()) * size - 6


def _term(name: str, size: int, w: np.ndarray, **kw: object) -> object:
    """TermSamples of whitened residuals ``w`` (N, size) of a squared-loss term."""
    from casadi_calib.engine.quality import TermSamples

    fit = Residual(name, ("T",), 16, size,
                   lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4))[:size],
                   Noise(sigma=SIGMA[:size]), components=("x", "y", "z", "rx", "ry", "rz")[:size],
                   units=(("m",) * 3 + ("rad",) * 3)[:size])
    return TermSamples(fit, w * SIGMA[:size], w, np.ones(len(w), dtype=bool), **kw)


def test_terms_combine_by_their_counted_components() -> None:
    """Two terms (50 samples of 6 components with kappa 2; 40 of 3 with noise estimated with
    nu = 200) and 4 prior rows, 6 fitted: dof = 418; by hand (module doc) ``d_t = m_t dof / M``,
    ``kappa = (4 + 2 300 + 120) / 424``, ``nu_eff = 2 dof^2 / (sqrt(2) d_2 / sqrt(200))^2``, and
    the range ``dof F(dof / kappa, nu_eff)``'s by scipy."""
    from casadi_calib.engine.quality import assess, gate_range

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 6)), rng.normal(size=(40, 3))
    prior = rng.normal(size=4)
    q = assess({"a": _term("a", 6, a, correlation=2.0),
                "b": _term("b", 3, b, noise_dof=200.0, noise_source="windows")}, prior, 6)
    dof, M = 418, 424
    kappa = (4 + 2 * 300 + 120) / M
    d_b = 120 * dof / M
    nu = 2 * dof**2 / (np.sqrt(2) * d_b / np.sqrt(200)) ** 2
    assert q.dof == dof and q.correlation == pytest.approx(kappa, rel=1e-12)
    assert q.noise_dof == pytest.approx(nu, rel=1e-12)
    assert q.chi2 == pytest.approx(np.sum(a**2) + np.sum(b**2) + np.sum(prior**2), rel=1e-12)
    lo, hi = (dof * stats.f.ppf(p, dof / kappa, nu) for p in (0.0005, 0.9995))
    assert q.chi2_range == pytest.approx((lo, hi), rel=1e-6)
    assert q.status == ("ok" if lo < q.chi2 < hi else "suspect")
    # known noise, correlated samples, another coverage: kappa chi-square(dof / kappa)
    lo, hi = gate_range(60, 0.95, correlation=2.0)
    assert (lo, hi) == pytest.approx(tuple(2 * stats.chi2.ppf([0.025, 0.975], 30)), rel=1e-6)


def test_kappa_is_exactly_one_when_every_term_is_independent() -> None:
    """1 prior row, terms of 12 and 6 components, 3 fitted (dof 16): the shares' sum over dof
    rounds to 0.9999999999999999, but independent terms give kappa 1 exactly, so the range is
    chi-square(16)'s (scipy) and a message names no correlation."""
    from casadi_calib.engine.quality import assess

    rng = np.random.default_rng(1)
    q = assess({"a": _term("a", 6, rng.normal(size=(2, 6))),
                "b": _term("b", 3, rng.normal(size=(2, 3)))}, rng.normal(size=1), 3)
    assert q.dof == 16 and q.correlation == 1.0
    assert q.chi2_range == pytest.approx(tuple(stats.chi2.ppf([0.0005, 0.9995], 16)), rel=1e-6)


def test_gate_off_still_reports_chi2_worst_samples_and_outliers() -> None:
    """``gate="off"``: no range and "ok", with chi2, the five largest norms (numpy's argsort)
    and a robust term's outliers (a norm^2 of 400 beyond the Bonferroni cut) counted."""
    from casadi_calib.engine.quality import TermSamples, assess

    rng = np.random.default_rng(6)
    w = rng.normal(size=(30, 6))
    w[11] *= 20 / np.linalg.norm(w[11])
    fit = pose_fit_problem(loss=huber()).residuals[0]
    q = assess({"pose": TermSamples(fit, w * SIGMA, w, np.ones(30, dtype=bool))},
               np.zeros(0), 6, gate="off")
    s2 = np.sum(w**2, axis=1)
    assert q.status == "ok" and q.chi2_range is None and q.message is None
    assert q.outliers == 1 and q.chi2 == pytest.approx(np.sum(np.delete(s2, 11)), rel=1e-12)
    assert [x.index for x in q.worst_samples] == list(np.argsort(-s2)[:5])
    assert q.worst_samples[0].whitened_norm == pytest.approx(20.0, rel=1e-12)


def test_suspect_messages_name_the_three_worst_and_the_causes() -> None:
    """Too high (residuals 3 sigma): the message gives the three worst samples, no fourth, and
    ends with the usual causes; too low (0.2 sigma, noise known): a warning, not suspect (issue
    28: the estimate is not in doubt, its sigma is pessimistic), that ends with the low causes
    alone; with the noise estimated (nu = 500), with the estimate's causes after them."""
    from casadi_calib.engine import quality
    from casadi_calib.engine.quality import assess

    rng = np.random.default_rng(9)
    w = rng.normal(size=(40, 6))
    high = assess({"pose": _term("pose", 6, 3 * w)}, np.zeros(0), 6)
    order = np.argsort(-np.sum(w**2, axis=1))
    assert high.status == "suspect" and high.message is not None
    assert [x.index for x in high.worst_samples[:4]] == list(order[:4])
    worst = "; ".join(x.describe() for x in high.worst_samples[:3])
    assert high.message.endswith(f"; worst samples: {worst}; {quality.CAUSES_HIGH}")
    assert high.worst_samples[3].describe() not in high.message
    low = assess({"pose": _term("pose", 6, 0.2 * w)}, np.zeros(0), 6)
    assert low.status == "ok" and low.message is not None
    assert low.message.endswith(quality.CAUSES_LOW)  # the low causes alone
    low = assess({"pose": _term("pose", 6, 0.2 * w, noise_dof=500.0)}, np.zeros(0), 6)
    assert low.message is not None and low.message.endswith(
        quality.CAUSES_LOW + quality.CAUSES_LOW_ESTIMATED)
    # issue 30: words a problem file's user reads too (result.json's solves carry scaled_std),
    # not the Python class's attribute
    for causes in (quality.CAUSES_HIGH, quality.CAUSES_LOW):
        assert "the result's scaled_std" in causes and "Result." not in causes

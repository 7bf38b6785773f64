"""The fit-quality gate with a noise estimated from the data (engine/quality.py's module doc):
the range against Monte Carlo draws of residuals
whitened by an estimated variance (false alarms and quantile fractions within binomial standard
errors of the nominal), the range unchanged for known noise, the pooled estimate's degrees of
freedom (io/noise.py) against the trace formula written out with matrices, and the plumbing
from the recordings to every kind's gate."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import casadi_calib
from casadi_calib.engine.chi2 import chi2_interval, f_quantile
from casadi_calib.engine.quality import TermSamples, assess, gate_range, range_parameters
from casadi_calib.engine.residuals import Noise, Observations, Residual
from casadi_calib.errors import InputError
from casadi_calib.io.noise import estimate_noise, noise_dof
from casadi_calib.outputs.provenance import fit_quality

ROOT = Path(__file__).resolve().parents[2]
TAIL = 5e-4  # each side of the gate's 99.9 % range


@pytest.mark.parametrize("dof", [1, 7, 73, 449, 3e5])
def test_known_noise_keeps_the_chi_square_range_exactly(dof: int) -> None:
    assert gate_range(dof) == chi2_interval(dof)
    assert gate_range(dof, 0.999, math.inf, 1.0) == chi2_interval(dof, 0.999)
    lo, hi = gate_range(dof, 0.999, math.inf, 2.5)  # kappa chi-square(dof / kappa)
    assert (lo, hi) == pytest.approx(2.5 * stats.chi2.ppf([TAIL, 1 - TAIL], dof / 2.5), rel=1e-8)
    lo, hi = gate_range(dof, 0.999, 300.0, 1.0)  # dof F(dof, nu)
    assert (lo, hi) == pytest.approx(dof * stats.f.ppf([TAIL, 1 - TAIL], dof, 300), rel=1e-8)


def _term(whitened: np.ndarray, **noise: object) -> TermSamples:
    residual = Residual("r", (), 0, whitened.shape[1], lambda v, d: d, Noise(sigma=1.0))
    n = whitened.shape[0]
    return TermSamples(residual, whitened, whitened, np.ones(n, bool), **noise)  # type: ignore[arg-type]


def test_assess_without_noise_dof_is_todays_gate() -> None:
    e = np.random.default_rng(0).normal(size=(50, 3))
    q = assess({"r": _term(e)}, np.zeros(0), 4)
    assert q.dof == 146 and q.chi2_range == chi2_interval(146)
    assert q.noise_dof == math.inf and q.correlation == 1.0


def test_range_parameters_by_hand() -> None:
    """One term: nu itself. Two terms of one source with one nu: one shared scale, nu again.
    Two independent sources of equal shares and nu: the extra variance halves, nu_eff = 2 nu.
    A prior's rows (known) dilute it: shares 100 and 100 of which one known, nu_eff = 4 nu."""
    assert range_parameters([(100.0, 300.0, "", 1.0)], 90) == pytest.approx((300.0, 1.0))
    nu, kappa = range_parameters([(60.0, 300.0, "a", 1.0), (40.0, 300.0, "a", 1.0)], 90)
    assert nu == pytest.approx(300.0) and kappa == 1.0
    nu, _ = range_parameters([(50.0, 300.0, "a", 1.0), (50.0, 300.0, "b", 1.0)], 90)
    assert nu == pytest.approx(600.0)
    nu, kappa = range_parameters([(100.0, math.inf, "", 1.0), (100.0, 300.0, "", 3.0)], 90)
    assert nu == pytest.approx(1200.0) and kappa == pytest.approx(2.0)
    # known, independent noise: exactly (inf, 1), whatever the shares' rounding
    assert range_parameters([(7.0, math.inf, "", 1.0), (13.0, math.inf, "a", 1.0)], 17) == (
        math.inf, 1.0)
    q = assess({"r": _term(np.ones((10, 2)), noise_dof=50.0)}, np.zeros(0), 2)
    assert q.noise_dof == pytest.approx(50.0)
    assert q.chi2_range == gate_range(18, 0.999, q.noise_dof, 1.0)


DRAWS = 20_000


def _fractions(chi2: np.ndarray, lo: float, hi: float, q05: float, q95: float) -> dict[str, float]:
    return {"alarm": float(np.mean((chi2 < lo) | (chi2 > hi))), "q05": float(np.mean(chi2 < q05)),
            "q95": float(np.mean(chi2 > q95))}


def _within(fraction: float, p: float, n: int = DRAWS, k: float = 4.0) -> bool:
    return abs(fraction - p) <= k * math.sqrt(p * (1 - p) / n)


def test_monte_carlo_residuals_whitened_by_an_estimated_variance() -> None:
    """dof = 400 residuals of sigma 1, whitened by s^2 from one window of nu + 1 = 301 messages
    (its sample variance: nu = 300 dof): chi2 = sum (r / s)^2. The new range's false alarms and
    the fractions beyond its 5 % / 95 % quantiles are nominal within 4 binomial standard errors;
    chi-square(dof)'s range (today's, for this noise) alarms far more often."""
    rng = np.random.default_rng(12)
    dof, nu = 400, 300
    r = rng.normal(size=(DRAWS, dof))
    window = rng.normal(size=(DRAWS, nu + 1))
    s2 = window.var(axis=1, ddof=1)
    chi2 = np.sum(r * r, axis=1) / s2
    term = _term(r[:1] / math.sqrt(s2[0]), noise_dof=float(nu))
    quality = assess({"r": term}, np.zeros(0), 0)
    assert quality.chi2 == pytest.approx(chi2[0]) and quality.noise_dof == pytest.approx(nu)
    assert quality.chi2_range is not None
    lo, hi = quality.chi2_range
    got = _fractions(chi2, lo, hi, dof * f_quantile(0.05, dof, nu), dof * f_quantile(0.95, dof, nu))
    assert _within(got["alarm"], 1e-3), got
    assert _within(got["q05"], 0.05) and _within(got["q95"], 0.05), got
    old = chi2_interval(dof)
    assert np.mean((chi2 < old[0]) | (chi2 > old[1])) > 10 * 1e-3


def test_monte_carlo_per_component_variances_are_at_most_nominal() -> None:
    """Two residual components with their own variance estimates (nu = 100 each, one source:
    the bound of the module doc): the true extra variance is half the one-scale bound's, so the
    false alarms are at most the nominal rate (one-sided, 4 standard errors)."""
    rng = np.random.default_rng(13)
    n, nu = 150, 100
    r = rng.normal(size=(DRAWS, n, 2))
    s2 = np.stack([rng.normal(size=(DRAWS, nu + 1)).var(axis=1, ddof=1) for _ in range(2)], 1)
    chi2 = np.sum(r * r / s2[:, None, :], axis=(1, 2))
    lo, hi = gate_range(2 * n, 0.999, float(nu), 1.0)
    alarms = float(np.mean((chi2 < lo) | (chi2 > hi)))
    assert alarms <= 1e-3 + 4 * math.sqrt(1e-3 * (1 - 1e-3) / DRAWS), alarms


def test_monte_carlo_serially_correlated_samples_with_an_estimated_variance() -> None:
    """AR(1) residuals (rho = 0.6, unit variance: kappa = (1 + rho^2) / (1 - rho^2)) whitened by
    an estimated variance of nu = 500: the range of dof F(dof / kappa, nu) holds its tails."""
    rng = np.random.default_rng(14)
    dof, nu, rho = 300, 500, 0.6
    kappa = (1 + rho**2) / (1 - rho**2)
    x = np.empty((DRAWS, dof))
    x[:, 0] = rng.normal(size=DRAWS)
    for i in range(1, dof):
        x[:, i] = rho * x[:, i - 1] + math.sqrt(1 - rho**2) * rng.normal(size=DRAWS)
    s2 = rng.chisquare(nu, size=DRAWS) / nu
    chi2 = np.sum(x * x, axis=1) / s2
    lo, hi = gate_range(dof, 0.999, float(nu), kappa)
    q05, q95 = (dof * f_quantile(p, dof / kappa, nu) for p in (0.05, 0.95))
    got = _fractions(chi2, lo, hi, q05, q95)
    assert _within(got["alarm"], 1e-3) and _within(got["q05"], 0.05), got
    assert _within(got["q95"], 0.05), got


def test_observations_refuse_a_bad_noise_dof_or_correlation() -> None:
    data = np.zeros((3, 1))
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(InputError, match="noise_dof"):
            Observations(data, noise_dof=bad)
    for bad in (0.5, math.inf, math.nan):
        with pytest.raises(InputError, match="correlation"):
            Observations(data, correlation=bad)


def test_pooled_dof_is_the_trace_formula_written_with_matrices() -> None:
    """nu = (sum_w tr(P R_w))^2 / sum_w tr(P R_w P R_w) with R_w Toeplitz(rho) and P the
    centring, built as matrices; white noise: sum_w (n_w - 1) exactly."""
    n = np.array([30.0, 45.0, 12.0])
    assert noise_dof(np.ones(1), n) == pytest.approx(float(np.sum(n - 1)), rel=1e-12)
    rho = np.r_[1.0, 0.6, 0.36, 0.2, 0.1]
    num = den = 0.0
    for m in n.astype(int):
        lags = np.abs(np.subtract.outer(np.arange(m), np.arange(m)))
        R = np.where(lags < rho.size, rho[np.minimum(lags, rho.size - 1)], 0.0)
        P = np.eye(m) - np.full((m, m), 1.0 / m)
        num += np.trace(P @ R)
        den += np.trace(P @ R @ P @ R)
    assert noise_dof(rho, n) == pytest.approx(num * num / den, rel=1e-12)
    white = [np.random.default_rng(5).normal(size=(int(k), 6)) for k in n]
    assert estimate_noise(white, correlated=False).dof == pytest.approx(float(np.sum(n - 1)))


@pytest.mark.parametrize("name", ["base_yaw", "base_centre", "force", "arm"])
def test_every_kind_with_noise_from_the_data_gives_its_gate_the_noise_dof(name: str) -> None:
    """The bundled problems (noise from the data): each solve's gate uses the estimate's dof
    (the arm: the smaller of the tool's and the base's) and reports it. The arm's priors add
    rows of known noise, which dilute the estimate's share of the dof (nu_eff = nu (M / m)^2,
    M rows of which m estimated): there nu_eff >= nu."""
    spec = casadi_calib.load_problem(ROOT / "problems" / f"{name}.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solved = casadi_calib.solve_problem(spec, {})
    ((_, record),) = solved.noise.items()
    assert record.source == "data"
    used = ("tool", "base") if name == "arm" else tuple(record.estimated)
    expected = min(float(record.estimated[k]["dof"]) for k in used if k in record.estimated)
    for result in solved.results.values():
        if name == "arm":
            assert result.gate_noise_dof >= expected
        else:
            assert result.gate_noise_dof == pytest.approx(expected, rel=1e-3)
        assert result.chi2_range == gate_range(result.dof, 0.999, result.gate_noise_dof, 1.0)
        assert fit_quality(result).distribution.startswith("dof F(dof, ")


def test_a_low_chi2_message_says_the_range_allows_for_the_estimated_noise() -> None:
    """Too low a chi2 with noise from the data: the message names the range's noise dof and
    the causes that remain once the estimate's own uncertainty is in the range (a warning,
    issue 28: the status stays ok)."""
    tiny = np.full((40, 2), 1e-3)
    q = assess({"r": _term(tiny, noise_dof=200.0)}, np.zeros(0), 2)
    assert q.status == "ok" and q.message is not None
    assert "range for the noise estimated with 200 degrees of freedom" in q.message
    assert "beyond what that estimate's own uncertainty (in the range) allows" in q.message
    known = assess({"r": _term(tiny)}, np.zeros(0), 2)
    assert known.message is not None and "estimated" not in known.message

"""engine/correlation.py against a known AR(1): the autocorrelation estimated from a series,
g, kappa and the per-sample weights; io/sampling.noise_scale against the AR(1) closed form;
the engine's covariance with and without stamps."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from casadi_calib.engine import correlation
from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.io.sampling import STENCIL, noise_scale
from casadi_calib.simulate.sensors import correlated


def _ar1(n: int, m: int, phi: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    period = 0.004
    t = np.arange(n) * period
    tau = -period / np.log(phi) if phi > 0 else 0.0
    return correlated(rng.normal(size=(n, m)), t, tau), t


@pytest.mark.parametrize("phi", [0.3, 0.7, 0.9])
def test_rho_g_and_kappa_of_a_known_ar1(phi: float) -> None:
    """rho_k = phi^k; g = (1 + phi) / (1 - phi) and kappa = (1 + phi^2) / (1 - phi^2) for a
    long run. Tolerances: rho_1's standard error (1 - phi^2) / sqrt(n m) (Bartlett), 4 of
    them; g's relative standard error over a window of K lags, sqrt(2 (2K + 1) / (n m)) (the
    rectangular-kernel long-run variance), 4 of them, plus the tail the window leaves out,
    ``2 phi^(K+1) / (1 - phi) / g``; kappa's the same (its sum has fewer effective terms)."""
    rng = np.random.default_rng(7)
    n, m = 6000, 6
    e, t = _ar1(n, m, phi, rng)
    c = correlation.estimate(e, t)
    assert abs(c.rho[1] - phi) < 4 * (1 - phi**2) / np.sqrt(n * m)
    assert not c.saturated
    g, kappa = (1 + phi) / (1 - phi), (1 + phi**2) / (1 - phi**2)
    K = c.rho.size - 1
    tolerance = 4 * np.sqrt(2 * (2 * K + 1) / (n * m)) + 2 * phi ** (K + 1) / (1 - phi) / g
    assert c.inefficiency == pytest.approx(g, rel=tolerance)
    assert c.kappa == pytest.approx(kappa, rel=tolerance)
    assert c.period_s == pytest.approx(0.004)


def test_white_residuals_are_white() -> None:
    """Independent residuals: rho_1 is below 3 standard errors (in 99.9 % of series), so
    rho = [1], g = kappa = 1 and no lag window."""
    rng = np.random.default_rng(3)
    c = correlation.estimate(rng.normal(size=(3000, 6)), np.arange(3000) * 0.01)
    assert c.rho.tolist() == [1.0]
    assert (c.inefficiency, c.kappa, c.window_s) == (1.0, 1.0, 0.0)


def test_a_slow_model_error_saturates_the_window() -> None:
    """A residual that varies slowly along the motion (a 0.2 Hz sine, larger than the noise)
    stays correlated to the end of the 0.25 s window: not noise."""
    rng = np.random.default_rng(4)
    t = np.arange(3000) * 0.004
    e = rng.normal(size=(3000, 6)) + 2.0 * np.sin(2 * np.pi * 0.2 * t)[:, None]
    c = correlation.estimate(e, t)
    assert c.saturated
    assert c.window_s == pytest.approx(correlation.MAX_WINDOW_S, abs=0.008)


def test_gaps_give_lags_in_time_not_in_index() -> None:
    """Every other message of an AR(1) series dropped: the pairs one sample apart are two
    periods apart, so rho at one period is estimated from the pairs left (the series' own
    period), and a sample's g counts its neighbours at their true lags."""
    rng = np.random.default_rng(5)
    phi = 0.8
    e, t = _ar1(8000, 6, phi, rng)
    keep = np.ones(t.size, bool)
    keep[1000:2000:2] = False  # a stretch at half the rate: lags of two periods there
    c = correlation.estimate(e[keep], t[keep])
    assert abs(c.rho[1] - phi) < 4 * (1 - phi**2) / np.sqrt(6 * keep.sum())
    rho = SampleCorrelation(np.array([1.0, 0.5, 0.25]), 0.01)
    g = rho.per_sample(np.array([0.0, 0.01, 0.02, 0.04, 0.10]))
    # at 0.00: itself 1, 0.01 away 0.5, 0.02 away 0.25, 0.04 away 0 (beyond 2 lags); at 0.02:
    # 1 + 0.5 (0.01) + 0.25 (0.00) + 0.25 (0.04); at 0.04: 1 + 0.25 (0.02); 0.10 alone
    assert g.tolist() == pytest.approx([1.75, 2.0, 2.0, 1.25, 1.0])


@pytest.mark.parametrize("phi", [0.0, 0.37, 0.72, 0.875])
def test_noise_scale_is_the_fourth_differences_shortfall(phi: float) -> None:
    """f = Var_white(u) / Var(u) for u the stencil applied to AR(1) noise of unit variance,
    against the variance of u measured on a long simulated series: 4 standard errors of that
    variance, ``sqrt(2 sum_m rho_u(m)^2 / n)`` with u's own autocorrelation from the stencil
    and ``rho_k = phi^k`` (``gamma_u(m) = sum_ij c_i c_j phi^|m + i - j|``)."""
    rng = np.random.default_rng(6)
    n = 100_000
    x = correlated(rng.normal(size=(n, 1)), np.arange(n) * 1.0, -1.0 / np.log(phi)
                   if phi > 0 else 0.0)[:, 0]
    c = np.asarray(STENCIL)
    u = np.convolve(x, c[::-1], mode="valid")
    measured = float(c @ c) / float(np.var(u))
    f = noise_scale(phi ** np.arange(5))
    offsets = np.subtract.outer(np.arange(c.size), np.arange(c.size))
    gamma = np.array([c @ (phi ** np.abs(m + offsets)) @ c for m in range(-400, 401)])
    se = np.sqrt(2.0 * np.sum((gamma / gamma[400]) ** 2) / n)
    assert f == pytest.approx(float(c @ c) / gamma[400], rel=1e-9)
    assert f == pytest.approx(measured, rel=4 * se)
    if phi == 0:
        assert f == 1.0


@pytest.mark.parametrize("robust", [False, True])
def test_stamped_samples_get_the_correlated_covariance(robust: bool) -> None:
    """A pose estimated from N = 400 AR(1) samples (phi = 0.8) with their stamps: the reported
    1-sigma against the Monte Carlo spread over D = 80 draws (a standard deviation's relative
    standard error 1 / sqrt(2 (D - 1)), 1 / sqrt(12 (D - 1)) = 3.2 % for the mean over the six
    components; 3.5 of it), squared and Huber (the sandwich's outer products weighted by g_i).
    Without stamps the squared loss reports sigma / sqrt(N), sqrt(g) = 3 times too small."""

    import casadi as ca

    from casadi_calib import lie
    from casadi_calib.engine import Loss, Noise, Observations, Problem, Residual, SE3Block, huber

    sigma = np.array([5e-4] * 3 + [1e-3] * 3)
    fit = Residual("pose", ("T",), 16, 6,
                   lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)), Noise(sigma=sigma),
                   huber(3.0) if robust else Loss())
    problem = Problem([SE3Block("T")], [fit])
    rng = np.random.default_rng(11 + robust)
    draws, n, phi = 80, 400, 0.8
    errors, stds, independent = [], [], []
    for _ in range(draws):
        xi, t = _ar1(n, 6, phi, rng)
        T = np.asarray(lie.se3_exp(xi * sigma)).reshape(-1, 4, 4)
        data = T.transpose(0, 2, 1).reshape(-1, 16)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = problem.solve({"pose": Observations(data, stamps=t)}, gate="off")
            if not robust:
                independent.append(problem.solve({"pose": data}, gate="off")["T"].std)
        errors.append(np.ravel(lie.se3_log(result["T"].value)))
        stds.append(result["T"].std)
    ratio = np.mean(stds, axis=0) / np.asarray(errors).std(axis=0)
    assert abs(ratio.mean() - 1.0) < 3.5 / np.sqrt(12 * (draws - 1)), ratio
    if not robust:
        ratio_old = np.mean(independent, axis=0) / np.asarray(errors).std(axis=0)
        assert abs(ratio_old.mean() - 1.0) > 0.5, ratio_old


def test_the_summary_rounds_each_number_to_its_digits() -> None:
    """result.json's numbers of rho = (1, 0.31234567, 0.1, 0, .., 0, 0.05) (10 lags) at
    P = 4.123456 ms, by hand: g = 1 + 2 (0.31234567 + 0.1 + 0.05) = 1.92469134 (4 decimals:
    1.9247), sqrt(g) = 1.38733245... (1.3873), kappa = 1 + 2 (0.31234567^2 + 0.01 + 0.0025) =
    1.2201196... (1.2201), a window of 10 P = 41.23456 ms (6 decimals: 0.041235), and the
    first 8 lags of rho to 4 decimals."""
    rho = np.array([1.0, 0.31234567, 0.1, 0, 0, 0, 0, 0, 0, 0, 0.05])
    got = SampleCorrelation(rho, 0.004123456, pairs=700, saturated=True).summary()
    assert got == {
        "inefficiency_g": 1.9247, "sigma_factor": 1.3873, "kappa": 1.2201, "lags": 10,
        "window_s": 0.041235, "period_s": 0.004123456,
        "rho": [0.3123, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "saturated": True}


def test_the_period_of_fewer_than_two_stamps_is_nan_without_a_warning() -> None:
    """No consecutive stamps, no period: NaN, and no numpy "Mean of empty slice" warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(correlation.period_of([1.5]))
        assert np.isnan(correlation.period_of([]))
    assert correlation.period_of([0, 2, 4, 7]) == 2.0  # integer stamps: the median step


def test_too_few_samples_or_no_period_are_white() -> None:
    """Fewer than 4 samples, or stamps without a positive spacing, are not estimated: rho =
    [1] and the period (0 without one). Three equal residuals of 8 components would otherwise
    give rho_1 = 1 over 16 products, above the 3 / sqrt(16) white limit."""
    c = correlation.estimate(np.ones((3, 8)), [0.0, 0.01, 0.02])
    assert c.rho.tolist() == [1.0] and c.period_s == pytest.approx(0.01)
    c = correlation.estimate(np.ones((1, 8)), [0.5])
    assert c.rho.tolist() == [1.0] and c.period_s == 0.0
    c = correlation.estimate(np.ones((8, 8)), [0.5] * 8)
    assert c.rho.tolist() == [1.0] and c.period_s == 0.0


def test_each_component_counts_at_its_own_scale() -> None:
    """An AR(1) component (phi = 0.8, unit variance) beside a white one 10 times larger: each
    scaled to unit mean square, rho_1 is the mean of their lag-one correlations, (0.8 + 0) / 2
    = 0.4 (standard error sqrt((1 - phi^2) + 1) / (2 sqrt(n)) = 0.0075; 4 of them); pairs
    counts the products behind rho_1, (n - 1) x 2 components."""
    rng = np.random.default_rng(8)
    n = 6000
    a, t = _ar1(n, 1, 0.8, rng)
    e = np.column_stack([a[:, 0], 10.0 * rng.normal(size=n)])
    c = correlation.estimate(e, t)
    assert abs(c.rho[1] - 0.4) < 4 * np.sqrt(1 - 0.8**2 + 1) / (2 * np.sqrt(n))
    assert c.pairs == (n - 1) * 2


@pytest.mark.parametrize(("period", "lags"), [(0.004, 61), (0.00396, 63)])
def test_a_saturated_sequence_sums_every_pair_inside_the_window(period: float, lags: int) -> None:
    """The slow sine of the saturation test keeps Geyer's pairs positive to the window's end:
    K = floor(0.25 s / P) lags (62 at 4 ms, 63 at 3.96 ms), summed in pairs (2m, 2m + 1) while
    2m + 1 <= K: lags 0..61 for K = 62, 0..63 for K = 63."""
    rng = np.random.default_rng(4)
    t = np.arange(3000) * period
    e = rng.normal(size=(3000, 6)) + 2.0 * np.sin(2 * np.pi * 0.2 * t)[:, None]
    c = correlation.estimate(e, t)
    assert c.saturated and c.rho.size - 1 == lags


def test_a_lag_with_a_single_pair_is_estimated_from_it() -> None:
    """60 pairs of messages one period apart (each pair one value, alternately +1 and -1), then
    a run of four +1 (one component): lag 1 has 63 products of +1, lag 2 two (the run's), lag 3
    one (its ends), lags 4-8 none. Each lag's mean product is 1, so rho = (1, 1, 1, 1), and the
    sequence stops at lag 4, which has no pair."""
    stamps = [10 * k + j for k in range(60) for j in (0, 1)] + [600, 601, 602, 603]
    values = [(-1.0) ** k for k in range(60) for _ in (0, 1)] + [1.0] * 4
    c = correlation.estimate(np.array(values)[:, None], np.array(stamps) * 0.01)
    assert c.rho.tolist() == [1.0, 1.0, 1.0, 1.0] and not c.saturated


def test_messages_closer_than_half_a_period_pair_at_no_lag() -> None:
    """Extra messages 0.2 periods after every 70th one (a jittered stream): the median spacing
    stays P, each extra message's pair with its predecessor rounds to lag 0 and counts for no
    rho_k (rho_0 = 1 is the components' own mean square). rho against every pair (i < j) summed
    by brute force over the rounded lags 1..K (the extra messages 70 periods apart, beyond the
    window of K = 62: no pair's index offset exceeds its lag + 1)."""
    rng = np.random.default_rng(9)
    period = 0.004
    e, t = _ar1(600, 2, 0.8, rng)
    extra = np.arange(5, 600, 70)
    t = np.sort(np.r_[t, t[extra] + 0.2 * period])
    e = np.insert(e, extra + 1, e[extra] + 0.1 * rng.normal(size=(extra.size, 2)), axis=0)
    assert np.median(np.diff(t)) == pytest.approx(period)
    c = correlation.estimate(e, t)
    z = e / np.sqrt(np.mean(e * e, axis=0))
    K = int(np.floor(correlation.MAX_WINDOW_S / period))
    lag = np.rint((t[None, :] - t[:, None]) / period)
    products = z @ z.T
    upper = np.triu(np.ones_like(lag, dtype=bool), 1)
    rho = [1.0] + [products[upper & (lag == k)].sum() / (2 * np.sum(upper & (lag == k)))
                   for k in range(1, K + 1)]
    assert c.rho.size > 3
    np.testing.assert_allclose(c.rho, rho[: c.rho.size], rtol=1e-12)
    assert c.pairs == 2 * np.sum(upper & (lag == 1))

"""Noise from the data: the pooled per-message covariance and n_eff recover what generated them.

Tolerances are the estimators' sampling errors: a variance from ``dof`` deviations lies in a
chi-square band; the inefficiency ``g = n / n_eff`` summed over ``K`` lags from ``N``
independent series' values has relative standard error ``sqrt(2 (2 K + 1) / N)`` (Madras and
Sokal, J. Stat. Phys. 50, 1988, eq. 2.14, for ``g = 2 tau_int``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.io import PoseTopic, Recording, base_rotation_samples
from casadi_calib.io.noise import estimate_noise
from casadi_calib.simulate import MotionProfile, SensorModel, SimConfig, simulate
from casadi_calib.simulate.sensors import correlated
from tests.stats import variance_ratio_band

SIGMA = np.array([3e-4, 3e-4, 5e-4, 1e-3, 1e-3, 2e-3])


def series(rng: np.random.Generator, windows: int, n: int, rho: float) -> list[np.ndarray]:
    """Deviations from each window's mean of AR(1) noise (lag-one correlation rho) of SIGMA."""
    tau = -1 / np.log(rho) if rho > 0 else 0.0  # in units of the message spacing
    out = []
    for _ in range(windows):
        x = correlated(rng.normal(size=(n, 6)), np.arange(n, dtype=float), tau) * SIGMA
        out.append(x - x.mean(axis=0))
    return out


def g_finite(rho: float, n: int) -> float:
    """Var(mean) n / sigma^2 of n AR(1) values: 1 + 2 sum_k (1 - k/n) rho^k."""
    k = np.arange(1, n)
    return float(1 + 2 * np.sum((1 - k / n) * rho**k))


@pytest.mark.parametrize("rho", [0.0, 0.6])
def test_pooled_covariance_and_n_eff(rho: float) -> None:
    windows, n = 10, 300
    est = estimate_noise(series(np.random.default_rng(4), windows, n, rho), period_s=0.005)
    g = g_finite(rho, n)
    # each variance: dof = messages / g, less a window mean each
    lo, hi = variance_ratio_band(windows * (n / g - 1))
    ratio = np.diag(est.cov) / SIGMA**2
    assert np.all((lo < ratio) & (ratio < hi)), (ratio, lo, hi)
    lags = est.rho.size - 1
    rel = 4 * np.sqrt(2 * (2 * lags + 1) / (windows * n * 6))
    expected = n / g
    assert np.all(np.abs(est.n_eff / expected - 1) < rel), (est.n_eff[0], expected, rel)
    if rho > 0:  # and the asymptote n (1 - rho) / (1 + rho)
        assert abs(est.n_eff[0] / (n * (1 - rho) / (1 + rho)) - 1) < rel + 2 / n
    # values two messages apart (poses at slower joint stamps): AR(1) of rho^2
    assert est.inefficiency_at(0.005) == pytest.approx(est.inefficiency)
    assert abs(est.inefficiency_at(0.010) / ((1 + rho**2) / (1 - rho**2)) - 1) < rel
    np.testing.assert_allclose(est.cov_of_mean, est.cov[None] / est.n_eff[:, None, None])


def test_white_noise_is_not_taken_for_correlated() -> None:
    est = estimate_noise(series(np.random.default_rng(5), 6, 150, 0.0))
    assert est.inefficiency == pytest.approx(1.0, abs=4 * np.sqrt(2 * 3 / (6 * 150 * 6)))


def test_correlated_vicon_noise_from_a_recording(tmp_path: Path) -> None:
    """Simulated base rotation with AR(1) Vicon noise: the per-message sigma, n_eff, and the
    window means' errors against the truth whitened by cov_T_wv (chi-square over W x 6)."""
    tau = 0.01  # 200 Hz: rho = exp(-0.005 / 0.01) = 0.61 between messages
    sensors = SensorModel(occlusions_per_minute=0.0, vicon_correlation_s=tau)
    motion = MotionProfile(hold_s=4.5, move_s=1.5)
    config = SimConfig(seed=2, poses=8, motion=motion, sensors=sensors)
    sim = simulate("base_rotation", tmp_path, config=config)
    with Recording(sim.bag) as rec:
        base = rec.read({"base": PoseTopic("/vicon/base/base")})["base"]
    samples = base_rotation_samples(base)
    noise = samples.noise
    rho = np.exp(-1 / (sensors.vicon_hz * tau))
    g = (1 + rho) / (1 - rho)
    per_message = np.array([sensors.position_noise_m] * 3 + [sensors.rotation_noise_rad] * 3)
    lo, hi = variance_ratio_band(np.sum(samples.n) / g)
    ratio = noise.sigma**2 / per_message**2
    assert np.all((lo < ratio) & (ratio < hi)), (ratio, lo, hi)
    rel = 4 * np.sqrt(2 * (2 * (noise.rho.size - 1) + 1) / (np.sum(samples.n) * 6))
    expected = np.array([n / g_finite(rho, int(n)) for n in samples.n])
    assert np.all(np.abs(noise.n_eff / expected - 1) < rel), (noise.n_eff / expected, rel)
    holds = sim.truth["static_poses"]
    mids = samples.windows.mean(axis=1)
    T_true = np.array([next(p["T_wv"] for p in holds if p["start_ns"] <= t < p["stop_ns"])
                       for t in mids])
    errors = np.asarray(lie.pose_error(T_true, samples.T_wv)).reshape(-1, 6)
    z2 = np.einsum("wi,wij,wj->w", errors, np.linalg.inv(samples.cov_T_wv), errors)
    lo, hi = variance_ratio_band(errors.size)
    assert lo < z2.sum() / errors.size < hi, z2.sum() / errors.size


def test_pooled_covariance_counts_each_window_mean_as_a_lost_degree_of_freedom() -> None:
    """Independent messages (``correlated=False``): the pooled covariance is numpy's
    ``sum_w sum_i d_wi d_wi^T / sum_w (n_w - 1)`` (the windows' unbiased scatter, pooled), with
    ``nu = sum_w (n_w - 1)``; short windows (3-8 messages) make ``sum_w n_w`` 20 % off."""
    rng = np.random.default_rng(12)
    windows = []
    for n in (3, 5, 8, 4, 6, 3, 7):
        x = rng.normal(size=(n, 6)) * SIGMA
        windows.append(x - x.mean(axis=0))
    est = estimate_noise(windows, correlated=False)
    scatter = sum(np.cov(d, rowvar=False, ddof=0) * len(d) for d in windows)
    dof = sum(len(d) - 1 for d in windows)
    np.testing.assert_allclose(est.cov, scatter / dof, rtol=1e-12, atol=1e-24)
    np.testing.assert_array_equal(est.n_eff, [len(d) for d in windows])
    assert est.dof == pytest.approx(dof, rel=1e-12)


def test_pooled_covariance_of_short_windows_is_unbiased() -> None:
    """White noise in 300 windows of 6 messages, with the correlation estimated: the mean of
    the six variance ratios is 1 within 4 of its standard errors (chi-square, 6 x 1500 dof,
    ``sqrt(2 / 9000)``) plus the estimated ``g``'s spread (``sqrt(2 (2 K + 1) / N)``, K = 3
    lags, N = 10,800 values, over ``n - g`` = 5: 0.7 %). Dividing by ``sum n`` instead of
    ``sum (n - g)`` would give 5 / 6."""
    rng = np.random.default_rng(7)
    windows = []
    for _ in range(300):
        x = rng.normal(size=(6, 6)) * SIGMA
        windows.append(x - x.mean(axis=0))
    est = estimate_noise(windows)
    ratio = float(np.mean(np.diag(est.cov) / SIGMA**2))
    tol = 4 * np.sqrt(2 / 9000) + 4 * np.sqrt(2 * 7 / 10_800) / 5
    assert abs(ratio - 1) < tol, (ratio, tol)

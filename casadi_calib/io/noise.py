"""Noise from the data: a per-message covariance pooled over the static windows, and how many
independent messages each window's mean is worth when the noise is correlated in time.

Window w holds n_w messages x_wi (a pose's tangent vector ``xi = log(T_w^-1 T_wi)`` at the
window's mean, joint positions, forces); d_wi = x_wi - mean_w are their deviations. For
stationary noise of per-message covariance ``S`` whose components share one autocorrelation
``rho_k`` (k messages apart),

    Var(mean_w) = S g_w / n_w = S / n_eff,w,   g_w = 1 + 2 sum_{k=1}^{n_w-1} (1 - k / n_w) rho_k,
    E[sum_i d_wi d_wi^T] = S (n_w - g_w),

so ``S = sum_wi d_wi d_wi^T / sum_w (n_w - g_w)``. ``rho_k`` is the autocorrelation of the
deviations (each component scaled by its sigma, averaged over components and windows), plus
the bias that subtracting the window's own mean gives it (``-g_w / n_w``); the sum stops at
Geyer's initial positive sequence (pairs ``rho_2m + rho_2m+1`` while positive: C. J. Geyer,
"Practical Markov chain Monte Carlo", Statistical Science 7(4), 1992, sec. 3.3). ``S`` and
``g`` depend on each other and are iterated. White noise gives ``g = 1``; AR(1) noise of
lag-one correlation ``rho``, ``g -> (1 + rho) / (1 - rho)``.

How well ``S`` is known: its degrees of freedom ``nu`` (``Var(S_jj) = 2 S_jj^2 / nu``, as a
Wishart(nu) / nu), by Satterthwaite's moment match of the Gaussian scatter per component (the
windows independent; F. E. Satterthwaite, Biometrics Bull. 2(6), 1946),

    E[sum_i d_wi^2] = S tr(P R_w) = S (n_w - g_w),
    Var(sum_i d_wi^2) = 2 S^2 tr(P R_w P R_w),
    tr(P R P R) = tr(R^2) - 2 |R 1|^2 / n + g^2,   tr(R^2) = n + 2 sum_k (n - k) rho_k^2,
    nu = (sum_w (n_w - g_w))^2 / sum_w tr(P R_w P R_w),

with ``R_w`` the window's (n_w, n_w) autocorrelation matrix (``rho_|i-j|``) and ``P = I - 1 1^T
/ n_w`` the removal of its mean: ``nu = sum_w (n_w - 1)`` for white noise; for AR(1) noise of
lag-one correlation ``rho`` and long windows ``nu -> sum_w n_w (1 - rho^2) / (1 + rho^2)``,
larger than the windows' summed ``n_eff = n (1 - rho) / (1 + rho)``: a variance is averaged
by the squared correlations, a mean by the correlations themselves. The uncertainty of
``rho`` itself is not counted (``nu`` is a little optimistic for strongly correlated noise:
Monte Carlo, three windows of 120-210 messages, 1000 draws: ``rho = 0.5`` 305 against 302
seen, ``rho = 0.8`` 113 against 90).

Messages must be evenly spaced (lags count messages); the static-window search rejects windows
with gaps. Pooling assumes the noise is the same in every window in the tangent space at each
window's mean (for poses: position noise and rotation noise in the body frame).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib.errors import DataError
from casadi_calib.io.streams import FloatArray, IntArray

_ITERATIONS = 8


@dataclass(frozen=True)
class NoiseEstimate:
    """Per-message covariance ``cov`` (d, d) pooled over the windows, each window's message
    count ``n`` (W,) and effective number of independent messages ``n_eff`` (W,), and the
    autocorrelation ``rho`` (K + 1,) summed (``rho[0] = 1``; K lags). ``labels`` name the
    components (units as the deviations': m, rad, N); ``period_s`` is the messages' spacing
    (s), NaN when not known; ``dof`` the degrees of freedom ``nu`` of ``cov`` (module doc;
    :func:`estimate_noise` sets it, ``inf`` means not known, the covariance then taken as
    exact by the fit-quality gate)."""

    cov: FloatArray
    n: IntArray
    n_eff: FloatArray
    rho: FloatArray
    labels: tuple[str, ...]
    period_s: float = float("nan")
    dof: float = float("inf")

    def inefficiency_at(self, spacing_s: float) -> float:
        """``g`` of a long run of values sampled ``spacing_s`` apart from this noise (poses
        interpolated at joint stamps while driving): ``1 + 2 sum_k rho(k spacing)``, ``rho``
        interpolated between the message lags, 0 beyond them; 1 without a known period."""
        if not (np.isfinite(self.period_s) and self.period_s > 0 and spacing_s > 0):
            return 1.0
        lags = np.arange(1, int(np.floor((self.rho.size - 1) * self.period_s / spacing_s)) + 1)
        values = np.interp(lags * spacing_s / self.period_s, np.arange(self.rho.size), self.rho)
        return float(max(1.0 + 2.0 * values.sum(), 1.0))

    @property
    def sigma(self) -> FloatArray:
        """Per-message standard deviation of each component (d,)."""
        return np.asarray(np.sqrt(np.clip(np.diag(self.cov), 0.0, None)))

    @property
    def inefficiency(self) -> float:
        """``g``: correlated messages per independent one, for a long window."""
        return float(1.0 + 2.0 * self.rho[1:].sum())

    @property
    def cov_of_mean(self) -> FloatArray:
        """Covariance of each window's mean (W, d, d): ``cov / n_eff``."""
        return np.asarray(self.cov[None] / self.n_eff[:, None, None])

    def summary(self) -> dict[str, Any]:
        """What was estimated, as JSON-ready numbers (for result.json)."""
        return {
            "sigma_per_message": dict(zip(self.labels, self.sigma.tolist(), strict=True)),
            "messages": self.n.tolist(),
            "n_eff": [round(float(v), 3) for v in self.n_eff],
            "inefficiency": round(self.inefficiency, 4),
            "correlation_lags": int(self.rho.size - 1),
            "period_s": float(self.period_s) if np.isfinite(self.period_s) else None,
            "dof": round(float(self.dof), 1) if np.isfinite(self.dof) else None,
        }


def _autocorrelation(z: list[FloatArray], k: int) -> tuple[float, float]:
    """Sum over windows of ``z_i . z_{i+k}`` and of the number of products (pairs x comps)."""
    total, count = 0.0, 0.0
    for zw in z:
        if zw.shape[0] > k:
            total += float(np.sum(zw[: zw.shape[0] - k] * zw[k:]))
            count += (zw.shape[0] - k) * zw.shape[1]
    return total, count


def _rho(z: list[FloatArray], g: FloatArray, n: FloatArray, lag: int) -> float | None:
    """Autocorrelation at ``lag`` of the scaled deviations ``z``, with the bias of the windows'
    own means removed: ``E[d_i d_i+k] = c_k - Var(mean)``, ``Var(mean) / S = g_w / n_w``."""
    total, count = _autocorrelation(z, lag)
    if count == 0:
        return None
    weights = np.clip(n - lag, 0.0, None)
    return total / count + float(np.sum(weights * g / n) / np.sum(weights))


def _sequence(z: list[FloatArray], g: FloatArray, n: FloatArray, max_lag: int) -> FloatArray:
    """``rho_0 .. rho_K``, K from Geyer's initial positive sequence (module doc)."""
    values = [1.0]
    first = _rho(z, g, n, 1) if max_lag >= 1 else None
    if first is None or 1.0 + first <= 0:
        return np.array(values)
    values.append(first)
    m = 1
    while 2 * m + 1 <= max_lag:
        a, b = _rho(z, g, n, 2 * m), _rho(z, g, n, 2 * m + 1)
        if a is None or b is None or a + b <= 0:
            break
        values += [a, b]
        m += 1
    return np.array(values)


def _inefficiency(rho: FloatArray, n: FloatArray) -> FloatArray:
    """``g_w`` for windows of ``n`` messages from the autocorrelation ``rho`` (rho[0] = 1)."""
    k = np.arange(1, rho.size)
    g = 1.0 + 2.0 * np.sum(np.clip(1.0 - k[None, :] / n[:, None], 0.0, None) * rho[None, 1:], 1)
    return np.asarray(np.clip(g, 1.0 / n, n))


def noise_dof(rho: FloatArray, n: FloatArray) -> float:
    """Satterthwaite's degrees of freedom ``nu`` of the pooled covariance (module doc) of
    windows of ``n`` messages with the autocorrelation ``rho`` (rho[0] = 1)."""
    expected, variance = 0.0, 0.0
    for n_w in np.asarray(n, dtype=float):
        m = int(n_w)
        r = np.asarray(rho[1:min(rho.size, m)], dtype=float)  # lags 1 .. min(K, n - 1)
        k = np.arange(1, r.size + 1)
        g = float(np.clip(1.0 + 2.0 * np.sum((1.0 - k / m) * r), 1.0 / m, m))
        row_sums = np.convolve(np.ones(m), np.r_[r[::-1], 1.0, r])[r.size: r.size + m]
        trace_r2 = m + 2.0 * float(np.sum((m - k) * r * r))
        expected += m - g
        variance += max(trace_r2 - 2.0 * float(row_sums @ row_sums) / m + g * g, 0.0)
    return expected * expected / variance if variance > 0 else float("inf")


def estimate_noise(
    deviations: Sequence[Any],
    labels: Sequence[str] | None = None,
    *,
    correlated: bool = True,
    period_s: float = float("nan"),
) -> NoiseEstimate:
    """Pooled per-message covariance and per-window ``n_eff`` (module doc) from the deviations
    of each window's messages from its mean, ``(n_w, d)`` arrays in message order, ``period_s``
    apart (recorded only). With ``correlated=False`` the messages are taken as independent
    (``n_eff = n``)."""
    d_w = [np.asarray(d, dtype=float) for d in deviations]
    if not d_w:
        raise DataError("noise estimate: no static window")
    width = d_w[0].shape[1] if d_w[0].ndim == 2 else -1
    if width < 1 or any(d.ndim != 2 or d.shape[1] != width for d in d_w):
        raise DataError("noise estimate: deviations must be (n_w, d) arrays of one width d")
    n = np.array([d.shape[0] for d in d_w], dtype=np.int64)
    if np.any(n < 2):
        raise DataError(f"noise estimate: windows of {n.min()} message; at least 2 needed")
    names = tuple(labels) if labels is not None else tuple(str(i) for i in range(width))
    scatter = sum(d.T @ d for d in d_w)
    nf = n.astype(float)
    g = np.ones(len(n))
    rho = np.ones(1)
    max_lag = int(n.max()) // 2
    for _ in range(_ITERATIONS if correlated else 1):
        cov = scatter / max(float(np.sum(nf - g)), 1.0)
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        live = sd > 0
        if not correlated or not np.any(live):
            break
        z = [d[:, live] / sd[live] for d in d_w]
        rho = _sequence(z, g, nf, max_lag)
        g_new = _inefficiency(rho, nf)
        if np.allclose(g_new, g, rtol=1e-6):
            g = g_new
            break
        g = g_new
    cov = scatter / max(float(np.sum(nf - g)), 1.0)
    return NoiseEstimate(np.asarray(cov), n, np.asarray(nf / g), rho, names, float(period_s),
                         noise_dof(rho, nf))

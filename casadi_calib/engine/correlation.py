"""Samples correlated in time: the autocorrelation of a term's whitened residuals at the
solution, and what it does to the covariance and to chi-square.

A term whose samples carry stamps ``t_i`` (s, one stream of evenly spaced messages, period
``P``, gaps allowed) is taken to have noise correlated in time: whitened residual components
``e_ic`` with ``E[e_ic e_kc] = rho(|t_i - t_k|)``, ``rho(0) = 1``, the same for every component.
The least-squares estimate then has the covariance of correlated residuals (a HAC sandwich,
W. K. Newey and K. D. West, Econometrica 55(3), 1987):

    Cov(x) = H^-1 B H^-1,   H = sum_i J_i^T J_i,   B = sum_{i,k} rho_ik J_i^T J_k,

``J_i`` the whitened Jacobian. Along a motion ``J_i`` changes little within the correlation
window, and writing ``J_i^T J_k = (J_i^T J_i + J_k^T J_k) / 2 - (J_i - J_k)^T (J_i - J_k) / 2``
the first-order terms cancel between the pairs (i, k) and (k, i), so

    B = sum_i g_i J_i^T J_i + O(|J_i - J_k|^2),   g_i = sum_k rho(|t_i - t_k|)

(:meth:`SampleCorrelation.per_sample`): each sample counts ``g_i`` times in B, which the
engine's Gauss-Newton pass gives with ``g_i`` in place of the sample's mask. For a long run
``g = 1 + 2 sum_k rho_k`` (AR(1) of lag-one correlation ``phi``: ``(1 + phi) / (1 - phi)``), so
the 1-sigma grow by ``sqrt(g)``; chi-square keeps its mean (dof) but its variance becomes
``2 dof kappa``, ``kappa = 1 + 2 sum_k rho_k^2`` (Gaussian components: ``Cov(e_i^2, e_k^2) =
2 rho_ik^2``).

``rho_k`` (lag ``k P``) is estimated model-based from the residuals at the solution (not from
the residual outer products, which are far noisier): each component scaled to unit mean
square, ``rho_k = mean of z_ic z_jc`` over the pairs whose stamps are ``k`` periods apart
(rounded); white (``rho = [1]``) unless ``rho_1`` exceeds :data:`WHITE_SIGMAS` standard
errors, else the sum stopped by Geyer's initial positive sequence (pairs ``rho_2m + rho_2m+1``
while positive; C. J. Geyer, Statistical Science 7(4), 1992, sec. 3.3) and at most
:data:`MAX_WINDOW_S` long. Noise decorrelates well within that; residuals still correlated at
the end of the window are not noise but a model error that varies slowly along the motion:
:attr:`SampleCorrelation.saturated` says so when the sequence reaches the window's end with its
last lags' mean above :data:`SATURATED_RHO` (noise has decayed to 0 there, within its standard
error ``sqrt(kappa / pairs)`` (Bartlett): 0.025 for 8 s at 100 Hz and a 30 ms correlation
time, whose largest fluctuation in 100 recordings was 0.094; a slow model error holds about
its share of the residual variance, 0.27 for one that doubles chi2), and the caller should not
read it as noise. A slow model error of less than about 20 % of the residual variance passes
as correlated noise: it then widens the 1-sigma rather than failing the gate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_WINDOW_S = 0.25
"""s: the longest lag window taken as noise correlation (Vicon's decorrelates within tens of ms)."""
WHITE_SIGMAS = 3.0
"""The residuals are white unless their lag-one correlation exceeds this many of its standard
errors under white noise (``1 / sqrt(pairs)``): noise in the estimate of ``rho`` then adds
neither sigma inflation nor chi-square spread to uncorrelated samples."""
SATURATED_RHO = 0.15
"""The mean of the window's last lags above which the residuals' correlation is a model error
(and above :data:`SATURATED_SIGMAS` white-noise standard errors ``1 / sqrt(pairs)``, for short
recordings)."""
SATURATED_SIGMAS = 6.0


@dataclass(frozen=True)
class SampleCorrelation:
    """The autocorrelation ``rho`` (K + 1,) of a term's whitened residuals at lags
    ``0, P, .., K P`` (``rho[0] = 1``), ``period_s`` = P (s), ``pairs`` the number of products
    behind ``rho[1]``, ``saturated`` when the sequence was still positive at
    :data:`MAX_WINDOW_S` (module docstring)."""

    rho: np.ndarray
    period_s: float
    pairs: int = 0
    saturated: bool = False

    @property
    def inefficiency(self) -> float:
        """``g = 1 + 2 sum_k rho_k``: correlated samples per independent one (long runs)."""
        return float(1.0 + 2.0 * self.rho[1:].sum())

    @property
    def kappa(self) -> float:
        """``kappa = 1 + 2 sum_k rho_k^2``: ``Var(chi2) = 2 dof kappa``."""
        return float(1.0 + 2.0 * np.sum(np.square(self.rho[1:])))

    @property
    def window_s(self) -> float:
        """The lag window summed (s)."""
        return float((self.rho.size - 1) * self.period_s)

    def per_sample(self, stamps_s: Any) -> np.ndarray:
        """``g_i = sum_k rho(|t_i - t_k|)`` (N,) over the samples at ``stamps_s`` (sorted, s),
        ``rho`` interpolated between its lags and 0 beyond the window; at least 0 (B stays
        positive semi-definite)."""
        t = np.asarray(stamps_s, dtype=float)
        g = np.ones(t.size)
        K = self.rho.size - 1
        if K == 0 or t.size < 2:
            return g
        lags = np.arange(K + 1)
        for offset in range(1, min(K, t.size - 1) + 1):
            lag = (t[offset:] - t[:-offset]) / self.period_s
            value = np.interp(lag, lags, self.rho, right=0.0)
            value[lag > K] = 0.0
            g[offset:] += value
            g[:-offset] += value
        return np.asarray(np.clip(g, 0.0, None))

    def summary(self) -> dict[str, Any]:
        """JSON-ready numbers (result.json)."""
        return {
            "inefficiency_g": round(self.inefficiency, 4),
            "sigma_factor": round(float(np.sqrt(max(self.inefficiency, 0.0))), 4),
            "kappa": round(self.kappa, 4),
            "lags": int(self.rho.size - 1),
            "window_s": round(self.window_s, 6),
            "period_s": float(self.period_s),
            "rho": [round(float(v), 4) for v in self.rho[1:9]],
            "saturated": self.saturated,
        }


def period_of(stamps_s: Any) -> float:
    """The samples' spacing P (s): the median difference of consecutive stamps."""
    t = np.asarray(stamps_s, dtype=float)
    steps = np.diff(t)
    return float(np.median(steps)) if steps.size else float("nan")


def _lagged_sums(z: np.ndarray, t: np.ndarray, period: float, K: int) -> tuple[np.ndarray, ...]:
    """Per lag k = 0..K: the sum of ``z_ic z_jc`` over pairs ``round((t_j - t_i) / P) = k`` and
    their number (pairs x components). A gap makes a pair's lag larger than its index offset,
    never smaller, so index offsets up to K find every pair."""
    sums, counts = np.zeros(K + 1), np.zeros(K + 1)
    sums[0], counts[0] = float(np.sum(z * z)), float(z.size)
    for offset in range(1, min(K, len(z) - 1) + 1):
        lag = np.rint((t[offset:] - t[:-offset]) / period).astype(np.int64)
        products = np.sum(z[offset:] * z[:-offset], axis=1)
        ok = (lag >= 1) & (lag <= K)
        sums += np.bincount(lag[ok], products[ok], minlength=K + 1)[: K + 1]
        counts += z.shape[1] * np.bincount(lag[ok], minlength=K + 1)[: K + 1]
    return sums, counts


def estimate(whitened: Any, stamps_s: Any, max_window_s: float = MAX_WINDOW_S
             ) -> SampleCorrelation:
    """``rho`` of the whitened residuals ``whitened`` (N, m) at ``stamps_s`` (N,) (sorted, s)
    (module docstring)."""
    e = np.asarray(whitened, dtype=float)
    t = np.asarray(stamps_s, dtype=float)
    period = period_of(t)
    if len(e) < 4 or not (np.isfinite(period) and period > 0):
        return SampleCorrelation(np.ones(1), period if np.isfinite(period) else 0.0)
    scale = np.sqrt(np.mean(e * e, axis=0))
    live = scale > 0
    z = e[:, live] / scale[live]
    K = max(1, min(int(np.floor(max_window_s / period)), len(e) // 4))
    sums, counts = _lagged_sums(z, t, period, K + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(counts > 0, sums / np.where(counts > 0, counts, 1.0), np.nan)
    r = r / r[0]
    values = [1.0]
    if not (np.isfinite(r[1]) and r[1] > WHITE_SIGMAS / np.sqrt(max(counts[1], 1.0))):
        return SampleCorrelation(np.array(values), period, int(counts[1]))
    values.append(float(r[1]))
    m, saturated = 1, False
    while True:
        if 2 * m + 1 > K:
            limit = max(SATURATED_RHO, SATURATED_SIGMAS / np.sqrt(max(counts[K], 1.0)))
            saturated = float(np.mean(values[-4:])) > limit
            break
        a, b = r[2 * m], r[2 * m + 1]
        if not (np.isfinite(a) and np.isfinite(b)) or a + b <= 0:
            break
        values += [float(a), float(b)]
        m += 1
    return SampleCorrelation(np.array(values), period, int(counts[1]), saturated)

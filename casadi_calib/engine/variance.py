"""Variance components: an unmodelled error estimated from the residuals with the fit (REML).

A sample's residual ``r_i`` (m components) has the covariance of the sensors ``S_i`` (known,
or estimated elsewhere) plus an unmodelled error made of ``k`` components of unknown variance
``theta_j`` with known patterns ``E_j`` (m x m; e.g. an isotropic position error
``E_p = diag(1, 1, 1, 0, 0, 0)`` and a rotation error ``E_r = diag(0, 0, 0, 1, 1, 1)``, per
sample, independent between samples):

    Sigma_i = S_i + sum_j theta_j E_j,        P_i = Sigma_i^-1.

The restricted (residual) maximum likelihood of the thetas, with the parameters fitted by
weighted least squares at these weights, solves the score equations

    r^T P E_j P r = tr(R E_j),      R = P - P A C A^T P,                        (REML)

(``A`` the residuals' Jacobian, ``C`` the parameters' covariance at the solution: the
leverage, the degrees of freedom the fit used, is ``tr(P A C A^T P E_j)``), i.e. each block's
weighted sum of squares equals its redundancy. They are solved by Fisher scoring, with the
expected information ``F_jl = 1/2 tr(R E_j R E_l)``, kept on ``theta >= 0`` (a component whose
score is negative at 0 stays there: the residuals show no error of that kind beyond the
sensors'), alternating with the fit (the weights change the estimate a little). ``F^-1`` is
the estimate's covariance. ``R`` is taken block-diagonal (each sample's own block, exact for
the score; the information then misses terms of order ``p / N``).

Sources: H. D. Patterson, R. Thompson, "Recovery of inter-block information when block sizes
are unequal", Biometrika 58(3), 1971 (REML); D. A. Harville, "Maximum likelihood approaches to
variance component estimation and to related problems", JASA 72(358), 1977, sec. 6 (the score
and Fisher scoring above); in geodesy the same iteration is W. Foerstner's variance-component
estimation (K. R. Koch, "Parameter Estimation and Hypothesis Testing in Linear Models", 2nd
ed., Springer 1999, sec. 3.6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TOLERANCE = 1e-3
"""The iteration stops when every theta moved less than this fraction of its own 1-sigma."""
MAX_ITERATIONS = 30


@dataclass(frozen=True)
class ModelError:
    """The unmodelled error of one residual term: per component (``names``, e.g. position and
    rotation) its per-sample 1-sigma ``sigma`` (``units``, e.g. m and rad: each of the
    pattern's axes gets ``sigma^2``), how it was obtained (``source``: "estimated", "given",
    "none"), and when estimated the 1-sigma of its variance ``variance_std`` (``F^-1``, the
    units squared), the redundancy ``tr(R E_j)`` of each block and the iterations used."""

    names: tuple[str, ...]
    units: tuple[str, ...]
    sigma: np.ndarray
    source: str
    variance_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    redundancy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iterations: int = 0
    converged: bool = True
    limits: tuple[float | None, ...] | None = None
    """Per component the largest plausible sigma it was tested against (None: not tested)."""

    def implausible(self) -> tuple[str, ...]:
        """The components estimated above their :attr:`limits`."""
        if self.source != "estimated" or self.limits is None:
            return ()
        return tuple(n for n, v, lim in zip(self.names, self.sigma, self.limits, strict=True)
                     if lim is not None and v > lim)

    def test(self) -> str | None:
        """What the plausibility test tested, against what, and its outcome (None: not
        tested)."""
        if self.source != "estimated" or self.limits is None:
            return None
        scales, shown = self.shown()
        parts = [f"{n} {s * v:.3g} {u} {'above' if lim is not None and v > lim else 'within'} "
                 f"{'-' if lim is None else f'{s * lim:.3g}'} {u}"
                 for n, v, lim, s, u in zip(self.names, self.sigma, self.limits, scales, shown,
                                            strict=True)]
        verdict = "implausible" if self.implausible() else "plausible"
        return f"unmodelled error per sample against max_model_error: {', '.join(parts)}: {verdict}"

    @property
    def sigma_std(self) -> np.ndarray:
        """The 1-sigma of ``sigma`` (delta method, ``sd(theta) / (2 sigma)``); NaN where sigma
        is 0 (there :meth:`upper` bounds it) or nothing was estimated."""
        if self.source != "estimated":
            return np.full(len(self.names), np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = self.variance_std / (2.0 * self.sigma)
        return np.where(self.sigma > 0, out, np.nan)

    @property
    def upper(self) -> np.ndarray:
        """``sqrt(theta + 2 sd(theta))``: about the one-sided 97.5 % bound of sigma (the
        estimate's normal approximation), a size the data cannot exclude below it."""
        if self.source != "estimated":
            return self.sigma.copy()
        return np.sqrt(np.maximum(self.sigma**2 + 2.0 * self.variance_std, 0.0))

    def consistent_with_zero(self) -> np.ndarray:
        """Per component: the variance within two of its 1-sigma of zero."""
        return np.asarray(self.sigma**2 <= 2.0 * self.variance_std)

    def shown(self) -> tuple[tuple[float, ...], tuple[str, ...]]:
        """The factors and units reports show: mm for m, deg for rad."""
        table = {"m": (1e3, "mm"), "rad": (math.degrees(1.0), "deg")}
        pairs = [table.get(u, (1.0, u)) for u in self.units]
        return tuple(p[0] for p in pairs), tuple(p[1] for p in pairs)

    def describe(self) -> str:
        """E.g. "unmodelled error 2.9 mm / 0.31 deg per sample (estimated, 1-sigma +- 0.2 mm /
        +- 0.02 deg)"; a component estimated at 0 is given with its bound (:attr:`upper`)."""
        scales, shown = self.shown()
        values = " / ".join(f"{s * v:.3g} {u}" for v, s, u in
                            zip(self.sigma, scales, shown, strict=True))
        if self.source != "estimated":
            return f"unmodelled error {values} per sample ({self.source})"
        parts = []
        for v, sd, up, s, u in zip(self.sigma, self.sigma_std, self.upper, scales, shown,
                                   strict=True):
            parts.append(f"+- {s * sd:.2g} {u}" if v > 0 and np.isfinite(sd)
                         else f"0, below {s * up:.2g} {u}")
        return f"unmodelled error {values} per sample (estimated, 1-sigma {' / '.join(parts)})"

    def as_dict(self) -> dict[str, Any]:
        """result.json's ``model_error`` of one term, in the shown units (mm, deg)."""
        scales, shown = self.shown()
        out: dict[str, Any] = {"source": self.source, "units": dict(zip(self.names, shown,
                                                                        strict=True))}
        for j, name in enumerate(self.names):
            s = scales[j]
            entry: dict[str, Any] = {"sigma": float(s * self.sigma[j])}
            if self.source == "estimated":
                sd = float(self.sigma_std[j])
                entry.update({
                    "sigma_std": s * sd if math.isfinite(sd) else None,
                    "upper_97_5": float(s * self.upper[j]),
                    "consistent_with_zero": bool(self.consistent_with_zero()[j]),
                })
            out[name] = entry
        if self.limits is not None:
            out["max"] = {n: None if lim is None else float(s * lim)
                          for n, lim, s in zip(self.names, self.limits, scales, strict=True)}
            out["test"] = self.test()
            out["plausible"] = not self.implausible()
        if self.source == "estimated":
            out["method"] = ("REML (Patterson & Thompson 1971) by Fisher scoring, alternating "
                             "with the fit")
            out["iterations"] = self.iterations
            out["converged"] = self.converged
        return out


def added(theta: np.ndarray, patterns: np.ndarray) -> np.ndarray:
    """``sum_j theta_j E_j`` (m x m)."""
    return np.einsum("j,jab->ab", np.asarray(theta, dtype=float), patterns)


@dataclass(frozen=True)
class Step:
    """One Fisher-scoring step: the new thetas, the information ``F`` at the old ones, the
    score's two sides (``quadratic`` ``r^T P E_j P r`` and ``redundancy`` ``tr(R E_j)``)."""

    theta: np.ndarray
    information: np.ndarray
    quadratic: np.ndarray
    redundancy: np.ndarray

    def moved(self, old: np.ndarray) -> bool:
        """Whether a theta moved more than :data:`TOLERANCE` of its 1-sigma."""
        sd = np.sqrt(np.abs(np.diag(_inverse(self.information))))
        scale = np.where(np.isfinite(sd) & (sd > 0), sd, np.maximum(np.abs(old), 1e-300))
        return bool(np.any(np.abs(self.theta - old) > TOLERANCE * scale))


def _inverse(F: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.inv(F)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(F)


def reml_step(raw: np.ndarray, covariance: np.ndarray, jacobian: np.ndarray,
              parameter_covariance: np.ndarray, patterns: np.ndarray,
              theta: np.ndarray) -> Step:
    """One Fisher-scoring step of the module doc's REML equations from ``theta`` (k,).

    ``raw`` (N, m): the residuals at the solution weighted with ``covariance`` (N, m, m, the
    sensors' plus ``sum theta_j E_j``); ``jacobian`` (N, m, p): each residual's derivative by
    the free parameters (the sign does not matter); ``parameter_covariance`` (p, p): their
    covariance at that solution (priors and active constraints included; infinite entries, the
    undetermined directions, count as not fitted); ``patterns`` (k, m, m)."""
    theta = np.asarray(theta, dtype=float)
    P = np.linalg.inv(covariance)
    C = np.array(parameter_covariance, dtype=float)
    finite = np.all(np.isfinite(C), axis=1)
    C = np.where(np.outer(finite, finite), C, 0.0)
    PA = P @ jacobian  # (N, m, p)
    R = P - PA @ C @ PA.transpose(0, 2, 1)  # each sample's block of R
    Pr = np.einsum("nab,nb->na", P, raw)
    quadratic = np.einsum("na,jab,nb->j", Pr, patterns, Pr)
    RE = np.einsum("nab,jbc->jnac", R, patterns)  # (k, N, m, m)
    redundancy = np.einsum("jnaa->j", RE)
    F = 0.5 * np.einsum("jnab,lnba->jl", RE, RE)
    score = 0.5 * (quadratic - redundancy)
    # Newton's step on the quadratic model -s^T d + d^T F d / 2, d = theta' - theta, with the
    # components it pushes below 0 held at 0 (d = -theta there) and the others refitted
    free = np.ones(theta.size, dtype=bool)
    new = theta.copy()
    for _ in range(theta.size + 1):
        held = ~free
        new = np.zeros_like(theta)
        if free.any():
            sub = np.ix_(free, free)
            rhs = score[free] + F[np.ix_(free, held)] @ theta[held]
            new[free] = theta[free] + np.linalg.lstsq(F[sub], rhs, rcond=None)[0]
        low = free & (new < 0)
        if not low.any():
            break
        free &= ~low
    return Step(np.maximum(new, 0.0), F, quadratic, redundancy)

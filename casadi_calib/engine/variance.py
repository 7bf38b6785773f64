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
the estimate's covariance. The score needs only each sample's own block of ``R``; the
information is of the whole ``R`` (its blocks alone overstate ``Var(theta)`` by about ``N m /
(N m - p)``: 1/3 on 8 poses and 12 parameters, which the t factor below would take for
fewer degrees of freedom).

Sources: H. D. Patterson, R. Thompson, "Recovery of inter-block information when block sizes
are unequal", Biometrika 58(3), 1971 (REML); D. A. Harville, "Maximum likelihood approaches to
variance component estimation and to related problems", JASA 72(358), 1977, sec. 6 (the score
and Fisher scoring above); in geodesy the same iteration is W. Foerstner's variance-component
estimation (K. R. Koch, "Parameter Estimation and Hypothesis Testing in Linear Models", 2nd
ed., Springer 1999, sec. 3.6).

The estimated error's own uncertainty in the parameters' 1-sigma (:func:`inflation`). The
parameters' covariance ``C(theta_hat)`` is the right one were the thetas known; they are
estimated from the same residuals, so a component's standardised error ``e_k / sqrt(V_k)``,
``V_k = C_kk(theta_hat)``, is not normal but heavier-tailed (Student's t when the variance is
one scaled chi-square). Per parameter component ``k``, split its variance into the sensors'
part and each theta's part: ``V(s S, theta)`` is homogeneous of degree 1 in the scale ``s``
of the sensors' covariance and the thetas together (without priors), so by Euler's theorem

    V_k = V_S,k + sum_j D_kj,     D_kj = theta_j dV_k/dtheta_j = theta_j g_kj,
    g_kj = sum_i u_ik^T E_j u_ik,   u_ik = P_i A_i C e_k       (dC/dtheta_j = C A^T P E_j P A C)

(``V_S,k = V_k - sum_j D_kj``, the sensors' and the priors' part, taken as known: the noise's
own degrees of freedom are the gate's, :mod:`.quality`). Each ``theta_hat_j`` is taken as a
scaled chi-square with its effective degrees of freedom (Satterthwaite's moment match,
F. E. Satterthwaite, "An approximate distribution of estimates of variance components",
Biometrics Bulletin 2(6), 1946)

    nu_j = 2 theta_j^2 / Var(theta_hat_j),        Var from F^-1 above,

independent of each other and of the estimate (exact for the residuals of a linear model
with known weights). The factor that makes the mean of ``e_k^2 / (f_k V_k)`` one (the NEES the
benchmarks check) is then ``f_k = E[V_k / V_hat_k]`` with ``V_hat_k = V_S,k + sum_j D_kj X_j``,
``X_j ~ chi2(nu_j) / nu_j``; with ``1/x = int_0^inf exp(-t x) dt`` and the chi-square's Laplace
transform ``E[exp(-t X_j)] = (1 + 2 t / nu_j)^(-nu_j / 2)``, in shares of ``V_k`` (``s_k =
V_S,k / V_k``, ``d_kj = D_kj / V_k``, ``s_k + sum_j d_kj = 1``):

    f_k = int_0^inf exp(-t s_k) prod_j (1 + 2 t d_kj / nu_j)^(-nu_j / 2) dt.          (T)

Limits: ``f = 1`` when no theta is estimated above 0 (``d = 0``, the unmodelled error absent)
or every ``nu_j`` is large; ``f = nu / (nu - 2)``, the variance of Student's t, when one theta
carries the whole variance (``s = 0``: the t factor, e.g. 1.125 for 18 dof, 6 % in sigma);
in between it rises with the estimated part's share, so a theta estimated near 0 (small
``nu_j``, little weight) barely changes the sigma. Reported 1-sigma are ``sqrt(f_k) sd_k``
(the covariance ``D C D``, ``D = diag(sqrt(f))``, correlations kept). A theta held at 0 by
its bound counts as known: the bound makes that estimate err only upwards.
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
    sigma_factor: tuple[float, float] | None = None
    """The smallest and largest ``sqrt(f_k)`` of :func:`inflation` the parameters' 1-sigma were
    multiplied by for this estimate's own uncertainty (None: not applied)."""
    variance_factors: np.ndarray | None = field(default=None, repr=False)
    """Those ``f_k`` (the result's free components, in its labels' order)."""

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
    def dof(self) -> np.ndarray:
        """Each variance's effective degrees of freedom ``nu_j = 2 theta_j^2 / Var(theta_j)``
        (Satterthwaite; the module doc): 0 where theta is 0, inf where it is not estimated
        (given, none) or its variance is 0."""
        theta = self.sigma**2
        if self.source != "estimated":
            return np.full(theta.size, np.inf)
        var = np.asarray(self.variance_std, dtype=float) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            nu = np.where(var > 0, 2.0 * theta**2 / var, np.inf)
        return np.where(theta > 0, nu, 0.0)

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
        text = f"unmodelled error {values} per sample (estimated, 1-sigma {' / '.join(parts)})"
        if self.sigma_factor is not None and self.sigma_factor[1] > 1.0:
            low, high = self.sigma_factor
            text += (f"; its own uncertainty widens the parameters' 1-sigma x{low:.3f}"
                     + (f"-{high:.3f}" if high > low else ""))
        return text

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
                nu = float(self.dof[j])
                entry.update({
                    "sigma_std": s * sd if math.isfinite(sd) else None,
                    "dof": nu if math.isfinite(nu) else None,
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
            if self.sigma_factor is not None:
                out["sigma_factor"] = {"min": self.sigma_factor[0], "max": self.sigma_factor[1]}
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
    redundancy = np.einsum("nab,jba->j", R, patterns)
    # F = 1/2 tr(R E_j R E_l) with the whole R = P - P A C A^T P (not its blocks): with
    # M_j = E_j P A, 2 F_jl = sum_i tr(P E_j P E_l) - 2 tr(C M_j^T P M_l) + tr(C B_j C B_l),
    # B_j = sum_i (P A)^T M_j
    PE = np.einsum("nab,jbc->jnac", P, patterns)
    M = np.einsum("jab,nbp->jnap", patterns, PA)
    CB = C @ np.einsum("nap,jnaq->jpq", PA, M)
    F = 0.5 * (np.einsum("jnab,lnba->jl", PE, PE)
               - 2.0 * np.einsum("jnap,lnap->jl", M @ C, np.einsum("nab,lnbp->lnap", P, M))
               + np.einsum("jpq,lqp->jl", CB, CB))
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


def student_factor(sensors: float, shares: np.ndarray, dof: np.ndarray) -> float:
    """``f = E[V / V_hat]`` of the module doc's (T): ``sensors`` the known share ``s`` of the
    variance, ``shares`` (k,) the estimated thetas' shares ``d_j`` (``s + sum d = 1``),
    ``dof`` (k,) their ``nu_j`` (inf: known). 1 without an estimated share; ``nu / (nu - 2)``
    for one share of 1; inf where the integral diverges (``s = 0`` and ``sum nu_j <= 2``).

    The integral is taken in ``y = log t`` (its integrand ``t h(t)`` decays like ``e^y`` below
    and at least like ``exp(-s e^y)`` or ``t^(1 - sum nu / 2)`` above, smooth: the trapezoid
    rule converges geometrically), from ``t = e^-30`` (the part below adds ``< e^-30``) to
    ``t = 45 / s`` (``exp(-45)`` beyond) or ``e^60``, with the power tail ``c t^-power``
    added in closed form when ``s = 0``."""
    shares = np.asarray(shares, dtype=float).ravel()
    dof = np.asarray(dof, dtype=float).ravel()
    use = shares > 0
    shares, dof = shares[use], dof[use]
    if shares.size == 0:
        return 1.0
    known = dof == np.inf
    sensors = float(sensors) + float(shares[known].sum())  # a known theta is known variance
    shares, dof = shares[~known], dof[~known]
    if shares.size == 0 or np.all(dof <= 0):
        return 1.0
    shares, dof = shares[dof > 0], dof[dof > 0]
    power = 0.5 * float(dof.sum())
    if sensors < 1e-20:  # below this exp(-t s) does not decay on the grid: the s = 0 case
        sensors = 0.0
    if sensors == 0.0 and power <= 1.0:
        return math.inf
    top = 60.0 if sensors == 0.0 else min(60.0, math.log(45.0 / sensors))
    y = np.arange(-30.0, top + 1e-9, 1.0 / 16.0)
    t = np.exp(y)

    def log_h(t: np.ndarray) -> np.ndarray:
        out = -t * sensors
        for d, nu in zip(shares, dof, strict=True):
            out = out - 0.5 * nu * np.log1p(2.0 * t * d / nu)
        return out

    g = np.exp(log_h(t) + y)
    total = float(np.sum(0.5 * (g[1:] + g[:-1])) / 16.0) + math.exp(-30.0)
    if sensors == 0.0:  # h(t) ~ c t^-power beyond the grid: its integral in closed form
        total += float(np.exp(log_h(t[-1:]))[0]) * float(t[-1]) / (power - 1.0)
    return max(total, 1.0)  # Jensen: E[V / V_hat] >= V / E[V_hat] = 1; rounding aside


def inflation(jacobian: np.ndarray, covariance: np.ndarray, parameter_covariance: np.ndarray,
              patterns: np.ndarray, theta: np.ndarray, dof: np.ndarray) -> np.ndarray:
    """Per parameter the factor ``f_k`` (p,) of the module doc's (T) by which its variance
    grows for the thetas' own uncertainty: ``jacobian`` (N, m, p) the residuals' derivatives
    by the free parameters, ``covariance`` (N, m, m) the samples' covariance the final fit
    weighted them with (the sensors' plus ``sum theta_j E_j``), ``parameter_covariance``
    (p, p) at that solution, ``patterns`` (k, m, m), ``theta`` (k,) and ``dof`` (k,) their
    ``nu_j`` (:attr:`ModelError.dof`). Undetermined parameters (infinite variance) get 1."""
    theta = np.asarray(theta, dtype=float)
    C = np.array(parameter_covariance, dtype=float)
    finite = np.all(np.isfinite(C), axis=1)
    out = np.ones(len(C))
    if not np.any(theta > 0) or not finite.any():
        return out
    C = np.where(np.outer(finite, finite), C, 0.0)
    U = np.linalg.solve(covariance, np.asarray(jacobian, dtype=float)) @ C  # P_i A_i C (N, m, p)
    g = np.einsum("nak,jab,nbk->kj", U, patterns, U)  # dV_k / dtheta_j
    V = np.diag(C)
    for k in np.flatnonzero(finite & (V > 0)):
        D = np.maximum(g[k] * theta, 0.0)
        total = float(D.sum())
        scale = max(float(V[k]), total)  # no priors: equal (Euler); priors: V above the sum
        out[k] = student_factor(1.0 - total / scale, D / scale, dof)
    return out

"""The fit-quality gate: is the weighted cost at the solution what the noise model predicts?

With residuals whitened by their noise (``e = W r``, ``W^T W = Sigma^-1``) and priors whitened by
theirs, a correct model at its least-squares solution gives

    chi2 = sum_i |e_i|^2 + |L^-1 xi_prior|^2  ~  chi-square(dof),
    dof  = (residual components counted) + (prior rows) - (directions fitted),

the directions fitted being the free directions the data or a prior determine (active
constraints and bounds remove theirs), when the noise is known. Outside the two-sided 99.9 %
range of chi2's distribution (below): too high, the result is "suspect", the model does not
fit (joints in the wrong order, frames swapped, a constraint, a bound or a fixed component
against the data, a wrong local minimum, noise sigmas set too small); too low, a warning that
keeps the status: the noise is overstated (the estimate is not in doubt, the reported 1-sigma
are too large; ``Result.scaled_std`` rescales them) or the samples are not independent. On
correctly weighted data the gate raises a false alarm in 0.05 % of the fits (the upper tail),
a warning in another 0.05 %, by construction.

What chi2 cannot see: the constraints and bounds active at the solution against the data
(:func:`constraints_against_data`, a score test), structure a model leaves out
(:func:`omitted_parameters`), and, when an unmodelled error per sample is estimated with the
fit (:mod:`.variance`, which then sets chi2 near its dof), whether that error is plausible
(:func:`implausible_model_error`).

Noise estimated from the data. When the whitening used a variance estimated with ``nu`` degrees
of freedom (``s^2 = sigma^2 X / nu``, ``X ~ chi-square(nu)``, independent of the residuals: the
static windows' spread about their own means), the statistic is

    chi2 = chi2_true / (X / nu)  ~  dof F(dof, nu)                          (one shared scale)

exactly (the ratio of independent chi-squares over their dof). Its variance, to first order in
``1 / nu``, is ``2 dof + 2 dof^2 / nu``: the gate that takes ``s^2`` as exact (chi-square(dof),
variance ``2 dof``) raises false alarms far above 0.1 % once ``dof / nu`` is not small (base_yaw:
``dof / nu ~ 0.9``, 1.5 % alarms). With a covariance ``S`` estimated as Wishart(nu) and
residuals loading on its directions by ``G = sum_i P_i`` (P_i the projection of sample i's
whitened residual onto the measurement space), the extra variance is ``2 tr(G^2) / nu``
(first-order delta method, ``Cov(D_ab, D_cd) = (d_ac d_bd + d_ad d_bc) / nu`` for
``S^-1/2 S_hat S^-1/2 = I + D``), at most the one-scale ``2 dof^2 / nu`` (``tr(G^2) <= tr(G)^2``):
the gate uses that bound, so its range is wide enough (to the second moment) whatever the
residuals' loading, and exact for one shared scale; several variance components estimated
from the same windows count as one source (tests/engine/test_quality_estimated_noise.py: two
separately estimated variances, alarms at most the nominal 0.1 %).

Serially correlated samples (``kappa = 1 + 2 sum_k rho_k^2``: ``Var(chi2_true) = 2 dof kappa``,
a scaled chi-square ``kappa chi-square(dof / kappa)`` matching mean and variance; set per term
by ``Observations.correlation``) and several terms combine by their moments: per term t its
share of the dof ``d_t = m_t dof / M`` (``m_t`` components counted of ``M``; priors: ``nu =
inf``, ``kappa = 1``),

    kappa = sum_t d_t kappa_t / dof,
    V     = sum_sources (sqrt(2) sum_{t in source} d_t / sqrt(nu_t))^2,     nu_eff = 2 dof^2 / V,

terms of one noise source (``Observations.noise_source``: one estimate, the same scale error)
adding their standard deviations (Cauchy-Schwarz: exact for one shared scale, an upper bound
otherwise), independent sources their variances. The range is then the two-sided ``coverage``
range of ``dof F(dof / kappa, nu_eff)`` (mean ``dof nu_eff / (nu_eff - 2)``, variance
``2 dof kappa + 2 dof^2 / nu_eff`` to first order), ``kappa chi-square(dof / kappa)`` when
every noise is known (``nu_eff = inf``), and exactly chi-square(dof)'s when also ``kappa = 1``.
Source: the F ratio of independent chi-squares (e.g. A. M. Mood, F. A. Graybill, D. C. Boes,
"Introduction to the Theory of Statistics", 3rd ed., 1974, sec. VI.4.3) and Satterthwaite's
moment matching (F. E. Satterthwaite, Biometrics Bull. 2(6), 1946).

Robust losses (Huber, Cauchy) are chosen because some samples are expected to be outliers, which
a plain chi-square would always flag. For a term with a robust loss the gate therefore uses the
squared whitened residuals of its inliers: a sample whose ``|e_i|^2`` exceeds the
``1 - 0.001 / N`` quantile of chi-square(size) (which a Gaussian sample of N reaches with
probability 0.1 %, Bonferroni) is left out, its components are not counted in ``dof``, and it is
reported as an outlier. The robust cost itself is not chi-square distributed and is not used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from casadi_calib.engine.chi2 import chi2_interval, chi2_quantile, f_quantile
from casadi_calib.engine.residuals import Residual
from casadi_calib.engine.result import WorstSample, describe_range
from casadi_calib.engine.variance import ModelError

Gate = Literal["two-sided", "upper", "off"]
COVERAGE = 0.999
WORST_SAMPLES = 5
CAUSES_HIGH = (
    "usual causes: joints listed in the wrong order, frames swapped or wrong (arm base and end "
    "effector, the base's zero pose, sensor_rpy), a constraint, a bound or a fixed component "
    "against the data, a wrong local minimum (try other start values), or noise sigmas set too "
    "small (the result's scaled_std gives the 1-sigma at the scale the residuals show)"
)
CAUSES_LOW = (
    "the residuals are smaller than the noise model says: the noise sigmas are overstated (the "
    "reported 1-sigma are then too large; the result's scaled_std = std * sqrt(chi2 / dof) "
    "rescales them) or the samples are not independent"
)
CAUSES_LOW_ESTIMATED = (
    "; the noise estimated from the static windows is larger than the fit's residuals show, "
    "beyond what that estimate's own uncertainty (in the range) allows: the windows noisier than "
    "the samples fitted (vibration while standing, a window not quite still), or a correlation "
    "in time found in the windows' noise that the samples do not have (n_eff too small)"
)


@dataclass(frozen=True)
class FitQuality:
    """The verdict; ``noise_dof`` (``nu_eff``) and ``correlation`` (``kappa``) the range's
    parameters (module doc; ``inf`` and 1 for known, independent noise: chi-square(dof))."""

    chi2: float
    dof: int
    chi2_range: tuple[float, float] | None
    status: str
    worst_samples: tuple[WorstSample, ...]
    outliers: int
    message: str | None
    noise_dof: float = math.inf
    correlation: float = 1.0


@dataclass(frozen=True)
class TermSamples:
    """What the gate needs of one term at the solution; ``noise_dof``, ``noise_source`` and
    ``correlation`` as :class:`~casadi_calib.engine.residuals.Observations`'."""

    residual: Residual
    raw: np.ndarray  # (N, size), the residual's units
    whitened: np.ndarray  # (N, size)
    mask: np.ndarray  # (N,) bool
    noise_dof: float = math.inf
    noise_source: str = ""
    correlation: float = 1.0


def gate_range(
    dof: float, coverage: float = COVERAGE, noise_dof: float = math.inf, correlation: float = 1.0
) -> tuple[float, float]:
    """The two-sided ``coverage`` range of ``dof F(dof / kappa, nu)`` (``nu = noise_dof``,
    ``kappa = correlation``; module doc): ``kappa chi-square(dof / kappa)``'s for ``nu = inf``,
    chi-square(dof)'s (:func:`~casadi_calib.engine.chi2.chi2_interval`) when also ``kappa = 1``."""
    if not (noise_dof > 0 and math.isfinite(correlation) and correlation > 0):
        raise ValueError(f"gate range: noise_dof {noise_dof}, correlation {correlation}")
    if math.isinf(noise_dof) and correlation == 1.0:
        return chi2_interval(dof, coverage)
    k = dof / correlation
    tail = 0.5 * (1.0 - coverage)
    if math.isinf(noise_dof):
        lo, hi = chi2_interval(k, coverage)
        return correlation * lo, correlation * hi
    return dof * f_quantile(tail, k, noise_dof), dof * f_quantile(1.0 - tail, k, noise_dof)


def range_parameters(
    shares: list[tuple[float, float, str, float]], dof: float
) -> tuple[float, float]:
    """``(nu_eff, kappa)`` of the module doc from per term ``(m_t, nu_t, source_t, kappa_t)``
    (``m_t`` components counted; the priors' rows as a term of ``nu = inf``, ``kappa = 1``)."""
    total = sum(m for m, _, _, _ in shares)
    if dof <= 0 or total <= 0:
        return math.inf, 1.0
    d = [(m * dof / total, nu, source, kappa) for m, nu, source, kappa in shares]
    # exactly 1 when every term's is (the chi-square(dof) range, not a rounded kappa's)
    kappa = (1.0 if all(kt == 1.0 for _, _, _, kt in d)
             else sum(dt * kt for dt, _, _, kt in d) / dof)
    sd: dict[str, float] = {}
    for dt, nu, source, _ in d:
        if math.isfinite(nu) and dt > 0:
            sd[source] = sd.get(source, 0.0) + math.sqrt(2.0) * dt / math.sqrt(nu)
    extra = sum(v * v for v in sd.values())
    return (2.0 * dof * dof / extra if extra > 0 else math.inf), kappa


def assess(
    terms: Mapping[str, TermSamples],
    prior_residual: np.ndarray,
    fitted: int,
    *,
    gate: Gate = "two-sided",
    coverage: float = COVERAGE,
    active: tuple[str, ...] = (),
) -> FitQuality:
    """chi2, dof and the verdict (module docstring). ``fitted``: directions determined by the
    data or a prior; ``active``: the constraints and bounds active at the solution (named in
    the message, a usual cause)."""
    chi2 = float(np.sum(np.square(prior_residual)))
    counted = int(prior_residual.size)
    shares = [(float(counted), math.inf, "", 1.0)]
    candidates: list[tuple[float, str, int]] = []
    outliers = 0
    for name, t in terms.items():
        index = np.flatnonzero(t.mask)
        # All samples included (the usual case): the residuals as they are, not a copy.
        included = t.whitened if index.size == len(t.whitened) else t.whitened[index]
        s = np.sum(np.square(included), axis=1)
        keep = np.ones(index.size, dtype=bool)
        if t.residual.loss.kind != "squared" and index.size:
            cut = chi2_quantile(1.0 - (1.0 - coverage) / index.size, t.residual.size)
            keep = s <= cut
            outliers += int((~keep).sum())
        chi2 += float(s[keep].sum())
        counted += int(keep.sum()) * t.residual.size
        shares.append((float(keep.sum() * t.residual.size), t.noise_dof, t.noise_source,
                       t.correlation))
        norms = np.sqrt(s)
        top = _top_candidates(norms)
        candidates.extend(
            (float(v), name, int(i)) for v, i in zip(norms[top], index[top], strict=True)
        )
    dof = counted - int(fitted)
    candidates.sort(reverse=True)
    worst = tuple(
        _worst(terms[name], name, i, norm) for norm, name, i in candidates[:WORST_SAMPLES]
    )
    nu, kappa = range_parameters(shares, dof)
    if gate == "off" or dof <= 0:
        return FitQuality(chi2, dof, None, "ok", worst, outliers, None, nu, kappa)
    lo, hi = gate_range(dof, coverage, nu, kappa)
    high, low = chi2 > hi, chi2 < lo and gate == "two-sided"
    if not (high or low):
        return FitQuality(chi2, dof, (lo, hi), "ok", worst, outliers, None, nu, kappa)
    where = "above" if high else "below"
    text = (
        f"fit quality {'suspect' if high else 'warning'}: chi2 {chi2:.4g} for {dof} degrees "
        f"of freedom (chi2/dof {chi2 / dof:.3g}) is {where} its {100 * coverage:g} % range "
        f"[{lo:.4g}, {hi:.4g}]" + describe_range(nu, kappa)
    )
    if high:
        text += "; worst samples: " + "; ".join(w.describe() for w in worst[:3])
        if active:
            text += f"; active at the solution (check them against the data): {', '.join(active)}"
        if outliers:
            text += f"; {outliers} sample(s) left out as outliers of the robust loss"
        text += "; " + CAUSES_HIGH
    else:
        text += (f": the estimates are not in doubt, their 1-sigma are pessimistic (scaled to "
                 f"the residuals, x{math.sqrt(max(chi2, 0.0) / dof):.3g}); " + CAUSES_LOW
                 + (CAUSES_LOW_ESTIMATED if math.isfinite(nu) else ""))
    return FitQuality(chi2, dof, (lo, hi), "suspect" if high else "ok", worst, outliers, text,
                      nu, kappa)


def constraints_against_data(
    grad: np.ndarray, H: np.ndarray, G: np.ndarray, names: tuple[str, ...],
    coverage: float = COVERAGE,
) -> str | None:
    """Are the constraints and bounds active at the solution against the data? Rao's score
    (Lagrange multiplier) test: at the constrained solution the cost ``1/2 chi2`` has the
    gradient ``g = J^T e`` (the constraints hold it off zero) and the Gauss-Newton Hessian
    ``H = J^T J`` (priors included), and if the constraints are true

        T = g^T H^+ g  ~  chi-square(rank G)

    (C. R. Rao, "Large sample tests of statistical hypotheses concerning several parameters",
    Proc. Cambridge Phil. Soc. 44, 1948; the step ``-H^+ g`` is where the data alone would
    go). ``T`` above its ``coverage`` quantile is a message naming each constraint whose own
    direction's score ``(g^T H^+ G_k^T)^2 / (G_k H^+ G_k^T)`` is above chi-square(1)'s (all of
    them when none is alone), else None. A constraint that fixes what the data do not
    determine has no score there (``g`` lies in the data's row space)."""
    if G.size == 0 or not np.all(np.isfinite(grad)):
        return None
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    keep = w > 1e-12 * max(float(w.max(initial=0.0)), 1e-300)
    H_plus = (V[:, keep] / w[keep]) @ V[:, keep].T
    step = H_plus @ grad
    T = float(grad @ step)
    rank = int(np.linalg.matrix_rank(G))
    if rank == 0 or chi2_quantile(coverage, rank) >= T:
        return None
    one = chi2_quantile(coverage, 1)
    own = []
    for k, name in enumerate(names):
        d = float(G[k] @ H_plus @ G[k])
        if d > 0:
            own.append((float(G[k] @ step) ** 2 / d, name))
    named = [f"{name} ({math.sqrt(t):.3g} sigma)" for t, name in sorted(own, reverse=True)
             if t > one] or [f"{name} ({math.sqrt(t):.3g} sigma)"
                             for t, name in sorted(own, reverse=True)]
    return (f"fit quality suspect: the constraints active at the solution are against the data "
            f"(score test: {T:.4g} for {rank} dof, above its {100 * coverage:g} % quantile "
            f"{chi2_quantile(coverage, rank):.4g}): the data alone would move {', '.join(named)}"
            "; check the constraint's value (a known height measured to another frame, a sign), "
            "the bound, or the frames it is written in")


def omitted_parameters(
    raw: np.ndarray, covariance: np.ndarray, jacobian: np.ndarray,
    parameter_covariance: np.ndarray, omitted: np.ndarray, names: tuple[str, ...],
    coverage: float = COVERAGE,
) -> tuple[float, int, float, list[tuple[float, str]]]:
    """Rao's score test of parameters left out of the model (residual structure the fit and
    its noise cannot absorb), C. R. Rao 1948 as :func:`constraints_against_data`: with each
    sample's residual ``r_i`` (N, m) weighted by ``P_i = covariance_i^-1``, the free
    parameters' derivatives ``A_i`` (N, m, p) and covariance ``C``, and the left-out ones'
    ``B_i`` (N, m, q, e.g. joint offsets),

        s = sum B_i^T P_i r_i,   V = sum B_i^T P_i B_i - K C K^T,  K = sum B_i^T P_i A_i,
        T = s^T V^+ s  ~  chi-square(rank V)

    when the left-out parameters are zero (what the free ones absorb exactly has no score).
    Returns ``(T, rank, quantile, [(z_k, name_k)])``, ``z_k`` each parameter's own score in
    sigmas, largest first."""
    P = np.linalg.inv(covariance)
    PB = P @ omitted
    s = np.einsum("nmq,nm->q", PB, raw)
    C = np.array(parameter_covariance, dtype=float)
    finite = np.all(np.isfinite(C), axis=1)
    C = np.where(np.outer(finite, finite), C, 0.0)
    K = np.einsum("nmq,nmp->qp", PB, jacobian)
    V = np.einsum("nmq,nmr->qr", PB, omitted) - K @ C @ K.T
    w, U = np.linalg.eigh(0.5 * (V + V.T))
    keep = w > 1e-8 * max(float(w.max(initial=0.0)), 1e-300)
    rank = int(keep.sum())
    if rank == 0:
        return 0.0, 0, math.inf, []
    T = float(((U[:, keep].T @ s) ** 2 / w[keep]).sum())
    own = [(abs(float(s[k])) / math.sqrt(V[k, k]), name) for k, name in enumerate(names)
           if V[k, k] > 1e-8 * max(float(w.max()), 1e-300)]
    return T, rank, chi2_quantile(coverage, rank), sorted(own, reverse=True)


CAUSES_MODEL_ERROR = (
    "a robot's own error (repeatability, compliance, geometry beyond the parameters) does not "
    "reach this: the model does not fit; usual causes: joints listed in the wrong order, "
    "frames swapped or wrong, a wrong robot model, a constraint, a bound or a fixed component "
    "against the data, a wrong local minimum, or the samples of another robot or tool"
)


def implausible_model_error(found: ModelError) -> str | None:
    """The gate's first question, for an unmodelled error estimated with the fit
    (:mod:`.variance`): is it what a robot's own error can be (``found.limits``: per component
    the largest plausible per-sample 1-sigma)? Returns the message naming each component above
    its limit (the status is then suspect), else None."""
    if not found.implausible():
        return None
    return (f"fit quality suspect: {found.test()} (the largest a robot's own error is taken "
            f"to reach: [noise] max_model_error); {found.describe()}; " + CAUSES_MODEL_ERROR)


def _top_candidates(norms: np.ndarray) -> np.ndarray:
    """Indices of the samples that can be among the :data:`WORST_SAMPLES` largest ``norms``:
    every sample at or above the ``WORST_SAMPLES``-th largest (ties kept, so sorting these
    ``(norm, term, sample)`` gives the same worst samples as sorting all); all of them when
    fewer, or when a norm is not finite. Linear in N, no Python object per sample."""
    if norms.size <= WORST_SAMPLES or not np.all(np.isfinite(norms)):
        return np.arange(norms.size)
    kth = np.partition(norms, norms.size - WORST_SAMPLES)[norms.size - WORST_SAMPLES]
    return np.flatnonzero(norms >= kth)


def _worst(t: TermSamples, name: str, i: int, norm: float) -> WorstSample:
    components = t.residual.component_names
    units = t.residual.units or ("",) * t.residual.size
    return WorstSample(
        name,
        i,
        norm,
        tuple((c, float(v)) for c, v in zip(components, t.raw[i], strict=True)),
        tuple(units),
    )

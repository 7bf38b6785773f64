"""The fit-quality gate: is the weighted cost at the solution what the noise model predicts?

With residuals whitened by their noise (``e = W r``, ``W^T W = Sigma^-1``) and priors whitened by
theirs, a correct model at its least-squares solution gives

    chi2 = sum_i |e_i|^2 + |L^-1 xi_prior|^2  ~  chi-square(dof),
    dof  = (residual components counted) + (prior rows) - (directions fitted),

the directions fitted being the free directions the data or a prior determine (active
constraints and bounds remove theirs). Outside the two-sided 99.9 % range of chi-square(dof) the
result is "suspect": too high, the model does not fit (joints in the wrong order, frames swapped,
a constraint, a bound or a fixed component against the data, a wrong local minimum, noise
sigmas set too small); too low, the noise is overstated (the reported 1-sigma are too large;
``Result.scaled_std`` rescales them) or the samples are not independent. On correctly weighted
data the gate raises a false alarm in 0.1 % of the fits, by construction.

Robust losses (Huber, Cauchy) are chosen because some samples are expected to be outliers, which
a plain chi-square would always flag. For a term with a robust loss the gate therefore uses the
squared whitened residuals of its inliers: a sample whose ``|e_i|^2`` exceeds the
``1 - 0.001 / N`` quantile of chi-square(size) (which a Gaussian sample of N reaches with
probability 0.1 %, Bonferroni) is left out, its components are not counted in ``dof``, and it is
reported as an outlier. The robust cost itself is not chi-square distributed and is not used.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from casadi_calib.engine.chi2 import chi2_interval, chi2_quantile
from casadi_calib.engine.residuals import Residual
from casadi_calib.engine.result import WorstSample

Gate = Literal["two-sided", "upper", "off"]
COVERAGE = 0.999
WORST_SAMPLES = 5
CAUSES_HIGH = (
    "usual causes: joints listed in the wrong order, frames swapped or wrong (arm base and end "
    "effector, the base's zero pose, sensor_rpy), a constraint, a bound or a fixed component "
    "against the data, a wrong local minimum (try other start values), or noise sigmas set too "
    "small (Result.scaled_std gives the 1-sigma at the scale the residuals show)"
)
CAUSES_LOW = (
    "the residuals are smaller than the noise model says: the noise sigmas are overstated (the "
    "reported 1-sigma are then too large; Result.scaled_std = std * sqrt(chi2 / dof) rescales "
    "them) or the samples are not independent"
)


@dataclass(frozen=True)
class FitQuality:
    chi2: float
    dof: int
    chi2_range: tuple[float, float] | None
    status: str
    worst_samples: tuple[WorstSample, ...]
    outliers: int
    message: str | None


@dataclass(frozen=True)
class TermSamples:
    """What the gate needs of one term at the solution."""

    residual: Residual
    raw: np.ndarray  # (N, size), the residual's units
    whitened: np.ndarray  # (N, size)
    mask: np.ndarray  # (N,) bool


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
    candidates: list[tuple[float, str, int]] = []
    outliers = 0
    for name, t in terms.items():
        index = np.flatnonzero(t.mask)
        s = np.sum(np.square(t.whitened[index]), axis=1)
        keep = np.ones(index.size, dtype=bool)
        if t.residual.loss.kind != "squared" and index.size:
            cut = chi2_quantile(1.0 - (1.0 - coverage) / index.size, t.residual.size)
            keep = s <= cut
            outliers += int((~keep).sum())
        chi2 += float(s[keep].sum())
        counted += int(keep.sum()) * t.residual.size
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
    if gate == "off" or dof <= 0:
        return FitQuality(chi2, dof, None, "ok", worst, outliers, None)
    lo, hi = chi2_interval(dof, coverage)
    high, low = chi2 > hi, chi2 < lo and gate == "two-sided"
    if not (high or low):
        return FitQuality(chi2, dof, (lo, hi), "ok", worst, outliers, None)
    where = "above" if high else "below"
    text = (
        f"fit quality suspect: chi2 {chi2:.4g} for {dof} degrees of freedom (chi2/dof "
        f"{chi2 / dof:.3g}) is {where} its {100 * coverage:g} % range [{lo:.4g}, {hi:.4g}]"
    )
    if high:
        text += "; worst samples: " + "; ".join(w.describe() for w in worst[:3])
        if active:
            text += f"; active at the solution (check them against the data): {', '.join(active)}"
        if outliers:
            text += f"; {outliers} sample(s) left out as outliers of the robust loss"
        text += "; " + CAUSES_HIGH
    else:
        text += ": " + CAUSES_LOW
    return FitQuality(chi2, dof, (lo, hi), "suspect", worst, outliers, text)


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

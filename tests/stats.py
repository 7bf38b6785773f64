"""Bands for statistical tests: chi-square quantiles without scipy."""

from __future__ import annotations

import math
from statistics import NormalDist


def chi2_quantile(p: float, dof: float) -> float:
    """The ``p`` quantile of a chi-square with ``dof`` degrees of freedom (Wilson-Hilferty:
    relative error below 1e-3 for dof >= 10)."""
    z = NormalDist().inv_cdf(p)
    h = 2.0 / (9.0 * dof)
    return dof * (1.0 - h + z * math.sqrt(h)) ** 3


def variance_ratio_band(dof: float, p: float = 1e-3) -> tuple[float, float]:
    """Two-sided ``1 - p`` band of ``s^2 / sigma^2`` for a variance estimated with ``dof``
    degrees of freedom."""
    return chi2_quantile(p / 2, dof) / dof, chi2_quantile(1 - p / 2, dof) / dof

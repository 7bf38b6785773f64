"""Quantiles of the chi-square, F and standard normal distributions, from scipy.

Thin wrappers that check their arguments (one :class:`~casadi_calib.errors.InputError` line
instead of a NaN) and compute what ``scipy.stats`` computes, by the same ``scipy.special``
functions its distributions call: ``chi2.ppf(p, k) = 2 gammaincinv(k / 2, p)``,
``f.ppf(p, d1, d2) = fdtri(d1, d2, p)``, ``norm.ppf(p) = ndtri(p)``. Called directly, not
through ``scipy.stats``: importing ``scipy.stats`` after the command's own modules cost 560 ms
(median of 5, 2-core machine, load 1.5: as much again as the package with casadi, Pinocchio
and rosbags), ``scipy.special`` 100 ms; and a call of a distribution's ``ppf`` about 30 us
against 1-2 us (solving the bundled problems asks for about 100 quantiles). ``scipy.special``
is imported at the first quantile (the first window search or fit-quality gate), not with the
package: importing it, ``casadi-calib simulate`` or ``--help`` never pay its 100 ms.

The F distribution's limits, which ``fdtri`` gives as NaN: ``F(d1, inf) = chi-square(d1) /
d1`` (a variance known exactly) and ``F(inf, d2) = d2 / chi-square(d2)``.
"""

from __future__ import annotations

import math
from typing import Any

from casadi_calib.errors import InputError


def _special() -> Any:
    """``scipy.special``, imported on first use (module docstring)."""
    from scipy import special  # on first use: 100 ms of imports (module docstring)

    return special


def _dof(k: float, what: str = "chi-square") -> None:
    if not (k > 0 and not math.isnan(k)):
        raise InputError(f"{what} degrees of freedom must be > 0, got {k}")


def _probability(p: float) -> None:
    if not 0.0 < p < 1.0:
        raise InputError(f"a probability strictly between 0 and 1 is needed, got {p}")


def normal_quantile(p: float) -> float:
    """``z`` with ``Phi(z) = p``, the standard normal distribution's quantile (0 < p < 1)."""
    _probability(p)
    return float(_special().ndtri(p))


def chi2_quantile(p: float, k: float) -> float:
    """``x`` with ``Pr(X <= x) = p`` for X chi-square with k > 0 (finite) degrees of freedom:
    ``2 P^-1(k / 2, p)``, ``P`` the regularized lower incomplete gamma function."""
    _probability(p)
    _dof(k)
    if math.isinf(k):
        raise InputError("chi-square degrees of freedom must be finite, got inf")
    return 2.0 * float(_special().gammaincinv(0.5 * k, p))


def chi2_interval(k: float, coverage: float = 0.999) -> tuple[float, float]:
    """The two-sided central interval holding ``coverage`` of chi-square(k)."""
    if not 0.0 < coverage < 1.0:
        raise InputError(f"coverage must be between 0 and 1, got {coverage}")
    tail = 0.5 * (1.0 - coverage)
    return chi2_quantile(tail, k), chi2_quantile(1.0 - tail, k)


def f_quantile(p: float, d1: float, d2: float) -> float:
    """``f`` with ``Pr(F <= f) = p`` for F with (d1, d2) degrees of freedom, either infinite
    (module docstring: ``F(d1, inf)`` is chi-square(d1) / d1)."""
    _probability(p)
    _dof(d1, "F")
    _dof(d2, "F")
    if math.isinf(d1) and math.isinf(d2):
        return 1.0
    if math.isinf(d2):
        return chi2_quantile(p, d1) / d1
    if math.isinf(d1):
        return d2 / chi2_quantile(1.0 - p, d2)
    return float(_special().fdtri(d1, d2, p))

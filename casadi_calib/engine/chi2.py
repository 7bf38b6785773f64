"""Chi-square and F distribution functions without scipy: CDF, survival function and quantiles.

``P(a, x)``, the regularized lower incomplete gamma function, by its power series for
``x < a + 1`` and by the continued fraction of ``Q = 1 - P`` (modified Lentz) otherwise, both as in
W. H. Press et al., "Numerical Recipes", 3rd ed., sec. 6.2 (``gser``/``gcf``); the chi-square CDF
with k degrees of freedom is ``P(k / 2, x / 2)``. Quantiles start from the Wilson-Hilferty
approximation (``chi2_k(p) ~ k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3``; E. B. Wilson, M. M. Hilferty,
PNAS 17, 1931) and are refined by Newton steps on the exact CDF, safeguarded by bisection; beyond
:data:`WILSON_HILFERTY_DOF` degrees of freedom the approximation alone is used (relative error
below 1e-6 there).

The F distribution: ``Pr(F <= f) = I_y(d1 / 2, d2 / 2)``, ``y = d1 f / (d1 f + d2)``, with
``I`` the regularized incomplete beta function by its continued fraction (modified Lentz, on
whichever of ``I_y(a, b)``, ``1 - I_(1-y)(b, a)`` converges fast: Numerical Recipes sec. 6.4,
``betacf``). Quantiles start from Paulson's cube-root approximation (E. Paulson, Ann. Math.
Statist. 13, 1942: ``((1 - 2/(9 d2)) f^(1/3) - (1 - 2/(9 d1))) / sqrt(2/(9 d2) f^(2/3) +
2/(9 d1))`` is nearly standard normal) and are refined like the chi-square's; beyond
:data:`WILSON_HILFERTY_DOF` degrees of freedom in either the approximation alone is used.
"""

from __future__ import annotations

import functools
import math
from typing import Any

from casadi_calib.errors import InputError

WILSON_HILFERTY_DOF = 10**6
_EPS = 1e-15
_TINY = 1e-300


def _check(k: float) -> None:
    if not (math.isfinite(k) and k > 0):
        raise InputError(f"chi-square degrees of freedom must be > 0, got {k}")


def _series(a: float, x: float) -> float:
    """P(a, x) by its power series (converges fast for x < a + 1)."""
    term = total = 1.0 / a
    ap = a
    for _ in range(100_000):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(-x + a * math.log(x) - math.lgamma(a))


def _continued_fraction(a: float, x: float) -> float:
    """Q(a, x) = 1 - P(a, x) by its continued fraction (converges fast for x > a + 1)."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, 100_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = _TINY if abs(d) < _TINY else d
        c = b + an / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return math.exp(-x + a * math.log(x) - math.lgamma(a)) * h


def gamma_p(a: float, x: float) -> float:
    """Regularized lower incomplete gamma function ``P(a, x)``, a > 0, x >= 0."""
    if x <= 0.0:
        return 0.0
    return _series(a, x) if x < a + 1.0 else 1.0 - _continued_fraction(a, x)


def gamma_q(a: float, x: float) -> float:
    """``Q(a, x) = 1 - P(a, x)``, accurate in the upper tail."""
    if x <= 0.0:
        return 1.0
    return 1.0 - _series(a, x) if x < a + 1.0 else _continued_fraction(a, x)


def chi2_cdf(x: float, k: float) -> float:
    """``Pr(X <= x)`` for X chi-square distributed with k degrees of freedom."""
    _check(k)
    return gamma_p(0.5 * k, 0.5 * x)


def chi2_sf(x: float, k: float) -> float:
    """``Pr(X > x)``, accurate far into the upper tail."""
    _check(k)
    return gamma_q(0.5 * k, 0.5 * x)


def normal_quantile(p: float) -> float:
    """Standard normal quantile by Newton steps on ``erfc`` (to double precision)."""
    if not 0.0 < p < 1.0:
        raise InputError(f"a probability strictly between 0 and 1 is needed, got {p}")
    z = 0.0
    if p != 0.5:
        # Start: the tail approximation sqrt(-2 log p') refined below.
        t = math.sqrt(-2.0 * math.log(min(p, 1.0 - p)))
        z = math.copysign(t - (2.515517 + 0.802853 * t + 0.010328 * t * t)
                          / (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t**3), p - 0.5)
    for _ in range(50):
        cdf = 0.5 * math.erfc(-z / math.sqrt(2.0))
        pdf = math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
        step = (cdf - p) / pdf
        z -= step
        if abs(step) < 1e-14 * max(1.0, abs(z)):
            break
    return z


def wilson_hilferty(p: float, k: float) -> float:
    """The Wilson-Hilferty approximation of the chi-square quantile."""
    _check(k)
    c = 2.0 / (9.0 * k)
    return k * max(1.0 - c + normal_quantile(p) * math.sqrt(c), 0.0) ** 3


@functools.lru_cache(maxsize=256)
def chi2_quantile(p: float, k: float) -> float:
    """``x`` with ``Pr(X <= x) = p`` for X chi-square with k degrees of freedom.

    Kept for the last 256 (p, k) asked (each costs 5-10 evaluations of the CDF, 0.1-0.2 ms at
    k = 60,000): a problem solved again with as many residuals asks for the same quantiles."""
    _check(k)
    x = wilson_hilferty(p, k)
    if k > WILSON_HILFERTY_DOF:
        return x
    upper = p > 0.5
    target = 1.0 - p if upper else p

    def error(v: float) -> float:  # in the tail's own probability, for relative accuracy
        return (chi2_sf(v, k) - target) if upper else (chi2_cdf(v, k) - target)

    def log_pdf(v: float) -> float:
        out = (0.5 * k - 1.0) * math.log(max(v, _TINY)) - 0.5 * v
        return out - (0.5 * k * math.log(2.0) + math.lgamma(0.5 * k))

    hi = max(2.0 * x, k + 10.0 * math.sqrt(2.0 * k) + 100.0)
    return _tail_root(error, log_pdf, x, hi, upper)


def _tail_root(error: Any, log_pdf: Any, x: float, hi: float, upper: bool) -> float:
    """The root of ``error`` (a tail probability minus its target: decreasing in x for the
    upper tail, increasing for the lower) by Newton's steps on the density ``exp(log_pdf)``,
    kept inside a bracket [0, hi] (hi doubled until it brackets) and bisected when a step
    leaves it; ``x`` the start (an approximation)."""
    lo = 0.0
    while error(hi) * (1 if upper else -1) > 0:
        hi *= 2.0
    x = min(max(x, lo), hi) if x > 0 else 0.5 * hi
    for _ in range(200):
        f = error(x)
        if (f > 0) == upper:
            lo = x
        else:
            hi = x
        log_p = log_pdf(x)
        pdf = math.exp(log_p) if log_p > -700 else 0.0
        slope = -pdf if upper else pdf
        step = f / slope if slope != 0 else math.inf
        candidate = x - step
        if not (lo < candidate < hi):
            candidate = 0.5 * (lo + hi)
        if abs(candidate - x) <= 1e-13 * x or hi - lo <= 1e-15 * hi:
            return candidate
        x = candidate
    return x


def chi2_interval(k: float, coverage: float = 0.999) -> tuple[float, float]:
    """The two-sided central interval holding ``coverage`` of chi-square(k)."""
    if not 0.0 < coverage < 1.0:
        raise InputError(f"coverage must be between 0 and 1, got {coverage}")
    tail = 0.5 * (1.0 - coverage)
    return chi2_quantile(tail, k), chi2_quantile(1.0 - tail, k)


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of ``I_x(a, b)`` (without its prefactor), Lentz's method."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = 1.0 / (_TINY if abs(d) < _TINY else d)
    h = d
    for m in range(1, 100_000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (_TINY if abs(d) < _TINY else d)
        c = 1.0 + aa / c
        c = _TINY if abs(c) < _TINY else c
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (_TINY if abs(d) < _TINY else d)
        c = 1.0 + aa / c
        c = _TINY if abs(c) < _TINY else c
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h


def _beta_log_front(a: float, b: float, x: float, xc: float) -> float:
    """``log(x^a xc^b / B(a, b))``, ``xc = 1 - x`` given on its own (no cancellation)."""
    log_beta = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    return a * math.log(x) + b * math.log(xc) - log_beta


def beta_inc(a: float, b: float, x: float, *, upper: bool = False,
             complement: float | None = None) -> float:
    """Regularized incomplete beta ``I_x(a, b)`` (``upper=True``: ``1 - I_x(a, b)``, accurate
    in that tail), a, b > 0, 0 <= x <= 1; ``complement``: ``1 - x`` when known more accurately
    than by the subtraction."""
    xc = 1.0 - x if complement is None else complement
    if x <= 0.0:
        return 1.0 if upper else 0.0
    if xc <= 0.0:
        return 0.0 if upper else 1.0
    if x < (a + 1.0) / (a + b + 2.0):
        low = math.exp(_beta_log_front(a, b, x, xc)) * _beta_fraction(a, b, x) / a
        return 1.0 - low if upper else low
    high = math.exp(_beta_log_front(b, a, xc, x)) * _beta_fraction(b, a, xc) / b
    return high if upper else 1.0 - high


def _f_y(f: float, d1: float, d2: float) -> tuple[float, float]:
    """``y = d1 f / (d1 f + d2)`` and ``1 - y``."""
    return d1 * f / (d1 * f + d2), d2 / (d1 * f + d2)


def f_cdf(f: float, d1: float, d2: float) -> float:
    """``Pr(F <= f)`` for F with (d1, d2) degrees of freedom."""
    _check(d1)
    _check(d2)
    if f <= 0:
        return 0.0
    y, yc = _f_y(f, d1, d2)
    return beta_inc(0.5 * d1, 0.5 * d2, y, complement=yc)


def f_sf(f: float, d1: float, d2: float) -> float:
    """``Pr(F > f)``, accurate in the upper tail."""
    _check(d1)
    _check(d2)
    if f <= 0:
        return 1.0
    y, yc = _f_y(f, d1, d2)
    return beta_inc(0.5 * d1, 0.5 * d2, y, upper=True, complement=yc)


def paulson(p: float, d1: float, d2: float) -> float:
    """Paulson's approximation of the F quantile (module doc)."""
    _check(d1)
    _check(d2)
    z = normal_quantile(p)
    a1, a2 = 2.0 / (9.0 * d1), 2.0 / (9.0 * d2)
    # (1 - a2) u - (1 - a1) = z sqrt(a2 u^2 + a1), u = f^(1/3): the root on z's side.
    qa = (1.0 - a2) ** 2 - z * z * a2
    qb = -2.0 * (1.0 - a1) * (1.0 - a2)
    qc = (1.0 - a1) ** 2 - z * z * a1
    disc = max(qb * qb - 4.0 * qa * qc, 0.0)
    if qa <= 0:  # d2 so small that the upper root does not exist: a crude start
        return max(math.exp(z * math.sqrt(2.0 / d1 + 2.0 / d2)), _TINY)
    u = (-qb + math.copysign(math.sqrt(disc), z)) / (2.0 * qa)
    return max(u, 1e-6) ** 3


def f_quantile(p: float, d1: float, d2: float) -> float:
    """``f`` with ``Pr(F <= f) = p`` for F with (d1, d2) degrees of freedom."""
    x = paulson(p, d1, d2)
    if min(d1, d2) > WILSON_HILFERTY_DOF:
        return x
    upper = p > 0.5
    target = 1.0 - p if upper else p

    def error(v: float) -> float:  # in the tail's own probability, for relative accuracy
        return (f_sf(v, d1, d2) - target) if upper else (f_cdf(v, d1, d2) - target)

    a, b = 0.5 * d1, 0.5 * d2

    def log_pdf(v: float) -> float:
        # pdf of F: y^(a-1) (1-y)^(b-1) / B(a, b) * dy/df, dy/df = y (1 - y) / f
        y, yc = _f_y(v, d1, d2)
        return (_beta_log_front(a, b, y, yc) - math.log(max(v, _TINY))
                if y > 0 and yc > 0 else -math.inf)

    return _tail_root(error, log_pdf, x, max(2.0 * x, 2.0), upper)

"""The regularized incomplete gamma and beta functions, both tails, in pure Python (math only).

``P(a, x) = 1/Gamma(a) int_0^x t^(a-1) e^-t dt`` and ``Q = 1 - P``; ``I_x(a, b) = 1/B(a, b)
int_0^x t^(a-1) (1-t)^(b-1) dt`` and ``1 - I_x(a, b) = I_(1-x)(b, a)``. Each function returns
both tails and the density at x, the smaller tail computed directly (so that its relative
accuracy holds however small it is) and the other as one minus it; engine/chi2.py inverts them.

Methods (Numerical Recipes, 3rd ed., 2007, sections 6.2 and 6.4; Temme, "Special functions",
1996, for the prefactors):
- The prefactors ``x^a e^-x / Gamma(a)`` and ``x^a (1-x)^b / B(a, b)`` through Stirling's series
  with the exponent ``a log1pmx(u)`` (``log1pmx(u) = log(1 + u) - u``, u the relative distance
  from the mean, no cancellation) once the shapes pass 10; below, by ``math.lgamma`` directly.
- Small and moderate shapes: the series ``P = x^a e^-x / Gamma(a + 1) sum_n x^n / ((a+1)...(a+n))``
  for ``x < a + 1``, else Lentz's continued fraction for Q; ``I_x(a, b)`` by its continued
  fraction (NR ``betacf``) on the side where it converges (``x < (a+1)/(a+b+2)``), or past the
  mean, while ``(a+b) x < 200``, by the series ``F(a+b, 1; a+1; x)`` of positive terms (DLMF
  8.17.8; the fraction of ``I_(1-x)(b, a)`` takes hundreds of terms there, which cancel).
- Large shapes (a > 40, or a, b > 40: the series and fractions need about 9 sqrt(a) terms):
  the tail integral itself by 24-point Gauss-Legendre quadrature from x to 11.5 standard
  deviations past the mean or 10 past x, whichever is farther (8 and 7.5 on the gamma's light
  lower side), the integrand in the same log1pmx form (NR ``gammpapprox``, ``betaiapprox``,
  which take 18 points and spans of 5-6 standard deviations past x: 1e-9 from the truncation
  alone at a = 40, and 3e-10 from the rule at a = 1e4).
Measured against scipy (tests/engine/test_special.py; mpmath by hand for a few): the smaller
tail to about 1e-13 relative, 1e-12 in the far tails (1e-19) of shapes of 1e5 and more.
"""

from __future__ import annotations

import math

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_EPS = 1e-16
_TINY = 1e-300
_MAX_TERMS = 100_000
"""A bound on the series' and fractions' terms (they need O(sqrt(a)) of them where they are used,
fewer than 200 here): never reached, it only keeps a NaN argument from looping."""

_GL_NODES = (
    0.0024063900014893447, 0.012635722014345263, 0.0308627239986336, 0.056792236497799464,
    0.08999900701304853, 0.12993790421072282, 0.17595317403151223, 0.22728926430558022,
    0.28310324618697746, 0.3424786601519183, 0.40444056626319186, 0.4679715535686972,
    0.5320284464313028, 0.5955594337368082, 0.6575213398480817, 0.7168967538130225,
    0.7727107356944198, 0.8240468259684878, 0.8700620957892772, 0.9100009929869515,
    0.9432077635022005, 0.9691372760013663, 0.9873642779856547, 0.9975936099985107)
_GL_WEIGHTS = (
    0.006170614899994345, 0.01426569431446678, 0.022138719408709706, 0.02964929245771818,
    0.03667324070554008, 0.0430950807659766, 0.04880932605205696, 0.05372213505798278,
    0.05775283402686276, 0.06083523646390165, 0.06291872817341412, 0.06396909767337601,
    0.06396909767337601, 0.06291872817341412, 0.06083523646390165, 0.05775283402686276,
    0.05372213505798278, 0.04880932605205696, 0.0430950807659766, 0.03667324070554008,
    0.02964929245771818, 0.022138719408709706, 0.01426569431446678, 0.006170614899994345)
"""The 24-point Gauss-Legendre rule on [0, 1]: nodes ``(1 + x_i) / 2``, weights ``w_i / 2``
(numpy.polynomial.legendre.leggauss(24), checked in tests/engine/test_special.py)."""

GAMMA_QUADRATURE_FROM = 40.0
"""Shape a above which P(a, x) is integrated by quadrature instead of its series or fraction."""
BETA_QUADRATURE_FROM = 40.0
"""min(a, b) above which I_x(a, b) is integrated by quadrature instead of its fraction."""


def log1pmx(u: float) -> float:
    """``log(1 + u) - u`` (u > -1) without the cancellation of the two terms near 0: for |u| <
    0.05, with ``s = u / (2 + u)``, ``log(1 + u) = 2 atanh(s)`` and ``u - 2s = s u``, so the
    value is ``-s u + 2 s^3 (1/3 + s^2/5 + s^4/7 + ...)`` (s^2 < 7e-4: 5 terms); beyond,
    ``math.log1p(u) - u`` loses at most a factor 40 (below 5e-15 relative)."""
    if -0.05 < u < 0.05:
        s = u / (2.0 + u)
        s2 = s * s
        series = 1 / 3 + s2 * (1 / 5 + s2 * (1 / 7 + s2 * (1 / 9 + s2 / 11)))
        return -s * u + 2.0 * s * s2 * series
    return math.log1p(u) - u


def log_gamma_correction(a: float) -> float:
    """``log Gamma*(a) = lgamma(a) - (a - 1/2) log a + a - log sqrt(2 pi)``, Stirling's remainder:
    the series ``sum B_2n / (2n (2n-1) a^(2n-1))`` (7 terms, below 1e-16 for a >= 10), else
    math.lgamma (no cancellation there: all terms below 30)."""
    if a >= 10.0:
        r = 1.0 / (a * a)
        return (1 / 12 - r * (1 / 360 - r * (1 / 1260 - r * (1 / 1680 - r * (
            1 / 1188 - r * (691 / 360360 - r / 156)))))) / a
    return math.lgamma(a) - (a - 0.5) * math.log(a) + a - _LOG_SQRT_2PI


def _gamma_exponent(a: float, x: float) -> float:
    """``a log1pmx(u)``, ``u = (x - a)/a``: the log of ``x^a e^-x`` over its value at x = a;
    near x = 0 (u near -1) through ``log(1 + u) = log(x / a)`` directly."""
    u = (x - a) / a
    return a * (log1pmx(u) if u > -0.5 else math.log(x / a) - u)


def gamma_prefix(a: float, x: float) -> float:
    """``x^a e^-x / Gamma(a)`` (x > 0): for a >= 10 as ``sqrt(a / 2 pi) exp(a log1pmx((x - a)/a)
    - log Gamma*(a))``, relative error a few 1e-16 however large a is."""
    if a >= 10.0:
        return math.sqrt(a / (2.0 * math.pi)) * math.exp(
            _gamma_exponent(a, x) - log_gamma_correction(a))
    return math.exp(a * math.log(x) - x - math.lgamma(a))


def _gamma_series(a: float, x: float) -> float:
    """``P(a, x)`` for x < a + 1: ``x^a e^-x / Gamma(a+1) sum_n x^n / ((a+1)...(a+n))``."""
    term = total = 1.0 / a
    ap = a
    for _ in range(_MAX_TERMS):
        ap += 1.0
        term *= x / ap
        total += term
        if term < total * _EPS:
            break
    return total * gamma_prefix(a, x)


def _gamma_fraction(a: float, x: float) -> float:
    """``Q(a, x)`` for x >= a + 1: the continued fraction ``1/(x+1-a- 1(1-a)/(x+3-a- ...))`` by
    Lentz's method (NR 3rd ed. ``gcf``)."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    i = 0.0
    for _ in range(_MAX_TERMS):
        i += 1.0
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        if abs(d) < _TINY:
            d = _TINY
        c = b + an / c
        if abs(c) < _TINY:
            c = _TINY
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h * gamma_prefix(a, x)


def _gamma_quadrature(a: float, x: float) -> float:
    """The tail of Gamma(a) beyond x away from the mean, ``int_x^xu t^(a-1) e^-t dt /
    Gamma(a)``, by 24-point Gauss-Legendre (module docstring; NR 3rd ed. ``gammpapprox``);
    positive, whichever side."""
    sd = math.sqrt(a)
    up = x > a
    xu = max(a + 11.5 * sd, x + 10.0 * sd) if up else max(0.0, min(a - 7.5 * sd, x - 8.0 * sd))
    h = xu - x
    total = 0.0
    for y, w in zip(_GL_NODES, _GL_WEIGHTS, strict=True):
        t = x + h * y
        total += w * math.exp(_gamma_exponent(a, t)) / t
    return abs(h) * total * math.sqrt(a / (2.0 * math.pi)) * math.exp(-log_gamma_correction(a))


def gamma_tails(a: float, x: float) -> tuple[float, float, float]:
    """``(P(a, x), Q(a, x), density)`` for a > 0, x > 0, the density ``x^(a-1) e^-x /
    Gamma(a)``."""
    density = gamma_prefix(a, x) / x
    if a > GAMMA_QUADRATURE_FROM:
        tail = _gamma_quadrature(a, x)
        return (1.0 - tail, tail, density) if x > a else (tail, 1.0 - tail, density)
    if x < a + 1.0:
        p = _gamma_series(a, x)
        return p, 1.0 - p, density
    q = _gamma_fraction(a, x)
    return 1.0 - q, q, density


def log_beta_function(a: float, b: float) -> float:
    """``log B(a, b)``; for a large b the difference ``lgamma(b) - lgamma(a + b)`` by Stirling's
    form, ``-(b - 1/2) log1p(a/b) - a log(a + b) + a + log Gamma*(b) - log Gamma*(a + b)``
    (lgamma(b) and lgamma(a + b) are each about b log b: their difference would carry b log b
    times 1e-16 absolute)."""
    if a > b:
        a, b = b, a
    if b < 10.0:
        return math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    if a < 10.0:
        return (math.lgamma(a) - (b - 0.5) * math.log1p(a / b) - a * math.log(a + b) + a
                + log_gamma_correction(b) - log_gamma_correction(a + b))
    return (_LOG_SQRT_2PI + (a - 0.5) * math.log(a / (a + b)) + b * math.log1p(-a / (a + b))
            - 0.5 * math.log(b) + log_gamma_correction(a) + log_gamma_correction(b)
            - log_gamma_correction(a + b))


def _beta_exponent(a: float, b: float, x: float) -> float:
    """``a log1pmx(u) + b log1pmx(v)``, ``u = ((a+b) x - a)/a``, ``v = -((a+b) x - a)/b``: the
    log of ``x^a (1-x)^b`` over its value at the mean a/(a+b); where u or v is near -1 (x near
    0 or 1), the logarithms ``log(1 + u) = log((a+b) x / a)``, ``log(1 + v) = log((a+b) (1-x) /
    b)`` directly."""
    n = a + b
    d = n * x - a
    u, v = d / a, -d / b
    ea = log1pmx(u) if u > -0.5 else math.log(n / a) + math.log(x) - u
    eb = log1pmx(v) if v > -0.5 else math.log(n / b) + math.log1p(-x) - v
    return a * ea + b * eb


def beta_prefix(a: float, b: float, x: float) -> float:
    """``x^a (1-x)^b / B(a, b)`` (0 < x < 1): for a, b >= 10 as ``sqrt(a b / (2 pi (a+b)))
    exp(a log1pmx(u) + b log1pmx(v) + ...)`` with ``u = ((a+b) x - a)/a``, ``v = -((a+b) x -
    a)/b`` (Temme 1996, 11.3; the two large logarithms do not cancel), else by logarithms."""
    if a >= 10.0 and b >= 10.0:
        n = a + b
        return math.sqrt(a * b / (2.0 * math.pi * n)) * math.exp(
            _beta_exponent(a, b, x) + log_gamma_correction(n) - log_gamma_correction(a)
            - log_gamma_correction(b))
    return math.exp(a * math.log(x) + b * math.log1p(-x) - log_beta_function(a, b))


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of ``I_x(a, b) a / prefix`` by Lentz's method (NR 3rd ed.
    ``betacf``), converging fast for x < (a + 1) / (a + b + 2)."""
    qab = a + b
    qap = a + 1.0
    qam = a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    if abs(d) < _TINY:
        d = _TINY
    d = 1.0 / d
    h = d
    m = 0.0
    for _ in range(_MAX_TERMS):
        m += 1.0
        m2 = 2.0 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        if abs(d) < _TINY:
            d = _TINY
        c = 1.0 + aa / c
        if abs(c) < _TINY:
            c = _TINY
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        if abs(d) < _TINY:
            d = _TINY
        c = 1.0 + aa / c
        if abs(c) < _TINY:
            c = _TINY
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h


def _beta_series(a: float, b: float, x: float) -> float:
    """``F(a+b, 1; a+1; x) = sum_n (a+b)_n / (a+1)_n x^n``, with ``I_x(a, b) = x^a (1-x)^b F /
    (a B(a, b))`` (DLMF 8.17.8): positive terms, about ``(a+b) x + 8 sqrt((a+b) x) + 40`` of
    them; where x is past (a+1)/(a+b+2) but (a+b) x is small, far cheaper than the continued
    fraction of I_(1-x)(b, a) (hundreds of terms, and its value cancels to 4e-11 for a < 1,
    b = 1e5)."""
    term = total = 1.0
    n = 0.0
    for _ in range(_MAX_TERMS):
        term *= x * (a + b + n) / (a + 1.0 + n)
        total += term
        n += 1.0
        if term < total * _EPS and x * (a + b + n) < a + 1.0 + n:
            break
    return total


def _beta_quadrature(a: float, b: float, x: float) -> float:
    """The tail of Beta(a, b) beyond x away from the mean, by 24-point Gauss-Legendre (module
    docstring; NR 3rd ed. ``betaiapprox``); positive."""
    n = a + b
    mu = a / n
    sd = math.sqrt(a * b / (n * n * (n + 1.0)))
    if x > mu:
        xu = min(1.0, max(mu + 11.5 * sd, x + 10.0 * sd))
    else:
        xu = max(0.0, min(mu - 11.5 * sd, x - 10.0 * sd))
    h = xu - x
    total = 0.0
    for y, w in zip(_GL_NODES, _GL_WEIGHTS, strict=True):
        t = x + h * y
        if not 0.0 < t < 1.0:
            continue
        e = _beta_exponent(a, b, t)
        total += w * math.exp(e) / (t * (1.0 - t))
    return abs(h) * total * math.sqrt(a * b / (2.0 * math.pi * n)) * math.exp(
        log_gamma_correction(n) - log_gamma_correction(a) - log_gamma_correction(b))


def beta_tails(a: float, b: float, x: float) -> tuple[float, float, float]:
    """``(I_x(a, b), 1 - I_x(a, b), density)`` for a, b > 0, 0 < x < 1, the density ``x^(a-1)
    (1-x)^(b-1) / B(a, b)``."""
    prefix = beta_prefix(a, b, x)
    density = prefix / (x * (1.0 - x))
    if a > BETA_QUADRATURE_FROM and b > BETA_QUADRATURE_FROM:
        tail = _beta_quadrature(a, b, x)
        return (1.0 - tail, tail, density) if x > a / (a + b) else (tail, 1.0 - tail, density)
    if x < (a + 1.0) / (a + b + 2.0):
        lower = prefix * _beta_fraction(a, b, x) / a
        return lower, 1.0 - lower, density
    if (a + b) * x < 200.0 and x < 0.5:
        lower = prefix * _beta_series(a, b, x) / a
        if lower < 0.999:  # else the upper tail, below 1e-3, by its own fraction
            return lower, 1.0 - lower, density
    upper = prefix * _beta_fraction(b, a, 1.0 - x) / b
    return 1.0 - upper, upper, density

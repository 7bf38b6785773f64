"""Quantiles of the chi-square, F and standard normal distributions, in pure Python.

Thin functions that check their arguments (one :class:`~casadi_calib.errors.InputError` line
instead of a NaN) and compute what ``scipy.stats`` computes:
- ``norm.ppf(p)``: Wichura's algorithm AS241 (PPND16, Applied Statistics 37, 1988, 477-484),
  rational approximations good to about 1e-16 relative (the coefficients of the standard
  library's ``statistics.NormalDist.inv_cdf``, whose import costs 7 ms: it imports decimal,
  fractions and random).
- ``chi2.ppf(p, k) = 2 P^-1(k/2, p)``, ``P`` the regularized lower incomplete gamma function.
- ``f.ppf(p, d1, d2) = d2 x / (d1 (1 - x))``, ``x = I^-1_p(d1/2, d2/2)`` the inverse of the
  regularized incomplete beta function; solved for ``1 - x = I^-1_(1-p)(d2/2, d1/2)`` instead
  where x passes 1/2, so that ``1 - x`` keeps its relative accuracy.
The inverses by Halley's method (NR 3rd ed., 2007, ``Gamma::invgammp``, ``Beta::invbetai``) in
``u = log x`` on the logarithm of the tail that p or 1 - p is on, ``g = log T(x) - log t``:
with ``dg/du = +-x density / T`` and ``d2g/du2 / (dg/du) = 1 + x ((log density)' - g')``, the
step is ``-(g/g_u) / (1 - g g_uu / (2 g_u^2))`` (exact in one step for a power-law tail), kept
inside the bracket that the signs of g so far give (bisected, in log x, where a step leaves
it); it stops after a step below ``1e-6 / n^(1/3)`` (n the sum of the shapes: the error left
is cubic). Starts: Wilson-Hilferty ``a (1 - 1/(9a) + z/(3 sqrt a))^3`` (z the normal
quantile), raised to the lower-tail bound ``(p Gamma(a+1))^(1/a)``; for the beta NR's
(Abramowitz & Stegun 26.5.22, the power laws of both tails for shapes below 1), or for one
shape ten times the other (and >= 10) the gamma limit ``-(b + (a-1)/2) log(1 - x) ~ Gamma(a)``.
Two to three evaluations of the tails each. The tails and densities come from
engine/special.py (series, Lentz's continued fractions, Gauss-Legendre quadrature for shapes
above 40).

Measured against scipy 1.17.1 (tests/engine/test_chi2.py: p from 1e-12 to 1 - 1e-9, dof from
0.1 to 1e6, every pair for F): ``ndtri`` to 4e-16 relative, ``2 gammaincinv(k/2, p)`` to 3e-14
(k up to 1e5; 5e-12 at k = 1e6, scipy's own error: the Cornish-Fisher expansion meets ours to
2e-16 there), ``fdtri`` to 6e-13 (dof up to 1e4) and 1e-11 (F(10, 1e6)); for 1e7 to 1e9 dof,
where scipy's gammaincinv is off by up to 8e-6, the Cornish-Fisher expansion to 4e-16.
A call (timeit, the 2-core machine at load 3; scipy's 1-2 us): the normal quantile 0.5 us;
chi-square 6-9 us for k <= 80, 17 us for k in 100..1e4 (median; at most 36 us); F 8 us (both
dof <= 80), 14 us (one <= 80, the other up to 1e4), 33 us (both in 100..1e4), at most 120 us
(dof 1e5, 1e6). Not scipy: importing ``scipy.special`` at the first quantile cost the command
0.20 s (it imports scipy._lib.array_api_compat, numpy.f2py, numpy.testing), against about 2 ms
for the hundred or so quantiles a solve asks for.

The F distribution's limits: ``F(d1, inf) = chi-square(d1) / d1`` (a variance known exactly)
and ``F(inf, d2) = d2 / chi-square(d2)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from casadi_calib.engine.special import beta_tails, gamma_tails
from casadi_calib.errors import InputError

_LAST_STEP = 1e-6
"""Halley's iteration stops after a step in log x below ``_LAST_STEP / n^(1/3)``, n the sum of
the shapes (at least 1): its error is cubic, about ``n`` times the step's cube (the tails vary
on the scale 1/sqrt(n) of log x), so at most 1e-18."""
_MAX_STEPS = 100


def _dof(k: float, what: str = "chi-square") -> None:
    if not (k > 0 and not math.isnan(k)):
        raise InputError(f"{what} degrees of freedom must be > 0, got {k}")


def _probability(p: float) -> None:
    if not 0.0 < p < 1.0:
        raise InputError(f"a probability strictly between 0 and 1 is needed, got {p}")


def _as241(p: float) -> float:
    """Wichura's AS241 (PPND16): ``Phi^-1(p)`` to about 1e-16 relative, 0 < p < 1."""
    q = p - 0.5
    if abs(q) <= 0.425:
        r = 0.180625 - q * q
        num = (((((((2.5090809287301226727e3 * r + 3.3430575583588128105e4) * r
                    + 6.7265770927008700853e4) * r + 4.5921953931549871457e4) * r
                  + 1.3731693765509461125e4) * r + 1.9715909503065514427e3) * r
                + 1.3314166789178437745e2) * r + 3.3871328727963666080e0) * q
        den = (((((((5.2264952788528545610e3 * r + 2.8729085735721942674e4) * r
                    + 3.9307895800092710610e4) * r + 2.1213794301586595867e4) * r
                  + 5.3941960214247511077e3) * r + 6.8718700749205790830e2) * r
                + 4.2313330701600911252e1) * r + 1.0)
        return num / den
    r = math.sqrt(-math.log(p if q < 0.0 else 1.0 - p))
    if r <= 5.0:
        r -= 1.6
        num = (((((((7.7454501427834140764e-4 * r + 2.2723844989269184583e-2) * r
                    + 2.4178072517745061177e-1) * r + 1.2704582524523683826e0) * r
                  + 3.6478483247632046050e0) * r + 5.7694972214606914055e0) * r
                + 4.6303378461565452959e0) * r + 1.4234371107496835773e0)
        den = (((((((1.0507500716444168432e-9 * r + 5.4759380849953449460e-4) * r
                    + 1.5198666563616457197e-2) * r + 1.4810397642748007459e-1) * r
                  + 6.8976733498510000455e-1) * r + 1.6763848301838038494e0) * r
                + 2.0531916266377588219e0) * r + 1.0)
    else:
        r -= 5.0
        num = (((((((2.0103343992922881326e-7 * r + 2.7115555687434875782e-5) * r
                    + 1.2426609473880784386e-3) * r + 2.6532189526576123093e-2) * r
                  + 2.9656057182850489123e-1) * r + 1.7848265399172913358e0) * r
                + 5.4637849111641143699e0) * r + 6.6579046435011037772e0)
        den = (((((((2.0442631033899397856e-15 * r + 1.4215117583164458887e-7) * r
                    + 1.8463183175100546818e-5) * r + 7.8686913114561325910e-4) * r
                  + 1.4875361290850614853e-2) * r + 1.3692988092273580531e-1) * r
                + 5.9983220655588793769e-1) * r + 1.0)
    z = num / den
    return -z if q < 0.0 else z


def normal_quantile(p: float) -> float:
    """``z`` with ``Phi(z) = p``, the standard normal distribution's quantile (0 < p < 1)."""
    _probability(p)
    return _as241(p)


Tails = Callable[[float], "tuple[float, float, float, float]"]
"""``x -> (lower tail, upper tail, density, d log density / dx)`` of a distribution."""


def _halley(tails: Tails, p: float, q: float, x: float, lo: float, hi: float,
            shapes: float) -> float:
    """x in (lo, hi) with lower tail p and upper tail q (``1 - p``, but given separately when
    it is more accurate), from the start x (module docstring): Halley's method in log x on the
    log of the smaller tail, bisection where a step leaves the bracket."""
    upper = p > 0.5
    log_target = math.log(q) if upper else math.log(p)
    last = _LAST_STEP / max(1.0, shapes) ** (1.0 / 3.0)
    for _ in range(_MAX_STEPS):
        lower_tail, upper_tail, density, dlog_density = tails(x)
        tail = upper_tail if upper else lower_tail
        if tail <= 0.0:  # x so far out that the tail underflows: the root is inwards
            g, slope = -math.inf, 0.0
        else:
            g = math.log(tail) - log_target
            slope = (-density if upper else density) / tail
        if g == 0.0:
            return x
        if (g > 0.0) != upper:  # the lower tail too large or the upper too small: x too far
            hi = x
        else:
            lo = x
        if math.isinf(g) or slope == 0.0:
            step = math.nan
        else:  # in u = log x: dg/du = x g', d2g/du2 / (dg/du) = 1 + x g''/g'
            newton = g / (x * slope)
            halley = 1.0 - 0.5 * newton * (1.0 + x * (dlog_density - slope))
            step = -newton / min(max(halley, 0.5), 2.0)
        if abs(step) <= last:
            return x * math.exp(step)
        new = x * math.exp(max(min(step, 50.0), -50.0))
        if not lo < new < hi:  # outside the bracket (or NaN): bisect it, in log x where open
            if math.isinf(hi):
                new = math.sqrt(x) if x < 0.25 else 4.0 * x
            elif lo <= 0.0:
                new = hi * hi if hi < 0.5 else math.sqrt(hi) if hi > 16.0 else 0.25 * hi
            else:
                new = math.sqrt(lo) * math.sqrt(hi)
        x = new
    return x


def chi2_quantile(p: float, k: float) -> float:
    """``x`` with ``Pr(X <= x) = p`` for X chi-square with k > 0 (finite) degrees of freedom:
    ``2 P^-1(k / 2, p)``, ``P`` the regularized lower incomplete gamma function."""
    _probability(p)
    _dof(k)
    if math.isinf(k):
        raise InputError("chi-square degrees of freedom must be finite, got inf")
    return 2.0 * _gamma_quantile(0.5 * float(k), float(p))


def _gamma_start(a: float, p: float) -> float:
    """A start for ``P^-1(a, p)``: Wilson-Hilferty's ``a (1 - 1/(9a) + z/(3 sqrt a))^3``,
    raised to the lower-tail bound ``(p Gamma(a + 1))^(1/a)`` (``P(a, x) <= x^a / Gamma(a+1)``)
    where p < 1/2 or that is not positive."""
    z = _as241(p)
    c = 1.0 - 1.0 / (9.0 * a) + z / (3.0 * math.sqrt(a))
    x = a * c * c * c if c > 0.0 else 0.0
    if p < 0.5 or x <= 0.0:
        x = max(x, math.exp((math.log(p) + math.lgamma(a + 1.0)) / a))
    return max(x, 1e-300)


def _gamma_quantile(a: float, p: float) -> float:
    """``P^-1(a, p)``: Halley's method from :func:`_gamma_start` (module docstring)."""

    def tails(t: float) -> tuple[float, float, float, float]:
        lower, upper, density = gamma_tails(a, t)
        return lower, upper, density, (a - 1.0) / t - 1.0

    return _halley(tails, p, 1.0 - p, _gamma_start(a, p), 0.0, math.inf, a)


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
    a, b = 0.5 * float(d1), 0.5 * float(d2)
    x, y = _beta_quantile(a, b, float(p))
    return float(d2) * x / (float(d1) * y)


def _beta_start(a: float, b: float, p: float) -> tuple[float, float]:
    """``(x, 1 - x)`` near ``I^-1_p(a, b)``, each to its own relative accuracy. For b >= 10 a, 10:
    ``-(b + (a-1)/2) log(1 - x)`` is nearly Gamma(a) (Abramowitz & Stegun 26.5.21's large-b
    limit), so ``1 - x = exp(-g / (b + (a-1)/2))`` from :func:`_gamma_start`'s g (and the mirror
    for a >= 10 b, 10); otherwise NR 3rd ed. ``invbetai``'s start, Abramowitz & Stegun 26.5.22 for
    a, b >= 1, else the tails' power laws ``I_x(a, b) ~ x^a / (a w)``, ``1 - I_x(a, b) ~
    (1-x)^b / (b w)``."""
    if b >= 10.0 * a and b >= 10.0:
        e = _gamma_start(a, p) / (b + 0.5 * (a - 1.0))
        return -math.expm1(-e), math.exp(-e)
    if a >= 10.0 * b and a >= 10.0:
        e = _gamma_start(b, 1.0 - p) / (a + 0.5 * (b - 1.0))
        return math.exp(-e), -math.expm1(-e)
    if a >= 1.0 and b >= 1.0:
        z = -_as241(p)  # A&S 26.5.22 takes the upper tail's quantile
        al = (z * z - 3.0) / 6.0
        h = 2.0 / (1.0 / (2.0 * a - 1.0) + 1.0 / (2.0 * b - 1.0))
        w = (z * math.sqrt(al + h) / h
             - (1.0 / (2.0 * b - 1.0) - 1.0 / (2.0 * a - 1.0)) * (al + 5.0 / 6.0 - 2.0 / (3.0 * h)))
        r = b / a * math.exp(min(2.0 * w, 700.0))  # (1 - x) / x
        return 1.0 / (1.0 + r), r / (1.0 + r)
    t = math.exp(a * math.log(a / (a + b))) / a
    u = math.exp(b * math.log(b / (a + b))) / b
    w = t + u
    if p < t / w:
        x = (a * w * p) ** (1.0 / a)
        return x, 1.0 - x
    y = (b * w * (1.0 - p)) ** (1.0 / b)
    return 1.0 - y, y


def _beta_quantile(a: float, b: float, p: float) -> tuple[float, float]:
    """``(x, 1 - x)`` with ``I_x(a, b) = p``, each to its own relative accuracy: solved for the
    one of x, 1 - x below 1/2 (``1 - x = I^-1_(1-p)(b, a)``), again for the other if it ends
    above."""
    x, y = _beta_start(a, b, p)
    if x <= 0.5:
        x = _beta_halley(a, b, p, 1.0 - p, max(x, 1e-300))
        if x <= 0.5:
            return x, 1.0 - x
        y = 1.0 - x
    y = _beta_halley(b, a, 1.0 - p, p, min(max(y, 1e-300), 0.5))
    return 1.0 - y, y


def _beta_halley(a: float, b: float, p: float, q: float, x: float) -> float:
    """x with ``I_x(a, b) = p`` and ``1 - I_x(a, b) = q`` from the start x."""
    def tails(t: float) -> tuple[float, float, float, float]:
        lower, upper, density = beta_tails(a, b, t)
        return lower, upper, density, (a - 1.0) / t - (b - 1.0) / (1.0 - t)

    return _halley(tails, p, q, x, 0.0, 1.0, a + b)

"""engine/chi2: the wrappers of scipy's quantiles against hand values (closed forms of the
chi-square and F distributions with 1, 2 or an even number of degrees of freedom, the normal
distribution through math.erfc), their limits (infinite and very large dof) and their refusal
of what has no quantile (dof 0, probabilities 0 and 1)."""

from __future__ import annotations

import math

import pytest

from casadi_calib.engine.chi2 import chi2_interval, chi2_quantile, f_quantile, normal_quantile
from casadi_calib.errors import InputError

P = (1e-6, 5e-4, 0.05, 0.5, 0.95, 1 - 5e-4, 1 - 1e-6)
REL = 1e-12
"""scipy's inverses gammaincinv and ndtri are accurate to a few units in the last place (about
1e-15, scipy 1.10.1 and 1.17.1 alike); 1e-12 leaves room for the hand formulas' rounding."""
REL_F = 1e-9
"""fdtri: 1e-15 in scipy 1.17.1, but the floor's (1.10.1, pyproject.toml) is off by up to 6e-10
in these cases (F(2, 300) at p = 1 - 1e-6: 2e-10; F(2, 1e6): 6e-10), far below what a 99.9 %
range needs."""


def _chi2_sf_even(x: float, k: int) -> float:
    """``Pr(X > x)`` for chi-square with even k: ``exp(-x/2) sum_{j < k/2} (x/2)^j / j!``."""
    h = 0.5 * x
    return math.exp(-h) * sum(h**j / math.factorial(j) for j in range(k // 2))


@pytest.mark.parametrize("p", P)
def test_chi2_quantile_with_two_dof_is_minus_twice_the_log(p: float) -> None:
    assert chi2_quantile(p, 2) == pytest.approx(-2.0 * math.log1p(-p), rel=REL)


@pytest.mark.parametrize("k", [2, 4, 10, 40])
def test_chi2_quantile_inverts_the_even_dof_survival_function(k: int) -> None:
    for p in P[2:]:  # where 1 - p is exact enough to compare the upper tail with
        assert _chi2_sf_even(chi2_quantile(p, k), k) == pytest.approx(1.0 - p, rel=1e-10)


def test_chi2_quantile_with_one_dof_is_the_squared_normal_quantile() -> None:
    """The tables' 3.841458820694124 (95 %) and 10.827566170662733 (99.9 %)."""
    assert chi2_quantile(0.95, 1) == pytest.approx(3.841458820694124, rel=REL)
    assert chi2_quantile(0.999, 1) == pytest.approx(10.827566170662733, rel=REL)
    assert chi2_quantile(0.95, 1) == pytest.approx(normal_quantile(0.975) ** 2, rel=REL)


def test_chi2_quantile_of_very_many_dof() -> None:
    """The median ``k - 2/3 + 4/(27 k)`` and, by the Cornish-Fisher expansion, the quantile
    ``k + z sqrt(2k) + 2/3 (z^2 - 1) + O(1/sqrt(k))`` (1e-4 at k = 1e8)."""
    k = 1e9
    assert chi2_quantile(0.5, k) == pytest.approx(k - 2.0 / 3.0, abs=1e-6)
    k, p = 1e8, 1 - 5e-4
    z = normal_quantile(p)
    assert chi2_quantile(p, k) == pytest.approx(k + z * math.sqrt(2 * k) + 2 / 3 * (z * z - 1),
                                                abs=1e-3)


def test_chi2_interval_is_its_two_tails() -> None:
    lo, hi = chi2_interval(2, 0.999)
    assert lo == pytest.approx(-2.0 * math.log1p(-5e-4), rel=REL)
    assert hi == pytest.approx(-2.0 * math.log(5e-4), rel=REL)
    assert chi2_interval(7) == pytest.approx((chi2_quantile(5e-4, 7), chi2_quantile(1 - 5e-4, 7)),
                                             rel=REL)


@pytest.mark.parametrize("p", P)
def test_normal_quantile_inverts_erfc(p: float) -> None:
    z = normal_quantile(p)
    assert 0.5 * math.erfc(-z / math.sqrt(2.0)) == pytest.approx(p, rel=REL)
    assert normal_quantile(0.975) == pytest.approx(1.959963984540054, rel=REL)
    assert normal_quantile(0.5) == 0.0


@pytest.mark.parametrize("p", P)
def test_f_quantile_closed_forms_in_both_argument_orders(p: float) -> None:
    """``Pr(F(2, d2) > f) = (1 + 2 f / d2)^(-d2/2)`` and ``Pr(F(d1, 2) <= f) = y^(d1/2)``,
    ``y = d1 f / (d1 f + 2)``: F(2, 4) and F(4, 2) differ, so the order of the dof is tested."""
    for d2 in (4.0, 7.5, 300.0, 1e6):
        assert f_quantile(p, 2, d2) == pytest.approx(
            0.5 * d2 * math.expm1(-2.0 / d2 * math.log1p(-p)), rel=REL_F)
    for d1 in (4.0, 9.0):
        log_y = 2.0 / d1 * math.log(p)  # 1 - y = -expm1(log y), without cancellation
        assert f_quantile(p, d1, 2) == pytest.approx(
            -2.0 * math.exp(log_y) / (d1 * math.expm1(log_y)), rel=REL_F)


@pytest.mark.parametrize("p", P)
def test_f_quantile_with_infinite_noise_dof_is_chi2_over_dof(p: float) -> None:
    """A variance known exactly: ``F(d1, inf) = chi-square(d1) / d1`` (F(2, inf): ``-log(1 -
    p)``), ``F(inf, d2) = d2 / chi-square(d2)`` (F(inf, 2): ``-1 / log p``), F(inf, inf) = 1;
    and a large finite noise dof approaches that limit L as ``L + L^2 / d2`` (the closed form's
    expansion: the next term, ``2/3 L^3 / d2^2``, is below 2e-10 of L here)."""
    limit = -math.log1p(-p)
    assert f_quantile(p, 2, math.inf) == pytest.approx(limit, rel=REL)
    assert f_quantile(p, 2, 1e6) == pytest.approx(limit + limit**2 / 1e6, rel=REL_F)
    assert f_quantile(p, 7, math.inf) == pytest.approx(chi2_quantile(p, 7) / 7, rel=REL)
    assert f_quantile(p, math.inf, 2) == pytest.approx(-1.0 / math.log(p), rel=REL)
    assert f_quantile(p, math.inf, math.inf) == 1.0


@pytest.mark.parametrize("dof", [0, -1, math.nan])
def test_no_quantile_without_degrees_of_freedom(dof: float) -> None:
    with pytest.raises(InputError, match=r"^chi-square degrees of freedom must be > 0, got "):
        chi2_quantile(0.5, dof)
    with pytest.raises(InputError, match=r"^chi-square degrees of freedom must be > 0, got "):
        chi2_interval(dof)
    with pytest.raises(InputError, match=r"^F degrees of freedom must be > 0, got "):
        f_quantile(0.5, dof, 10)
    with pytest.raises(InputError, match=r"^F degrees of freedom must be > 0, got "):
        f_quantile(0.5, 10, dof)


def test_no_quantile_of_a_certainty() -> None:
    for p in (0.0, 1.0, -0.1, math.nan):
        with pytest.raises(InputError, match="a probability strictly between 0 and 1"):
            normal_quantile(p)
        with pytest.raises(InputError, match="a probability strictly between 0 and 1"):
            chi2_quantile(p, 3)
        with pytest.raises(InputError, match="a probability strictly between 0 and 1"):
            f_quantile(p, 3, 4)
    with pytest.raises(InputError, match="chi-square degrees of freedom must be finite"):
        chi2_quantile(0.5, math.inf)
    for coverage in (0.0, 1.0):  # 0 would give the median twice, 1 infinite ends
        with pytest.raises(InputError, match=f"coverage must be between 0 and 1, got {coverage}"):
            chi2_interval(3, coverage)

"""engine/special: the incomplete gamma and beta functions (both tails and the density) against
scipy's gammainc, gammaincc, betainc (a test dependency) in each of their methods' regimes, and
the Gauss-Legendre rule against numpy's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special as sc

from casadi_calib.engine import special
from casadi_calib.engine.special import (
    BETA_QUADRATURE_FROM,
    GAMMA_QUADRATURE_FROM,
    beta_tails,
    gamma_tails,
    log1pmx,
)

Z = (-6.0, -3.0, -1.0, -0.2, 0.4, 1.0, 3.0, 6.0)
"""Standard scores of x: both tails, out to about 1e-9 (tails below that are checked through the
quantiles in test_chi2.py)."""


def test_the_quadrature_is_numpys_gauss_legendre_rule_on_0_1() -> None:
    nodes, weights = np.polynomial.legendre.leggauss(len(special._GL_NODES))
    assert np.allclose(special._GL_NODES, 0.5 * (1.0 + nodes), rtol=0, atol=1e-16)
    assert np.allclose(special._GL_WEIGHTS, 0.5 * weights, rtol=0, atol=1e-16)


@pytest.mark.parametrize("u", [-0.9, -0.29, -1e-3, -1e-9, 1e-9, 1e-3, 0.39, 3.0])
def test_log1pmx_is_log1p_minus_u_without_cancellation(u: float) -> None:
    """Against ``sum (-1)^(n+1) u^n / n`` from n = 2 (exact enough below |u| = 0.01: 12 terms),
    else math.log1p(u) - u (cancelling at most a factor 10 there)."""
    if abs(u) < 0.01:
        expected = sum((-1) ** (n + 1) * u**n / n for n in range(2, 14))
    else:
        expected = math.log1p(u) - u
    assert log1pmx(u) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("a", [0.05, 0.5, 3.0, 15.0, GAMMA_QUADRATURE_FROM + 1, 300.0, 1e5])
def test_gamma_tails_are_scipys(a: float) -> None:
    """Series or continued fraction below GAMMA_QUADRATURE_FROM, quadrature above: the smaller
    tail to 1e-12 relative (measured 3e-14; 1e-12 at a = 5e5, z = 9), the density against
    ``exp((a-1) log x - x - lgamma(a))`` (accurate to a log's rounding times a few hundred)."""
    for z in Z:
        x = a * (1.0 - 1.0 / (9.0 * a) + z / (3.0 * math.sqrt(a))) ** 3
        if x <= 0.0:
            continue
        lower, upper, density = gamma_tails(a, x)
        assert lower + upper == pytest.approx(1.0, rel=1e-15)
        if z < 0:
            assert lower == pytest.approx(float(sc.gammainc(a, x)), rel=1e-12), (a, z)
        else:
            assert upper == pytest.approx(float(sc.gammaincc(a, x)), rel=1e-12), (a, z)
        expected = math.exp((a - 1.0) * math.log(x) - x - math.lgamma(a))
        assert density == pytest.approx(expected, rel=1e-10)


@pytest.mark.parametrize(("a", "b"), [(0.05, 0.5), (0.5, 30.0), (3.0, 3.0), (30.0, 2.0),
                                      (0.5, 3000.0), (BETA_QUADRATURE_FROM + 1, 60.0),
                                      (300.0, 5000.0), (5e4, 100.0)])
def test_beta_tails_are_scipys(a: float, b: float) -> None:
    """The continued fraction (either side) and the quadrature: x at the normal approximation's
    z from the mean, the smaller tail to 1e-12 relative (measured 1e-13)."""
    n = a + b
    mean, sd = a / n, math.sqrt(a * b / (n * n * (n + 1.0)))
    for z in Z:
        x = mean + z * sd
        if not 0.0 < x < 1.0:
            continue
        lower, upper, density = beta_tails(a, b, x)
        assert lower + upper == pytest.approx(1.0, rel=1e-15)
        if z < 0:
            assert lower == pytest.approx(float(sc.betainc(a, b, x)), rel=1e-12), (a, b, z)
        else:
            assert upper == pytest.approx(float(sc.betainc(b, a, 1.0 - x)), rel=1e-12), (a, b, z)
        log_density = ((a - 1.0) * math.log(x) + (b - 1.0) * math.log1p(-x) - math.lgamma(a)
                       - math.lgamma(b) + math.lgamma(n))
        assert density == pytest.approx(math.exp(log_density), rel=1e-9)


@pytest.mark.parametrize("a", [0.05, 0.5, 1.0, 3.7, 9.99, 10.0, 25.0, 1e4])
def test_stirlings_remainder_by_its_recurrence(a: float) -> None:
    """``log Gamma*(a) - log Gamma*(a + 1) = (a + 1/2) log1p(1/a) - 1`` (from ``Gamma(a + 1) =
    a Gamma(a)``, by hand): below 10 the lgamma form, carried up to the series past 10."""
    k = max(0, math.ceil(10.0 - a))
    expected = special.log_gamma_correction(a + k) + sum(
        (a + j + 0.5) * math.log1p(1.0 / (a + j)) - 1.0 for j in range(k))
    assert special.log_gamma_correction(a) == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(("a", "b"), [(0.5, 3.0), (3.0, 9.5), (2.5, 40.0), (40.0, 2.5),
                                      (12.0, 15.0), (300.0, 5000.0), (1e5, 1e6)])
def test_log_beta_is_scipys_betaln(a: float, b: float) -> None:
    """All three forms (both shapes below 10, one, neither) against scipy's betaln, to 1e-13
    relative."""
    assert special.log_beta_function(a, b) == pytest.approx(float(sc.betaln(a, b)), rel=1e-13)


def test_log_beta_of_a_small_and_a_huge_shape() -> None:
    """``log B(a, b) = lgamma(a) - a log b - a (a - 1) / (2 b) + O(a^3 / b^2)`` for b >> a (by
    hand, from Stirling's ``lgamma(b) - lgamma(a + b)``): at a = 0.1, b = 1e6 the remainder is
    6e-15. (scipy 1.17.1's betaln is off by 1.4e-9 there: 0.87116163969 for 0.87116164094.)"""
    a, b = 0.1, 1e6
    expected = math.lgamma(a) - a * math.log(b) - a * (a - 1.0) / (2.0 * b)
    assert special.log_beta_function(a, b) == pytest.approx(expected, rel=1e-13)

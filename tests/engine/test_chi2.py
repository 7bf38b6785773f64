"""engine/chi2: the quantiles against hand values (closed forms of the
chi-square and F distributions with 1, 2 or an even number of degrees of freedom, the normal
distribution through math.erfc), their limits (infinite and very large dof) and their refusal
of what has no quantile (dof 0, probabilities 0 and 1); and issue 31's grid against scipy's
inverses (a test dependency), with the package importing no scipy."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from scipy import special

from casadi_calib.engine.chi2 import chi2_interval, chi2_quantile, f_quantile, normal_quantile
from casadi_calib.errors import InputError

P = (1e-6, 5e-4, 0.05, 0.5, 0.95, 1 - 5e-4, 1 - 1e-6)
REL = 1e-12
"""The quantiles are accurate to a few units in the last place (about 1e-15, as scipy's
gammaincinv and ndtri); 1e-12 leaves room for the hand formulas' rounding."""
REL_F = 1e-11
"""The F quantile against its closed forms: 4e-13 measured (the quantile of 2 or 9 dof over a
few thousand rounding steps of the inverse); 1e-9 while these tests went through scipy, whose
floor (1.10.1, pyproject.toml) has fdtri off by up to 6e-10 here (F(2, 300) at p = 1 - 1e-6:
2e-10; F(2, 1e6): 6e-10): that case is now test_f_quantile_is_scipys_fdtri_on_the_grid's."""
REL_F_EXPANSION = 1e-9
"""The two-term expansion ``L + L^2 / d2`` of F(2, 1e6): its truncation, below 2e-10 of L."""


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
    assert f_quantile(p, 2, 1e6) == pytest.approx(limit + limit**2 / 1e6, rel=REL_F_EXPANSION)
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


# The grid of issue 31 against scipy (a test dependency: an independent implementation, Boost's
# and Cephes' inverses in C), and the package's own import without it.

GRID_P = (1e-12, 1e-9, 1e-6, 5e-4, 0.01, 0.05, 0.3, 0.5, 0.7, 0.95, 0.99, 1 - 5e-4, 1 - 1e-6,
          1 - 1e-9)
GRID_DOF = (0.1, 0.5, 1, 1.5, 2, 3, 5.5, 10, 30, 100, 300, 1000, 3000, 1e4, 1e5, 1e6)
REL_GRID = 1e-10
"""Issue 31's bound on the difference from scipy. Measured: 3e-14 (chi-square up to 1e5 dof; 5e-12
at 1e6, scipy's gammaincinv drifting), 6e-13 (F, dof up to 1e4), 1e-11 (F(10, 1e6))."""


@pytest.mark.parametrize("p", (*GRID_P, 1e-14, 1e-15, 1e-20, 1 - 1e-14))
def test_normal_quantile_is_scipys_ndtri(p: float) -> None:
    """AS241 and scipy's ndtri are both good to a few units in the last place (AS241's
    tail forms split at r = sqrt(-log p) = 5, p = 1.4e-11: 1e-14 and 1e-15 are beyond it)."""
    assert normal_quantile(p) == pytest.approx(float(special.ndtri(p)), rel=1e-14, abs=1e-300)


@pytest.mark.parametrize("k", GRID_DOF)
def test_chi2_quantile_is_scipys_gammaincinv_on_the_grid(k: float) -> None:
    for p in GRID_P:
        expected = 2.0 * float(special.gammaincinv(0.5 * k, p))
        assert chi2_quantile(p, k) == pytest.approx(expected, rel=REL_GRID), (p, k)


def _cornish_fisher(p: float, k: float) -> float:
    """The chi-square quantile's Cornish-Fisher expansion (Abramowitz & Stegun 26.4.18):
    ``k + s z + 2/3 (z^2 - 1) + (z^3 - 7z) / (9 s) - (6z^4 + 14z^2 - 32) / (405 k) + (9z^5 +
    256z^3 - 433z) / (4860 k s)``, ``s = sqrt(2k)``, z the normal quantile; its error relative to
    the quantile falls as k^-3 (5e-8 at k = 1e3, 4e-11 at 1e4, 3e-14 at 1e5 against scipy), so
    from k = 1e7 on it is the quantile to rounding."""
    z = normal_quantile(p)
    s = math.sqrt(2.0 * k)
    return (k + s * z + 2 / 3 * (z * z - 1) + (z**3 - 7 * z) / (9 * s)
            - (6 * z**4 + 14 * z * z - 32) / (405 * k)
            + (9 * z**5 + 256 * z**3 - 433 * z) / (4860 * k * s))


@pytest.mark.parametrize("k", [1e7, 1e8, 1e9])
def test_chi2_quantile_of_1e7_to_1e9_dof_is_the_cornish_fisher_expansion(k: float) -> None:
    """Not scipy here: its gammaincinv (and gammainc) lose accuracy past k = 1e6 (8e-6 relative
    at k = 1e8, p = 1e-6, 1.17.1), the expansion is exact to rounding (1e-13: sums of terms up to
    1e9 in double precision)."""
    for p in GRID_P:
        assert chi2_quantile(p, k) == pytest.approx(_cornish_fisher(p, k), rel=1e-13), (p, k)


def test_cornish_fisher_expansion_is_scipys_quantile_where_both_hold() -> None:
    """The expansion itself, against scipy where scipy is exact (to 1e-14 below k = 1e6): its
    truncation, 4e-11 at k = 1e4, 3e-14 at k = 1e5."""
    for k, rel in ((1e4, 1e-10), (1e5, 1e-13)):
        for p in GRID_P:
            expected = 2.0 * float(special.gammaincinv(0.5 * k, p))
            assert _cornish_fisher(p, k) == pytest.approx(expected, rel=rel), (p, k)


def _log_beta_density(x: float, a: float, b: float) -> float:
    return ((a - 1) * math.log(x) + (b - 1) * math.log1p(-x) - math.lgamma(a) - math.lgamma(b)
            + math.lgamma(a + b))


@pytest.mark.parametrize("d1", GRID_DOF)
def test_f_quantile_is_scipys_fdtri_on_the_grid(d1: float) -> None:
    """Every pair (d1, d2) of the grid at every p. Where scipy's own fdtri is off by more than
    the bound (up to 6e-10 in scipy 1.10.1: note on REL_F), the quantile f is checked by the
    forward function instead: the relative error of f implied by ``I_x(d1/2, d2/2) - p``
    (scipy's betainc; for the upper tail ``I_(1-x)(d2/2, d1/2)``), ``(I_x - p) / (density(x) x
    (1-x))`` with ``x = d1 f / (d1 f + d2)`` (``d log f / dx = 1 / (x (1-x))``)."""
    for d2 in GRID_DOF:
        a, b = 0.5 * d1, 0.5 * d2
        for p in GRID_P:
            f = f_quantile(p, d1, d2)
            expected = float(special.fdtri(d1, d2, p))
            if abs(f - expected) <= REL_GRID * expected:
                continue
            x, y = d1 * f / (d1 * f + d2), d2 / (d1 * f + d2)
            if p < 0.5:
                miss = float(special.betainc(a, b, x)) - p
            else:
                miss = (1.0 - p) - float(special.betainc(b, a, y))
            implied = abs(miss) / math.exp(_log_beta_density(x, a, b) + math.log(x) + math.log(y))
            assert implied <= REL_GRID, (p, d1, d2, f, expected)


def test_the_inverses_take_at_most_four_evaluations_of_the_tails(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """engine/chi2's docstring: from its starts, Halley's steps need two to three evaluations of
    the tails (four for a few F far out) over the whole grid: what keeps a quantile at tens of
    us. Counted, not timed."""
    from casadi_calib.engine import chi2

    calls = [0]

    def counted(tails: Any) -> Any:
        def wrapped(*args: float) -> Any:
            calls[0] += 1
            return tails(*args)
        return wrapped

    monkeypatch.setattr(chi2, "gamma_tails", counted(chi2.gamma_tails))
    monkeypatch.setattr(chi2, "beta_tails", counted(chi2.beta_tails))
    most = {"chi-square": 0, "F": 0}
    for p in GRID_P:
        for k in GRID_DOF:
            calls[0] = 0
            chi2_quantile(p, k)
            most["chi-square"] = max(most["chi-square"], calls[0])
            for d2 in GRID_DOF:
                calls[0] = 0
                f_quantile(p, k, d2)
                most["F"] = max(most["F"], calls[0])
    assert most["chi-square"] <= 3 and most["F"] <= 4, most


def test_the_package_and_its_quantiles_do_not_import_scipy() -> None:
    """Issue 31: importing scipy.special costs 0.2 s of the command's start-up."""
    code = ("import casadi_calib.cli, sys; from casadi_calib.engine.chi2 import chi2_quantile, "
            "f_quantile, normal_quantile; chi2_quantile(0.5, 3); f_quantile(0.9, 3, 7); "
            "normal_quantile(0.9); print('scipy' in sys.modules)")
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60, env=env, cwd=root)
    assert run.stdout.strip() == "False"

"""The clock offset refined by the fit (calibrations/clock.py): the profile's parabolas on
known cost curves (on a simulated continuously moving arm: tests/simulate/test_layouts.py's vicon
layout)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from casadi_calib.calibrations.clock import CONVERGED, refine


@dataclass
class _Solved:
    cost: float
    delta: float


def _profile(c_star: float, k: float, delta_star: float, cubic: float = 0.0):
    calls: list[float] = []

    def solve_at(delta: float) -> _Solved:
        calls.append(delta)
        d = delta - delta_star
        return _Solved(c_star + 0.5 * k * d * d + cubic * d**3, delta)

    return solve_at, calls


def _slope(at: _Solved, plus: _Solved, minus: _Solved, h: float) -> dict[str, float]:
    return {"x": (plus.delta - minus.delta) / (2 * h)}


def test_a_quadratic_profile_gives_its_minimum_and_curvature_exactly() -> None:
    k, delta_star = 1 / (5e-6) ** 2, 31e-6  # sigma 5 us, 6 sigma from the start
    solve_at, calls = _profile(3000.0, k, delta_star)
    fit, at = refine(solve_at, 25e-6, _slope)
    assert fit.delta_s == pytest.approx(delta_star, abs=1e-3 * 5e-6)
    assert fit.std_s == pytest.approx(5e-6, rel=1e-9)
    assert at.delta == fit.delta_s
    assert fit.solves == len(calls)
    assert fit.sensitivity == {"x": pytest.approx(1.0)}


def test_a_cubic_term_is_followed_to_the_minimum() -> None:
    """With a skewed profile the first parabola misses; recentring converges to the true
    minimum within CONVERGED standard errors."""
    k, delta_star = 1 / (5e-6) ** 2, -12e-6
    cubic = 0.2 * k / (36 * 5e-6)  # the curvature 20 % higher 6 sigma above the minimum
    solve_at, _ = _profile(100.0, k, delta_star, cubic)
    fit, _ = refine(solve_at, 30e-6, _slope)
    # the true minimum of c* + k d^2/2 + a d^3 is at d = 0
    assert abs(fit.delta_s - delta_star) <= CONVERGED * 5e-6 + 1e-9


def test_a_flat_profile_is_not_determined() -> None:
    solve_at, _ = _profile(10.0, 0.0, 0.0)
    fit, at = refine(solve_at, 1e-5, _slope)
    assert fit.std_s is None and fit.delta_s == 0.0 and at.delta == 0.0

"""The clock offset refined by the fit (calibrations/clock.py): the profile's parabolas on
known cost curves (on a simulated continuously moving arm: tests/simulate/test_layouts.py's vicon
layout)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from casadi_calib.calibrations.clock import CONVERGED, block_sensitivity, refine, refine_arm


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


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_steps_are_clipped_to_two_half_widths_for_at_most_four_parabolas(side: float
                                                                             ) -> None:
    """The minimum 100 sigma away (either side), the first half-width one sigma: each parabola
    (exact on a quadratic) would step 100 sigma but goes 2 h = 2 sigma, four times (ROUNDS),
    so the fit ends at 8 sigma after 4 x 3 + 3 solves, its sigma the profile's."""
    sigma = 5e-6
    solve_at, calls = _profile(10.0, 1 / sigma**2, side * 100 * sigma)
    fit, at = refine(solve_at, sigma, _slope)
    assert fit.delta_s == pytest.approx(side * 8 * sigma, rel=1e-9) and at.delta == fit.delta_s
    assert fit.solves == len(calls) == 15
    assert fit.std_s == pytest.approx(sigma, rel=1e-6)
    assert fit.curvature == pytest.approx(1 / sigma**2, rel=1e-6)


def test_the_half_width_never_goes_below_a_microsecond() -> None:
    """A profile 10 ns wide, started with no step: every parabola's points are 1 us
    (MIN_STEP_S) from its centre, and the final three solves at the minimum and +-1 us."""
    sigma = 1e-8
    solve_at, calls = _profile(10.0, 1 / sigma**2, 0.0)
    fit, _ = refine(solve_at, 0.0, _slope)
    assert fit.delta_s == 0.0 and calls[:3] == [0.0, 1e-6, -1e-6]
    assert calls[-3:] == [0.0, 1e-6, -1e-6] and fit.solves == 6
    assert fit.std_s == pytest.approx(sigma, rel=1e-6)


def test_the_final_parabola_is_one_sigma_wide_when_the_first_one_converged() -> None:
    """The start at the minimum with a first half-width of 10 sigma: the first parabola's step
    is 0 (converged), and the final three solves, which give the curvature and the
    sensitivity, are at the minimum and +-1 sigma, not +-10 sigma."""
    sigma = 5e-6
    solve_at, calls = _profile(10.0, 1 / sigma**2, 0.0)
    fit, _ = refine(solve_at, 10 * sigma, _slope)
    assert calls[:3] == [0.0, 10 * sigma, -10 * sigma]
    assert calls[3:] == [0.0, pytest.approx(sigma, rel=1e-12), pytest.approx(-sigma, rel=1e-12)]
    assert fit.delta_s == 0.0 and fit.solves == 6


def test_a_flat_profile_costs_one_parabola_and_reports_no_sensitivity() -> None:
    solve_at, calls = _profile(10.0, 0.0, 0.0)
    fit, _ = refine(solve_at, 1e-5, _slope)
    assert (fit.solves, fit.sensitivity, fit.curvature) == (3, {}, 0.0)
    assert calls == [0.0, 1e-5, -1e-5, 0.0]


@dataclass
class _Value:
    value: np.ndarray


class _Result(dict):
    labels: tuple[str, ...] = ()
    cost: float = 0.0


def _result(values: dict[str, np.ndarray], labels: tuple[str, ...]) -> _Result:
    out = _Result({name: _Value(v) for name, v in values.items()})
    out.labels = labels
    return out


def test_block_sensitivity_is_the_central_difference_of_each_free_label() -> None:
    """Right-perturbed T moved by exp(+-h s) (Pinocchio's exp6) and a vector by +-h v: the
    central difference of the tangent perturbations is s and v (exactly, log(exp(h s)) = h s);
    a fixed component (not among the labels) is left out."""
    import pinocchio as pin

    from casadi_calib.engine.parameters import SE3Block, VectorBlock

    h, s, v = 2e-6, np.array([0.1, -0.2, 0.3, 0.01, 0.02, -0.03]), np.array([4.0, -5.0])
    T = pin.exp6(pin.Motion(np.array([0.3, 0.1, -0.2, 0.4, -0.1, 0.2]))).homogeneous
    moved = {sign: pin.exp6(pin.Motion(sign * h * s)).homogeneous for sign in (1, -1)}
    p = np.array([1.0, 2.0])
    labels = ("T.x", "T.y", "T.z", "T.rx", "T.ry", "T.rz", "p.a")  # p.b fixed
    at = _result({"T": T, "p": p}, labels)
    plus = _result({"T": T @ moved[1], "p": p + h * v}, labels)
    minus = _result({"T": T @ moved[-1], "p": p - h * v}, labels)
    blocks = [SE3Block("T"), VectorBlock("p", p, names=("a", "b"), fixed=("b",))]
    got = block_sensitivity(blocks, at, plus, minus, h)
    assert list(got) == list(labels)
    np.testing.assert_allclose([got[k] for k in labels[:6]], s, rtol=1e-6, atol=0)
    assert got["p.a"] == pytest.approx(4.0, rel=1e-9)


def test_refine_arm_shifts_the_coordinates_and_starts_from_the_first_solve() -> None:
    """``solve`` sees ``q - q_rate dtau``; a cost ``(dtau - 20 us)^2 / (2 sigma^2)`` read back
    from the shift it was given has its minimum there, and a block value ``p = 3 dtau`` its
    sensitivity 3; every solve after the first gets the first one's calibration as its start."""
    from casadi_calib.engine.parameters import VectorBlock

    sigma, delta_star = 5e-6, 20e-6
    q, q_rate = np.array([[0.5, -0.2], [0.1, 0.3]]), np.array([[1.0, 2.0], [-0.5, 0.25]])
    starts: list[object] = []
    made: list[_Cal] = []

    def solve(q_shifted: np.ndarray, previous: object) -> _Cal:
        starts.append(previous)
        delta = float(np.mean((q - q_shifted) / q_rate))
        np.testing.assert_allclose(q - q_rate * delta, q_shifted, rtol=0, atol=1e-15)
        result = _result({"p": np.array([3.0 * delta])}, ("p.a",))
        result.cost = 0.5 * (delta - delta_star) ** 2 / sigma**2
        made.append(_Cal(result))
        return made[-1]

    class _Calibrator:
        blocks = (VectorBlock("p", [0.0], names=("a",)),)

    fit = refine_arm(_Calibrator(), q, q_rate, sigma, solve)
    assert fit.delta_s == pytest.approx(delta_star, abs=1e-3 * sigma)
    assert fit.std_s == pytest.approx(sigma, rel=1e-6)
    assert fit.sensitivity == {"p.a": pytest.approx(3.0, rel=1e-6)}
    assert starts[0] is None and len(starts) == fit.solves
    assert all(start is made[0] for start in starts[1:])


@dataclass
class _Cal:
    result: _Result

"""The log's angle shared with Jl^-1 and V^-1 (lie/expressions.py): the same numbers as the
textbook formulas (Barfoot's products of P and R, sin/cos of |w|), as automatic
differentiation and as finite differences, at 0, on both sides of every switch and near pi."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.lie import expressions as ex

SMALL = float(np.sqrt(ex.SMALL_ANGLE_SQ))
WIDE = float(np.sqrt(ex.Q_SERIES_SQ))
PI_SWITCH = float(np.arccos(ex.NEAR_PI_COS))
ANGLES = [
    0.0,
    1e-8,
    SMALL * (1 - 1e-7),
    SMALL * (1 + 1e-7),
    SMALL * (1 + 1e-5),  # |w|^2 above the switch, sin^2 below it: the log's series decides
    WIDE * (1 - 1e-7),
    WIDE * (1 + 1e-7),
    1.0,
    np.pi / 2 - 1e-7,  # cot(t/2) from (1 + cos t)/sin t above, sin t/(1 - cos t) below
    np.pi / 2 + 1e-7,
    PI_SWITCH - 1e-7,
    PI_SWITCH + 1e-7,
    np.pi - 1e-4,
    np.pi - 1e-9,
    np.pi,
]


def _barfoot(xi: ca.SX) -> ca.SX:
    """The textbook Jl^-1 (Barfoot 2017, eqs. 7.86, 7.95), Q from the products of P and R and
    its coefficients from sin and cos of t = |phi| (the package's formula before 2026-12-15)."""
    rho, phi = xi[0:3], xi[3:6]
    t2 = ca.dot(phi, phi)
    small = t2 < ex.SMALL_ANGLE_SQ
    t = ca.sqrt(ca.if_else(small, 1.0, t2))
    c1 = ca.if_else(small, ex._series(t2, ex._C_SERIES), (1 - ca.sin(t) / t) / (t * t))
    d = ca.if_else(
        small,
        ex._series(t2, ex._D_SERIES),
        (1 - 0.5 * t * ca.cos(t / 2) / ca.sin(t / 2)) / (t * t),
    )
    wide = t2 < ex.Q_SERIES_SQ
    tw = ca.sqrt(ca.if_else(wide, 1.0, t2))
    c2 = ca.if_else(
        wide, ex._series(t2, ex._Q2_SERIES), (tw * tw + 2 * ca.cos(tw) - 2) / (2 * tw**4)
    )
    c3 = ca.if_else(
        wide,
        ex._series(t2, ex._Q3_SERIES),
        (2 * tw - 3 * ca.sin(tw) + tw * ca.cos(tw)) / (2 * tw**5),
    )
    P, R = ex.so3_hat(phi), ex.so3_hat(rho)
    PR, RP = ca.mtimes(P, R), ca.mtimes(R, P)
    PRP = ca.mtimes(PR, P)
    Q = (
        0.5 * R
        + c1 * (PR + RP + PRP)
        + c2 * (ca.mtimes(P, PR) + ca.mtimes(RP, P) - 3 * PRP)
        + c3 * (ca.mtimes(PRP, P) + ca.mtimes(P, PRP))
    )
    J_inv = ca.DM.eye(3) - 0.5 * P + d * ca.mtimes(P, P)
    top = ca.horzcat(J_inv, -ca.mtimes([J_inv, Q, J_inv]))
    return ca.vertcat(top, ca.horzcat(ca.DM.zeros(3, 3), J_inv))


def _functions() -> dict[str, ca.Function]:
    xi, u = ca.SX.sym("xi", 6), ca.SX.sym("u", 6)
    T1, T2 = ca.SX.sym("T1", 4, 4), ca.SX.sym("T2", 4, 4)
    e, Jl_inv = ex.pose_error_and_left_jacobian_inverse(T1, T2)
    e_moved = ex.pose_error(ca.mtimes(T1, ex.se3_exp(u)), T2)
    return {
        "barfoot": ca.Function("barfoot", [xi], [_barfoot(xi)]),
        "standalone": ca.Function("standalone", [xi], [ex.se3_left_jacobian_inverse(xi)]),
        "shared": ca.Function("shared", [T1, T2], [e, Jl_inv]),
        "pose_error": ca.Function("pose_error", [T1, T2], [ex.pose_error(T1, T2)]),
        # d e(T1 exp(u)) / du at u = 0 = -Jl^-1(e), by automatic differentiation
        "ad": ca.Function("ad", [T1, T2, u], [ca.jacobian(e_moved, u)]),
        "moved": ca.Function("moved", [T1, T2, u], [e_moved]),
        "v_inverse": ca.Function("v_inverse", [xi], [ex._so3_jacobian_inverse(xi[3:6])]),
    }


FUNCTIONS = _functions()


def _pair(rng: np.random.Generator, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """T1, T2 with log(T1^-1 T2) of rotation angle ``angle`` (a random axis and translation)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    T1 = lie.se3_exp(np.r_[rng.normal(size=3), rng.uniform(0, 3) * rng.normal(size=3) / 3])
    T2 = T1 @ pin.exp6(np.r_[rng.normal(size=3), angle * axis]).homogeneous
    return T1, T2


@pytest.mark.parametrize("angle", ANGLES)
def test_shared_angle_gives_the_textbook_numbers(angle: float) -> None:
    """e is pose_error's to the bit; Jl^-1(e) is the standalone function's and the textbook
    formula's to 1e-12 (relative to its size); V^-1 r (the log's translation) is Pinocchio's."""
    f = FUNCTIONS
    rng = np.random.default_rng(int(angle * 1e6) % 2**32)
    for _ in range(10):
        T1, T2 = _pair(rng, angle)
        e, Jl_inv = (np.asarray(m) for m in f["shared"](T1, T2))
        assert np.array_equal(e, np.asarray(f["pose_error"](T1, T2)))
        scale = max(1.0, np.abs(Jl_inv).max())
        for reference in ("standalone", "barfoot"):
            expected = np.asarray(f[reference](e))
            np.testing.assert_allclose(Jl_inv, expected, rtol=0, atol=1e-12 * scale)
        log6 = pin.log6(pin.SE3(np.linalg.inv(T1) @ T2)).vector
        if angle < np.pi - 1e-6:  # at pi either sign of the axis is right
            atol = 1e-12 * max(1, np.abs(log6).max())
            np.testing.assert_allclose(e.ravel(), log6, rtol=0, atol=atol)
        xi = rng.normal(size=6)
        xi[3:] *= angle / np.linalg.norm(xi[3:])
        np.testing.assert_allclose(
            np.asarray(f["standalone"](xi)), np.asarray(f["barfoot"](xi)), rtol=0,
            atol=1e-12 * max(1.0, np.abs(np.asarray(f["barfoot"](xi))).max()),
        )


@pytest.mark.parametrize("angle", ANGLES)
def test_shared_jacobian_against_differentiation(angle: float) -> None:
    """-Jl^-1(e) = d e(T1 exp(u)) / du at 0: by automatic differentiation to 1e-12 and by
    central differences (h = 1e-6: truncation and rounding about 1e-9)."""
    f = FUNCTIONS
    rng = np.random.default_rng(int(angle * 1e7) % 2**32 + 1)
    for _ in range(4):
        T1, T2 = _pair(rng, angle)
        _, Jl_inv = (np.asarray(m) for m in f["shared"](T1, T2))
        ad = np.asarray(f["ad"](T1, T2, np.zeros(6)))
        scale = max(1.0, np.abs(ad).max())
        if angle < np.pi - 1e-6:
            np.testing.assert_allclose(-Jl_inv, ad, rtol=0, atol=1e-11 * scale)
            h = 1e-6
            moved = [np.asarray(f["moved"](T1, T2, h * k)).ravel() for k in np.eye(6)]
            back = [np.asarray(f["moved"](T1, T2, -h * k)).ravel() for k in np.eye(6)]
            fd = np.column_stack([(a - b) / (2 * h) for a, b in zip(moved, back, strict=True)])
            np.testing.assert_allclose(-Jl_inv, fd, rtol=0, atol=1e-7 * scale)
        assert np.all(np.isfinite(Jl_inv))


def _reference_coefficients(t: np.longdouble) -> np.ndarray:
    """D, c1, c2, c3 in extended precision (80-bit: 11 more bits than the cancellations near
    the switches lose), by their closed forms, or by two more series terms below t = 1e-3."""
    t2 = t * t
    if t < 1e-3:
        series = [1 / 12 + t2 / 720, 1 / 6 - t2 / 120, 1 / 24 - t2 / 720, 1 / 120 - t2 / 2520]
        return np.array(series, dtype=np.longdouble)
    s, c = np.sin(t), np.cos(t)
    return np.array(
        [
            (1 - t / 2 * np.cos(t / 2) / np.sin(t / 2)) / t2,
            (t - s) / (t2 * t),
            (t2 + 2 * c - 2) / (2 * t2 * t2),
            (2 * t - 3 * s + t * c) / (2 * t2 * t2 * t),
        ]
    )


def _coefficient_function(shared: bool) -> ca.Function:
    T = ca.SX.sym("T", 4, 4)
    if shared:
        w, angle = ex._so3_log_angle(T[0:3, 0:3])
    else:
        w = ca.SX.sym("w", 3)
        angle = ex._angle_of(ca.dot(w, w))
    t2 = ca.dot(w, w)
    out = ca.vertcat(ex._d_coefficient(t2, angle), *ex._q_coefficients(t2, angle))
    return ca.Function("coefficients", [T if shared else w], [out, w])


@pytest.mark.parametrize("angle", ANGLES)
def test_coefficients_to_their_cancellation_error(angle: float) -> None:
    """D, c1, c2, c3 from the log's angle (and from |w| alone) against extended precision,
    relative to their size, within their closed forms' cancellation: D's and c1's numerators
    are ~t^2/12 and ~t^2/6 of terms of size 1 (50 eps / t^2: 1.1e-11 at the 1e-3 switch), c2's
    and c3's ~t^4/12 and ~t^4/60 (1000 eps / t^4 at the 0.1 switch); below a switch the series
    are exact to rounding. 1 - cos t in place of sin^2 t / (1 + cos t) loses 5e-9 in D."""
    shared, alone = _coefficient_function(True), _coefficient_function(False)
    rng = np.random.default_rng(int(angle * 1e5) % 2**32 + 2)
    for _ in range(10):
        T1, T2 = _pair(rng, angle)
        got, w = (np.asarray(m).ravel() for m in shared(np.linalg.inv(T1) @ T2))
        t = np.linalg.norm(w.astype(np.longdouble))
        expected = _reference_coefficients(t).astype(float)
        eps, t2 = np.finfo(float).eps, float(t * t)
        closed = 50 * eps / max(t2, ex.SMALL_ANGLE_SQ), 1000 * eps / max(t2, ex.Q_SERIES_SQ) ** 2
        tolerance = np.maximum(1e-14, np.array([closed[0], closed[0], closed[1], closed[1]]))
        np.testing.assert_array_less(np.abs(got - expected), tolerance * np.abs(expected))
        got_alone = np.asarray(alone(w)[0]).ravel()
        np.testing.assert_array_less(np.abs(got_alone - expected), tolerance * np.abs(expected))

"""The formulas of SO(3) and SE(3) as CasADi expressions (``SX``/``MX``/``DM`` in, same out),
with the Taylor branches described in :mod:`casadi_calib.lie`. Inputs are taken as given: shapes
and values are checked by :mod:`casadi_calib.lie.numeric` for numeric inputs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca

SMALL_ANGLE_SQ = 1e-3
"""Switch between Taylor series and closed forms, in ``angle^2`` (rad^2)."""

NEAR_PI_COS = -0.5
"""``log`` takes the axis from the symmetric part of ``C`` when ``cos(angle)`` is below this."""


def _series(t2: Any, coefficients: Sequence[float]) -> Any:
    """Horner evaluation of ``sum_k c_k t2^k``."""
    result = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        result = c + t2 * result
    return result


# Taylor coefficients in t^2 of the coefficient functions of exp and log.
_A_SERIES = (1.0, -1.0 / 6, 1.0 / 120, -1.0 / 5040, 1.0 / 362880)  # sin t / t
_B_SERIES = (0.5, -1.0 / 24, 1.0 / 720, -1.0 / 40320, 1.0 / 3628800)  # (1 - cos t) / t^2
_C_SERIES = (1.0 / 6, -1.0 / 120, 1.0 / 5040, -1.0 / 362880, 1.0 / 39916800)  # (t - sin t) / t^3
_D_SERIES = (1.0 / 12, 1.0 / 720, 1.0 / 30240, 1.0 / 1209600, 1.0 / 47900160)
# asin(s) / s in s^2 = sin^2 t: (2k)! / (4^k (k!)^2 (2k + 1)).
_ASIN_SERIES = (1.0, 1.0 / 6, 3.0 / 40, 5.0 / 112, 35.0 / 1152, 63.0 / 2816)


def _exp_coefficients(t2: Any) -> tuple[Any, Any, Any]:
    """``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3`` of ``t^2``."""
    small = t2 < SMALL_ANGLE_SQ
    t = ca.sqrt(ca.if_else(small, 1.0, t2))
    a_exact = ca.sin(t) / t
    half = ca.sin(t / 2) / (t / 2)
    b_exact = 0.5 * half * half
    c_exact = (1 - a_exact) / (t * t)
    return (
        ca.if_else(small, _series(t2, _A_SERIES), a_exact),
        ca.if_else(small, _series(t2, _B_SERIES), b_exact),
        ca.if_else(small, _series(t2, _C_SERIES), c_exact),
    )


def so3_hat(w: Any) -> Any:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def so3_vee(K: Any) -> Any:
    return ca.vertcat(K[2, 1], K[0, 2], K[1, 0])


def so3_exp(w: Any) -> Any:
    """``exp(w^) = I + A K + B K^2`` (Rodrigues), ``K = w^``."""
    K = so3_hat(w)
    a, b, _ = _exp_coefficients(ca.dot(w, w))
    return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)


def _so3_log_angle(C: Any) -> tuple[Any, tuple[Any, Any, Any, Any]]:
    """``w = log(C)^vee`` and its angle ``(small, t, sin t, cos t)`` (:func:`so3_log`): where
    ``small`` is false, ``t`` is the signed angle with ``w = t a`` for a unit axis ``a`` (``|t|``
    the rotation angle), ``sin t`` and ``cos t`` its sine and cosine; where ``small`` is true
    they are harmless numbers (``t`` in ``[pi/4, pi/2]``, ``sin t = 1``) for the unused closed
    forms of :func:`_d_coefficient` and :func:`_q_coefficients`.

    One square root and one ``atan2`` serve both branches (in SX code both branches are
    computed): the regular branch's ``|s|`` or the near-pi branch's column norm ``|c|``, and
    ``atan2`` of the selected signed sine."""
    s = 0.5 * ca.vertcat(C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1])
    cos_t = 0.5 * (C[0, 0] + C[1, 1] + C[2, 2] - 1)
    x = ca.dot(s, s)
    near_pi = cos_t < NEAR_PI_COS
    small = ca.logic_and(x < SMALL_ANGLE_SQ, cos_t > 0)
    sym = 0.5 * (C + C.T) - cos_t * ca.DM.eye(3)
    d0, d1, d2 = sym[0, 0], sym[1, 1], sym[2, 2]
    column = ca.if_else(
        ca.logic_and(d0 >= d1, d0 >= d2),
        sym[:, 0],
        ca.if_else(d1 >= d2, sym[:, 1], sym[:, 2]),
    )
    # Regular: u = s = sin(t) a, r = |s| = sin t. Near pi: u = c, the largest column of
    # (1 - cos t) a a^T (a multiple of a), r = |c|, a = c / r up to sign, sin t = s . c / r
    # (signed: t = atan2(sin t, cos t) and w = (t / r) c then have the right sign).
    u = ca.if_else(near_pi, column, s)
    r = ca.sqrt(ca.if_else(near_pi, ca.dot(column, column), ca.if_else(small, 1.0, x)))
    sin_t = ca.if_else(near_pi, ca.dot(s, column) / r, r)
    t = ca.atan2(sin_t, cos_t)
    factor = ca.if_else(small, _series(x, _ASIN_SERIES), t / r)
    return factor * u, (small, t, sin_t, cos_t)


def so3_log(C: Any) -> Any:
    """``log(C)^vee = t * axis`` with ``t`` in ``[0, pi]``.

    Away from ``pi``: ``w = (t / sin t) s`` with ``s = vee(C - C^T) / 2 = sin(t) axis``, and
    ``t / sin t = asin(|s|) / |s|`` as a series in ``|s|^2`` near 0.
    Near ``pi``: ``(C + C^T) / 2 - cos(t) I = (1 - cos t) axis axis^T`` gives the axis ``a`` up to
    sign from its largest column; then ``w = atan2(s . a, cos t) a`` fixes the sign.
    """
    return _so3_log_angle(C)[0]


def se3_exp(xi: Any) -> Any:
    v, w = xi[0:3], xi[3:6]
    K = so3_hat(w)
    KK = ca.mtimes(K, K)
    a, b, c = _exp_coefficients(ca.dot(w, w))
    C = ca.DM.eye(3) + a * K + b * KK
    r = ca.mtimes(ca.DM.eye(3) + b * K + c * KK, v)
    return ca.vertcat(ca.horzcat(C, r), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def _angle_of(t2: Any) -> tuple[Any, Any, Any, Any]:
    """``(small, t, sin t, cos t)`` of a rotation angle given by ``t^2`` (``t = 1`` where
    ``small``), as :func:`_so3_log_angle` gives them."""
    small = t2 < SMALL_ANGLE_SQ
    t = ca.sqrt(ca.if_else(small, 1.0, t2))
    return small, t, ca.sin(t), ca.cos(t)


def _d_coefficient(t2: Any, angle: tuple[Any, Any, Any, Any]) -> Any:
    """``D = (1 - A / (2 B)) / t^2 = (1 - (t / 2) cot(t / 2)) / t^2`` of ``J^-1``.

    ``cot(t/2) = (1 + cos t) / sin t = sin t / (1 - cos t)``: the first for ``cos t >= 0`` (no
    cancellation near 0, where ``1 - cos t`` loses digits), the second below (no 0 / 0 near pi)."""
    small, t, sin_t, cos_t = angle
    upper = cos_t >= 0
    cot_half = ca.if_else(upper, 1 + cos_t, sin_t) / ca.if_else(upper, sin_t, 1 - cos_t)
    d_exact = (1 - 0.5 * t * cot_half) / (t * t)
    return ca.if_else(small, _series(t2, _D_SERIES), d_exact)


def _so3_jacobian_inverse(w: Any, angle: tuple[Any, Any, Any, Any] | None = None) -> Any:
    """``J^-1(w) = V(w)^-1 = I - K / 2 + D K^2``, ``D = (1 - A / (2 B)) / t^2``, ``K = w^``;
    ``angle``: ``w``'s ``(small, t, sin t, cos t)`` when known (:func:`_so3_log_angle`)."""
    t2 = ca.dot(w, w)
    d = _d_coefficient(t2, _angle_of(t2) if angle is None else angle)
    K = so3_hat(w)
    return ca.DM.eye(3) - 0.5 * K + d * ca.mtimes(K, K)


def _se3_log_angle(T: Any) -> tuple[Any, tuple[Any, Any, Any, Any]]:
    """:func:`se3_log` and the angle of its rotation (:func:`_so3_log_angle`)."""
    w, angle = _so3_log_angle(T[0:3, 0:3])
    return ca.vertcat(ca.mtimes(_so3_jacobian_inverse(w, angle), T[0:3, 3]), w), angle


def se3_log(T: Any) -> Any:
    """``[V(w)^-1 r; w]`` with ``w = log(C)``."""
    return _se3_log_angle(T)[0]


# Barfoot, "State Estimation for Robotics" (2017), eq. 7.86: the coefficients of Q(rho, phi).
_Q2_SERIES = (1.0 / 24, -1.0 / 720, 1.0 / 40320, -1.0 / 3628800, 1.0 / 479001600)
# (t^2 + 2 cos t - 2) / (2 t^4)
_Q3_SERIES = (1.0 / 120, -1.0 / 2520, 1.0 / 120960, -1.0 / 9979200, 1.0 / 1245404160)
# (2 t - 3 sin t + t cos t) / (2 t^5)
Q_SERIES_SQ = 0.1
"""``c2`` and ``c3`` cancel to ``t^4`` and ``t^5`` in their closed forms: their series take over
up to ``t^2 = 0.1``, where the next terms are below 1e-16."""


def _q_coefficients(t2: Any, angle: tuple[Any, Any, Any, Any]) -> tuple[Any, Any, Any]:
    """``c1 = (t - sin t)/t^3``, ``c2 = (t^2 + 2 cos t - 2)/(2 t^4)``,
    ``c3 = (2 t - 3 sin t + t cos t)/(2 t^5)`` of :func:`se3_left_jacobian_inverse`."""
    small, t, sin_t, cos_t = angle
    c1 = ca.if_else(small, _series(t2, _C_SERIES), (1 - sin_t / t) / (t * t))
    wide = t2 < Q_SERIES_SQ
    tt = t * t
    c2 = ca.if_else(wide, _series(t2, _Q2_SERIES), (tt + 2 * cos_t - 2) / (2 * tt * tt))
    c3 = ca.if_else(
        wide, _series(t2, _Q3_SERIES), (2 * t - 3 * sin_t + t * cos_t) / (2 * tt * tt * t)
    )
    return c1, c2, c3


def _left_jacobian_inverse(xi: Any, angle: tuple[Any, Any, Any, Any]) -> Any:
    """``Jl^-1(xi)`` (:func:`se3_left_jacobian_inverse`) from the rotation's angle."""
    rho, phi = xi[0:3], xi[3:6]
    t2 = ca.dot(phi, phi)
    c1, c2, c3 = _q_coefficients(t2, angle)
    # Barfoot's products of P = phi^ and R = rho^ in vector form, with a^ b^ = b a^T - (a.b) I:
    # P R + R P + P R P = rho phi^T + phi rho^T - 2 (phi.rho) I - (phi.rho) P,
    # P P R + R P P - 3 P R P = (phi x (phi x rho))^ + (phi.rho) P,
    # P R P P + P P R P = -2 (phi.rho) P P,  P P = phi phi^T - t^2 I.
    P = so3_hat(phi)
    pr = ca.dot(phi, rho)
    outer = ca.mtimes(rho, phi.T)
    PP = ca.mtimes(phi, phi.T) - t2 * ca.DM.eye(3)
    Q = (
        0.5 * so3_hat(rho)
        + c1 * (outer + outer.T - 2 * pr * ca.DM.eye(3))
        + (c2 - c1) * pr * P
        + c2 * so3_hat(ca.cross(phi, ca.cross(phi, rho)))
        - 2 * c3 * pr * PP
    )
    J_inv = ca.DM.eye(3) - 0.5 * P + _d_coefficient(t2, angle) * PP
    top = ca.horzcat(J_inv, -ca.mtimes([J_inv, Q, J_inv]))
    return ca.vertcat(top, ca.horzcat(ca.DM.zeros(3, 3), J_inv))


def se3_left_jacobian_inverse(xi: Any) -> Any:
    """``Jl^-1`` with ``log(exp(d) exp(xi)) = xi + Jl^-1(xi) d + O(d^2)``, ``xi = [rho; phi]``:

        Jl^-1 = [[J^-1, -J^-1 Q J^-1], [0, J^-1]],   J^-1 = I - phi^/2 + D phi^^2,
        Q = rho^/2 + c1 (P R + R P + P R P) + c2 (P P R + R P P - 3 P R P)
            + c3 (P R P P + P P R P),   P = phi^, R = rho^,

    with ``c1 = (t - sin t)/t^3``, ``c2 = (t^2 + 2 cos t - 2)/(2 t^4)``,
    ``c3 = (2 t - 3 sin t + t cos t)/(2 t^5)`` (Barfoot 2017, eqs. 7.86 and 7.95), each by its
    Taylor series below the small-angle switch (``c2``, ``c3``: below :data:`Q_SERIES_SQ`); the
    products of ``P`` and ``R`` are written with vectors (:func:`_left_jacobian_inverse`)."""
    return _left_jacobian_inverse(xi, _angle_of(ca.dot(xi[3:6], xi[3:6])))


def pose_error_and_left_jacobian_inverse(T1: Any, T2: Any) -> tuple[Any, Any]:
    """``(e, Jl^-1(e))``, ``e = pose_error(T1, T2)``, sharing the angle's ``t``, ``sin t`` and
    ``cos t`` between the log and the coefficients (the same functions: equal to rounding)."""
    e, angle = _se3_log_angle(ca.mtimes(se3_inverse(T1), T2))
    return e, _left_jacobian_inverse(e, angle)


def se3_adjoint(T: Any) -> Any:
    """``Ad(T) = [[C, r^ C], [0, C]]``: ``T exp(xi) T^-1 = exp(Ad(T) xi)`` for ``xi = [v; w]``."""
    C, r = T[0:3, 0:3], T[0:3, 3]
    return ca.vertcat(ca.horzcat(C, ca.mtimes(so3_hat(r), C)), ca.horzcat(ca.DM.zeros(3, 3), C))


def se3_inverse(T: Any) -> Any:
    C_t = T[0:3, 0:3].T
    return ca.vertcat(ca.horzcat(C_t, -ca.mtimes(C_t, T[0:3, 3])), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def pose_error(T1: Any, T2: Any) -> Any:
    return se3_log(ca.mtimes(se3_inverse(T1), T2))


def quat_xyzw_to_rotation(q: Any) -> Any:
    """Rotation of a quaternion of any non-zero norm: ``2 / |q|^2`` scales the usual formula."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = 2 / (x * x + y * y + z * z + w * w)
    return ca.vertcat(
        ca.horzcat(1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)),
        ca.horzcat(s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)),
        ca.horzcat(s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)),
    )


def rotation_to_quat_xyzw(C: Any) -> Any:
    """Shepperd's method: the branch of the largest of ``w^2, x^2, y^2, z^2``; ``w >= 0``."""
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    candidates = []
    # Branch by largest 4 q_i^2 - 1 in {tr, 2 C_00 - tr, 2 C_11 - tr, 2 C_22 - tr}.
    sw = 2 * ca.sqrt(ca.fmax(1 + tr, 1e-300))
    candidates.append(
        (
            1 + tr,
            ca.vertcat(
                (C[2, 1] - C[1, 2]) / sw, (C[0, 2] - C[2, 0]) / sw, (C[1, 0] - C[0, 1]) / sw, sw / 4
            ),
        )
    )
    sx = 2 * ca.sqrt(ca.fmax(1 + C[0, 0] - C[1, 1] - C[2, 2], 1e-300))
    candidates.append(
        (
            1 + C[0, 0] - C[1, 1] - C[2, 2],
            ca.vertcat(
                sx / 4, (C[0, 1] + C[1, 0]) / sx, (C[0, 2] + C[2, 0]) / sx, (C[2, 1] - C[1, 2]) / sx
            ),
        )
    )
    sy = 2 * ca.sqrt(ca.fmax(1 - C[0, 0] + C[1, 1] - C[2, 2], 1e-300))
    candidates.append(
        (
            1 - C[0, 0] + C[1, 1] - C[2, 2],
            ca.vertcat(
                (C[0, 1] + C[1, 0]) / sy, sy / 4, (C[1, 2] + C[2, 1]) / sy, (C[0, 2] - C[2, 0]) / sy
            ),
        )
    )
    sz = 2 * ca.sqrt(ca.fmax(1 - C[0, 0] - C[1, 1] + C[2, 2], 1e-300))
    candidates.append(
        (
            1 - C[0, 0] - C[1, 1] + C[2, 2],
            ca.vertcat(
                (C[0, 2] + C[2, 0]) / sz, (C[1, 2] + C[2, 1]) / sz, sz / 4, (C[1, 0] - C[0, 1]) / sz
            ),
        )
    )
    best_key, best_q = candidates[0]
    for key, q in candidates[1:]:
        better = key > best_key
        best_q = ca.if_else(better, q, best_q)
        best_key = ca.if_else(better, key, best_key)
    return ca.if_else(best_q[3] < 0, -best_q, best_q)


def _rot_x(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def _rot_y(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def _rot_z(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rpy_to_rotation(rpy: Any) -> Any:
    return ca.mtimes(ca.mtimes(_rot_z(rpy[2]), _rot_y(rpy[1])), _rot_x(rpy[0]))


def rotation_to_rpy(C: Any) -> Any:
    """Inverse of ``Rz(y) Ry(p) Rx(r)`` with ``p`` in ``[-pi/2, pi/2]``.

    ``p = atan2(-C_20, |(C_21, C_22)|)``, ``r = atan2(C_21, C_22)``, and yaw from
    ``M = C Rx(r)^T = Rz(y) Ry(p)``: ``y = atan2(-M_01, M_11)``, which stays well conditioned at
    gimbal lock, so ``rpy -> C -> rpy -> C`` is exact everywhere."""
    m = ca.sqrt(C[2, 1] * C[2, 1] + C[2, 2] * C[2, 2])
    pitch = ca.atan2(-C[2, 0], m)
    roll = ca.atan2(C[2, 1], C[2, 2])
    c, s = ca.cos(roll), ca.sin(roll)
    yaw = ca.atan2(-(c * C[0, 1] - s * C[0, 2]), c * C[1, 1] - s * C[1, 2])
    return ca.vertcat(roll, pitch, yaw)

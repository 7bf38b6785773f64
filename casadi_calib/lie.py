"""SO(3) and SE(3) on CasADi types, exact and twice differentiable where calibrations start.

Conventions (as Pinocchio's ``exp3/log3/exp6/log6`` and the note, eq. 5):

- ``T = [[C, r], [0, 1]]`` is a 4x4 homogeneous transform; ``T_ab`` is the pose of {b} in {a}.
- Tangent vectors of SE(3) are ``xi = [v; w]``: translation part first, then rotation (rad).
- ``exp(xi) = [[exp(w^), V(w) v], [0, 1]]`` with ``V = I + B K + C K^2``, ``K = w^``.
- ``pose_error(T1, T2) = log(T1^-1 T2)``: the note's Xi (eq. 5).
- Roll-pitch-yaw as in URDF origins: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- Quaternions are stored ``(x, y, z, w)`` as in ROS messages and Pinocchio's coeffs().

Every function takes CasADi ``SX``, ``MX`` or ``DM`` and returns the same kind, or numpy arrays
and returns numpy (with an optional leading batch dimension: ``(N, 4, 4) -> (N, 6)``).
Numeric inputs are checked (finite values, unit quaternions, orthonormal rotations); symbolic
inputs cannot be and are taken as given.

Numerics. The coefficient functions of exp and log (``sin t / t`` and friends) are evaluated by
their Taylor series in ``t^2`` below a switch and by the closed form above it, with
``casadi.if_else``; the closed form is fed a harmless argument where it is not selected, so
reverse-mode derivatives of the unused branch never produce ``0 * inf``. Series are kept to
``t^8`` and the switch is at ``t^2 = 1e-3``: the truncation error of the series there is below
1e-20 in value and 1e-15 in second derivative, and the closed forms' cancellation error in second
derivatives is about ``eps / t^2 ~ 1e-13``. The value, Jacobian and Hessian are therefore exact to
rounding on both sides of the switch, including at 0, where IPOPT's exact Hessian needs them.
``log`` near ``pi`` recovers the axis from the symmetric part of ``C`` (the antisymmetric part
vanishes there) and the angle from ``atan2`` of the signed sine, so it needs no square root.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cache
from typing import Any, TypeAlias

import casadi as ca
import numpy as np

from casadi_calib.errors import InputError

Matrix: TypeAlias = Any
"""A CasADi ``SX``, ``MX`` or ``DM`` or a numpy array; functions return the same kind."""

UNIT_TOLERANCE = 1e-6
"""Accepted deviation of a numeric quaternion's norm from 1, and of ``C^T C`` from ``I``.

Inputs within it are normalised (quaternions) or used as they are (rotations); beyond it the
conversion raises :class:`~casadi_calib.errors.InputError`."""

_SMALL_ANGLE_SQ = 1e-3
"""Switch between Taylor series and closed forms, in ``angle^2`` (rad^2)."""

_NEAR_PI_COS = -0.5
"""``log`` takes the axis from the symmetric part of ``C`` when ``cos(angle)`` is below this."""

_Symbolic = (ca.SX, ca.MX)


def _is_symbolic(*args: Any) -> bool:
    return any(isinstance(a, _Symbolic) for a in args)


def _is_dm(*args: Any) -> bool:
    return any(isinstance(a, ca.DM) for a in args)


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
    small = t2 < _SMALL_ANGLE_SQ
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


def _so3_hat(w: Any) -> Any:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def _so3_vee(K: Any) -> Any:
    return ca.vertcat(K[2, 1], K[0, 2], K[1, 0])


def _so3_exp(w: Any) -> Any:
    """``exp(w^) = I + A K + B K^2`` (Rodrigues), ``K = w^``."""
    K = _so3_hat(w)
    a, b, _ = _exp_coefficients(ca.dot(w, w))
    return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)


def _so3_log(C: Any) -> Any:
    """``log(C)^vee = t * axis`` with ``t`` in ``[0, pi]``.

    Away from ``pi``: ``w = (t / sin t) s`` with ``s = vee(C - C^T) / 2 = sin(t) axis``, and
    ``t / sin t = asin(|s|) / |s|`` as a series in ``|s|^2`` near 0.
    Near ``pi``: ``(C + C^T) / 2 - cos(t) I = (1 - cos t) axis axis^T`` gives the axis ``a`` up to
    sign from its largest column; then ``w = atan2(s . a, cos t) a`` fixes the sign.
    """
    s = 0.5 * ca.vertcat(C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1])
    cos_t = 0.5 * (C[0, 0] + C[1, 1] + C[2, 2] - 1)
    x = ca.dot(s, s)
    near_pi = cos_t < _NEAR_PI_COS
    small = ca.logic_and(x < _SMALL_ANGLE_SQ, cos_t > 0)
    x_safe = ca.if_else(ca.logic_or(small, near_pi), 1.0, x)
    sin_t = ca.sqrt(x_safe)
    factor = ca.if_else(small, _series(x, _ASIN_SERIES), ca.atan2(sin_t, cos_t) / sin_t)
    w_regular = factor * s

    sym = 0.5 * (C + C.T) - cos_t * ca.DM.eye(3)
    d0, d1, d2 = sym[0, 0], sym[1, 1], sym[2, 2]
    column = ca.if_else(
        ca.logic_and(d0 >= d1, d0 >= d2),
        sym[:, 0],
        ca.if_else(d1 >= d2, sym[:, 1], sym[:, 2]),
    )
    column = ca.if_else(near_pi, column, ca.DM([1.0, 0.0, 0.0]))
    axis = column / ca.sqrt(ca.dot(column, column))
    w_near_pi = ca.atan2(ca.dot(s, axis), cos_t) * axis
    return ca.if_else(near_pi, w_near_pi, w_regular)


def _se3_exp(xi: Any) -> Any:
    v, w = xi[0:3], xi[3:6]
    K = _so3_hat(w)
    KK = ca.mtimes(K, K)
    a, b, c = _exp_coefficients(ca.dot(w, w))
    C = ca.DM.eye(3) + a * K + b * KK
    r = ca.mtimes(ca.DM.eye(3) + b * K + c * KK, v)
    return ca.vertcat(ca.horzcat(C, r), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def _so3_jacobian_inverse(w: Any) -> Any:
    """``J^-1(w) = V(w)^-1 = I - K / 2 + D K^2``, ``D = (1 - A / (2 B)) / t^2``, ``K = w^``."""
    t2 = ca.dot(w, w)
    small = t2 < _SMALL_ANGLE_SQ
    t = ca.sqrt(ca.if_else(small, 1.0, t2))
    # 1 - A / (2 B) = 1 - t sin t / (2 (1 - cos t)) = 1 - (t / 2) cos(t/2) / sin(t/2)
    d_exact = (1 - 0.5 * t * ca.cos(t / 2) / ca.sin(t / 2)) / (t * t)
    d = ca.if_else(small, _series(t2, _D_SERIES), d_exact)
    K = _so3_hat(w)
    return ca.DM.eye(3) - 0.5 * K + d * ca.mtimes(K, K)


def _se3_log(T: Any) -> Any:
    """``[V(w)^-1 r; w]`` with ``w = log(C)``."""
    w = _so3_log(T[0:3, 0:3])
    return ca.vertcat(ca.mtimes(_so3_jacobian_inverse(w), T[0:3, 3]), w)


# Barfoot, "State Estimation for Robotics" (2017), eq. 7.86: the coefficients of Q(rho, phi).
_Q2_SERIES = (1.0 / 24, -1.0 / 720, 1.0 / 40320, -1.0 / 3628800, 1.0 / 479001600)
# (t^2 + 2 cos t - 2) / (2 t^4)
_Q3_SERIES = (1.0 / 120, -1.0 / 2520, 1.0 / 120960, -1.0 / 9979200, 1.0 / 1245404160)
# (2 t - 3 sin t + t cos t) / (2 t^5)


def _se3_left_jacobian_inverse(xi: Any) -> Any:
    """``Jl^-1`` with ``log(exp(d) exp(xi)) = xi + Jl^-1(xi) d + O(d^2)``, ``xi = [rho; phi]``:

        Jl^-1 = [[J^-1, -J^-1 Q J^-1], [0, J^-1]],   J^-1 = I - phi^/2 + D phi^^2,
        Q = rho^/2 + c1 (P R + R P + P R P) + c2 (P P R + R P P - 3 P R P)
            + c3 (P R P P + P P R P),   P = phi^, R = rho^,

    with ``c1 = (t - sin t)/t^3``, ``c2 = (t^2 + 2 cos t - 2)/(2 t^4)``,
    ``c3 = (2 t - 3 sin t + t cos t)/(2 t^5)`` (Barfoot 2017, eqs. 7.86 and 7.95), each by its
    Taylor series below the small-angle switch."""
    rho, phi = xi[0:3], xi[3:6]
    t2 = ca.dot(phi, phi)
    _, _, c1 = _exp_coefficients(t2)
    # c2 and c3 cancel to t^4 and t^5 in their closed forms: their series take over up to
    # t^2 = 0.1, where the next terms are below 1e-16.
    wide = t2 < 0.1
    tw = ca.sqrt(ca.if_else(wide, 1.0, t2))
    c2 = ca.if_else(wide, _series(t2, _Q2_SERIES), (tw * tw + 2 * ca.cos(tw) - 2) / (2 * tw**4))
    c3 = ca.if_else(
        wide, _series(t2, _Q3_SERIES), (2 * tw - 3 * ca.sin(tw) + tw * ca.cos(tw)) / (2 * tw**5)
    )
    P, R = _so3_hat(phi), _so3_hat(rho)
    PR, RP = ca.mtimes(P, R), ca.mtimes(R, P)
    PRP = ca.mtimes(PR, P)
    Q = (
        0.5 * R
        + c1 * (PR + RP + PRP)
        + c2 * (ca.mtimes(P, PR) + ca.mtimes(RP, P) - 3 * PRP)
        + c3 * (ca.mtimes(PRP, P) + ca.mtimes(P, PRP))
    )
    J_inv = _so3_jacobian_inverse(phi)
    top = ca.horzcat(J_inv, -ca.mtimes([J_inv, Q, J_inv]))
    return ca.vertcat(top, ca.horzcat(ca.DM.zeros(3, 3), J_inv))


def _se3_adjoint(T: Any) -> Any:
    """``Ad(T) = [[C, r^ C], [0, C]]``: ``T exp(xi) T^-1 = exp(Ad(T) xi)`` for ``xi = [v; w]``."""
    C, r = T[0:3, 0:3], T[0:3, 3]
    return ca.vertcat(ca.horzcat(C, ca.mtimes(_so3_hat(r), C)), ca.horzcat(ca.DM.zeros(3, 3), C))


def _se3_inverse(T: Any) -> Any:
    C_t = T[0:3, 0:3].T
    return ca.vertcat(ca.horzcat(C_t, -ca.mtimes(C_t, T[0:3, 3])), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def _pose_error(T1: Any, T2: Any) -> Any:
    return _se3_log(ca.mtimes(_se3_inverse(T1), T2))


def _quat_xyzw_to_rotation(q: Any) -> Any:
    """Rotation of a quaternion of any non-zero norm: ``2 / |q|^2`` scales the usual formula."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = 2 / (x * x + y * y + z * z + w * w)
    return ca.vertcat(
        ca.horzcat(1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)),
        ca.horzcat(s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)),
        ca.horzcat(s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)),
    )


def _rotation_to_quat_xyzw(C: Any) -> Any:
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


def _rpy_to_rotation(rpy: Any) -> Any:
    return ca.mtimes(ca.mtimes(_rot_z(rpy[2]), _rot_y(rpy[1])), _rot_x(rpy[0]))


def _rotation_to_rpy(C: Any) -> Any:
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


@cache
def _numeric_function(name: str) -> ca.Function:
    """An SX Function of one of the private implementations, built once on first use."""
    impl, shapes, _ = _SIGNATURES[name]
    args = [ca.SX.sym(f"x{i}", *shape) for i, shape in enumerate(shapes)]
    return ca.Function(name, args, [impl(*args)])


def _as_shape(name: str, value: Any, shape: tuple[int, int]) -> Any:
    rows, cols = value.shape if hasattr(value, "shape") and len(value.shape) == 2 else (-1, -1)
    if (rows, cols) != shape and not (cols == shape[0] and rows == 1 and shape[1] == 1):
        raise InputError(f"{name}: expected a {shape[0]}x{shape[1]} input, got {rows}x{cols}")
    return value.T if (rows, cols) != shape else value


def _dispatch(name: str, *args: Any) -> Any:
    """Symbolic inputs go through the implementation, numeric ones through a cached Function."""
    impl, shapes, check = _SIGNATURES[name]
    if _is_symbolic(*args):
        return impl(*(_as_shape(name, a, s) for a, s in zip(args, shapes, strict=True)))
    if _is_dm(*args):
        dms = [_as_shape(name, ca.DM(a), s) for a, s in zip(args, shapes, strict=True)]
        numeric = [np.asarray(d, dtype=float) for d in dms]
        _check_finite(name, numeric)
        if check is not None:
            check(name, *numeric)
        return _numeric_function(name)(*dms)
    return _call_numpy(name, args)


def _numpy_core_shape(shape: tuple[int, int]) -> tuple[int, ...]:
    return (shape[0],) if shape[1] == 1 else shape


def _call_numpy(name: str, args: Sequence[Any]) -> np.ndarray:
    """Evaluate on numpy arrays; a leading batch dimension is mapped in one Function call."""
    _, shapes, check = _SIGNATURES[name]
    arrays = [np.asarray(a, dtype=float) for a in args]
    batch: tuple[int, ...] | None = None
    flat: list[np.ndarray] = []
    for a, shape in zip(arrays, shapes, strict=True):
        core = _numpy_core_shape(shape)
        if a.shape == (shape[0], 1) and shape[1] == 1:
            a = a[:, 0]
        if a.ndim < len(core) or a.shape[a.ndim - len(core) :] != core or a.ndim > len(core) + 1:
            raise InputError(
                f"{name}: expected an array of shape {core} or (N, *{core}), got {a.shape}"
            )
        this_batch = a.shape[: a.ndim - len(core)]
        if batch is not None and this_batch != batch:
            raise InputError(f"{name}: inputs have different batch shapes {batch} and {this_batch}")
        batch = this_batch
        flat.append(a.reshape((-1, *core)))
    _check_finite(name, flat)
    if check is not None:
        check(name, *flat)
    n = int(flat[0].shape[0])
    function = _numeric_function(name)
    stacked = [_stack(a) for a in flat]
    out = np.asarray(function.map(n)(*stacked) if n > 1 else function(*stacked))
    out_shape = function.size_out(0)
    result = _unstack(out, n, out_shape)
    return result if batch else result[0]


def _stack(a: np.ndarray) -> np.ndarray:
    """(N, r, c) -> (r, N c) as horzcat, (N, r) -> (r, N)."""
    if a.ndim == 2:
        return a.T
    n, r, c = a.shape
    return a.transpose(1, 0, 2).reshape(r, n * c)


def _unstack(out: np.ndarray, n: int, shape: tuple[int, int]) -> np.ndarray:
    r, c = shape
    if c == 1:
        return out.reshape(r, n).T.copy()
    return out.reshape(r, n, c).transpose(1, 0, 2).copy()


def _check_finite(name: str, arrays: Sequence[np.ndarray]) -> None:
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise InputError(f"{name}: input contains non-finite values (nan or inf)")


def _check_quaternions(name: str, q: np.ndarray) -> None:
    norms = np.linalg.norm(q.reshape(-1, 4), axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > UNIT_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        what = "zero" if norms[i] == 0 else "non-unit"
        raise InputError(
            f"{name}: {what} quaternion (x, y, z, w) at index {i}: norm {norms[i]:.9g} differs "
            f"from 1 by more than {UNIT_TOLERANCE:g}"
        )


def _check_rotations(name: str, C: np.ndarray) -> None:
    C = C.reshape(-1, 3, 3)
    # Columns a, b, c: max |C^T C - I| from their six dot products, det = a . (b x c); four
    # times faster than a batched Gram matrix and np.linalg.det.
    a, b, c = (np.ascontiguousarray(C[:, :, k]) for k in range(3))

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("ni,ni->n", u, v)

    err = np.abs(dot(a, a) - 1)
    for e in (dot(b, b) - 1, dot(c, c) - 1, dot(a, b), dot(a, c), dot(b, c)):
        np.maximum(err, np.abs(e), out=err)
    cross = np.column_stack(
        [
            b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1],
            b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2],
            b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0],
        ]
    )
    det = dot(a, cross)
    bad = np.flatnonzero((err > UNIT_TOLERANCE) | (det <= 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{name}: matrix at index {i} is not a rotation (max |C^T C - I| = {err[i]:.3g}, "
            f"det = {det[i]:.6g}; tolerance {UNIT_TOLERANCE:g})"
        )


def _check_transforms(name: str, *Ts: np.ndarray) -> None:
    for T in Ts:
        T = T.reshape(-1, 4, 4)
        bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
        bad = np.flatnonzero(bottom > UNIT_TOLERANCE)
        if bad.size:
            raise InputError(
                f"{name}: matrix at index {int(bad[0])} is not homogeneous "
                f"(bottom row {T[int(bad[0]), 3, :].tolist()} instead of [0, 0, 0, 1])"
            )
        _check_rotations(name, T[:, :3, :3])


_Check = Callable[..., None] | None
_SIGNATURES: dict[str, tuple[Callable[..., Any], tuple[tuple[int, int], ...], _Check]] = {
    "so3_hat": (_so3_hat, ((3, 1),), None),
    "so3_vee": (_so3_vee, ((3, 3),), None),
    "so3_exp": (_so3_exp, ((3, 1),), None),
    "so3_log": (_so3_log, ((3, 3),), _check_rotations),
    "se3_exp": (_se3_exp, ((6, 1),), None),
    "se3_log": (_se3_log, ((4, 4),), _check_transforms),
    "se3_inverse": (_se3_inverse, ((4, 4),), _check_transforms),
    "pose_error": (_pose_error, ((4, 4), (4, 4)), _check_transforms),
    "se3_left_jacobian_inverse": (_se3_left_jacobian_inverse, ((6, 1),), None),
    "se3_adjoint": (_se3_adjoint, ((4, 4),), _check_transforms),
    "quat_xyzw_to_rotation": (_quat_xyzw_to_rotation, ((4, 1),), _check_quaternions),
    "rotation_to_quat_xyzw": (_rotation_to_quat_xyzw, ((3, 3),), _check_rotations),
    "rpy_to_rotation": (_rpy_to_rotation, ((3, 1),), None),
    "rotation_to_rpy": (_rotation_to_rpy, ((3, 3),), _check_rotations),
}


def so3_hat(w: Matrix) -> Matrix:
    """Skew-symmetric matrix ``w^`` with ``w^ u = w x u``; (3,) -> (3, 3)."""
    return _dispatch("so3_hat", w)


def so3_vee(K: Matrix) -> Matrix:
    """Inverse of :func:`so3_hat`: ``[K_21, K_02, K_10]``; (3, 3) -> (3,)."""
    return _dispatch("so3_vee", K)


def so3_exp(w: Matrix) -> Matrix:
    """Rotation ``exp(w^) = I + (sin t / t) K + ((1 - cos t) / t^2) K^2``, ``t = |w|`` (rad)."""
    return _dispatch("so3_exp", w)


def so3_log(C: Matrix) -> Matrix:
    """Rotation vector ``w = t * axis`` with ``exp(w^) = C`` and ``t`` in ``[0, pi]``.

    At exactly ``t = pi`` either sign of the axis may be returned."""
    return _dispatch("so3_log", C)


def se3_exp(xi: Matrix) -> Matrix:
    """Transform ``exp([v; w]) = [[exp(w^), V(w) v], [0, 1]]``, ``V = I + B K + C K^2``."""
    return _dispatch("se3_exp", xi)


def se3_log(T: Matrix) -> Matrix:
    """Twist ``xi = [v; w]`` with ``se3_exp(xi) = T``: ``w = log(C)``, ``v = V(w)^-1 r``."""
    return _dispatch("se3_log", T)


def se3_inverse(T: Matrix) -> Matrix:
    """``T^-1 = [[C^T, -C^T r], [0, 1]]`` (exact, no matrix inversion): ``T_ab -> T_ba``."""
    if _is_symbolic(T) or _is_dm(T):
        return _dispatch("se3_inverse", T)
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"se3_inverse: expected shape (4, 4) or (N, 4, 4), got {T.shape}")
    _check_finite("se3_inverse", [T])
    _check_transforms("se3_inverse", T)
    C_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = C_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", C_t, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def se3_compose(*Ts: Matrix) -> Matrix:
    """Product ``T_1 @ T_2 @ ...`` of transforms, so subscripts cancel: ``T_ab @ T_bc = T_ac``."""
    if not Ts:
        raise InputError("se3_compose: needs at least one transform")
    if _is_symbolic(*Ts) or _is_dm(*Ts):
        result = Ts[0]
        for T in Ts[1:]:
            result = ca.mtimes(result, T)
        return result
    arrays = [np.asarray(T, dtype=float) for T in Ts]
    for a in arrays:
        if a.shape[-2:] != (4, 4):
            raise InputError(f"se3_compose: expected shape (4, 4) or (N, 4, 4), got {a.shape}")
    result_np = arrays[0]
    for a in arrays[1:]:
        result_np = result_np @ a
    return result_np


def pose_error(T1: Matrix, T2: Matrix) -> Matrix:
    """The note's eq. (5): ``Xi(T1, T2) = log(T1^-1 T2)``, a 6-vector ``[v; w]`` (m, rad)."""
    return _dispatch("pose_error", T1, T2)


def se3_left_jacobian_inverse(xi: Matrix) -> Matrix:
    """``Jl^-1(xi)`` (6x6): ``log(exp(d) exp(xi)) = xi + Jl^-1(xi) d + O(|d|^2)``."""
    return _dispatch("se3_left_jacobian_inverse", xi)


def se3_adjoint(T: Matrix) -> Matrix:
    """``Ad(T)`` (6x6) for ``[v; w]`` tangents: ``T @ exp(xi) = exp(Ad(T) xi) @ T``."""
    return _dispatch("se3_adjoint", T)


def quat_xyzw_to_rotation(q_xyzw: Matrix) -> Matrix:
    """Rotation matrix of a quaternion stored ``(x, y, z, w)``.

    Numeric quaternions must have a norm within :data:`UNIT_TOLERANCE` of 1 and are normalised;
    a zero or non-unit one raises :class:`~casadi_calib.errors.InputError`."""
    return _dispatch("quat_xyzw_to_rotation", q_xyzw)


def rotation_to_quat_xyzw(C: Matrix) -> Matrix:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, with ``w >= 0``."""
    return _dispatch("rotation_to_quat_xyzw", C)


def rpy_to_rotation(rpy: Matrix) -> Matrix:
    """``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from ``(roll, pitch, yaw)`` in rad, as in URDF."""
    return _dispatch("rpy_to_rotation", rpy)


def rotation_to_rpy(C: Matrix) -> Matrix:
    """``(roll, pitch, yaw)``, ``pitch`` in ``[-pi/2, pi/2]``; inverse of :func:`rpy_to_rotation`.

    Equal to Pinocchio's ``rpy.matrixToRpy`` away from gimbal lock (``|pitch| = pi/2``). Near it,
    where Pinocchio sets roll to 0 and loses up to 1e-3 rad, roll keeps its value from
    ``atan2(C_21, C_22)`` and yaw absorbs the rest, so the round trip stays exact."""
    return _dispatch("rotation_to_rpy", C)


def as_transforms(T: Any, what: str, count: int | None = None, *, batch: bool = True) -> np.ndarray:
    """``T`` as a checked float array of transforms, (N, 4, 4) (or (4, 4) with ``batch=False``).

    Raises :class:`~casadi_calib.errors.InputError` naming ``what`` when the shape is wrong,
    ``count`` poses were expected and another number came, or a matrix is not a rigid transform
    (non-finite, bottom row not ``[0, 0, 0, 1]``, rotation not orthonormal)."""
    arr = np.asarray(T, dtype=float)
    expected = (4, 4) if not batch else (count if count is not None else "N", 4, 4)
    if (not batch and arr.shape != (4, 4)) or (
        batch
        and (
            arr.ndim != 3
            or arr.shape[1:] != (4, 4)
            or (count is not None and arr.shape[0] != count)
        )
    ):
        raise InputError(f"{what} must have shape {expected}, got {arr.shape}")
    try:
        _check_finite("se3", [arr])
        _check_transforms("se3", arr)
    except InputError as err:
        raise InputError(f"{what}: {str(err).removeprefix('se3: ')}") from err
    return arr


def transform(C: Matrix, r: Matrix) -> Matrix:
    """Homogeneous transform ``[[C, r], [0, 1]]`` from a rotation and a translation (m)."""
    if _is_symbolic(C, r) or _is_dm(C, r):
        return ca.vertcat(ca.horzcat(C, ca.reshape(r, 3, 1)), ca.DM([[0.0, 0.0, 0.0, 1.0]]))
    C = np.asarray(C, dtype=float)
    r = np.asarray(r, dtype=float).reshape(*C.shape[:-2], 3)
    out = np.zeros((*C.shape[:-2], 4, 4))
    out[..., :3, :3] = C
    out[..., :3, 3] = r
    out[..., 3, 3] = 1.0
    return out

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

from typing import Any, TypeAlias

import casadi as ca
import numpy as np

from casadi_calib.errors import InputError
from casadi_calib.lie import expressions
from casadi_calib.lie.numeric import (  # noqa: F401  UNIT_TOLERANCE, all_finite: the API
    UNIT_TOLERANCE,
    all_finite,
    check_finite,
    check_transforms,
    dispatch,
    is_dm,
    is_symbolic,
)

Matrix: TypeAlias = Any
"""A CasADi ``SX``, ``MX`` or ``DM`` or a numpy array; functions return the same kind."""

def so3_hat(w: Matrix) -> Matrix:
    """Skew-symmetric matrix ``w^`` with ``w^ u = w x u``; (3,) -> (3, 3)."""
    return dispatch("so3_hat", w)


def so3_vee(K: Matrix) -> Matrix:
    """Inverse of :func:`so3_hat`: ``[K_21, K_02, K_10]``; (3, 3) -> (3,)."""
    return dispatch("so3_vee", K)


def so3_exp(w: Matrix) -> Matrix:
    """Rotation ``exp(w^) = I + (sin t / t) K + ((1 - cos t) / t^2) K^2``, ``t = |w|`` (rad)."""
    return dispatch("so3_exp", w)


def so3_log(C: Matrix) -> Matrix:
    """Rotation vector ``w = t * axis`` with ``exp(w^) = C`` and ``t`` in ``[0, pi]``.

    At exactly ``t = pi`` either sign of the axis may be returned."""
    return dispatch("so3_log", C)


def se3_exp(xi: Matrix) -> Matrix:
    """Transform ``exp([v; w]) = [[exp(w^), V(w) v], [0, 1]]``, ``V = I + B K + C K^2``."""
    return dispatch("se3_exp", xi)


def se3_log(T: Matrix) -> Matrix:
    """Twist ``xi = [v; w]`` with ``se3_exp(xi) = T``: ``w = log(C)``, ``v = V(w)^-1 r``."""
    return dispatch("se3_log", T)


def se3_inverse(T: Matrix) -> Matrix:
    """``T^-1 = [[C^T, -C^T r], [0, 1]]`` (exact, no matrix inversion): ``T_ab -> T_ba``."""
    if is_symbolic(T) or is_dm(T):
        return dispatch("se3_inverse", T)
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"se3_inverse: expected shape (4, 4) or (N, 4, 4), got {T.shape}")
    check_finite("se3_inverse", [T])
    check_transforms("se3_inverse", T)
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
    if is_symbolic(*Ts) or is_dm(*Ts):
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
    return dispatch("pose_error", T1, T2)


def se3_left_jacobian_inverse(xi: Matrix) -> Matrix:
    """``Jl^-1(xi)`` (6x6): ``log(exp(d) exp(xi)) = xi + Jl^-1(xi) d + O(|d|^2)``."""
    return dispatch("se3_left_jacobian_inverse", xi)


def pose_error_and_left_jacobian_inverse(T1: Matrix, T2: Matrix) -> tuple[Matrix, Matrix]:
    """``(e, Jl^-1(e))`` with ``e = pose_error(T1, T2)``: what a closed-form Jacobian of a pose
    residual needs (``d e = -Jl^-1(e) u`` for ``T1 exp(u)``). Symbolic inputs share the
    rotation angle's sine and cosine between the log and ``Jl^-1`` (no further square root,
    sine or cosine); the numbers equal those of the two functions to rounding."""
    if is_symbolic(T1, T2):
        for T in (T1, T2):
            if T.shape != (4, 4):
                raise InputError(
                    "pose_error_and_left_jacobian_inverse: expected 4x4 inputs, got "
                    f"{T.shape[0]}x{T.shape[1]}"
                )
        return expressions.pose_error_and_left_jacobian_inverse(T1, T2)
    e = pose_error(T1, T2)
    return e, se3_left_jacobian_inverse(e)


def se3_adjoint(T: Matrix) -> Matrix:
    """``Ad(T)`` (6x6) for ``[v; w]`` tangents: ``T @ exp(xi) = exp(Ad(T) xi) @ T``."""
    return dispatch("se3_adjoint", T)


def quat_xyzw_to_rotation(q_xyzw: Matrix) -> Matrix:
    """Rotation matrix of a quaternion stored ``(x, y, z, w)``.

    Numeric quaternions must have a norm within :data:`UNIT_TOLERANCE` of 1 and are normalised;
    a zero or non-unit one raises :class:`~casadi_calib.errors.InputError`."""
    return dispatch("quat_xyzw_to_rotation", q_xyzw)


def rotation_to_quat_xyzw(C: Matrix) -> Matrix:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, with ``w >= 0``."""
    return dispatch("rotation_to_quat_xyzw", C)


def rpy_to_rotation(rpy: Matrix) -> Matrix:
    """``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from ``(roll, pitch, yaw)`` in rad, as in URDF."""
    return dispatch("rpy_to_rotation", rpy)


def rotation_to_rpy(C: Matrix) -> Matrix:
    """``(roll, pitch, yaw)``, ``pitch`` in ``[-pi/2, pi/2]``; inverse of :func:`rpy_to_rotation`.

    Equal to Pinocchio's ``rpy.matrixToRpy`` away from gimbal lock (``|pitch| = pi/2``). Near it,
    where Pinocchio sets roll to 0 and loses up to 1e-3 rad, roll keeps its value from
    ``atan2(C_21, C_22)`` and yaw absorbs the rest, so the round trip stays exact."""
    return dispatch("rotation_to_rpy", C)


def as_transforms(
    T: Any, what: str, count: int | None = None, *, batch: bool = True, rigid: bool = True
) -> np.ndarray:
    """``T`` as a checked float array of transforms, (N, 4, 4) (or (4, 4) with ``batch=False``).

    Raises :class:`~casadi_calib.errors.InputError` naming ``what`` when the shape is wrong,
    ``count`` poses were expected and another number came, or a matrix is not a rigid transform
    (non-finite, bottom row not ``[0, 0, 0, 1]``, rotation not orthonormal; with
    ``rigid=False`` only the shape and finiteness are checked here, for a caller that checks
    the rest itself and calls this again to name what is wrong)."""
    arr = np.asarray(T, dtype=float)
    expected = "(4, 4)" if not batch else f"({count if count is not None else 'N'}, 4, 4)"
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
        check_finite("se3", [arr])
        if rigid:
            check_transforms("se3", arr)
    except InputError as err:
        raise InputError(f"{what}: {str(err).removeprefix('se3: ')}") from err
    return arr


def transform(C: Matrix, r: Matrix) -> Matrix:
    """Homogeneous transform ``[[C, r], [0, 1]]`` from a rotation and a translation (m)."""
    if is_symbolic(C, r) or is_dm(C, r):
        return ca.vertcat(ca.horzcat(C, ca.reshape(r, 3, 1)), ca.DM([[0.0, 0.0, 0.0, 1.0]]))
    C = np.asarray(C, dtype=float)
    r = np.asarray(r, dtype=float).reshape(*C.shape[:-2], 3)
    out = np.zeros((*C.shape[:-2], 4, 4))
    out[..., :3, :3] = C
    out[..., :3, 3] = r
    out[..., 3, 3] = 1.0
    return out

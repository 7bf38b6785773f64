"""The arm chain's noise: the covariance of the pose residual ``log(T_pred^-1 T_wt)`` from the
covariances of the measured tool and base poses, and a planar base's poses from its
coordinates."""

from __future__ import annotations

from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.zero_pose import adjoint
from casadi_calib.errors import InputError


def _covariances(cov: Any, n: int, what: str) -> np.ndarray:
    arr = np.asarray(cov, dtype=float)
    if arr.shape == (6, 6):
        arr = np.broadcast_to(arr, (n, 6, 6))
    if arr.shape != (n, 6, 6) or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite (6, 6) or ({n}, 6, 6); got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def residual_covariance(
    T_wb: Any, T_wt: Any, cov_T_wt: Any, cov_T_wb: Any = None
) -> np.ndarray:
    """Covariance (N, 6, 6) of the arm residual ``log(T_pred^-1 T_wt)`` of each sample from the
    covariances (N, 6, 6) or (6, 6) of the measured tool poses ``T_wt`` and, if given, base
    poses ``T_wb`` (right tangent, [v; w]: m^2, m rad, rad^2): ``S_t + Ad(A^-1) S_b Ad(A^-1)^T``
    with ``A = T_wb^-1 T_wt`` (module docstring; exact to first order at a zero residual)."""
    T_t = lie.as_transforms(T_wt, "T_wt")
    n = len(T_t)
    cov = _covariances(cov_T_wt, n, "cov_T_wt").copy()
    if cov_T_wb is not None:
        T_b = lie.as_transforms(T_wb, "T_wb", n)
        S_b = _covariances(cov_T_wb, n, "cov_T_wb")
        A_inv = np.asarray(lie.se3_inverse(T_t)) @ T_b
        Ad = np.stack([adjoint(a) for a in A_inv])
        cov += Ad @ S_b @ Ad.transpose(0, 2, 1)
    return np.asarray(0.5 * (cov + cov.transpose(0, 2, 1)))


def _planar(q_b: Any) -> np.ndarray:
    q = np.asarray(q_b, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3 or not np.all(np.isfinite(q)):
        raise InputError(f"q_b must be finite (N, 3) planar coordinates x, y, yaw; got {q.shape}")
    return q


def planar_base(q_b: Any) -> np.ndarray:
    """``T_wb`` (N, 4, 4) from planar base coordinates (N, 3): x, y (m), yaw (rad)."""
    q = _planar(q_b)
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    T = np.zeros((len(q), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :2, 3] = q[:, :2]
    return T


def planar_base_columns(q_b: Any, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`planar_base` flattened column-major, (N, 16) (the same numbers): entry ``4 c + r``
    of row i is ``T_wb,i[r, c]``; written into ``out`` (N, 16) when given (rows checked)."""
    q = _planar(q_b)
    if out is None:
        T = np.empty((len(q), 16))
    elif out.shape != (len(q), 16):
        raise InputError(f"q_b has {len(q)} rows for {len(out)} samples")
    else:
        T = out
    # Each column written once, in place (out is usually a strided view of the samples).
    np.cos(q[:, 2], out=T[:, 0])
    np.sin(q[:, 2], out=T[:, 1])
    np.negative(T[:, 1], out=T[:, 4])
    T[:, 5] = T[:, 0]
    T[:, 2:4] = T[:, 6:10] = 0.0
    T[:, 11] = T[:, 14] = 0.0
    T[:, 10] = T[:, 15] = 1.0
    T[:, 12:14] = q[:, :2]
    return T

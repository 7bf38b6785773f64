"""The Vicon zero pose of a model (note sec. 2).

With {v} the frame of the Vicon model and {r} the true robot frame, ``T_wr = T_wv T_vr``.
vicon_bridge publishes ``T_raw Z^-1`` for a zero pose ``Z``; the zero pose that makes the
published frame {r} is

    T_wv^0 = T_vr^-1                                            (note sec. 2)

when ``T_vr`` was calibrated against raw poses. Data are usually recorded with some zero pose
``Z_0`` already active: the recorded frame {v'} is then ``T_wv' = T_raw Z_0^-1`` and the
calibration gives ``T_v'r``. Since ``T_raw Z^-1 = T_wr = T_raw Z_0^-1 T_v'r``,

    Z = T_v'r^-1 Z_0.

Uncertainty: with ``T_vr = T_hat exp(xi)``, ``xi ~ N(0, Sigma)`` (right perturbation, [v; w]),
``Z = Z_hat exp(-Ad(Z_hat^-1) xi)``, so ``Cov(Z) = Ad(Z^-1) Sigma Ad(Z^-1)^T``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint of a transform for twists [v; w]: ``exp(Ad(T) xi) = T exp(xi) T^-1``."""
    C, r = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = C
    Ad[3:, 3:] = C
    Ad[:3, 3:] = lie.so3_hat(r) @ C
    return Ad


def check_transform(T: Any, what: str) -> np.ndarray:
    """``T`` as a checked (4, 4) array; :class:`InputError` naming ``what`` otherwise."""
    return lie.as_transforms(T, what, batch=False)


def check_covariance(cov: Any, n: int, what: str) -> np.ndarray:
    arr = np.asarray(cov, dtype=float)
    if arr.shape != (n, n):
        raise InputError(f"{what} must be a symmetric ({n}, {n}) matrix, got shape {arr.shape}")
    # finite first: NaN is unequal to itself and would be reported as an asymmetric matrix
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite and positive semi-definite")
    if not np.allclose(arr, arr.T, rtol=1e-9, atol=0):
        raise InputError(f"{what} must be symmetric")
    if np.min(np.linalg.eigvalsh(arr)) < -1e-12 * max(1.0, float(np.abs(arr).max())):
        raise InputError(f"{what} must be finite and positive semi-definite")
    return arr


@dataclass(frozen=True)
class ZeroPose:
    """A vicon_bridge zero pose ``T_wv^0`` (4x4) and its covariance (6x6, right perturbation
    ``[v; w]`` in m and rad; zeros when the input had none)."""

    T: np.ndarray
    covariance: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """``zero_pose/position/{x,y,z}`` (m)."""
        return self.T[:3, 3].copy()

    @property
    def orientation_xyzw(self) -> np.ndarray:
        """``zero_pose/orientation/{x,y,z,w}``."""
        return np.asarray(lie.rotation_to_quat_xyzw(self.T[:3, :3]))

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def zero_pose(T_vr: Any, covariance: Any = None, *, active_zero_pose: Any = None) -> ZeroPose:
    """``Z = T_vr^-1 Z_0``: the zero pose that makes vicon_bridge publish {r}.

    ``T_vr`` is the calibrated pose of {r} in the recorded model frame; ``active_zero_pose`` the
    zero pose ``Z_0`` vicon_bridge applied while recording (identity if it published raw poses).
    ``covariance`` (6x6) is that of ``T_vr`` (right perturbation, [v; w])."""
    T = check_transform(T_vr, "T_vr")
    Z0 = (
        np.eye(4)
        if active_zero_pose is None
        else check_transform(active_zero_pose, "active_zero_pose")
    )
    Z = lie.se3_inverse(T) @ Z0
    if covariance is None:
        return ZeroPose(Z, np.zeros((6, 6)))
    Sigma = check_covariance(covariance, 6, "covariance of T_vr")
    Ad = adjoint(lie.se3_inverse(Z))
    return ZeroPose(Z, Ad @ Sigma @ Ad.T)


def recorded_to_raw(T_wv_recorded: Any, active_zero_pose: Any) -> np.ndarray:
    """Raw Vicon poses ``T_raw = T_recorded Z_0`` from poses recorded under zero pose ``Z_0``
    ((4, 4) or (N, 4, 4))."""
    T = np.asarray(T_wv_recorded, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"recorded poses must be (4, 4) or (N, 4, 4), got {T.shape}")
    return np.asarray(T @ check_transform(active_zero_pose, "active_zero_pose"))


def apply_zero_pose(T_raw: Any, zero: ZeroPose | Any) -> np.ndarray:
    """What vicon_bridge publishes under a zero pose: ``T_raw Z^-1`` ((4, 4) or (N, 4, 4)).

    E.g. the base poses ``T_wb`` for the arm calibration from raw Vicon poses of the base."""
    T = np.asarray(T_raw, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"raw poses must be (4, 4) or (N, 4, 4), got {T.shape}")
    Z = zero.T if isinstance(zero, ZeroPose) else check_transform(zero, "zero pose")
    return np.asarray(T @ lie.se3_inverse(Z))


def rezeroed_covariance(
    cov_recorded: Any, zero: ZeroPose | Any, active_zero_pose: Any = None
) -> np.ndarray:
    """Covariance (N, 6, 6) of the poses ``T_recorded Z_0 Z^-1`` (:func:`recorded_to_raw` then
    :func:`apply_zero_pose`) from that of ``T_recorded`` (N, 6, 6) or (6, 6), both in the right
    tangent of the pose: ``T exp(xi) M = T M exp(Ad(M^-1) xi)`` with ``M = Z_0 Z^-1``. The zero
    pose's own uncertainty is common to every pose and is not added."""
    cov = np.asarray(cov_recorded, dtype=float)
    if cov.shape[-2:] != (6, 6):
        raise InputError(f"covariances must be (6, 6) or (N, 6, 6), got {cov.shape}")
    Z0 = np.eye(4) if active_zero_pose is None else check_transform(active_zero_pose, "Z_0")
    Z = zero.T if isinstance(zero, ZeroPose) else check_transform(zero, "zero pose")
    Ad = adjoint(Z @ lie.se3_inverse(Z0))
    return np.asarray(Ad @ cov @ Ad.T)

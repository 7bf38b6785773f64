"""The base's forward direction (note sec. 3.2).

It takes measured Vicon poses ``T_wv,i`` of the base's model {v} along straight drives.
Eq. (3): each drive k is a straight line whose heading ``psi_k`` the base keeps; the note's
angles ``dtheta_i = atan2(p_y,i, p_x,i)``, ``p_i = C_wv,0^T (r_i - r_0)``, averaged on
the circle give the start. The engine then fits every drive's line at once:

    e_i = [ n(phi_k) . r_w,i^vw - o_k ;  wrap(psi_i - psi_k) ]      (m, rad),

``phi_k = psi_k + theta_vb + alpha_k`` the direction of motion in {w}, ``n(phi) = (-sin phi,
cos phi)``, ``o_k`` the line's offset, ``psi_i`` the measured yaw, ``alpha_k`` the commanded
direction in the body frame (0: forward). With ``frame="world"`` the controller rotates a
world-frame command ``alpha_k`` by the measured yaw, so the base moves along
``phi_k = alpha_k + theta_vb`` whatever its heading, and only the first row is used.
Then ``C_bv = C_z(-theta_vb)``. The rows are whitened by ``sigma_p``, ``sigma_r``, or, given each
pose's covariance ``S_i``, by ``J_i S_i J_i^T`` with ``J_i`` the rows' derivative with respect to
the pose's right perturbation [v; w] (at the start's directions ``phi_k``).

The solve goes through the engine's fit-quality gate (``gate=``, see
:func:`casadi_calib.engine.solve.solve`); a base that does not rotate (yaw span below
:data:`ROTATION_SIGMAS` sigma) or does not drive (a drive below :data:`DRIVE_SIGMAS` sigma of
the position noise) is a :class:`~casadi_calib.errors.DataError`, not a solution.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.planar import (
    DRIVE_SIGMAS,
    SIGMA_POSITION,
    SIGMA_ROTATION,
    checked_poses,
    pose_covariances,
    wrap,
    yaw_of,
)
from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import (
    DataError,
    InputError,
)


@dataclass(frozen=True)
class BaseYaw:
    """Yaw offset ``theta_vb`` (rad, the base's forward direction in {v}) and its ``std``;
    ``C_bv = C_z(-theta_vb)``. ``theta_note`` is the note's eq. (3) (circular mean of the
    per-sample angles); ``drive_angles`` those angles per drive."""

    result: Result
    theta_vb: float
    std: float
    theta_note: float
    drive_angles: tuple[np.ndarray, ...]

    @property
    def C_bv(self) -> np.ndarray:
        return np.asarray(lie.rpy_to_rotation(np.array([0.0, 0.0, -self.theta_vb])))

    @property
    def C_vb(self) -> np.ndarray:
        return self.C_bv.T


def _one_hot(k: int, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[k] = 1.0
    return out


@lru_cache(maxsize=16)
def _yaw_problem(
    drives: int, frame: str, sigma_position: float, sigma_rotation: float, loss: Loss
) -> Problem:
    body = frame == "body"

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        onehot = d[4 : 4 + drives]
        alpha = d[3]
        phi = v["theta"][0] + alpha
        if body:
            heading = ca.dot(onehot, v["heading"])
            phi = phi + heading
        perpendicular = -ca.sin(phi) * d[0] + ca.cos(phi) * d[1] - ca.dot(onehot, v["offset"])
        if not body:
            return perpendicular
        dpsi = d[2] - heading
        return ca.vertcat(perpendicular, ca.atan2(ca.sin(dpsi), ca.cos(dpsi)))

    labels = tuple(f"drive{k}" for k in range(drives))
    blocks = [VectorBlock("theta", [0.0], names=("theta_vb",), units=("rad",))]
    if body:
        blocks.append(
            VectorBlock("heading", np.zeros(drives), names=labels, units=("rad",) * drives)
        )
    blocks.append(VectorBlock("offset", np.zeros(drives), names=labels, units=("m",) * drives))
    size = 2 if body else 1
    sigma = [sigma_position, sigma_rotation][:size]
    components = ("perpendicular", "yaw")[:size]
    term = Residual(
        "drive",
        tuple(b.name for b in blocks),
        4 + drives,
        size,
        residual,
        Noise(sigma=sigma),
        loss,
        components,
    )
    return Problem(blocks, [term])


def _drive_covariance(
    T: np.ndarray, S: np.ndarray, phi: float, frame: Literal["body", "world"]
) -> np.ndarray:
    """Covariance (N, m, m) of a drive's residual rows from its poses' covariances ``S``
    (N, 6, 6): the perpendicular ``n(phi) . r`` moves by ``n(phi) . (C v)_xy`` and the yaw
    ``atan2(C_10, C_00)`` by its derivative along ``C [w]x`` (right perturbation [v; w])."""
    C = T[:, :3, :3]
    n_phi = np.array([-np.sin(phi), np.cos(phi), 0.0])
    J = np.zeros((len(T), 2, 6))
    J[:, 0, :3] = n_phi @ C
    for j in range(3):
        dC = C @ lie.so3_hat(np.eye(3)[j])
        J[:, 1, 3 + j] = (C[:, 0, 0] * dC[:, 1, 0] - C[:, 1, 0] * dC[:, 0, 0]) / (
            C[:, 0, 0] ** 2 + C[:, 1, 0] ** 2
        )
    m = 2 if frame == "body" else 1
    J = J[:, :m]
    return np.asarray(J @ S @ J.transpose(0, 2, 1))


def drive_angles(T_wv: np.ndarray, alpha: float, frame: Literal["body", "world"]) -> np.ndarray:
    """The note's ``dtheta_i`` (i >= 1) of one drive, less the commanded direction ``alpha``.

    Body frame: ``p_i = C_wv,0^T (r_i - r_0)``; world frame: ``p_i = C_z(-alpha) (r_i - r_0)``.
    """
    dr = T_wv[1:, :3, 3] - T_wv[0, :3, 3]
    if frame == "body":
        p = dr @ T_wv[0, :3, :3]
        return np.asarray(wrap(np.arctan2(p[:, 1], p[:, 0]) - alpha))
    return np.asarray(wrap(np.arctan2(dr[:, 1], dr[:, 0]) - alpha))


def circular_mean(angles: np.ndarray) -> float:
    return float(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))))


def calibrate_base_yaw(
    drives: Sequence[Any] | np.ndarray,
    *,
    frame: Literal["body", "world"] = "body",
    command_direction: float | Sequence[float] = 0.0,
    sigma_position: float = SIGMA_POSITION,
    sigma_rotation: float = SIGMA_ROTATION,
    loss: Loss | None = None,
    gate: Gate = "two-sided",
    covariances: Sequence[Any] | None = None,
) -> BaseYaw:
    """Yaw offset ``theta_vb`` from one or more straight drives (module docstring).

    ``drives``: per drive an (N_k, 4, 4) array of poses ``T_wv``, N_k >= 2, in the order driven.
    ``frame``: the frame of the drive command, ``"body"`` (the note) or ``"world"``;
    ``command_direction``: commanded direction of motion (rad) in that frame, one for all drives
    or one per drive (0 = along x). ``covariances``: per drive the (N_k, 6, 6) covariances of its
    poses (right tangent, m^2, m rad, rad^2: a static window's mean, a single message while
    moving; e.g. :func:`~casadi_calib.io.samples.drive_covariances`), used instead of the
    sigmas when given."""
    if frame not in ("body", "world"):
        raise InputError(f"frame must be 'body' or 'world', got {frame!r}")
    if isinstance(drives, np.ndarray) and drives.ndim == 3:
        drives = [drives]
    poses = [checked_poses(T, f"drive {k}", 2) for k, T in enumerate(drives)]
    if not poses:
        raise DataError("calibrate_base_yaw needs at least one drive")
    K = len(poses)
    alphas = (
        np.broadcast_to(np.asarray(command_direction, dtype=float), (K,))
        if np.ndim(command_direction) == 0
        else np.asarray(command_direction, dtype=float)
    )
    if alphas.shape != (K,) or not np.all(np.isfinite(alphas)):
        raise InputError(f"command_direction must be one angle or {K}, got {command_direction}")
    for k, T in enumerate(poses):
        length = float(np.linalg.norm(T[-1, :2, 3] - T[0, :2, 3]))
        if length < DRIVE_SIGMAS * sigma_position:
            raise DataError(
                f"drive {k} moves only {1e3 * length:.2f} mm (< {DRIVE_SIGMAS:g} sigma of the "
                f"position noise, {1e3 * DRIVE_SIGMAS * sigma_position:.1f} mm): the base does not "
                "drive there, too short to give a direction; record straight drives"
            )
    angles = tuple(drive_angles(T, float(a), frame) for T, a in zip(poses, alphas, strict=True))
    theta0 = circular_mean(np.concatenate(angles))
    headings = np.array([circular_mean(yaw_of(T)) for T in poses])
    phis = theta0 + alphas + (headings if frame == "body" else 0.0)
    offsets = np.array(
        [
            np.mean(-np.sin(p) * T[:, 0, 3] + np.cos(p) * T[:, 1, 3])
            for p, T in zip(phis, poses, strict=True)
        ]
    )
    data = np.vstack(
        [
            np.column_stack(
                [
                    T[:, 0, 3],
                    T[:, 1, 3],
                    yaw_of(T),
                    np.full(len(T), a),
                    np.tile(_one_hot(k, K), (len(T), 1)),
                ]
            )
            for k, (T, a) in enumerate(zip(poses, alphas, strict=True))
        ]
    )
    problem = _yaw_problem(K, frame, float(sigma_position), float(sigma_rotation), loss or Loss())
    nominal: dict[str, Any] = {"theta": [theta0], "offset": offsets}
    if frame == "body":
        nominal["heading"] = headings
    observed: Any = data
    if covariances is not None:
        if len(covariances) != K:
            raise InputError(f"covariances: {len(covariances)} arrays for {K} drives")
        cov = np.concatenate(
            [
                _drive_covariance(T, pose_covariances(S, len(T), f"covariances[{k}]"), p, frame)
                for k, (T, S, p) in enumerate(zip(poses, covariances, phis, strict=True))
            ]
        )
        observed = Observations(data, covariance=np.ascontiguousarray(cov))
    result = problem.solve({"drive": observed}, nominal=nominal, gate=gate)
    theta = float(wrap(result["theta"].value[0]))
    return BaseYaw(result, theta, float(result["theta"].std[0]), theta0, angles)

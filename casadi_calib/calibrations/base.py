"""The mobile base: centre of rotation (note sec. 3.1) and forward direction (sec. 3.2).

Both take measured Vicon poses ``T_wv,i`` (N, 4, 4) of the base's model {v} (recorded under
whatever zero pose was active; use the same one for both and pass it to
:func:`base_zero_pose`). Angles are in rad, positions in m.

Centre of rotation, eq. (2). The note's linear least squares
``min |C_wv,i r_v^bv + r_w,i^vw - C_wv,0 r_v^bv - r_w,0^vw|^2`` gives the start; the engine
then solves the same model with the centre ``r_w^bw`` as an explicit unknown, so that sample 0
is not privileged and each sample's residual is independent:

    e_i = C_wv,i r_v^bv + r_w,i^vw - r_w^bw      (m; x, y only when planar),

with covariance ``sigma_p^2 I + sigma_r^2 C_i [r]x [r]x^T C_i^T`` (position noise and the
orientation noise seen at the lever ``r_v^bv``), or, given each pose's covariance ``S_i`` (of a
window's mean; right tangent [v; w]), ``J_i S_i J_i^T`` with ``J_i = [C_i, -C_i [r]x]``.

Yaw, eq. (3). Each drive k is a straight line whose heading ``psi_k`` the base keeps; the
note's angles ``dtheta_i = atan2(p_y,i, p_x,i)``, ``p_i = C_wv,0^T (r_i - r_0)``, averaged on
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

Both solves go through the engine's fit-quality gate (``gate=``, see
:func:`casadi_calib.engine.solve.solve`); a base that does not rotate (yaw span below
:data:`ROTATION_SIGMAS` sigma) or does not drive (a drive below :data:`DRIVE_SIGMAS` sigma of
the position noise) is a :class:`~casadi_calib.errors.DataError`, not a solution.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.zero_pose import ZeroPose, zero_pose
from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import (
    DataError,
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
)

SIGMA_POSITION = 5e-4
SIGMA_ROTATION = 1e-3
MIN_YAW_SPAN = np.radians(20.0)
"""Below this span of yaw angles the centre of rotation is poorly determined (its error grows
as 1 / span) and a warning is issued."""
ROTATION_SIGMAS = 10.0
"""The base "does not rotate" (an error) when the span of its yaws is below this many standard
deviations of a yaw difference, ``sqrt(2) sigma_rotation``: the centre would be noise over
nothing."""
DRIVE_SIGMAS = 20.0
"""A drive shorter than this many position-noise sigmas gives no direction: an error."""


def _poses(T: Any, what: str, minimum: int) -> np.ndarray:
    arr = lie.as_transforms(T, what)
    if arr.shape[0] < minimum:
        raise DataError(f"{what}: needs at least {minimum} poses, got {arr.shape[0]}")
    return arr


def yaw_of(T: np.ndarray) -> np.ndarray:
    """Yaw (rad) of poses or rotations, ``atan2(C_10, C_00)``."""
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def wrap(angle: Any) -> Any:
    """Angle wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle), 2 * np.pi)


def yaw_span(yaws: np.ndarray) -> float:
    """The smallest arc (rad) that holds all the angles."""
    a = np.sort(np.mod(yaws, 2 * np.pi))
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    return float(2 * np.pi - gaps.max())


def _flat(T: np.ndarray) -> np.ndarray:
    return T.transpose(0, 2, 1).reshape(len(T), 16)


def _pose_covariances(cov: Any, n: int, what: str = "covariance") -> np.ndarray:
    """(N, 6, 6) covariances of poses from (N, 6, 6) or one (6, 6)."""
    arr = np.asarray(cov, dtype=float)
    if arr.shape == (6, 6):
        arr = np.broadcast_to(arr, (n, 6, 6))
    if arr.shape != (n, 6, 6) or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite (6, 6) or ({n}, 6, 6); got shape {arr.shape}")
    return arr


def _identifiability(message: str, strict: bool) -> None:
    if strict:
        raise IdentifiabilityError(message)
    warnings.warn(message, IdentifiabilityWarning, stacklevel=3)


@dataclass(frozen=True)
class BaseCentre:
    """Centre of rotation: ``r_v_bv`` (3,), the centre {b} in the model frame {v}, and
    ``covariance`` (3, 3); ``r_w_bw`` the centre in {w}. ``r_v_bv_note`` is the note's eq. (2)
    solution. ``determined`` is False when the yaw span was below the threshold."""

    result: Result
    r_v_bv: np.ndarray
    covariance: np.ndarray
    r_w_bw: np.ndarray
    r_v_bv_note: np.ndarray
    yaw_span: float
    determined: bool

    def r_b_vb(self, C_bv: np.ndarray) -> np.ndarray:
        """``r_b^vb = -C_bv r_v^bv``: the translation of the zero pose (the note's warning)."""
        return np.asarray(-C_bv @ self.r_v_bv)


LEVER_SIGMAS = 10.0
"""A direction of r_v^bv counts as determined when the orientations turn it by this many
orientation-noise sigmas (RMS about their mean)."""


def _weakest_lever(C: np.ndarray) -> tuple[np.ndarray, float]:
    """Direction ``a`` of ``r_v^bv`` that the orientations move least, and the RMS of
    ``|(C_i - mean C) a|`` (rad): only a change of orientation that moves ``C_i a`` can
    separate ``r_v^bv`` from the centre ``r_w^bw`` along ``a``. Noise-free reasoning on the
    measured orientations; the engine's rank test would see their noise as information."""
    D = (C - C.mean(axis=0)).reshape(-1, 3)
    lam, V = np.linalg.eigh(D.T @ D / len(C))
    return V[:, 0], float(np.sqrt(max(lam[0], 0.0)))


def centre_note(T_wv: np.ndarray, planar: bool = True) -> np.ndarray:
    """The note's eq. (2) by linear least squares (x, y only when planar, z then 0)."""
    A = (T_wv[1:, :3, :3] - T_wv[0, :3, :3]).reshape(-1, 3)
    b = (T_wv[0, :3, 3] - T_wv[1:, :3, 3]).reshape(-1)
    if planar:
        rows = np.tile([True, True, False], len(T_wv) - 1)
        x = np.linalg.lstsq(A[rows][:, :2], b[rows], rcond=None)[0]
        return np.r_[x, 0.0]
    return np.asarray(np.linalg.lstsq(A, b, rcond=None)[0])


@lru_cache(maxsize=8)
def _centre_problem(planar: bool, height: float, loss: Loss) -> Problem:
    m = 2 if planar else 3

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        T = ca.reshape(d, 4, 4)
        e = ca.mtimes(T[0:3, 0:3], v["r_v_bv"]) + T[0:3, 3]
        return e[0:m] - v["r_w_bw"]

    names = ("x", "y", "z")
    term = Residual(
        "centre",
        ("r_v_bv", "r_w_bw"),
        16,
        m,
        residual,
        Noise(sigma=[SIGMA_POSITION] * m),
        loss,
        names[:m],
    )
    blocks = [
        VectorBlock(
            "r_v_bv",
            [0.0, 0.0, height],
            names=names,
            units=("m",) * 3,
            fixed=("z",) if planar else (),
        ),
        VectorBlock("r_w_bw", np.zeros(m), names=names[:m], units=("m",) * m),
    ]
    return Problem(blocks, [term])


def calibrate_base_centre(
    T_wv: Any,
    *,
    planar: bool = True,
    height: float = 0.0,
    sigma_position: float = SIGMA_POSITION,
    sigma_rotation: float = SIGMA_ROTATION,
    min_yaw_span: float = MIN_YAW_SPAN,
    loss: Loss | None = None,
    strict: bool = False,
    gate: Gate = "two-sided",
    covariance: Any = None,
) -> BaseCentre:
    """Centre of rotation ``r_v^bv`` from poses at (>= 3) yaw angles (module docstring).

    ``planar``: estimate x, y with ``z = height`` (a rotation about the vertical cannot
    determine z); otherwise all three, and the engine's identifiability report names what the
    rotations leave undetermined. Warns (raises with ``strict``) when the yaws span less than
    ``min_yaw_span`` rad. ``covariance``: (N, 6, 6) or (6, 6) covariance of each pose (right
    tangent, m^2, m rad, rad^2; e.g. ``BaseRotationSamples.cov_T_wv``), used instead of the
    sigmas when given."""
    T = _poses(T_wv, "T_wv", 3)
    for name, s in (("sigma_position", sigma_position), ("sigma_rotation", sigma_rotation)):
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"{name} must be > 0, got {s}")
    span = yaw_span(yaw_of(T))
    span_sigma = float(np.sqrt(2.0) * sigma_rotation)
    if span < ROTATION_SIGMAS * span_sigma:
        raise DataError(
            f"the base does not rotate: its yaws span {np.degrees(span):.3f} deg, less than "
            f"{ROTATION_SIGMAS:g} sigma of a yaw difference ({np.degrees(span_sigma):.3f} deg): "
            "the centre of rotation cannot be computed; record the base turned to several yaws "
            "(at least 20 deg apart), or check that the base topic is the base's model"
        )
    determined = bool(span >= min_yaw_span)
    if not determined:
        _identifiability(
            f"the base yaws span only {np.degrees(span):.1f} deg (< "
            f"{np.degrees(min_yaw_span):.0f} deg): the centre of rotation is poorly determined; "
            "rotate the base further",
            strict,
        )
    if not planar:
        axis, rms_angle = _weakest_lever(T[:, :3, :3])
        if rms_angle < LEVER_SIGMAS * sigma_rotation:
            determined = False
            _identifiability(
                "the rotations are all about one axis: r_v_bv along "
                f"({axis[0]:+.3f}, {axis[1]:+.3f}, {axis[2]:+.3f}) in {{v}} (r_v_bv.z for a level "
                f"model) is not determined (RMS tilt about it {rms_angle:.1e} rad); use "
                "planar=True with a known height",
                strict,
            )
    start = centre_note(T, planar)
    if planar:
        start[2] = height
    m = 2 if planar else 3
    lever = lie.so3_hat(start)
    C = T[:, :3, :3]
    if covariance is None:
        cov = sigma_position**2 * np.eye(3) + sigma_rotation**2 * C @ lever @ lever.T @ (
            C.transpose(0, 2, 1)
        )
    else:
        J = np.concatenate([C, -C @ lever], axis=2)
        S = _pose_covariances(covariance, len(T))
        cov = J @ S @ J.transpose(0, 2, 1)
    centre_w = np.mean(C @ start + T[:, :3, 3], axis=0)[:m]
    problem = _centre_problem(planar, float(height), loss or Loss())
    result = problem.solve(
        {"centre": Observations(_flat(T), covariance=np.ascontiguousarray(cov[:, :m, :m]))},
        nominal={"r_v_bv": start, "r_w_bw": centre_w},
        gate=gate,
    )
    est = result["r_v_bv"]
    r = np.asarray(est.value).ravel()
    return BaseCentre(
        result,
        r,
        est.covariance,
        np.asarray(result["r_w_bw"].value).ravel(),
        start,
        span,
        determined,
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
    poses = [_poses(T, f"drive {k}", 2) for k, T in enumerate(drives)]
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
                _drive_covariance(T, _pose_covariances(S, len(T), f"covariances[{k}]"), p, frame)
                for k, (T, S, p) in enumerate(zip(poses, covariances, phis, strict=True))
            ]
        )
        observed = Observations(data, covariance=np.ascontiguousarray(cov))
    result = problem.solve({"drive": observed}, nominal=nominal, gate=gate)
    theta = float(wrap(result["theta"].value[0]))
    return BaseYaw(result, theta, float(result["theta"].std[0]), theta0, angles)


def base_zero_pose(centre: BaseCentre, yaw: BaseYaw, *, active_zero_pose: Any = None) -> ZeroPose:
    """The base's zero pose, orientation and position together: ``T_vb = [C_z(theta_vb),
    r_v^bv]`` and ``Z = T_vb^-1 Z_0`` (so the translation is ``r_b^vb = -C_bv r_v^bv`` when
    ``Z_0 = I``), with the centre's and the yaw's covariances (independent) propagated.
    Both calibrations must come from poses recorded under the same ``active_zero_pose``."""
    T_vb = lie.transform(yaw.C_vb, centre.r_v_bv)
    cov = np.zeros((6, 6))
    # T_vb exp(xi): a translation error dr in {v} is xi_v = C_bv dr; a yaw error is xi_w,z.
    C_bv = yaw.C_bv
    cov_r = np.where(np.isfinite(centre.covariance), centre.covariance, 0.0)
    cov[:3, :3] = C_bv @ cov_r @ C_bv.T
    cov[5, 5] = yaw.std**2
    return zero_pose(T_vb, cov, active_zero_pose=active_zero_pose)

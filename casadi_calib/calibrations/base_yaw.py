"""The base's forward direction (note sec. 3.2).

It takes measured Vicon poses ``T_wv,i`` of the base's model {v} along straight drives.
Eq. (3): each drive k is a straight line whose heading ``psi_k`` the base keeps; the note's
angles ``dtheta_i = atan2(p_y,i, p_x,i)``, ``p_i = C_wv,0^T (r_i - r_0)``, averaged on
the circle give the start. The engine then fits every drive's line at once:

    e_i = [ n(phi_l) . r_w,i^vw - o_l ;  wrap(psi_i - psi_r) ]      (m, rad),

``phi_l = psi_r + theta_vb + alpha_l`` the direction of motion of line l in {w}, ``n(phi) =
(-sin phi, cos phi)``, ``o_l`` the line's offset, ``psi_i`` the measured yaw, ``psi_r`` the
heading of the run the line belongs to, ``alpha_l`` the commanded direction in the body frame
(0: forward). With ``frame="world"`` the controller rotates a world-frame command ``alpha_k``
by the measured yaw, so the base moves along ``phi_l = alpha_l + theta_vb`` whatever its
heading, and only the first row is used.

A stop between two drives (the same static window's mean pose at the end of one drive and the
start of the next) is ONE sample of both: counted once, its noise is common to both lines.
Drives joined through stops form a *run* of one heading ``psi_r`` (the base does not turn while
it stands, and each drive keeps its heading), and two drives of a run that meet at a stop with
parallel commands (``alpha_a = alpha_b`` mod pi) are one *line* (the stop lies on both): the
stop is then one pose of that line. Where lines of different directions meet, the stop gives
the rows ``[n(phi_a) . r - o_a ; n(phi_b) . r - o_b ; wrap(psi - psi_r)]`` with their joint
covariance. (Two copies of the stop weighted as independent samples would count its noise
twice: the reported sigma too large, and the fit's chi2 not chi-square at its dof.)

Then ``C_bv = C_z(-theta_vb)``. The rows are whitened by ``sigma_p``, ``sigma_r``, or, given
each pose's covariance ``S_i``, by ``J_i S_i J_i^T`` with ``J_i`` the rows' derivative with
respect to the pose's right perturbation [v; w] (at the start's directions ``phi_l``).

The solve goes through the engine's fit-quality gate (``gate=``, see
:func:`casadi_calib.engine.solve.solve`); a base that does not rotate (yaw span below
:data:`ROTATION_SIGMAS` sigma) or does not drive (a drive below :data:`DRIVE_SIGMAS` sigma of
the position noise) is a :class:`~casadi_calib.errors.DataError`, not a solution.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.planar import (
    DRIVE_SIGMAS,
    SIGMA_POSITION,
    SIGMA_ROTATION,
    EngineFit,
    checked_poses,
    pose_covariances,
    wrap,
    yaw_of,
)
from casadi_calib.engine.native.switch import Backend, resolve_backend
from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import (
    DataError,
    InputError,
)

NUISANCE_BLOCKS = ("heading", "offset")
"""The blocks estimated only to fit the drives, not results: each run's heading (rad) and
each line's lateral offset (m)."""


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
    fit: EngineFit | None = None
    """The engine problem, weighted samples and nominal values solved (None: not solved here)."""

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
    lines: int, runs: int, junctions: bool, frame: str, sigma_position: float,
    sigma_rotation: float, loss: Loss, backend: Backend,
) -> Problem:
    """Rows of a pose on line ``l`` of run ``r`` (data ``[x, y, psi, alpha_l, onehot_l,
    onehot_r]``) and, with ``junctions``, of a stop where two lines meet (data ``[x, y, psi,
    alpha_a, alpha_b, onehot_a, onehot_b, onehot_r]``: both perpendiculars, then the yaw);
    kept by its arguments and the backend the environment chose (``resolve_backend``)."""
    body = frame == "body"

    def perpendicular(v: Mapping[str, Any], x: Any, y: Any, alpha: Any, line: Any,
                      run: Any) -> Any:
        phi = v["theta"][0] + alpha
        if body:
            phi = phi + ca.dot(run, v["heading"])
        return -ca.sin(phi) * x + ca.cos(phi) * y - ca.dot(line, v["offset"])

    def yaw(v: Mapping[str, Any], psi: Any, run: Any) -> Any:
        dpsi = psi - ca.dot(run, v["heading"])
        return ca.atan2(ca.sin(dpsi), ca.cos(dpsi))

    def on_line(v: Mapping[str, Any], d: Any) -> Any:
        line, run = d[4 : 4 + lines], d[4 + lines : 4 + lines + runs]
        e = perpendicular(v, d[0], d[1], d[3], line, run)
        return ca.vertcat(e, yaw(v, d[2], run)) if body else e

    def at_junction(v: Mapping[str, Any], d: Any) -> Any:
        a, b = d[5 : 5 + lines], d[5 + lines : 5 + 2 * lines]
        run = d[5 + 2 * lines : 5 + 2 * lines + runs]
        e = ca.vertcat(perpendicular(v, d[0], d[1], d[3], a, run),
                       perpendicular(v, d[0], d[1], d[4], b, run))
        return ca.vertcat(e, yaw(v, d[2], run)) if body else e

    heading, offset = NUISANCE_BLOCKS
    blocks = [VectorBlock("theta", [0.0], names=("theta_vb",), units=("rad",))]
    if body:
        blocks.append(VectorBlock(heading, np.zeros(runs), names=_labels("run", runs),
                                  units=("rad",) * runs))
    blocks.append(VectorBlock(offset, np.zeros(lines), names=_labels("line", lines),
                              units=("m",) * lines))
    names = tuple(b.name for b in blocks)
    size = 2 if body else 1
    terms = [Residual("drive", names, 4 + lines + runs, size, on_line,
                      Noise(sigma=[sigma_position, sigma_rotation][:size]), loss,
                      ("perpendicular", "yaw")[:size])]
    if junctions:
        terms.append(Residual(
            "stop", names, 5 + 2 * lines + runs, size + 1, at_junction,
            Noise(sigma=[sigma_position, sigma_position, sigma_rotation][: size + 1]), loss,
            ("perpendicular_before", "perpendicular_after", "yaw")[: size + 1]))
    return Problem(blocks, terms, backend=backend)


def _labels(what: str, n: int) -> tuple[str, ...]:
    return tuple(f"{what}{k}" for k in range(n))


def _rows_jacobian(T: np.ndarray, phis: Sequence[float], yaw: bool) -> np.ndarray:
    """Derivative (N, m, 6) of the rows ``n(phi_j) . r`` (one per ``phis``) and, with ``yaw``,
    ``atan2(C_10, C_00)`` with respect to each pose's right perturbation [v; w]: the
    perpendicular moves by ``n(phi) . (C v)_xy``, the yaw along ``C [w]x``."""
    C = T[:, :3, :3]
    J = np.zeros((len(T), len(phis) + int(yaw), 6))
    for j, phi in enumerate(phis):
        J[:, j, :3] = np.array([-np.sin(phi), np.cos(phi), 0.0]) @ C
    if yaw:
        for j in range(3):
            dC = C @ lie.so3_hat(np.eye(3)[j])
            J[:, -1, 3 + j] = (C[:, 0, 0] * dC[:, 1, 0] - C[:, 1, 0] * dC[:, 0, 0]) / (
                C[:, 0, 0] ** 2 + C[:, 1, 0] ** 2
            )
    return J


def _drive_covariance(
    T: np.ndarray, S: np.ndarray, phi: float, frame: Literal["body", "world"]
) -> np.ndarray:
    """Covariance (N, m, m) of a drive's residual rows (perpendicular, and yaw in the body
    frame) from its poses' covariances ``S`` (N, 6, 6): ``J S J^T``, ``J`` from
    :func:`_rows_jacobian`."""
    J = _rows_jacobian(T, [phi], frame == "body")
    return np.asarray(J @ S @ J.transpose(0, 2, 1))


class _Union:
    """Union-find over ``n`` items."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def join(self, i: int, j: int) -> None:
        self.parent[self.find(i)] = self.find(j)

    def labels(self) -> np.ndarray:
        roots = [self.find(i) for i in range(len(self.parent))]
        order = {r: k for k, r in enumerate(dict.fromkeys(roots))}
        return np.array([order[r] for r in roots], dtype=int)


@dataclass(frozen=True)
class _Layout:
    """Which drives share a stop. ``stops``: per shared stop, its pose and the (drive, index)
    of each occurrence; ``run`` (K,): drives joined through shared stops (one heading: the
    base does not turn while it stands); ``line`` (K,): drives joined through a shared stop
    with parallel commanded directions (one straight line: it stands on both)."""

    stops: tuple[tuple[np.ndarray, tuple[tuple[int, int], ...]], ...]
    run: np.ndarray
    line: np.ndarray


PARALLEL = 1e-9
"""``|sin(alpha_a - alpha_b)|`` below which two drives through one stop are one line."""


def _layout(poses: Sequence[np.ndarray], alphas: np.ndarray) -> _Layout:
    """Shared stops: an end pose of one drive equal to an end pose of another (the mean of
    the static window between two legs, which :func:`~casadi_calib.io.drives.base_drive_samples`
    puts at the end of the one and the start of the next)."""
    ends = [(k, i) for k, T in enumerate(poses) for i in sorted({0, len(T) - 1})]
    groups: list[list[tuple[int, int]]] = []
    for k, i in ends:
        for group in groups:
            k0, i0 = group[0]
            if k0 != k and np.array_equal(poses[k0][i0], poses[k][i]):
                group.append((k, i))
                break
        else:
            groups.append([(k, i)])
    shared = [g for g in groups if len(g) > 1]
    runs, lines = _Union(len(poses)), _Union(len(poses))
    for group in shared:
        for (a, _), (b, _) in pairwise(group):
            runs.join(a, b)
            if abs(np.sin(alphas[a] - alphas[b])) < PARALLEL:
                lines.join(a, b)
    stops = tuple((poses[g[0][0]][g[0][1]], tuple(g)) for g in shared)
    return _Layout(stops, runs.labels(), lines.labels())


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
    noise_dof: float = math.inf,
) -> BaseYaw:
    """Yaw offset ``theta_vb`` from one or more straight drives (module docstring).

    ``drives``: per drive an (N_k, 4, 4) array of poses ``T_wv``, N_k >= 2, in the order driven.
    ``frame``: the frame of the drive command, ``"body"`` (the note) or ``"world"``;
    ``command_direction``: commanded direction of motion (rad) in that frame, one for all drives
    or one per drive (0 = along x). ``covariances``: per drive the (N_k, 6, 6) covariances of its
    poses (right tangent, m^2, m rad, rad^2: a static window's mean, a single message while
    moving; e.g. :func:`~casadi_calib.io.samples.drive_covariances`), used instead of the
    sigmas when given; ``noise_dof``: the degrees of freedom they were estimated with (one
    estimate: :attr:`~casadi_calib.io.noise.NoiseEstimate.dof`), for the fit-quality gate's
    range (``inf``: known exactly)."""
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
    layout = _layout(poses, alphas)
    body = frame == "body"
    L, R = int(layout.line.max()) + 1, int(layout.run.max()) + 1
    line_alpha = np.array([alphas[int(np.flatnonzero(layout.line == j)[0])] for j in range(L)])
    line_run = np.array([layout.run[int(np.flatnonzero(layout.line == j)[0])] for j in range(L)])
    headings = np.array([
        circular_mean(np.concatenate([yaw_of(T) for T, r in zip(poses, layout.run, strict=True)
                                      if r == run]))
        for run in range(R)
    ])
    phis = theta0 + line_alpha + (headings[line_run] if body else 0.0)
    offsets = np.array([
        np.mean(np.concatenate([-np.sin(phis[j]) * T[:, 0, 3] + np.cos(phis[j]) * T[:, 1, 3]
                                for T, ll in zip(poses, layout.line, strict=True) if ll == j]))
        for j in range(L)
    ])
    if covariances is not None and len(covariances) != K:
        raise InputError(f"covariances: {len(covariances)} arrays for {K} drives")
    S = (
        [pose_covariances(c, len(T), f"covariances[{k}]")
         for k, (T, c) in enumerate(zip(poses, covariances, strict=True))]
        if covariances is not None
        else [np.broadcast_to(np.diag([sigma_position**2] * 3 + [sigma_rotation**2] * 3),
                              (len(T), 6, 6)) for T in poses]
    )
    shared = {occurrence for _, occurrences in layout.stops for occurrence in occurrences}
    rows: list[np.ndarray] = []
    cov: list[np.ndarray] = []
    stop_rows: list[np.ndarray] = []
    stop_cov: list[np.ndarray] = []

    def on_line(T: np.ndarray, S_T: np.ndarray, j: int) -> None:
        rows.append(np.column_stack([
            T[:, 0, 3], T[:, 1, 3], yaw_of(T), np.full(len(T), line_alpha[j]),
            np.tile(np.r_[_one_hot(j, L), _one_hot(int(line_run[j]), R)], (len(T), 1)),
        ]))
        cov.append(_drive_covariance(T, S_T, float(phis[j]), frame))

    for k, T in enumerate(poses):
        keep = [i for i in range(len(T)) if (k, i) not in shared]
        on_line(T[keep], S[k][keep], int(layout.line[k]))
    for T_s, occurrences in layout.stops:
        k, i = occurrences[0]
        touched = list(dict.fromkeys(int(layout.line[d]) for d, _ in occurrences))
        if len(touched) == 1:
            on_line(T_s[None], S[k][i : i + 1], touched[0])
            continue
        if len(touched) > 2:
            raise InputError(f"a stop (drive {k}, pose {i}) is on {len(touched)} drives' lines; "
                             "a stop joins at most two drives")
        a, b = touched
        stop_rows.append(np.r_[T_s[0, 3], T_s[1, 3], yaw_of(T_s[None])[0], line_alpha[a],
                               line_alpha[b], _one_hot(a, L), _one_hot(b, L),
                               _one_hot(int(line_run[a]), R)])
        J = _rows_jacobian(T_s[None], [float(phis[a]), float(phis[b])], body)[0]
        stop_cov.append(J @ S[k][i] @ J.T)
    problem = _yaw_problem(L, R, bool(stop_rows), frame, float(sigma_position),
                           float(sigma_rotation), loss or Loss(), resolve_backend("auto"))
    nominal: dict[str, Any] = {"theta": [theta0], "offset": offsets}
    if body:
        nominal["heading"] = headings
    data = np.vstack(rows)
    # Both terms' noise is one estimate (the static windows' pose covariance): one source.
    dof = noise_dof if covariances is not None else math.inf
    observed: dict[str, Any] = {
        "drive": Observations(data, covariance=np.ascontiguousarray(np.concatenate(cov)),
                              noise_dof=dof, noise_source="pose")
        if covariances is not None else data
    }
    if stop_rows:
        observed["stop"] = Observations(np.array(stop_rows),
                                        covariance=np.ascontiguousarray(np.array(stop_cov)),
                                        noise_dof=dof, noise_source="pose")
    result = problem.solve(observed, nominal=nominal, gate=gate)
    theta = float(wrap(result["theta"].value[0]))
    return BaseYaw(result, theta, float(result["theta"].std[0]), theta0, angles,
                   EngineFit(problem, observed, nominal))

"""The base's centre of rotation (note sec. 3.1).

It takes measured Vicon poses ``T_wv,i`` (N, 4, 4) of the base's model {v} (recorded under
whatever zero pose was active). Eq. (2): the note's linear least squares
``min |C_wv,i r_v^bv + r_w,i^vw - C_wv,0 r_v^bv - r_w,0^vw|^2`` gives the start; the engine
then solves the same model with the centre ``r_w^bw`` as an explicit unknown, so that sample 0
is not privileged and each sample's residual is independent:

    e_i = C_wv,i r_v^bv + r_w,i^vw - r_w^bw      (m; x, y only when planar),

with covariance ``sigma_p^2 I + sigma_r^2 C_i [r]x [r]x^T C_i^T`` (position noise and the
orientation noise seen at the lever ``r_v^bv``), or, given each pose's covariance ``S_i`` (of a
window's mean; right tangent [v; w]), ``J_i S_i J_i^T`` with ``J_i = [C_i, -C_i [r]x]``.

The solve goes through the engine's fit-quality gate (``gate=``, see
:func:`casadi_calib.engine.solve.solve`); a base that does not rotate (yaw span below
:data:`ROTATION_SIGMAS` sigma) or does not drive (a drive below :data:`DRIVE_SIGMAS` sigma of
the position noise) is a :class:`~casadi_calib.errors.DataError`, not a solution.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.planar import (
    MIN_YAW_SPAN,
    ROTATION_SIGMAS,
    SIGMA_POSITION,
    SIGMA_ROTATION,
    EngineFit,
    checked_poses,
    flat_poses,
    pose_covariances,
    report_unidentifiable,
    yaw_of,
    yaw_span,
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
    fit: EngineFit | None = None
    """The engine problem, weighted samples and nominal values solved (None: not solved here)."""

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
def _centre_problem(planar: bool, height: float, loss: Loss, backend: Backend) -> Problem:
    """The centre's problem, kept (by its arguments and the backend the environment chose:
    :func:`~casadi_calib.engine.native.switch.resolve_backend`)."""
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
    return Problem(blocks, [term], backend=backend)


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
    noise_dof: float = math.inf,
    one_axis: str = "use planar=True with a known height",
) -> BaseCentre:
    """Centre of rotation ``r_v^bv`` from poses at (>= 3) yaw angles (module docstring).

    ``planar``: estimate x, y with ``z = height`` (a rotation about the vertical cannot
    determine z); otherwise all three, and the engine's identifiability report names what the
    rotations leave undetermined. Warns (raises with ``strict``) when the yaws span less than
    ``min_yaw_span`` rad. ``covariance``: (N, 6, 6) or (6, 6) covariance of each pose (right
    tangent, m^2, m rad, rad^2; e.g. ``BaseRotationSamples.cov_T_wv``), used instead of the
    sigmas when given; ``noise_dof``: the degrees of freedom it was estimated with
    (:attr:`~casadi_calib.io.noise.NoiseEstimate.dof`), for the fit-quality gate's range
    (``inf``: known exactly); ``one_axis``: the advice of the warning on rotations all about one
    axis (the caller's words: a problem file names its ``planar`` and ``height`` keys)."""
    T = checked_poses(T_wv, "T_wv", 3)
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
        report_unidentifiable(
            f"the base yaws span only {np.degrees(span):.1f} deg (< "
            f"{np.degrees(min_yaw_span):.0f} deg): the centre of rotation is poorly determined; "
            "rotate the base further",
            strict,
        )
    if not planar:
        axis, rms_angle = _weakest_lever(T[:, :3, :3])
        if rms_angle < LEVER_SIGMAS * sigma_rotation:
            determined = False
            report_unidentifiable(
                "the rotations are all about one axis: r_v_bv along "
                f"({axis[0]:+.3f}, {axis[1]:+.3f}, {axis[2]:+.3f}) in {{v}} (r_v_bv.z for a level "
                f"model) is not determined (RMS tilt about it {rms_angle:.1e} rad); "
                f"{one_axis}",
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
        S = pose_covariances(covariance, len(T))
        cov = J @ S @ J.transpose(0, 2, 1)
    centre_w = np.mean(C @ start + T[:, :3, 3], axis=0)[:m]
    problem = _centre_problem(planar, float(height), loss or Loss(), resolve_backend("auto"))
    data = {"centre": Observations(flat_poses(T), covariance=np.ascontiguousarray(cov[:, :m, :m]),
                                   noise_dof=math.inf if covariance is None else noise_dof,
                                   noise_source="pose")}
    nominal = {"r_v_bv": start, "r_w_bw": centre_w}
    result = problem.solve(data, nominal=nominal, gate=gate)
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
        EngineFit(problem, data, nominal),
    )

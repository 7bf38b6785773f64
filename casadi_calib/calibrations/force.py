"""Force-sensor orientation from a hanging mass (note sec. 5).

With a known mass ``m`` hanging from a zeroed sensor, every force sample ``f_f,i`` (N, in the
sensor frame {f}) rotated into a gravity-aligned frame {b} should equal ``m g``. The note solves

    argmin_{dC}  1/2 sum_i | dC Cbar_bf,i f_f,i - m g |^2,        C_bf = dC Cbar_bf,

with ``Cbar_bf`` the nominal orientation (from forward kinematics). With one orientation only the
tilt is observable, so ``dC = exp([wx, wy, 0])`` rotates about the horizontal axes of {b}
(:func:`calibrate_force_tilt`).

Beyond the note (:func:`calibrate_force_orientation`): with samples at several arm
configurations the constant unknown is the sensor's mounting, a correction on the sensor side,
``C_bf,i = Cbar_bf,i dC`` with full ``dC`` in SO(3), yaw included. Optionally a force bias
``b`` (N, in {f}) and a scale ``s`` on the weight (equivalently an unknown mass ``s m``):

    r_i = Cbar_bf,i dC (f_f,i - b) - s m g      (N, in {b}; sigma per force component).

Rotations preserve isotropic noise, so ``sigma`` is the sensor's per-component force noise.

A correction of more than :data:`MAX_CORRECTION` (30 degrees) is not a mounting tolerance but a
wrong nominal orientation (``sensor_rpy`` forgotten or with the wrong sign): it is a
:class:`~casadi_calib.errors.PlausibilityWarning`. Solves go through the engine's fit-quality
gate (``gate=``, see :func:`casadi_calib.engine.solve.solve`).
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
from casadi_calib.engine.native.switch import Backend, resolve_backend
from casadi_calib.engine.parameters import SO3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import (
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
    PlausibilityWarning,
    warn,
)

GRAVITY = (0.0, 0.0, -9.81)
"""Gravity in {b}, m/s^2, as the authors' recordings assume."""

YAW_SPREAD_SIGMAS = 10.0
"""The yaw counts as determined when the spread of gravity directions seen by the sensor moves
the expected force by this many noise sigmas (RMS over samples)."""

MAX_CORRECTION = float(np.radians(30.0))
"""Largest plausible angle (rad) of the correction dC from the nominal sensor orientation."""

MAGNITUDE_TOLERANCE = 0.05
"""Relative mismatch between mean |f| and m|g| above which a warning is issued."""


class ForceMagnitudeWarning(UserWarning):
    """The measured force magnitude disagrees with m|g| (sensor scale, bias, or wrong mass)."""


@dataclass(frozen=True)
class ForceCalibration:
    """Result of a force-sensor calibration.

    ``delta_C`` is the correction (left of the nominal in tilt mode, right of it in the
    multi-orientation mode), ``C_bf`` the corrected orientation of the first sample.
    ``tilt`` (rad) is the angle ``dC`` moves the vertical by, ``arccos(dC_33)``, which a yaw
    about gravity does not change; ``magnitude_ratio`` is mean |f - b| / (m |g|)."""

    result: Result
    delta_C: np.ndarray
    C_bf: np.ndarray
    tilt: float
    tilt_std: float
    magnitude_ratio: float
    mode: str
    yaw_determined: bool = False

    @property
    def delta_quat_xyzw(self) -> np.ndarray:
        return np.asarray(lie.rotation_to_quat_xyzw(self.delta_C))

    @property
    def C_bf_quat_xyzw(self) -> np.ndarray:
        return np.asarray(lie.rotation_to_quat_xyzw(self.C_bf))

    @property
    def magnitude_mismatch(self) -> float:
        """``magnitude_ratio - 1``: +0.10 means the sensor reads 10 % more than m|g|."""
        return self.magnitude_ratio - 1.0


def _check_inputs(
    forces_f: Any, C_bf_nominal: Any, mass: float, gravity: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = np.asarray(forces_f, dtype=float)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
        raise InputError(f"forces_f must have shape (N, 3), got {f.shape}")
    if not np.all(np.isfinite(f)):
        bad = int(np.argwhere(~np.isfinite(f))[0, 0])
        raise InputError(f"forces_f: sample {bad} is not finite")
    C = np.asarray(C_bf_nominal, dtype=float)
    if C.shape == (3, 3):
        C = np.broadcast_to(C, (f.shape[0], 3, 3))
    if C.shape != (f.shape[0], 3, 3):
        raise InputError(
            f"C_bf_nominal must be (3, 3) or ({f.shape[0]}, 3, 3) like forces_f, got {C.shape}"
        )
    lie.rotation_to_quat_xyzw(C)  # raises InputError on a non-rotation
    if not (np.isfinite(mass) and mass > 0):
        raise InputError(f"mass must be a positive number of kg, got {mass}")
    g = np.asarray(gravity, dtype=float).ravel()
    if g.size != 3 or not np.all(np.isfinite(g)) or np.linalg.norm(g) == 0:
        raise InputError(f"gravity must be a non-zero 3-vector, got {gravity}")
    return f, np.ascontiguousarray(C), g


def _data(f: np.ndarray, C: np.ndarray) -> np.ndarray:
    return np.hstack([f, C.transpose(0, 2, 1).reshape(len(f), 9)])


def _observed(f: np.ndarray, C: np.ndarray, covariance: Any, noise_dof: float) -> Any:
    """The samples, weighted by each mean force's covariance (N^2, in {f}) rotated into {b}
    by its nominal orientation, ``Cbar_i S_i Cbar_i^T``, when given (the correction dC is a
    few degrees: its effect on the weights is second order), estimated with ``noise_dof``
    degrees of freedom; else by ``sigma``."""
    data = _data(f, C)
    if covariance is None:
        return data
    S = np.asarray(covariance, dtype=float)
    if S.shape == (3, 3):
        S = np.broadcast_to(S, (len(f), 3, 3))
    if S.shape != (len(f), 3, 3) or not np.all(np.isfinite(S)):
        raise InputError(f"covariance must be finite (3, 3) or ({len(f)}, 3, 3), got {S.shape}")
    rotated = C @ S @ C.transpose(0, 2, 1)
    symmetric = 0.5 * (rotated + rotated.transpose(0, 2, 1))
    return Observations(data, covariance=np.ascontiguousarray(symmetric), noise_dof=noise_dof,
                        noise_source="force")


def _magnitude(f: np.ndarray, bias: np.ndarray, weight: float) -> float:
    ratio = float(np.mean(np.linalg.norm(f - bias, axis=1)) / weight)
    return ratio


def _warn_magnitude(ratio: float, weight: float, tolerance: float) -> None:
    if abs(ratio - 1.0) > tolerance:
        warn(
            f"mean force magnitude {ratio * weight:.3f} N differs from m|g| = {weight:.3f} N by "
            f"{100 * (ratio - 1):+.1f} % (more than {100 * tolerance:.0f} %): check the mass, the "
            "sensor's bias and scale",
            ForceMagnitudeWarning,
            stacklevel=3,
        )


def _tilt(
    delta_C: np.ndarray, covariance: np.ndarray, labels: tuple[str, ...]
) -> tuple[float, float]:
    """Tilt angle arccos(dC_33) and its standard deviation from the rx, ry covariance."""
    tilt = float(np.arccos(np.clip(delta_C[2, 2], -1.0, 1.0)))
    # Under a left perturbation exp(w) dC the column z = dC e_z moves by w x z, so
    # d tilt = -d z_3 / sin(tilt) = w . (e_z x z) / sin(tilt).
    z = delta_C[:, 2]
    s = np.sqrt(max(1.0 - z[2] ** 2, 1e-300))
    grad_left = np.cross(np.array([0.0, 0.0, 1.0]), z) / s
    grad = grad_left[[("rx", "ry", "rz").index(c) for c in labels]]
    var = float(grad @ covariance @ grad)
    return tilt, float(np.sqrt(var)) if np.isfinite(var) else float("inf")


def _warn_implausible(angle: float, what: str, limit: float) -> None:
    if angle > limit:
        warn(
            f"the force sensor's {what} from its nominal orientation is {np.degrees(angle):.1f} "
            f"deg (more than {np.degrees(limit):.0f} deg): is sensor_rpy right? The nominal "
            "orientation C_bf (the sensor's frame in the robot model, or sensor_rpy) is likely "
            "missing or wrong; the correction is not a mounting tolerance",
            PlausibilityWarning,
            stacklevel=3,
        )


def _force_term(blocks: tuple[str, ...], residual: Any, sigma: float, loss: Loss) -> Residual:
    """The one-sample force residual (N, in {b}) of a sample ``[f_f (3), Cbar_bf (9,
    column-major)]``, with ``sigma`` per component."""
    return Residual("force", blocks, 12, 3, residual, Noise(sigma=[sigma] * 3), loss,
                    ("fx", "fy", "fz"), units=("N",) * 3)


def tilt_problem(mass: float, g: tuple[float, ...], sigma: float, loss: Loss) -> Problem:
    """The tilt problem, kept so that repeated calibrations do not rebuild the solver (by its
    arguments and the backend the environment chooses now:
    :func:`~casadi_calib.engine.native.switch.resolve_backend`)."""
    return _tilt_problem(mass, g, sigma, loss, resolve_backend("auto"))


@lru_cache(maxsize=8)
def _tilt_problem(mass: float, g: tuple[float, ...], sigma: float, loss: Loss,
                  backend: Backend) -> Problem:
    weight_vec = ca.DM(mass * np.asarray(g))

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        C_nom = ca.reshape(d[3:12], 3, 3)
        return ca.mtimes([v["dC"], C_nom, d[0:3]]) - weight_vec

    term = _force_term(("dC",), residual, sigma, loss)
    return Problem([SO3Block("dC", np.eye(3), axes=("rx", "ry"), side="left")], [term],
                   backend=backend)


def _yaw_spread(C: np.ndarray, g: np.ndarray) -> float:
    """RMS angle (rad, as sin) between each sample's gravity direction in {f} and their mean.

    The nominal orientations carry no noise, so unlike the noisy Jacobian this says exactly
    whether the data hold more than one orientation about gravity."""
    u = np.einsum("nji,j->ni", C, g / np.linalg.norm(g))
    mean = u.mean(axis=0)
    mean /= np.linalg.norm(mean)
    return float(np.sqrt(np.mean(np.sum(np.cross(u, mean) ** 2, axis=1))))


def calibrate_force_tilt(
    forces_f: Any,
    C_bf_nominal: Any,
    mass: float,
    *,
    gravity: Any = GRAVITY,
    sigma: float = 0.1,
    loss: Loss | None = None,
    magnitude_tolerance: float = MAGNITUDE_TOLERANCE,
    max_correction: float = MAX_CORRECTION,
    gate: Gate = "two-sided",
    covariance: Any = None,
    noise_dof: float = math.inf,
) -> ForceCalibration:
    """The note's calibration: ``dC`` about the x and y axes of {b} (left of ``Cbar_bf``).

    ``forces_f`` (N, 3) N in {f}, bias removed; ``C_bf_nominal`` (3, 3) or (N, 3, 3);
    ``mass`` kg; ``sigma`` N per force component, or ``covariance`` (N, 3, 3) N^2 of each
    sample (e.g. :attr:`~casadi_calib.io.samples.ForceSamples.cov_f`), estimated with
    ``noise_dof`` degrees of freedom (:attr:`~casadi_calib.io.noise.NoiseEstimate.dof`; ``inf``:
    known exactly), for the fit-quality gate's range. Residual
    ``r_i = dC Cbar_bf,i f_f,i - m g``. Warns (:class:`ForceMagnitudeWarning`) when mean |f|
    differs from m|g| by more than ``magnitude_tolerance``, and
    (:class:`~casadi_calib.errors.PlausibilityWarning`) when the tilt exceeds ``max_correction``
    rad."""
    f, C, g = _check_inputs(forces_f, C_bf_nominal, mass, gravity)
    problem = tilt_problem(float(mass), tuple(g.tolist()), float(sigma), loss or Loss())
    weight = float(mass * np.linalg.norm(g))
    ratio = _magnitude(f, np.zeros(3), weight)
    _warn_magnitude(ratio, weight, magnitude_tolerance)
    result = problem.solve({"force": _observed(f, C, covariance, noise_dof)}, gate=gate)
    dC = result["dC"].value
    tilt, tilt_std = _tilt(dC, result["dC"].covariance, result["dC"].components)
    _warn_implausible(tilt, "tilt", max_correction)
    return ForceCalibration(result, dC, dC @ C[0], tilt, tilt_std, ratio, "tilt")


def orientation_problem(
    mass: float, g: tuple[float, ...], sigma: float, bias: bool, scale: bool, loss: Loss
) -> Problem:
    """The multi-orientation problem, kept so that repeated calibrations reuse the solver (by
    its arguments and the backend the environment chooses now)."""
    return _orientation_problem(mass, g, sigma, bias, scale, loss, resolve_backend("auto"))


@lru_cache(maxsize=8)
def _orientation_problem(
    mass: float, g: tuple[float, ...], sigma: float, bias: bool, scale: bool, loss: Loss,
    backend: Backend,
) -> Problem:
    weight_vec = ca.DM(mass * np.asarray(g))
    names = ["dC"] + (["bias"] if bias else []) + (["scale"] if scale else [])

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        C_nom = ca.reshape(d[3:12], 3, 3)
        f_i = d[0:3] - v["bias"] if bias else d[0:3]
        s = v["scale"][0] if scale else 1.0
        return ca.mtimes([C_nom, v["dC"], f_i]) - s * weight_vec

    term = _force_term(tuple(names), residual, sigma, loss)
    blocks: list[Any] = [SO3Block("dC", np.eye(3), side="right")]
    if bias:
        blocks.append(VectorBlock("bias", np.zeros(3), names=("fx", "fy", "fz"), units=("N",) * 3))
    if scale:
        blocks.append(VectorBlock("scale", [1.0], names=("s",), units=("",)))
    return Problem(blocks, [term], backend=backend)


def calibrate_force_orientation(
    forces_f: Any,
    C_bf_nominal: Any,
    mass: float,
    *,
    gravity: Any = GRAVITY,
    sigma: float = 0.1,
    bias: bool = False,
    scale: bool = False,
    loss: Loss | None = None,
    magnitude_tolerance: float = MAGNITUDE_TOLERANCE,
    strict: bool = False,
    max_correction: float = MAX_CORRECTION,
    gate: Gate = "two-sided",
    covariance: Any = None,
    noise_dof: float = math.inf,
    one_orientation: str = "use calibrate_force_tilt",
) -> ForceCalibration:
    """Multi-orientation mode: full ``dC`` (yaw included) on the sensor side,
    ``C_bf,i = Cbar_bf,i dC``, with ``Cbar_bf,i`` (N, 3, 3) from the arm's forward kinematics at
    several configurations; optionally a bias ``b`` (N, {f}) and a scale ``s`` of the weight.

    Residual ``r_i = Cbar_bf,i dC (f_f,i - b) - s m g`` (N). With one orientation the yaw (and a
    bias) is not determined: the engine's identifiability warning names it, or raises
    :class:`~casadi_calib.errors.IdentifiabilityError` with ``strict=True``. The result's
    blocks are ``dC``, and ``bias`` (components fx, fy, fz) and ``scale`` when asked for.
    ``covariance`` and ``noise_dof`` as for :func:`calibrate_force_tilt`; ``one_orientation``
    is the warning's advice for samples of one orientation besides recording more (the
    caller's words: a problem file names its ``mode`` key)."""
    f, C, g = _check_inputs(forces_f, C_bf_nominal, mass, gravity)
    spread = _yaw_spread(C, g)
    noise = sigma if covariance is None else float(
        np.sqrt(np.mean(np.trace(np.asarray(covariance, dtype=float), axis1=-2, axis2=-1)) / 3)
    )
    yaw_determined = spread * mass * float(np.linalg.norm(g)) > YAW_SPREAD_SIGMAS * noise
    if not yaw_determined:
        message = (
            f"the samples hold one orientation (gravity directions in {{f}} spread "
            f"{np.degrees(spread):.2f} deg RMS): the rotation of the sensor about gravity (dC yaw)"
            f"{' and the bias' if bias else ''} are not determined; {one_orientation} or "
            "record at several arm configurations"
        )
        if strict:
            raise IdentifiabilityError(message)
        warn(message, IdentifiabilityWarning, stacklevel=2)
    problem = orientation_problem(
        float(mass), tuple(g.tolist()), float(sigma), bias, scale, loss or Loss()
    )
    result = problem.solve({"force": _observed(f, C, covariance, noise_dof)}, strict=strict,
                           gate=gate)
    b = result["bias"].value.ravel() if bias else np.zeros(3)
    weight = float(mass * np.linalg.norm(g))
    ratio = _magnitude(f, b, weight)
    if not scale:
        _warn_magnitude(ratio, weight, magnitude_tolerance)
    dC = result["dC"].value
    # The same correction on the left of the first nominal, L = C0 dC C0^T, where
    # C0 dC exp(w) = exp(C0 dC w) C0 dC: its perturbation is (C0 dC) w.
    left = C[0] @ dC @ C[0].T
    J = C[0] @ dC
    cov_left = J @ result["dC"].covariance @ J.T
    tilt, tilt_std = _tilt(left, cov_left, ("rx", "ry", "rz"))
    angle = float(np.linalg.norm(lie.so3_log(dC))) if yaw_determined else tilt
    _warn_implausible(angle, "correction" if yaw_determined else "tilt", max_correction)
    return ForceCalibration(
        result, dC, C[0] @ dC, tilt, tilt_std, ratio, "orientation", yaw_determined
    )

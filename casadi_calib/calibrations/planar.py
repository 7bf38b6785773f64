"""What the base calibrations share: planar poses, yaw angles, noise defaults and the checks
that say a recording cannot determine the base (note sec. 3). Angles in rad, positions in m."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Observations
from casadi_calib.errors import (
    DataError,
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
    warn,
)


@dataclass(frozen=True)
class EngineFit:
    """One base calibration as the engine solved it: its ``problem``, its samples per residual
    term (``data``: arrays or Observations, each weighted as for the solve) and the blocks'
    ``nominal`` values it was solved about: what a joint problem
    (:mod:`~casadi_calib.calibrations.robot`) takes the base's terms from."""

    problem: Problem
    data: Mapping[str, Observations | np.ndarray]
    nominal: Mapping[str, np.ndarray | list[float]]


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


def checked_poses(T: Any, what: str, minimum: int) -> np.ndarray:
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


def flat_poses(T: np.ndarray) -> np.ndarray:
    return T.transpose(0, 2, 1).reshape(len(T), 16)


def pose_covariances(cov: Any, n: int, what: str = "covariance") -> np.ndarray:
    """(N, 6, 6) covariances of poses from (N, 6, 6) or one (6, 6)."""
    arr = np.asarray(cov, dtype=float)
    if arr.shape == (6, 6):
        arr = np.broadcast_to(arr, (n, 6, 6))
    if arr.shape != (n, 6, 6) or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite (6, 6) or ({n}, 6, 6); got shape {arr.shape}")
    return arr


def report_unidentifiable(message: str, strict: bool) -> None:
    if strict:
        raise IdentifiabilityError(message)
    warn(message, IdentifiabilityWarning, stacklevel=3)

"""SE(3) through Pinocchio (``exp6``, ``log6``, inverse): an implementation independent of
``casadi_calib.lie`` for the tests' expected values."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """``exp6(scale * n)``, ``n ~ N(0, I_6)``."""
    return np.asarray(pin.exp6(pin.Motion(scale * rng.normal(size=6))).homogeneous)


def exp6(xi: np.ndarray) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(np.asarray(xi, float))).homogeneous)


def log6(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.log6(pin.SE3(T[:3, :3], T[:3, 3])).vector)


def inverse(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.SE3(T[:3, :3], T[:3, 3]).inverse().homogeneous)

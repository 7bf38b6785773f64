"""The engine tests' reference problem: one SE(3) block ``T`` fitted to noisy poses of it
(``r = log(T^-1 T_i)``, 6 components in m and rad), and the recordings it reads."""

from __future__ import annotations

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual

SIGMA = np.array([1e-3, 1e-3, 1e-3, 5e-3, 5e-3, 5e-3])  # m, rad


def twist(xi: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of the twist [v; w] (translation first): ``expm`` of it is the pose."""
    v, w = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    M[:3, 3] = v
    return M


def flat(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) -> (N, 16), column-major per matrix as ca.reshape(d, 4, 4) reads it."""
    return np.asarray(T).transpose(0, 2, 1).reshape(len(T), 16)


def noisy(rng: np.random.Generator, T: np.ndarray, n: int) -> np.ndarray:
    """``n`` poses ``T exp(SIGMA * N(0, I))``."""
    return np.stack([T @ lie.se3_exp(SIGMA * rng.normal(size=6)) for _ in range(n)])


def pose_fit_problem(loss: object = None, constraints: tuple = (), **block: object) -> Problem:
    """The pose fit of ``T`` (nominal identity; ``block`` passed to its SE3Block: fixed,
    bounds, prior) with noise ``SIGMA``, ``loss`` if given, and ``constraints``."""
    fit = Residual(
        "pose", ("T",), 16, 6,
        lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
        Noise(sigma=SIGMA),
        components=("x", "y", "z", "rx", "ry", "rz"),
        units=("m",) * 3 + ("rad",) * 3,
        **({"loss": loss} if loss is not None else {}),
    )
    return Problem([SE3Block("T", np.eye(4), **block)], [fit], constraints)  # type: ignore[arg-type]

"""The base standing still while the arm is recorded: one unknown Vicon pose of the base for
every arm window, its windows' means the measurements of that pose.

The arm's residual through each window's own base mean (:mod:`.chain`) carries that mean's
noise, its orientation noise times the lever arm to the tool, into every window, and no
number of windows averages it out: the base's error is the same for all of them only if the
model says the base is one. Here it is one pose ``T_wv`` (the base model's Vicon pose while
the arm moves, under the zero pose active when recording), and each window ``k`` measures it:

    r_k = Xi(T_wv, T_wv,k) = log(T_wv^-1 T_wv,k)                  (m, rad; right tangent [v; w])

weighted by the covariance ``S_k`` of window k's mean (the per-message noise over the
window's effective number of messages, :mod:`casadi_calib.io.averaging`). Whether the base
did stand still is a test of these residuals alone: at the weighted mean ``T_bar`` (the
stationary point of ``sum_k r_k^T S_k^-1 r_k``, solved by Gauss-Newton with ``dr_k/dxi =
-Jr^-1(r_k) ~ -I``: the windows lie within a few noise sigmas of each other)

    chi2 = sum_k r_k(T_bar)^T S_k^-1 r_k(T_bar)  ~  chi-square(6 (W - 1))

(``6 (W - 1) F(6 (W - 1), nu)`` with the noise estimated on ``nu`` degrees of freedom,
:func:`casadi_calib.engine.quality.gate_range`). A base that rocked or crept between windows
by more than its noise lies above that range's top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.engine.quality import gate_range
from casadi_calib.errors import InputError

ITERATIONS = 20
"""Gauss-Newton steps of the weighted mean at most (it converges in two or three)."""


@dataclass(frozen=True)
class StillBase:
    """The still base's test: ``T_wv`` (4x4) the weighted SE(3) mean of the windows' base
    poses, ``covariance`` (6x6, right tangent [v; w]: m^2, m rad, rad^2) ``(sum_k S_k^-1)^-1``,
    ``chi2`` of the windows about it on ``dof = 6 (W - 1)``, its two-sided 99.9 % range
    ``chi2_range`` (noise estimated on ``noise_dof``) and ``still``: chi2 within the range's
    top."""

    T_wv: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    chi2_range: tuple[float, float]
    noise_dof: float

    @property
    def still(self) -> bool:
        return self.chi2 <= self.chi2_range[1]

    def describe(self) -> str:
        """One line: the chi2 against its range."""
        return (f"chi2 {self.chi2:.1f} of the base's {self.dof // 6 + 1} window poses about "
                f"their mean, 99.9 % range {self.chi2_range[0]:.1f}-{self.chi2_range[1]:.1f} "
                f"(dof {self.dof})")


def _log(T: np.ndarray) -> np.ndarray:
    return np.asarray(lie.se3_log(T), dtype=float).reshape(-1, 6)


def still_base(T_wv: Any, cov_T_wv: Any, noise_dof: float = math.inf) -> StillBase:
    """:class:`StillBase` of the windows' base poses ``T_wv`` (W, 4, 4) with their means'
    covariances ``cov_T_wv`` (W, 6, 6) (module docstring)."""
    T = lie.as_transforms(T_wv, "T_wv")
    n = len(T)
    if n < 2:
        raise InputError(f"a still base needs at least 2 windows' base poses; got {n}")
    S = np.asarray(cov_T_wv, dtype=float)
    if S.shape != (n, 6, 6) or not np.all(np.isfinite(S)):
        raise InputError(f"cov_T_wv must be finite ({n}, 6, 6); got shape {S.shape}")
    W = np.linalg.inv(S)
    info = W.sum(axis=0)
    mean = T[0].copy()
    for _ in range(ITERATIONS):
        r = _log(np.asarray(lie.se3_inverse(mean)) @ T)
        step = np.linalg.solve(info, np.einsum("kij,kj->i", W, r))
        mean = mean @ np.asarray(lie.se3_exp(step), dtype=float).reshape(4, 4)
        if np.linalg.norm(step) < 1e-13:
            break
    r = _log(np.asarray(lie.se3_inverse(mean)) @ T)
    chi2 = float(np.einsum("ki,kij,kj->", r, W, r))
    dof = 6 * (n - 1)
    cov = np.linalg.inv(info)
    return StillBase(mean, 0.5 * (cov + cov.T), chi2, dof,
                     gate_range(dof, noise_dof=noise_dof), noise_dof)

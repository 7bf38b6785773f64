"""Closing the loop on a plan: record the planned poses in simulation many times and solve each
with the arm calibration; the spread of the estimates is what the plan predicted.

A draw: at each pose q_k the tool's pose ``T_wt,k = T_ba T_ae(q_k) T_et exp(xi_k)`` with
Pinocchio's forward kinematics (not the CasADi code the calibration uses), the truth at the
nominal values, the base at the world origin, and ``xi_k ~ N(0, diag(sigma_p^2 I, sigma_r^2
I))`` the problem's Vicon noise (m, rad); the calibration starts from its closed form. The error
of a block is ``log(T_true^-1 T_est)`` (m, rad), the right perturbation its std is reported on.

Without priors the spread matches the predicted sigma; a prior centred on the truth (as here,
at the nominal values) makes the spread ``(H + H_p)^-1 H (H + H_p)^-1``, below the predicted
``(H + H_p)^-1``, which treats the prior's mean as uncertain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.robot.kinematics import pinocchio_pose


@dataclass(frozen=True)
class MonteCarlo:
    """Per free component (``labels``) of T_ba and T_et: the RMS error over ``draws`` solves
    (m, rad; the truth is known, so this is the spread about it)."""

    labels: tuple[str, ...]
    rms: np.ndarray
    draws: int


def tool_poses(
    calibrator: ArmCalibrator,
    q: np.ndarray,
    sigma_position: float,
    sigma_rotation: float,
    rng: np.random.Generator,
    arm_base: str = "arm_base",
    ee: str = "ee",
) -> np.ndarray:
    """Noisy ``T_wt`` (K, 4, 4) at the poses ``q`` (K, nv), the truth at the blocks' nominals."""
    T_ba, T_et = calibrator.blocks[0].nominal, calibrator.blocks[1].nominal
    out = np.empty((len(q), 4, 4))
    for k, qk in enumerate(q):
        T_ae = pinocchio_pose(calibrator.model, ee, qk, base=arm_base)
        xi = np.concatenate([rng.normal(0.0, sigma_position, 3),
                             rng.normal(0.0, sigma_rotation, 3)])
        out[k] = T_ba @ T_ae @ T_et @ np.asarray(lie.se3_exp(xi))
    return out


def monte_carlo(
    calibrator: ArmCalibrator,
    q: np.ndarray,
    draws: int,
    seed: int,
    sigma_position: float,
    sigma_rotation: float,
    arm_base: str = "arm_base",
    ee: str = "ee",
) -> MonteCarlo:
    """Solve ``draws`` simulated recordings of the poses ``q``; the RMS error per component."""
    rng = np.random.default_rng(seed)
    truth = {"T_ba": calibrator.blocks[0].nominal, "T_et": calibrator.blocks[1].nominal}
    labels: list[str] = []
    errors = []
    for _ in range(draws):
        T_wt = tool_poses(calibrator, q, sigma_position, sigma_rotation, rng, arm_base, ee)
        cal = calibrator.solve(q, T_wt)
        row, labels = [], []
        for name in ("T_ba", "T_et"):
            estimate = cal.result[name]
            xi = np.asarray(lie.se3_log(lie.se3_inverse(truth[name]) @ estimate.value)).ravel()
            for i, c in enumerate(estimate.components):
                if c not in estimate.fixed:
                    labels.append(f"{name}.{c}")
                    row.append(xi[i])
        errors.append(row)
    E = np.asarray(errors)
    return MonteCarlo(tuple(labels), np.sqrt(np.mean(E * E, axis=0)), draws)

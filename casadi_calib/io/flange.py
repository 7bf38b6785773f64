"""Arm samples from the controller's flange poses instead of joint states: a stream of
``T_ae`` (the end effector {e} in the arm's base {a}, from the robot's own forward kinematics,
e.g. a Franka driver's ``O_T_EE``) and the tracker's tool poses, cut into the same static
windows as joint states would be (:mod:`.windows`: every stream still), each averaged on SE(3)
(:mod:`.averaging`) with the covariance of its mean from the windows' own scatter, as the
tracker's.

The samples are :class:`~.samples.ArmSamples` whose ``q_a`` (W, 12) are the mean flange
poses' top 3x4 rows, column-major (what
:class:`~casadi_calib.calibrations.arm.ArmCalibrator` without a robot model reads), and
whose ``cov_q`` (W, 6, 6) is the covariance of each mean flange pose (right tangent at the
mean; m^2, m rad, rad^2), ``noise["flange"]`` its estimate.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from casadi_calib.calibrations.arm import FLANGE_COORDINATES, flange_coordinates
from casadi_calib.calibrations.zero_pose import adjoint
from casadi_calib.io.averaging import pose_means
from casadi_calib.io.samples import ArmSamples, arm_samples
from casadi_calib.io.streams import FloatArray, JointStream, PoseStream
from casadi_calib.io.windows import StaticConfig, Window
from casadi_calib.lie import se3_inverse


def flange_samples(
    flange: PoseStream,
    tool: PoseStream,
    base: PoseStream | None = None,
    *,
    config: StaticConfig | None = None,
    time_offset_ns: int = 0,
    min_windows: int = 3,
) -> ArmSamples:
    """One ``(T_ae, T_wb, T_wt)`` per static arm configuration; the tracker's streams are moved
    to the flange poses' clock first (``t - time_offset_ns``). The controller's flange poses
    are its encoders through its own FK, so the windows are :func:`~.samples.arm_samples`' with
    them as the joint stream (edges from their noise, :mod:`.windows`); only each window's
    flange pose is averaged on SE(3) instead of per coordinate."""
    encoders = JointStream(flange.t_ns, FLANGE_COORDINATES,
                           flange_coordinates(flange.matrices()), topic=flange.topic,
                           source=flange.source)
    samples = arm_samples(encoders, tool, base, config=config,
                          time_offset_ns=int(time_offset_ns), min_windows=min_windows)
    bounds = [Window(int(lo), int(hi)) for lo, hi in samples.windows]
    T_ae = pose_means(flange, bounds)
    q = flange_coordinates(T_ae.T)
    noise = {("flange" if k == "joints" else k): v for k, v in samples.noise.items()}
    noise["flange"] = T_ae.noise
    return replace(samples, q_a=q, q_std=np.zeros_like(q), n_joints=T_ae.n,
                   cov_q=T_ae.cov_of_mean, noise=noise)


def flange_covariance(cov_T_ae: FloatArray, T_et: FloatArray) -> FloatArray:
    """The flange poses' noise as the residual sees it (N, 6, 6; m^2, m rad, rad^2): a
    measured ``T_ae exp(n_e)`` predicts ``T_ba T_ae exp(n_e) T_et = T_pred exp(Ad(T_et^-1)
    n_e)``, so to first order the residual ``log(T_pred^-1 A)`` moves by ``-Ad(T_et^-1) n_e``
    and its covariance gains ``Ad(T_et^-1) S_e Ad(T_et^-1)^T``, added to the tracker's ``S_t``
    like the base's term (:func:`~casadi_calib.calibrations.chain.residual_covariance`).
    ``cov_T_ae`` (N, 6, 6) or (6, 6), right tangent; ``T_et`` (4, 4) the tool on the flange."""
    Ad = adjoint(np.asarray(se3_inverse(np.asarray(T_et, dtype=float))).reshape(4, 4))
    S = np.asarray(cov_T_ae, dtype=float)
    return np.asarray(Ad @ S @ Ad.T)

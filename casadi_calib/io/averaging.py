"""One sample per static window: means, and the spread kept as the sample's noise estimate.

Poses are averaged on SE(3) (the Karcher mean with the right perturbation of the package,
``T_i = T exp(xi_i)``, ``xi = [v; w]``): starting from the first pose,

    xi_i = log(T^-1 T_i),   T <- T exp(mean_i xi_i),   until |mean_i xi_i| < tol,

and the spread is the sample covariance ``S = sum_i xi_i xi_i^T / (n - 1)`` (m^2, m rad, rad^2)
at the mean. ``S / n`` is the covariance of the mean if the per-message noise is white; Vicon
and force-sensor noise is often correlated over a few frames, so each result also carries a
:class:`~casadi_calib.io.noise.NoiseEstimate` pooled over its windows (:mod:`.noise`), whose
``cov_of_mean`` (per-message covariance / n_eff) is the covariance of each window's mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import DataError
from casadi_calib.io.noise import NoiseEstimate, estimate_noise
from casadi_calib.io.streams import FloatArray, IntArray, JointStream, PoseStream, WrenchStream
from casadi_calib.io.windows import Window

POSE_LABELS = ("x", "y", "z", "rx", "ry", "rz")


def se3_mean(
    T: FloatArray, max_iter: int = 20, tol: float = 1e-12
) -> tuple[FloatArray, FloatArray]:
    """SE(3) mean ``(4, 4)`` of poses ``(N, 4, 4)`` and their spread ``(6, 6)`` around it."""
    mean, xi = se3_mean_deviations(T, max_iter, tol)
    return mean, xi.T @ xi / max(xi.shape[0] - 1, 1)


def se3_mean_deviations(
    T: FloatArray, max_iter: int = 20, tol: float = 1e-12
) -> tuple[FloatArray, FloatArray]:
    """SE(3) mean ``(4, 4)`` of poses ``(N, 4, 4)`` and each pose's ``log(mean^-1 T_i)`` (N, 6)."""
    return se3_means_deviations([T], max_iter, tol)[0]


def se3_means_deviations(
    sets: Sequence[FloatArray], max_iter: int = 20, tol: float = 1e-12
) -> list[tuple[FloatArray, FloatArray]]:
    """:func:`se3_mean_deviations` of each set of poses: from its first pose, ``mean <- mean
    exp(s)`` with ``s`` the mean of ``log(mean^-1 T_i)``, until ``|s| < tol`` (or
    ``max_iter`` steps). The sets iterate together: each step is one ``se3_log`` of the poses
    of every set still iterating and one ``se3_exp`` of their steps, a numeric batch of
    :mod:`casadi_calib.lie` evaluating each pose on its own (the same numbers as one set at
    a time, for two calls a step instead of two a set and step)."""
    Ts = [np.asarray(T, dtype=float).reshape(-1, 4, 4) for T in sets]
    if any(T.shape[0] == 0 for T in Ts):
        raise DataError("cannot average zero poses")
    if not Ts:
        return []
    means = [T[0] for T in Ts]
    active = list(range(len(Ts)))
    for _ in range(max_iter):
        if not active:
            break
        xis = _deviations([Ts[k] for k in active], [means[k] for k in active])
        steps = np.array([xi.mean(axis=0) for xi in xis]).reshape(-1, 6)
        moves = np.asarray(lie.se3_exp(steps)).reshape(-1, 4, 4)
        still = []
        for k, step, move in zip(active, steps, moves, strict=True):
            means[k] = means[k] @ move
            if not np.linalg.norm(step) < tol:
                still.append(k)
        active = still
    return list(zip(means, _deviations(Ts, means), strict=True))


def _deviations(Ts: Sequence[FloatArray], means: Sequence[FloatArray]) -> list[FloatArray]:
    """Each set's ``log(mean^-1 T_i)`` (N_k, 6), in one ``se3_log`` of all the sets."""
    relative = np.concatenate([np.asarray(lie.se3_inverse(m)) @ T
                               for m, T in zip(means, Ts, strict=True)])
    xi = np.asarray(lie.se3_log(relative)).reshape(-1, 6)
    return np.split(xi, np.cumsum([T.shape[0] for T in Ts])[:-1])


@dataclass(frozen=True)
class PoseMeans:
    """Per window: SE(3) mean ``T`` (W, 4, 4) of a pose stream, spread ``cov`` (W, 6, 6) of the
    messages around it (see the module doc), message count ``n`` (W,); ``noise`` the per-message
    covariance pooled over the windows and each window's ``n_eff``."""

    T: FloatArray
    cov: FloatArray
    n: IntArray
    noise: NoiseEstimate

    @property
    def cov_of_mean(self) -> FloatArray:
        """Covariance of each mean (W, 6, 6), m^2, m rad, rad^2: pooled per-message covariance
        / n_eff (``noise.cov_of_mean``)."""
        return self.noise.cov_of_mean


@dataclass(frozen=True)
class JointMeans:
    """Per window: mean joint positions ``q`` (W, n), their standard deviation ``std`` over the
    window's messages (W, n), and message count ``n`` (W,); ``noise`` the per-message
    covariance pooled over the windows and each window's ``n_eff``."""

    q: FloatArray
    std: FloatArray
    n: IntArray
    noise: NoiseEstimate

    @property
    def cov_of_mean(self) -> FloatArray:
        """Covariance of each mean (W, n, n): pooled per-message covariance / n_eff."""
        return self.noise.cov_of_mean


@dataclass(frozen=True)
class ForceMeans:
    """Per window: mean force ``f`` (W, 3) in N and torque ``tau`` (W, 3) in N m in the sensor
    frame, per-message force covariance ``cov`` (W, 3, 3), standard error of the mean force
    ``stderr = sqrt(diag(cov) / n)`` (W, 3), message count ``n`` (W,); ``noise`` the force's
    per-message covariance pooled over the windows and each window's ``n_eff``."""

    f: FloatArray
    tau: FloatArray
    cov: FloatArray
    stderr: FloatArray
    n: IntArray
    noise: NoiseEstimate

    @property
    def cov_of_mean(self) -> FloatArray:
        """Covariance of each mean force (W, 3, 3), N^2: pooled per-message covariance / n_eff."""
        return self.noise.cov_of_mean


def _no_noise(labels: tuple[str, ...]) -> NoiseEstimate:
    """The estimate of no window: nothing measured (NaN covariance)."""
    width = len(labels)
    return NoiseEstimate(
        np.full((width, width), np.nan), np.zeros(0, np.int64), np.zeros(0), np.ones(1), labels
    )


def _pooled(
    devs: list[FloatArray], labels: tuple[str, ...], stamps: list[IntArray]
) -> NoiseEstimate:
    if not devs:
        return _no_noise(labels)
    period = float(np.median(np.concatenate([np.diff(t) for t in stamps]))) / 1e9
    return estimate_noise(devs, labels, period_s=period)


def _rows(stream: PoseStream | JointStream | WrenchStream, window: Window) -> IntArray:
    t = stream.t_ns
    lo = np.searchsorted(t, window.start_ns, side="left")
    hi = np.searchsorted(t, window.stop_ns, side="left")
    if hi - lo < 2:
        raise DataError(
            f"{stream.source}: topic {stream.topic}: {hi - lo} messages in the static window "
            f"{window.start_ns / 1e9:.3f}-{window.stop_ns / 1e9:.3f} s; at least 2 needed"
        )
    return np.arange(lo, hi)


def pose_means(poses: PoseStream, windows: Sequence[Window]) -> PoseMeans:
    """SE(3) mean and spread of ``poses`` in each window."""
    Ts, covs, ns, devs, stamps, sets = [], [], [], [], [], []
    for window in windows:
        part = poses.take(_rows(poses, window))
        stamps.append(part.t_ns)
        sets.append(part.matrices())
        ns.append(len(part))
    for T, xi in se3_means_deviations(sets):
        Ts.append(T)
        covs.append(xi.T @ xi / max(len(xi) - 1, 1))
        devs.append(xi)
    return PoseMeans(
        np.array(Ts).reshape(-1, 4, 4),
        np.array(covs).reshape(-1, 6, 6),
        np.array(ns, np.int64),
        _pooled(devs, POSE_LABELS, stamps),
    )


def joint_means(joints: JointStream, windows: Sequence[Window]) -> JointMeans:
    """Mean and standard deviation of the joint positions in each window."""
    width = len(joints.names)
    q, std, ns, devs, stamps = [], [], [], [], []
    for window in windows:
        rows = _rows(joints, window)
        stamps.append(joints.t_ns[rows])
        values = joints.position[rows]
        q.append(values.mean(axis=0))
        std.append(values.std(axis=0, ddof=1))
        ns.append(rows.size)
        devs.append(values - q[-1])
    return JointMeans(
        np.array(q).reshape(-1, width),
        np.array(std).reshape(-1, width),
        np.array(ns, np.int64),
        _pooled(devs, tuple(joints.names), stamps),
    )


def force_means(wrenches: WrenchStream, windows: Sequence[Window]) -> ForceMeans:
    """Mean force with its standard error, and mean torque, in each window."""
    f, tau, cov, ns, devs, stamps = [], [], [], [], [], []
    for window in windows:
        rows = _rows(wrenches, window)
        stamps.append(wrenches.t_ns[rows])
        force = wrenches.force[rows]
        f.append(force.mean(axis=0))
        tau.append(wrenches.torque[rows].mean(axis=0))
        cov.append(np.cov(force, rowvar=False, ddof=1))
        ns.append(rows.size)
        devs.append(force - f[-1])
    cov_a = np.array(cov).reshape(-1, 3, 3)
    n = np.array(ns, np.int64)
    stderr = np.sqrt(np.diagonal(cov_a, axis1=1, axis2=2) / n[:, None])
    noise = _pooled(devs, ("fx", "fy", "fz"), stamps)
    return ForceMeans(
        np.array(f).reshape(-1, 3), np.array(tau).reshape(-1, 3), cov_a, stderr, n, noise
    )

"""Calibration samples per procedure: what each calibration of the note consumes.

Every extractor takes streams (from :class:`~casadi_calib.io.bags.Recording`), finds static
windows (:mod:`.windows`), averages each window (:mod:`.averaging`) and returns a frozen
dataclass of numpy arrays, one row per window, with the dropped candidates and the detection
summary. Mocap streams are moved to the joint-state clock first, ``t - time_offset_ns``
(``"estimate"`` measures the offset by :func:`~casadi_calib.io.timing.estimate_time_offset`).

Frames: {w} the Vicon world, {v} the base's Vicon model, {b} the base, {t} the tool's Vicon
model (the tool frame), {f} the force sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from casadi_calib.errors import DataError
from casadi_calib.io.averaging import (
    ForceMeans,
    JointMeans,
    force_means,
    joint_means,
    pose_means,
)
from casadi_calib.io.noise import NoiseEstimate
from casadi_calib.io.streams import FloatArray, IntArray, JointStream, PoseStream, WrenchStream
from casadi_calib.io.timing import estimate_time_offset, shift
from casadi_calib.io.windows import Rejected, StaticConfig, WindowSearch, find_static_windows

Offset = int | Literal["estimate"]


def aligned(
    joints: JointStream | None, poses: PoseStream, offset: Offset
) -> tuple[PoseStream, int]:
    if offset == "estimate":
        if joints is None:
            raise DataError("estimating a time offset needs a joint-state stream")
        offset = estimate_time_offset(joints, poses)
    moved = shift(poses, -int(offset))
    if not isinstance(moved, PoseStream):
        raise TypeError("shift changed the stream type")
    return moved, int(offset)


def bounds(search: WindowSearch) -> IntArray:
    return np.array([[w.start_ns, w.stop_ns] for w in search.windows], np.int64).reshape(-1, 2)


@dataclass(frozen=True)
class BaseRotationSamples:
    """Base poses at each yaw the base was turned to, for the centre of rotation (eq. 2).

    ``windows`` (W, 2) ns; ``T_wv`` (W, 4, 4) SE(3) mean of the base model's pose per window with
    ``cov_wv`` (W, 6, 6) its per-message spread and ``n`` (W,) messages; ``yaw`` (W,) the yaw
    of ``C_wv`` (rad), for reference. ``cov_T_wv`` (W, 6, 6) is the covariance of each mean
    (m^2, m rad, rad^2; right tangent at the mean), from ``noise``, the per-message covariance
    pooled over the windows with each window's ``n_eff`` (:mod:`.noise`)."""

    windows: IntArray
    T_wv: FloatArray
    cov_wv: FloatArray
    n: IntArray
    yaw: FloatArray
    rejected: tuple[Rejected, ...]
    summary: str
    cov_T_wv: FloatArray
    noise: NoiseEstimate


def base_rotation_samples(
    base: PoseStream,
    joints: JointStream | None = None,
    *,
    config: StaticConfig | None = None,
    time_offset_ns: Offset = 0,
    min_windows: int = 3,
) -> BaseRotationSamples:
    """Static base poses of a base-rotation recording (joints, if given, must be still too)."""
    base, _ = aligned(joints, base, time_offset_ns) if joints is not None else (base, 0)
    search = find_static_windows([base] + ([joints] if joints is not None else []), config)
    search.require(min_windows, f"{base.source}: base rotation on {base.topic}")
    means = pose_means(base, search.windows)
    yaw = np.arctan2(means.T[:, 1, 0], means.T[:, 0, 0])
    return BaseRotationSamples(
        bounds(search),
        means.T,
        means.cov,
        means.n,
        yaw,
        search.rejected,
        search.summary,
        means.cov_of_mean,
        means.noise,
    )


@dataclass(frozen=True)
class ArmSamples:
    """Arm configurations and the measured tool poses, for the mount and tool (eq. 4).

    Per window: ``q_a`` (W, n) mean joint positions in the order of ``joint_names`` with
    ``q_std`` (W, n); ``T_wt`` (W, 4, 4) SE(3) mean tool pose with ``cov_wt`` (W, 6, 6);
    ``T_wb`` (W, 4, 4) the base model's mean pose (``T_wb`` once the base zero pose is
    calibrated), or ``None`` without a base stream, with ``cov_wb``. ``cov_wt``/``cov_wb`` are
    each window's spread of the messages; the covariances of the means (right tangent at the
    mean; m^2, m rad, rad^2) are ``cov_T_wt``, ``cov_T_wb`` (W, 6, 6) and ``cov_q`` (W, n, n),
    from the per-message covariances pooled over the windows and each window's ``n_eff``,
    ``noise["tool"]``, ``noise["base"]``, ``noise["joints"]`` (:mod:`.noise`)."""

    windows: IntArray
    joint_names: tuple[str, ...]
    q_a: FloatArray
    q_std: FloatArray
    T_wt: FloatArray
    cov_wt: FloatArray
    T_wb: FloatArray | None
    cov_wb: FloatArray | None
    n_joints: IntArray
    n_tool: IntArray
    time_offset_ns: int
    rejected: tuple[Rejected, ...]
    summary: str
    cov_T_wt: FloatArray
    cov_T_wb: FloatArray | None
    cov_q: FloatArray
    noise: dict[str, NoiseEstimate]
    q_rate: FloatArray | None = None
    """(W, n) joint velocities at the samples (rad/s or m/s): the slope of the joint messages
    each motion sample was interpolated between (``sampling = "motion"`` only), for the clock
    offset's refinement (:mod:`casadi_calib.calibrations.clock`)."""
    marker: IntArray | None = None
    """(W,) which marker each sample measured, an index into ``[data] tool_markers`` (or
    ``tool_topics``): a point measurement of several markers, its samples grouped by marker."""

    def noise_summary(self) -> dict[str, dict[str, object]]:
        """What was estimated per stream, JSON-ready (for result.json)."""
        return {name: estimate.summary() for name, estimate in self.noise.items()}


def arm_samples(
    joints: JointStream,
    tool: PoseStream,
    base: PoseStream | None = None,
    *,
    config: StaticConfig | None = None,
    time_offset_ns: Offset = 0,
    min_windows: int = 3,
) -> ArmSamples:
    """One ``(q_a, T_wb, T_wt)`` per static arm configuration."""
    tool, offset = aligned(joints, tool, time_offset_ns)
    if base is not None:
        base, _ = aligned(None, base, offset)
    streams: list[JointStream | PoseStream] = [joints, tool]
    if base is not None:
        streams.append(base)
    search = find_static_windows(streams, config)
    search.require(min_windows, f"{tool.source}: arm configurations on {tool.topic}")
    q: JointMeans = joint_means(joints, search.windows)
    T_wt = pose_means(tool, search.windows)
    T_wb = pose_means(base, search.windows) if base is not None else None
    return ArmSamples(
        bounds(search),
        joints.names,
        q.q,
        q.std,
        T_wt.T,
        T_wt.cov,
        None if T_wb is None else T_wb.T,
        None if T_wb is None else T_wb.cov,
        q.n,
        T_wt.n,
        offset,
        search.rejected,
        search.summary,
        T_wt.cov_of_mean,
        None if T_wb is None else T_wb.cov_of_mean,
        q.cov_of_mean,
        {"tool": T_wt.noise, "joints": q.noise, **({} if T_wb is None else {"base": T_wb.noise})},
    )


@dataclass(frozen=True)
class ForceSamples:
    """Mean forces with a hanging mass, for the sensor tilt (note, sec. 5).

    Per loaded window: ``f_f`` (W, 3) mean force in {f} (N) with ``f_stderr`` (W, 3) and
    per-message covariance ``f_cov`` (W, 3, 3); ``tau_f`` (W, 3) mean torque (N m); ``n`` (W,)
    messages; ``q`` (W, n) mean joint positions if joints were given. Windows whose force is
    below ``min_load_fraction m g`` (the mass not hanging) are among ``rejected``. ``cov_f``
    (W, 3, 3) is the covariance of each mean force (N^2), from ``noise``, the per-message force
    covariance pooled over every static window (loaded or not) and each window's ``n_eff``."""

    windows: IntArray
    f_f: FloatArray
    f_stderr: FloatArray
    f_cov: FloatArray
    tau_f: FloatArray
    n: IntArray
    mass_kg: float
    joint_names: tuple[str, ...]
    q: FloatArray | None
    rejected: tuple[Rejected, ...]
    summary: str
    cov_f: FloatArray
    noise: NoiseEstimate


def force_samples(
    wrenches: WrenchStream,
    mass_kg: float,
    joints: JointStream | None = None,
    *,
    config: StaticConfig | None = None,
    gravity: float = 9.81,
    min_load_fraction: float = 0.5,
    min_windows: int = 1,
) -> ForceSamples:
    """Mean force per static window with the mass hanging."""
    if not mass_kg > 0:
        raise DataError(f"force samples: the hanging mass must be positive, not {mass_kg} kg")
    streams: list[WrenchStream | JointStream] = [wrenches]
    if joints is not None:
        streams.append(joints)
    search = find_static_windows(streams, config)
    means: ForceMeans = force_means(wrenches, search.windows)
    magnitude = np.linalg.norm(means.f, axis=1)
    loaded = magnitude >= min_load_fraction * mass_kg * gravity
    rejected = list(search.rejected) + [
        Rejected(
            w.start_ns,
            w.stop_ns,
            f"unloaded: |f| = {m:.2f} N < {min_load_fraction:g} m g "
            f"= {min_load_fraction * mass_kg * gravity:.2f} N",
        )
        for w, m, ok in zip(search.windows, magnitude, loaded, strict=True)
        if not ok
    ]
    kept = WindowSearch(
        tuple(w for w, ok in zip(search.windows, loaded, strict=True) if ok),
        tuple(rejected),
        search.summary + f"; {int((~loaded).sum())} windows without the mass",
    )
    kept.require(min_windows, f"{wrenches.source}: force with a hanging mass on {wrenches.topic}")
    q = joint_means(joints, kept.windows).q if joints is not None else None
    return ForceSamples(
        bounds(kept),
        means.f[loaded],
        means.stderr[loaded],
        means.cov[loaded],
        means.tau[loaded],
        means.n[loaded],
        float(mass_kg),
        joints.names if joints is not None else (),
        q,
        kept.rejected,
        kept.summary,
        means.cov_of_mean[loaded],
        means.noise,
    )

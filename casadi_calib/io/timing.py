"""Time alignment of streams: interpolation at another stream's stamps, constant clock offsets.

Interpolation never extrapolates: a query before the first or after the last sample, or inside
a gap longer than ``max_gap_ns`` (an occluded Vicon model), has no value and is reported invalid.
Rotations are interpolated by slerp on the unit quaternion, positions linearly:

    u = (t - t_k) / (t_k+1 - t_k),   r(t) = (1 - u) r_k + u r_k+1,
    q(t) = sin((1 - u) a) / sin(a) q_k + sin(u a) / sin(a) q_k+1,   cos(a) = |q_k . q_k+1|,

with ``q_k+1`` negated when ``q_k . q_k+1 < 0`` (the shorter arc).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from casadi_calib.errors import DataError
from casadi_calib.io.streams import (
    FloatArray,
    IntArray,
    JointStream,
    PoseStream,
    Stream,
    message_sigma,
    rotation_signal,
)

BoolArray = NDArray[np.bool_]


def bracket(
    t_src: IntArray, t_query: IntArray, max_gap_ns: int | None = None
) -> tuple[IntArray, FloatArray, BoolArray]:
    """Left neighbour index ``k``, fraction ``u`` in [0, 1] and validity of each query time."""
    k = np.searchsorted(t_src, t_query, side="right") - 1
    valid = (k >= 0) & (t_query <= t_src[-1]) if t_src.size else np.zeros(t_query.shape, bool)
    k = np.clip(k, 0, max(t_src.size - 2, 0))
    if t_src.size < 2:
        exact = valid & (t_query == (t_src[0] if t_src.size else 0))
        return np.zeros_like(k), np.zeros(t_query.shape), exact
    span = (t_src[k + 1] - t_src[k]).astype(float)
    u = np.clip((t_query - t_src[k]) / span, 0.0, 1.0)
    if max_gap_ns is not None:
        valid &= (span <= max_gap_ns) | (u == 0.0) | (u == 1.0)
    return k, u, valid


def slerp(q0: FloatArray, q1: FloatArray, u: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) a fraction ``u`` of the way from ``q0`` to ``q1``."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    small = angle < 1e-6  # sin(a) ~ a: the weights tend to the linear ones
    sin_a = np.where(small, 1.0, np.sin(angle))
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * angle) / sin_a)
    w1 = np.where(small, u, np.sin(u * angle) / sin_a)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def interpolate_poses(
    poses: PoseStream, t_ns: IntArray, max_gap_ns: int | None = None
) -> tuple[PoseStream, BoolArray]:
    """Poses at the query times where they are defined, and the validity mask of the queries."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    k, u, valid = bracket(poses.t_ns, t_ns, max_gap_ns)
    k, u = k[valid], u[valid]
    if len(poses) < 2:
        return replace(
            poses, t_ns=t_ns[valid], position=poses.position[k], quat_xyzw=poses.quat_xyzw[k]
        ), valid
    position = (1.0 - u)[:, None] * poses.position[k] + u[:, None] * poses.position[k + 1]
    quat = slerp(poses.quat_xyzw[k], poses.quat_xyzw[k + 1], u)
    return replace(poses, t_ns=t_ns[valid], position=position, quat_xyzw=quat), valid


def interpolate_joints(
    joints: JointStream, t_ns: IntArray, max_gap_ns: int | None = None
) -> tuple[JointStream, BoolArray]:
    """Joint positions (linear) at the query times where they are defined, and the mask."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    k, u, valid = bracket(joints.t_ns, t_ns, max_gap_ns)
    k, u = k[valid], u[valid]
    hi = np.minimum(k + 1, len(joints) - 1)
    position = (1.0 - u)[:, None] * joints.position[k] + u[:, None] * joints.position[hi]
    return replace(joints, t_ns=t_ns[valid], position=position, velocity=None), valid


def shift(stream: Stream, offset_ns: int) -> Stream:
    """The same stream with ``offset_ns`` added to every stamp."""
    return replace(stream, t_ns=stream.t_ns + np.int64(offset_ns))


def motion_speed(
    stream: JointStream | PoseStream, span_s: float = 0.1
) -> tuple[FloatArray, FloatArray]:
    """A speed signal (times in s from the stream's first stamp, speeds) for clock alignment.

    Differences over ``span_s`` rather than neighbouring samples, so that measurement noise
    (sigma / dt) does not swamp the motion. Pose speed adds translation (m/s) and rotation
    (rad/s) times a 0.5 m lever, so turning in place and driving both register."""
    t = (stream.t_ns - stream.t_ns[0]) / 1e9
    if t.size < 3:
        return t, np.zeros_like(t)
    period = float(np.median(np.diff(t)))
    step = max(round(span_s / period), 1)
    if isinstance(stream, JointStream):
        delta = np.linalg.norm(stream.position[step:] - stream.position[:-step], axis=1)
    else:
        move = np.linalg.norm(stream.position[step:] - stream.position[:-step], axis=1)
        dot = np.abs(np.sum(stream.quat_xyzw[step:] * stream.quat_xyzw[:-step], axis=1))
        delta = move + 0.5 * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    dt = t[step:] - t[:-step]
    return 0.5 * (t[step:] + t[:-step]), delta / dt


def noise_speed(stream: JointStream | PoseStream, span_s: float = 0.1) -> float:
    """The speed (as :func:`motion_speed`'s) that the measurement noise alone gives: per
    component ``s = 1.4826 MAD(x_k-1 - 2 x_k + x_k+1) / sqrt(6)`` (white noise; smooth motion
    adds little), then ``sqrt(2 sum s^2) / (step dt)`` (poses: translation plus 0.5 m times
    the rotation, from twice the quaternion's vector part)."""
    if len(stream) < 5:
        return 0.0
    period = float(np.median(np.diff(stream.t_ns))) / 1e9
    step = max(round(span_s / period), 1)
    if isinstance(stream, JointStream):
        parts = [stream.position]
    else:
        parts = [stream.position, 0.5 * rotation_signal(stream.quat_xyzw)]
    floor = 0.0
    for values in parts:
        sigma = message_sigma(values)
        floor += float(np.sqrt(2.0 * np.sum(sigma**2))) / (step * period)
    return floor


def _has_motion(stream: JointStream | PoseStream, speed: FloatArray) -> bool:
    """Whether ``speed`` (:func:`motion_speed`) shows motion to align clocks with: its 99th
    percentile above 5 times its median (still most of the time, moving some of it), or, for a
    robot moving most of the time, above 5 times its 5th percentile (still at times) and above
    5 times the speed of the noise alone (:func:`noise_speed`)."""
    top = float(np.quantile(speed, 0.99))
    if top > 5 * float(np.median(speed)) + 1e-12:
        return True
    return top > 5 * float(np.quantile(speed, 0.05)) + 1e-12 and top > 5 * noise_speed(stream)


def estimate_time_offset(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    grid_s: float = 0.001,
) -> int:
    """Constant offset (ns) of the mocap clock: ``t_pose - offset ~ t_joint`` for one instant.

    Maximises the cross-correlation of the two streams' motion-speed signals (both vanish when
    the robot stands still and rise together when it moves) on a ``grid_s`` grid within
    ``+-max_offset_s``, refined by a parabola through the peak and its neighbours. Needs motion
    in both streams (:func:`_has_motion`); raises :class:`DataError` if either has none."""
    t0 = min(int(joints.t_ns[0]), int(poses.t_ns[0])) if len(joints) and len(poses) else 0
    signals = []
    for stream in (joints, poses):
        t, speed = motion_speed(stream)
        if t.size < 3 or not _has_motion(stream, speed):
            raise DataError(
                f"{stream.source}: topic {stream.topic}: no motion to align clocks with"
            )
        signals.append(((stream.t_ns[0] - t0) / 1e9 + t, speed))
    start = max(s[0][0] for s in signals)
    stop = min(s[0][-1] for s in signals)
    if stop - start < 4 * max_offset_s:
        raise DataError(
            f"{poses.source}: topics {joints.topic} and {poses.topic} overlap for "
            f"{max(stop - start, 0):.3f} s, too short to estimate a clock offset"
        )
    grid = np.arange(start, stop, grid_s)
    a, b = (np.interp(grid, t, s) for t, s in signals)
    max_lag = round(max_offset_s / grid_s)
    # Pearson correlation per lag of the joint signal's interior (fixed) with the pose signal
    # shifted by the lag: a plain correlation sum is biased by how much of the pose signal's
    # energy each lag happens to cover, which moves the peak of a broad correlation by ms.
    core = slice(max_lag, grid.size - max_lag)
    m = grid.size - 2 * max_lag
    inner = np.zeros_like(a)
    inner[core] = a[core] - a[core].mean()
    size = 1 << int(np.ceil(np.log2(2 * grid.size)))
    corr = np.fft.irfft(np.fft.rfft(b, size) * np.conj(np.fft.rfft(inner, size)), size)
    lags = np.arange(-max_lag, max_lag + 1)
    c1, c2 = np.r_[0.0, np.cumsum(b)], np.r_[0.0, np.cumsum(b * b)]
    lo, hi = max_lag + lags, max_lag + lags + m
    s1, s2 = c1[hi] - c1[lo], c2[hi] - c2[lo]
    spread = np.sqrt(np.maximum(s2 - s1 * s1 / m, 1e-300))
    values = corr[lags % size] / spread
    i = int(np.argmax(values))
    refine = 0.0
    if 0 < i < values.size - 1:
        y0, y1, y2 = values[i - 1], values[i], values[i + 1]
        denominator = y0 - 2 * y1 + y2
        refine = 0.5 * (y0 - y2) / denominator if denominator != 0 else 0.0
    return round((lags[i] + refine) * grid_s * 1e9)


def time_offset_std(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    segments: int = 4,
    grid_s: float = 0.001,
) -> float | None:
    """Standard error (s) of :func:`estimate_time_offset`, from its spread over disjoint
    segments of the overlap: ``std(offset_i) / sqrt(K)`` over the K segments (at most
    ``segments``, each at least ``5 max_offset_s`` long) that have motion in both streams;
    ``None`` when fewer than two do."""
    start = max(int(joints.t_ns[0]), int(poses.t_ns[0]))
    stop = min(int(joints.t_ns[-1]), int(poses.t_ns[-1]))
    count = min(segments, int((stop - start) / 1e9 // (5 * max_offset_s)))
    offsets = []
    for i in range(count):
        lo = start + (stop - start) * i // count
        hi = start + (stop - start) * (i + 1) // count
        margin = int(max_offset_s * 1e9)
        try:
            offsets.append(estimate_time_offset(
                joints.between(lo, hi), poses.between(lo - margin, hi + margin), max_offset_s,
                grid_s,
            ))
        except DataError:
            continue
    if len(offsets) < 2:
        return None
    return float(np.std(offsets, ddof=1) / np.sqrt(len(offsets)) / 1e9)

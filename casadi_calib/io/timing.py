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


def _cubic(t_ns: IntArray, values: FloatArray, query_ns: IntArray) -> FloatArray:
    """Cubic Hermite interpolation (N, d) -> (Q, d) with the tangents of the neighbours'
    differences (Catmull-Rom on uneven stamps): exact for quadratics, so that a servo's ringing
    sampled at a few tens of Hz keeps its shape (linear interpolation flattens its peaks by
    ``(omega dt)^2 / 8``). Queries outside are held at the ends."""
    t = (t_ns - t_ns[0]) / 1e9
    x = np.clip((query_ns - t_ns[0]) / 1e9, 0.0, t[-1])
    if t.size < 3:
        return np.stack([np.interp(x, t, v) for v in values.T], axis=1)
    k = np.clip(np.searchsorted(t, x, side="right") - 1, 0, t.size - 2)
    slope = np.empty_like(values)
    slope[1:-1] = (values[2:] - values[:-2]) / (t[2:] - t[:-2])[:, None]
    slope[0] = (values[1] - values[0]) / (t[1] - t[0])
    slope[-1] = (values[-1] - values[-2]) / (t[-1] - t[-2])
    h = (t[k + 1] - t[k])[:, None]
    u = (x - t[k])[:, None] / h
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return np.asarray(h00 * values[k] + h10 * h * slope[k] + h01 * values[k + 1]
                      + h11 * h * slope[k + 1])


def grid_speed(stream: JointStream | PoseStream, t_ns: IntArray, span_s: float) -> FloatArray:
    """:func:`motion_speed`'s speed at the times ``t_ns``, from the stream interpolated
    (:func:`_cubic`; quaternions on one hemisphere, normalised) at ``t -+ span_s / 2``: the same
    difference in time for every stream whatever its rate, so that two streams of one motion
    give one signal (differences over a number of messages are spans of different lengths
    at different rates, which weight a servo's ringing after a move differently and move a
    correlation's peak by ms)."""
    half = round(span_s * 5e8)
    if isinstance(stream, JointStream):
        q0, q1 = (_cubic(stream.t_ns, stream.position, t_ns + sign * half) for sign in (-1, 1))
        return np.asarray(np.linalg.norm(q1 - q0, axis=1) / span_s)
    quat = stream.quat_xyzw.copy()
    flip = np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0, -1.0, 1.0))
    quat[1:] *= flip[:, None]
    values = np.column_stack([stream.position, quat])
    v0, v1 = (_cubic(stream.t_ns, values, t_ns + sign * half) for sign in (-1, 1))
    move = np.linalg.norm(v1[:, :3] - v0[:, :3], axis=1)
    q0 = v0[:, 3:] / np.linalg.norm(v0[:, 3:], axis=1, keepdims=True)
    q1 = v1[:, 3:] / np.linalg.norm(v1[:, 3:], axis=1, keepdims=True)
    dot = np.abs(np.sum(q0 * q1, axis=1))
    return np.asarray((move + 0.5 * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))) / span_s)


def _has_motion(stream: JointStream | PoseStream, speed: FloatArray) -> bool:
    """Whether ``speed`` (:func:`motion_speed`) shows motion to align clocks with: its 99th
    percentile above 5 times its median (still most of the time, moving some of it), or, for a
    robot moving most of the time, above 5 times its 5th percentile (still at times) and above
    5 times the speed of the noise alone (:func:`noise_speed`)."""
    top = float(np.quantile(speed, 0.99))
    if top > 5 * float(np.median(speed)) + 1e-12:
        return True
    return top > 5 * float(np.quantile(speed, 0.05)) + 1e-12 and top > 5 * noise_speed(stream)


SPEED_SPAN_S = 0.1
"""s: the span of :func:`motion_speed`'s differences in the clock alignment."""


STILL_FRACTION = 0.01
"""The joints stand still where their speed is below this fraction of its peak: the moves
between such stretches are the clock offset's independent pieces (:func:`time_offset`)."""
BLOCK_S = 2.0
"""s: a move longer than this is cut into pieces this long (:func:`time_offset`), each far
longer than the noise's reach (:data:`SPEED_SPAN_S` plus two message periods)."""


def time_offset(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    grid_s: float = 0.001,
) -> tuple[int, float | None]:
    """Constant offset (ns) of the mocap clock, ``t_pose - offset ~ t_joint`` for one instant,
    and its standard error (s; ``None`` without enough motion to say).

    The two streams' motion-speed signals (:func:`motion_speed`: both vanish when the robot
    stands still and rise together when it moves), on a ``grid_s`` grid, joints ``a(t)``
    (the interior, fixed), poses ``b(t + tau)`` within ``+-max_offset_s``: ``tau`` maximises
    their Pearson correlation (refined by a parabola through the peak and its neighbours),
    which is the least-squares shift of the regression ``a ~ beta_0 + beta_1 b(t + tau)``
    (its residual sum is ``S_aa (1 - rho^2)``). Needs motion in both streams
    (:func:`_has_motion`); raises :class:`DataError` if either has none.

    Standard error, to first order in the pose signal's error ``n = b(t + tau) - (a -
    beta_0) / beta_1`` (the joints' noise is negligible) with ``d = a' / beta_1`` the
    noise-free slope of ``b``: ``dtau = -sum_i d_i n_i / sum_i d_i^2``. The sum is split into
    pieces ``G_j = sum_{i in j} d_i n_i``: each move between stills of the joints (speed
    below :data:`STILL_FRACTION` of its peak), cut into :data:`BLOCK_S` blocks when longer;
    the pieces are taken as independent (a move's noise reaches :data:`SPEED_SPAN_S` plus two
    message periods; the error of sampling a move's fast parts, a servo's ringing, differs
    per move), so, cluster-robust with K pieces,

        Var(tau) = K / (K - 1) sum_j G_j^2 / (sum_i d_i^2)^2,

    ``None`` with fewer than two pieces or without a parabola's refinement (the peak at an end
    of the range). It holds when the two signals are the same function of the motion up to
    scale and offset (as the turning speeds of :func:`~.sampling.rotation_offset` are): a
    joint speed against a tool's translation speed differ in shape along a move, which moves
    the peak by a bias no noise-based error accounts for. With K ~ 7 moves the std has ~6
    dof; at 25 Hz joints the ringing's sampling error shares its sign across a recording's
    moves in part (benchmarks/README.md: 2-sigma coverage 84 %)."""
    t0 = min(int(joints.t_ns[0]), int(poses.t_ns[0])) if len(joints) and len(poses) else 0
    signals = []
    periods = []
    for stream in (joints, poses):
        if len(stream) < 3:  # one message of the tool (or none within the base's span)
            raise DataError(
                f"{stream.source}: topic {stream.topic}: {len(stream)} message"
                f"{'' if len(stream) == 1 else 's'} to align clocks with (at least 3, and "
                "motion, are needed; a recording of the arm has hundreds)"
            )
        t, speed = motion_speed(stream, SPEED_SPAN_S)
        if not _has_motion(stream, speed):
            raise DataError(
                f"{stream.source}: topic {stream.topic}: no motion to align clocks with"
            )
        signals.append(((stream.t_ns[0] - t0) / 1e9 + t, speed))
        periods.append(float(np.median(np.diff(stream.t_ns))) / 1e9)
    start = max(s[0][0] for s in signals)
    stop = min(s[0][-1] for s in signals)
    if stop - start < 4 * max_offset_s:
        raise DataError(
            f"{poses.source}: topics {joints.topic} and {poses.topic} overlap for "
            f"{max(stop - start, 0):.3f} s, too short to estimate a clock offset"
        )
    grid = np.arange(start, stop, grid_s)
    a, b = (grid_speed(stream, t0 + np.round(grid * 1e9).astype(np.int64), SPEED_SPAN_S)
            for stream in (joints, poses))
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
    if not 0 < i < values.size - 1:
        return round(lags[i] * grid_s * 1e9), None
    y0, y1, y2 = values[i - 1], values[i], values[i + 1]
    denominator = y0 - 2 * y1 + y2
    refine = 0.5 * (y0 - y2) / denominator if denominator != 0 else 0.0
    tau = (lags[i] + refine) * grid_s
    # the standard error at tau (module docstring of this function)
    a_core = a[core]
    b_tau = np.interp(grid[core] + tau, grid, b)
    beta_1, beta_0 = np.polyfit(b_tau, a_core, 1)
    if not beta_1 > 0:
        return round(tau * 1e9), None
    n = b_tau - (a_core - beta_0) / beta_1
    d = np.gradient(a_core, grid_s) / beta_1
    moving = a_core > STILL_FRACTION * float(a_core.max())
    # pieces: each move from rest to rest, in blocks of at most BLOCK_S (a mostly moving arm)
    starts = np.r_[moving[0], moving[1:] & ~moving[:-1]]
    move = np.cumsum(starts) - 1
    since = np.arange(m) - np.flatnonzero(starts)[np.maximum(move, 0)]
    block = move * (int(since.max() * grid_s / BLOCK_S) + 1) + (since * grid_s // BLOCK_S)
    _, piece = np.unique(block[moving], return_inverse=True)
    G = np.bincount(piece, weights=(d * n)[moving])
    information = float(np.sum(d * d))
    if G.size < 2 or not information > 0:
        return round(tau * 1e9), None
    return round(tau * 1e9), float(np.sqrt(G.size / (G.size - 1) * np.sum(G**2)) / information)


def estimate_time_offset(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    grid_s: float = 0.001,
) -> int:
    """Constant offset (ns) of the mocap clock, ``t_pose - offset ~ t_joint`` for one instant
    (:func:`time_offset`)."""
    return time_offset(joints, poses, max_offset_s, grid_s)[0]


def time_offset_std(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    grid_s: float = 0.001,
) -> float | None:
    """Standard error (s) of :func:`estimate_time_offset` (:func:`time_offset`)."""
    return time_offset(joints, poses, max_offset_s, grid_s)[1]

"""Time alignment of streams: interpolation at another stream's stamps, constant clock offsets.

Interpolation never extrapolates: a query before the first or after the last sample, or inside
a gap longer than ``max_gap_ns`` (an occluded Vicon model), has no value and is reported invalid.
Rotations are interpolated by slerp on the unit quaternion, positions linearly:

    u = (t - t_k) / (t_k+1 - t_k),   r(t) = (1 - u) r_k + u r_k+1,
    q(t) = sin((1 - u) a) / sin(a) q_k + sin(u a) / sin(a) q_k+1,   cos(a) = |q_k . q_k+1|,

with ``q_k+1`` negated when ``q_k . q_k+1 < 0`` (the shorter arc).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from casadi_calib.errors import DataError
from casadi_calib.io.streams import (
    FloatArray,
    IntArray,
    JointStream,
    PoseStream,
    Stream,
    format_stamp,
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


CUBIC_CHUNK = 1 << 14
"""Queries per pass of :func:`_cubic_pairs` and :func:`grid_speed`: their temporaries (a few arrays
of this many rows) stay in the processor's cache instead of streaming a 100 MB array per
operation through memory, and are reused instead of arrays of every query whose pages a new
process faults in (about 3 ms per 4 MB here). :func:`grid_speed` of both streams of a 263 s
turning grid at 0.5 ms (526,000 points) took 49, 38, 35, 41 and 62 ms at 2^12 .. 2^16."""


@dataclass(frozen=True)
class _Hermite:
    """Cubic Hermite interpolation (N, d) -> (d, Q) with the tangents of the neighbours'
    differences (Catmull-Rom on uneven stamps): exact for quadratics, so that a servo's ringing
    sampled at a few tens of Hz keeps its shape (linear interpolation flattens its peaks by
    ``(omega dt)^2 / 8``); queries outside are held at the ends, and each query's value
    depends on it alone. It is a table of one column per interval
    ``k`` (rows ``t_k``, its width ``h``, the values ``v_k`` and ``v_k+1`` and the tangents
    ``s_k`` and ``s_k+1``, ``d`` rows each), evaluated in the Hermite form

        p(u) = h00 v_k + h10 h s_k + h01 v_k+1 + h11 h s_k+1,   u = (x - t_k) / h,

    summed in that order: the operations of the gathers per query it replaces, to the bit.
    Not Horner's form of the same cubic, which would save another 4 ms of the 263 s turning
    grid's 13: its other rounding of the quaternions moves the turning speeds where the arm
    stands still (``arccos`` near 1 turns 1e-16 into 1e-9 rad/s) and with them a part's
    leverage-corrected sigma by up to 5e-9 of itself (40 bench_clock_offset recordings)."""

    t0_ns: int
    t: FloatArray
    values: FloatArray
    table: FloatArray

    @staticmethod
    def of(t_ns: IntArray, values: FloatArray) -> _Hermite:
        """The table of the stamps ``t_ns`` (N,) and ``values`` (N, d)."""
        t = (t_ns - t_ns[0]) / 1e9
        if t.size < 3:
            return _Hermite(int(t_ns[0]), t, values, np.empty((0, 0)))
        slope = np.empty_like(values)
        slope[1:-1] = (values[2:] - values[:-2]) / (t[2:] - t[:-2])[:, None]
        slope[0] = (values[1] - values[0]) / (t[1] - t[0])
        slope[-1] = (values[-1] - values[-2]) / (t[-1] - t[-2])
        width = t[1:] - t[:-1]
        table = np.concatenate([t[:-1, None], width[:, None], values[:-1], values[1:],
                                slope[:-1], slope[1:]], axis=1).T.copy()
        return _Hermite(int(t_ns[0]), t, values, table)

    def at(self, query_ns: IntArray) -> FloatArray:
        """The interpolant at ``query_ns`` (a few thousand: one pass), (d, Q): a row per
        column of the values. Sorted queries (a grid) fill each interval in one run, so
        their intervals' columns are repeated run by run (``np.repeat``) instead of searched
        and gathered query by query: the same columns, hence the same numbers, and
        the 525,956 queries of 4 columns of a 263 s turning grid in 13 ms
        instead of 23 (a binary search and four gathers of rows per query)."""
        t = self.t
        x = np.clip((query_ns - self.t0_ns) / 1e9, 0.0, t[-1])
        if t.size < 3:
            return np.stack([np.interp(x, t, v) for v in self.values.T])
        last = t.size - 2
        if x.size and bool(np.all(x[1:] >= x[:-1])):
            # k_i = clip(searchsorted(t, x_i, "right") - 1, 0, N - 2): interval j > first
            # starts at the first query >= t_j
            lo, hi = np.clip(np.searchsorted(t, x[[0, -1]], side="right") - 1, 0, last)
            starts = np.searchsorted(x, t[lo + 1:hi + 1], side="left")
            runs = np.diff(np.r_[0, starts, x.size])
            block = np.repeat(self.table[:, lo:hi + 1], runs, axis=1)
        else:
            k = np.clip(np.searchsorted(t, x, side="right") - 1, 0, last)
            block = self.table.take(k, axis=1)
        d = self.values.shape[1]
        h = block[1]
        u = (x - block[0]) / h
        u2, u3 = u**2, u**3
        h00, h10 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u
        h01, h11 = -2 * u3 + 3 * u2, u3 - u2
        v0, v1, s0, s1 = (block[2 + i * d:2 + (i + 1) * d] for i in range(4))
        r = h00 * v0
        r += h10 * h * s0
        r += h01 * v1
        r += h11 * h * s1
        return r


def _cubic_pairs(
    spline: _Hermite, t_ns: IntArray, lo_ns: int, hi_ns: int,
    prepare: Callable[[FloatArray], None] | None = None,
) -> Iterator[tuple[slice, FloatArray, FloatArray]]:
    """Per :data:`CUBIC_CHUNK` rows ``c`` of the sorted times ``t_ns``, ``spline`` at
    ``t_ns[c] + lo_ns`` and at ``t_ns[c] + hi_ns`` ((d, rows) each), every evaluated block
    first passed to ``prepare`` (in place). When the grid's step divides ``hi_ns - lo_ns``,
    the queries at ``+ hi_ns`` are those at ``+ lo_ns`` ``m`` rows on: the block of a chunk
    is then one evaluation of its rows and ``m`` more (for 16,384 rows and ``m = 200``, 1.2 %
    over half the work of two), its two results views of it; else two evaluations. Each
    query's value is its own either way (:meth:`_Hermite.at`'s)."""
    n = t_ns.size
    for a in range(0, n, CUBIC_CHUNK):
        c = slice(a, min(a + CUBIC_CHUNK, n))
        lo, hi = t_ns[c] + lo_ns, t_ns[c] + hi_ns
        rows = lo.size
        m = int(np.searchsorted(lo, hi[0]))
        if 0 < m < rows and np.array_equal(hi[:rows - m], lo[m:]):
            both = spline.at(np.concatenate([lo, hi[rows - m:]]))
            if prepare is not None:
                prepare(both)
            yield c, both[:, :rows], both[:, m:]
            continue
        v0, v1 = spline.at(lo), spline.at(hi)
        if prepare is not None:
            prepare(v0)
            prepare(v1)
        yield c, v0, v1


def grid_speed(stream: JointStream | PoseStream, t_ns: IntArray, span_s: float) -> FloatArray:
    """:func:`motion_speed`'s speed at the times ``t_ns``, from the stream interpolated
    (:class:`_Hermite`; quaternions on one hemisphere, normalised) at ``t -+ span_s / 2``: the same
    difference in time for every stream whatever its rate, so that two streams of one motion
    give one signal (differences over a number of messages are spans of different lengths
    at different rates, which weight a servo's ringing after a move differently and move a
    correlation's peak by ms).

    Chunk by chunk (:func:`_cubic_pairs`): the interpolation, the normalisation and the
    speed of :data:`CUBIC_CHUNK` rows at a time, so that no array of every query but the
    speeds is made: on the 263 s turning grid of 526,000 points at 0.5 ms, 18 ms per stream
    instead of 40 (whole arrays of the queries' values and units: 2,700 page faults more
    per stream)."""
    half = round(span_s * 5e8)
    t_ns = np.asarray(t_ns)
    out = np.empty(t_ns.size)
    if isinstance(stream, JointStream):
        for c, q0, q1 in _cubic_pairs(_Hermite.of(stream.t_ns, stream.position), t_ns,
                                      -half, half):
            out[c] = _row_norm((q1 - q0).T) / span_s
        return out
    quat = stream.quat_xyzw.copy()
    flip = np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0, -1.0, 1.0))
    quat[1:] *= flip[:, None]
    # a stream without positions (rotation_offset's turning alone) moves by exactly 0
    turning = not stream.position.any()
    values = quat if turning else np.column_stack([stream.position, quat])

    def normalise(block: FloatArray) -> None:  # each query's quaternion over its norm, once
        r = block[-4:]
        np.divide(r, _row_norm(r.T), out=r)

    for c, v0, v1 in _cubic_pairs(_Hermite.of(stream.t_ns, values), t_ns, -half, half,
                                  normalise):
        move: FloatArray | float
        move = 0.0 if turning else _row_norm((v1[:3] - v0[:3]).T)
        dot = np.abs(_row_dot(v0[-4:].T, v1[-4:].T))
        out[c] = (move + 0.5 * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))) / span_s
    return out


def _row_dot(x: FloatArray, y: FloatArray) -> FloatArray:
    """``sum_j x_ij y_ij`` per row, summed in column order."""
    total = x[:, 0] * y[:, 0]
    for j in range(1, x.shape[1]):
        total += x[:, j] * y[:, j]
    return total


def _row_norm(x: FloatArray) -> FloatArray:
    """The Euclidean norm of each row."""
    return np.asarray(np.sqrt(_row_dot(x, x)))


def _has_motion(stream: JointStream | PoseStream, speed: FloatArray) -> bool:
    """Whether ``speed`` (:func:`motion_speed`) shows motion to align clocks with: its 99th
    percentile above 5 times its median (still most of the time, moving some of it), or, for a
    robot moving most of the time, above 5 times its 5th percentile (still at times) and above
    5 times the speed of the noise alone (:func:`noise_speed`)."""
    top = float(np.quantile(speed, 0.99))
    if top > 5 * float(np.median(speed)) + 1e-12:
        return True
    return top > 5 * float(np.quantile(speed, 0.05)) + 1e-12 and top > 5 * noise_speed(stream)


def fft_size(n: int) -> int:
    """The smallest ``2^a 3^b 5^c >= n`` (a length numpy's FFT is fast at)."""
    best = 1 << max(int(n - 1).bit_length(), 0)
    five = 1
    while five < best:
        three = five
        while three < best:
            size = three << max(int(-(-n // three) - 1).bit_length(), 0)
            best = min(best, size)
            three *= 3
        five *= 5
    return best


SPEED_SPAN_S = 0.1
"""s: the span of :func:`motion_speed`'s differences in the clock alignment."""


STILL_FRACTION = 0.01
"""The joints stand still where their speed is below this fraction of its peak: the moves
between such stretches are the clock offset's independent pieces (:func:`time_offset`)."""
BLOCK_S = 2.0
"""s: a move longer than this is cut into pieces this long (:func:`time_offset`), each far
longer than the noise's reach (:data:`SPEED_SPAN_S` plus two message periods)."""


def lag_correlation(a: FloatArray, b: FloatArray, max_lag: int) -> FloatArray:
    """Per lag ``l = -max_lag .. max_lag``, the Pearson correlation of ``a``'s interior
    ``a[L:n-L]`` (``L = max_lag``, fixed) with ``b[L+l:n-L+l]``, times the norm of the
    interior's deviations from its mean (a constant: the peak's place and shape are the
    correlation's). A plain correlation sum would be biased by how much of ``b``'s energy
    each lag happens to cover, which moves the peak of a broad correlation by ms.

    The sums over the ``n - 2L`` products for all lags at once by FFT: a circular correlation
    of any length ``>= n`` (:func:`fft_size`), since the interior shifted by at most ``L``
    stays within ``0 .. n-1`` and never wraps; the spreads by cumulative sums
    (:func:`_prefix_sums`). The spectra are multiplied in place, the inverse written over
    the interior: three arrays of ``n`` fewer (no faster when warm; each new 4 MB array
    costs a new process about 3 ms of page faults here)."""
    n = a.size
    core = slice(max_lag, n - max_lag)
    m = n - 2 * max_lag
    size = fft_size(n)
    inner = np.zeros(size)
    np.subtract(a[core], a[core].mean(), out=inner[core])
    spectrum = np.fft.rfft(b, size)
    other = np.fft.rfft(inner, size)
    spectrum *= np.conjugate(other, out=other)
    del other
    corr = np.fft.irfft(spectrum, size, out=inner)  # inner's values are in the spectrum
    lags = np.arange(-max_lag, max_lag + 1)
    lo, hi = max_lag + lags, max_lag + lags + m
    (c1_lo, c1_hi), (c2_lo, c2_hi) = _prefix_sums(b, [lo, hi])
    s1, s2 = c1_hi - c1_lo, c2_hi - c2_lo
    spread = np.sqrt(np.maximum(s2 - s1 * s1 / m, 1e-300))
    return np.asarray(corr[lags % size] / spread)


def _prefix_sums(x: FloatArray, at: Sequence[IntArray]) -> tuple[list[FloatArray],
                                                                    list[FloatArray]]:
    """``c1 = [0, cumsum(x)]`` and ``c2 = [0, cumsum(x * x)]`` at each index array of ``at``
    (``c1[j]`` the sum of ``x[:j]``), without the arrays of every prefix: the cumulative sums
    :data:`CUBIC_CHUNK` values at a time, each chunk's first value plus the sum so far (the
    same additions in the same order as one ``cumsum``, hence the same numbers)."""
    wanted = np.concatenate(at)
    c1, c2 = np.zeros(wanted.size), np.zeros(wanted.size)
    carry1 = carry2 = 0.0
    for a in range(0, x.size, CUBIC_CHUNK):
        chunk = x[a:a + CUBIC_CHUNK]
        sums, squares = chunk.copy(), chunk * chunk
        sums[0] += carry1
        squares[0] += carry2
        np.cumsum(sums, out=sums)
        np.cumsum(squares, out=squares)
        carry1, carry2 = float(sums[-1]), float(squares[-1])
        here = (wanted > a) & (wanted <= a + chunk.size)
        c1[here] = sums[wanted[here] - a - 1]
        c2[here] = squares[wanted[here] - a - 1]
    cuts = np.cumsum([len(i) for i in at])[:-1]
    return np.split(c1, cuts), np.split(c2, cuts)


def time_offset(
    joints: JointStream,
    poses: PoseStream,
    max_offset_s: float = 0.5,
    grid_s: float = 0.001,
    *,
    leverage: bool = False,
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
    moves in part (benchmarks/README.md: 2-sigma coverage 84 %).

    ``leverage``: the standard error of a part of a recording (the clock-jump check's,
    :func:`segment_offsets`), each piece's score corrected for its leverage ``h_j = I_j /
    I`` (its share ``I_j = sum_{i in j} d_i^2`` of the information ``I``):

        Var(tau) = sum_j (G_j / (1 - h_j))^2 / I^2,

    the jackknife's (leave one piece out: ``tau_(j) - tau = G_j / (I (1 - h_j))``; CR3 of
    the cluster-robust variances). The residual score of a piece that carries much of the
    information is small because the piece itself placed ``tau``: ``E G_j^2 = (1 - h_j)^2
    V_j + h_j^2 sum_{k != j} V_k`` for independent pieces of variance ``V_k``, where the
    ``K / (K - 1)`` above assumes ``h_j = 1 / K``. A part of a recording of arrivals that
    ring holds one or two of them, and a ring's two or three half-periods (pieces between
    the speed's zeros) carry almost all its information: ``h_j`` of 0.3-0.6, the residual
    scores a fraction of the errors, and the parts' offsets 5 of their cluster-robust sigmas
    apart in 2.5 % of bench_accuracy's constant-offset whole_robot draws (measured in
    benchmarks/bench_clock_jump.py: :data:`CHANGE_SIGMAS`). ``None``
    also when one piece holds all the information (``h_j = 1``: nothing to check it by).
    The whole recording's error (``leverage`` false) is the cluster-robust one above."""
    return speed_grid(joints, poses, max_offset_s, grid_s).offset(leverage=leverage)


def _motion_signals(joints: JointStream | PoseStream, poses: PoseStream,
                    t0: int) -> list[tuple[FloatArray, FloatArray]]:
    """Each stream's :func:`motion_speed` (times in s from ``t0``, speeds); raises
    :class:`DataError` for a stream with fewer than 3 messages or without motion."""
    signals = []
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
    return signals


def _overlap(joints: JointStream | PoseStream, poses: PoseStream,
             signals: list[tuple[FloatArray, FloatArray]],
             max_offset_s: float) -> tuple[float, float]:
    """The span (s from the signals' origin) both speed signals cover; raises
    :class:`DataError` when it is shorter than ``4 max_offset_s``."""
    start = max(s[0][0] for s in signals)
    stop = min(s[0][-1] for s in signals)
    if stop - start < 4 * max_offset_s:
        raise DataError(
            f"{poses.source}: topics {joints.topic} and {poses.topic} overlap for "
            f"{max(stop - start, 0):.3f} s, too short to estimate a clock offset"
        )
    return float(start), float(stop)


@dataclass(frozen=True)
class SpeedGrid:
    """The two speed signals of :func:`time_offset` on one grid: ``grid`` (s from
    ``t0_ns``, step ``grid_s``), the joints' ``a`` and the poses' ``b`` (rad/s, or m/s plus
    0.5 m times rad/s) at its times, the lags searched ``+-max_offset_s``. :meth:`offset` is
    the whole recording's clock offset; :meth:`part` a part's, from the same grid's points
    within it (the clock-jump check's segments: the interpolation done once)."""

    t0_ns: int
    grid: FloatArray
    a: FloatArray
    b: FloatArray
    grid_s: float
    max_offset_s: float

    def offset(self, leverage: bool = False) -> tuple[int, float | None]:
        """:func:`time_offset` of the whole grid: offset (ns), standard error (s; with each
        piece's ``leverage``, :func:`time_offset`'s, when true)."""
        return _grid_offset(self.grid, self.a, self.b, self.max_offset_s, self.grid_s,
                            leverage)

    def part(self, joints: JointStream | PoseStream, poses: PoseStream,
             leverage: bool = True) -> tuple[int, float | None]:
        """:func:`time_offset` of ``joints`` and ``poses`` (both streams cut to a part of
        this grid's span, as :meth:`PoseStream.between` cuts them): the same checks (3
        messages, motion, ``4 max_offset_s`` of overlap) and the same span (where both
        parts' speed signals are), but this grid's points within that span instead of a grid
        of its own. The difference from the part's own grid is the grid's phase (less than
        ``grid_s``) and the interpolation at the part's two ends, which here uses the
        messages beyond them. The standard error is a part's: :func:`time_offset`'s with
        ``leverage`` (false: the whole recording's kind, for comparison)."""
        signals = _motion_signals(joints, poses, self.t0_ns)
        start, stop = _overlap(joints, poses, signals, self.max_offset_s)
        lo, hi = np.searchsorted(self.grid, [start, stop])
        inside = slice(int(lo), int(hi))
        return _grid_offset(self.grid[inside], self.a[inside], self.b[inside],
                            self.max_offset_s, self.grid_s, leverage)


def speed_grid(joints: JointStream | PoseStream, poses: PoseStream,
               max_offset_s: float = 0.5, grid_s: float = 0.001) -> SpeedGrid:
    """The speed signals of :func:`time_offset` on its grid (:class:`SpeedGrid`); raises
    :class:`DataError` as :func:`time_offset` does."""
    t0 = min(int(joints.t_ns[0]), int(poses.t_ns[0])) if len(joints) and len(poses) else 0
    signals = _motion_signals(joints, poses, t0)
    start, stop = _overlap(joints, poses, signals, max_offset_s)
    grid = np.arange(start, stop, grid_s)
    stamps = np.multiply(grid, 1e9)
    t_ns = np.round(stamps, out=stamps).astype(np.int64)
    del stamps
    t_ns += t0
    a, b = (grid_speed(stream, t_ns, SPEED_SPAN_S) for stream in (joints, poses))
    return SpeedGrid(t0, grid, a, b, grid_s, max_offset_s)


def _grid_offset(grid: FloatArray, a: FloatArray, b: FloatArray, max_offset_s: float,
                 grid_s: float, leverage: bool = False) -> tuple[int, float | None]:
    """:func:`time_offset`'s correlation, refinement and standard error (with each piece's
    ``leverage`` when true) on the speeds ``a`` (joints) and ``b`` (poses) at the times
    ``grid`` (s). The grid's arrays are computed in place, two of them at once, rather than
    a new one per operation: on a 263 s grid at 0.5 ms, warm and side by side, 38 ms instead
    of 55 (4,100 page faults instead of 6,000, most of those left the FFTs' own buffers)."""
    max_lag = round(max_offset_s / grid_s)
    core = slice(max_lag, grid.size - max_lag)
    m = grid.size - 2 * max_lag
    values = lag_correlation(a, b, max_lag)
    lags = np.arange(-max_lag, max_lag + 1)
    i = int(np.argmax(values))
    if not 0 < i < values.size - 1:
        return round(lags[i] * grid_s * 1e9), None
    y0, y1, y2 = values[i - 1], values[i], values[i + 1]
    denominator = y0 - 2 * y1 + y2
    refine = 0.5 * (y0 - y2) / denominator if denominator != 0 else 0.0
    tau = (lags[i] + refine) * grid_s
    # the standard error at tau (module docstring of this function)
    a_core = a[core]
    b_tau = np.empty(m)
    inside_grid = grid[core]
    for lo in range(0, m, CUBIC_CHUNK):  # np.interp per value: the same numbers by chunk
        c = slice(lo, lo + CUBIC_CHUNK)
        b_tau[c] = np.interp(inside_grid[c] + tau, grid, b)
    # the straight line a ~ beta_0 + beta_1 b in closed form (centred sums: polyfit's SVD of a
    # million rows for the same two numbers costs more than the rest of this step)
    b_mean, a_mean = float(b_tau.mean()), float(a_core.mean())
    work = np.subtract(b_tau, b_mean)  # the deviations b_tau - b_mean, squared
    work *= work
    b_var = float(np.sum(work))
    for lo in range(0, m, CUBIC_CHUNK):  # (b_tau - b_mean) (a_core - a_mean)
        c = slice(lo, lo + CUBIC_CHUNK)
        np.multiply(b_tau[c] - b_mean, a_core[c] - a_mean, out=work[c])
    beta_1 = float(np.sum(work)) / b_var if b_var > 0 else 0.0
    beta_0 = a_mean - beta_1 * b_mean
    if not beta_1 > 0:
        return round(tau * 1e9), None
    n = work  # b_tau - (a_core - beta_0) / beta_1
    np.subtract(a_core, beta_0, out=n)
    n /= beta_1
    np.subtract(b_tau, n, out=n)
    d = _gradient(a_core, grid_s, out=b_tau)
    d /= beta_1
    moving = a_core > STILL_FRACTION * float(a_core.max())
    piece = _piece_labels(moving, grid_s)
    n *= d
    G = np.bincount(piece, weights=n[moving])
    dd = np.multiply(d, d, out=d)
    information = float(np.sum(dd))
    if G.size < 2 or not information > 0:
        return round(tau * 1e9), None
    if leverage:
        # CR3: each piece's residual score over (1 - h_j), h_j its share of the information
        remaining = 1.0 - np.bincount(piece, weights=dd[moving]) / information
        if not remaining.min() > 1e-12:
            return round(tau * 1e9), None
        return round(tau * 1e9), float(np.sqrt(np.sum((G / remaining) ** 2)) / information)
    return round(tau * 1e9), float(np.sqrt(G.size / (G.size - 1) * np.sum(G**2)) / information)


def _gradient(f: FloatArray, step: float, out: FloatArray) -> FloatArray:
    """``np.gradient(f, step)`` (central differences, one-sided at the ends) into ``out``:
    its operations, without its temporaries."""
    if f.size < 2:
        out[...] = np.gradient(f, step)  # np.gradient's error for too short an array
        return out
    np.subtract(f[2:], f[:-2], out=out[1:-1])
    out[1:-1] /= 2.0 * step
    out[0] = (f[1] - f[0]) / step
    out[-1] = (f[-1] - f[-2]) / step
    return out


def _piece_labels(moving: BoolArray, grid_s: float) -> IntArray:
    """The piece (0, 1, ...) of each moving point of the grid (``moving`` true), in grid
    order: each run of moving points (a move from rest to rest) cut into blocks of
    :data:`BLOCK_S`, a block's ``i``-th point from its run's start in block ``i grid_s //
    BLOCK_S`` (:func:`time_offset`'s pieces). The blocks' starts come from the longest run's
    table of those numbers, the labels from one cumulative sum over the moving points."""
    edges = np.flatnonzero(np.diff(np.r_[0, moving.view(np.int8), 0]))
    lengths = edges[1::2] - edges[::2]
    if not lengths.size:
        return np.zeros(0, np.int64)
    since = np.arange(int(lengths.max())) * grid_s // BLOCK_S
    cuts = np.r_[0, np.flatnonzero(since[1:] != since[:-1]) + 1]
    # each run's first point and each block's within it, as places among the moving points
    first = np.cumsum(np.r_[0, lengths[:-1]])
    new = (first[:, None] + cuts[None, :])[cuts[None, :] < lengths[:, None]]
    flags = np.zeros(int(lengths.sum()), np.int64)
    flags[new] = 1
    labels = np.cumsum(flags, out=flags)
    labels -= 1
    return labels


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


MIN_PIECES = 6
"""Moves (or :data:`BLOCK_S` blocks of a long move) per part of a recording whose clock offset
is estimated on its own (:func:`segment_offsets`): the offset's standard error is
cluster-robust over them, each corrected for its leverage (:func:`time_offset`'s
``leverage``: a part's information is often one or two arrivals' rings)."""
MAX_SEGMENTS = 8
CHANGE_SIGMAS = 5.0
"""Consecutive parts whose offsets differ by more than this many standard errors of the
difference (and :data:`CHANGE_FLOOR_S`) disagree: the clock changes between them. Five, as
each part's standard error has few degrees of freedom (Student's t with 10: 5 sigma or more
in 0.05 % of the pairs). On the example arm recording (one clock, 25 Hz joints; the 400
draws of benchmarks/bench_accuracy.py's whole_robot) the leverage-corrected errors give the
parts' differences a z of std 0.94 (``|z|`` p99 3.2) and a warning in 2 recordings (0.5 %),
where the plain cluster-robust ones gave std 1.39 (p99 4.6) and warned in 10 (2.5 %);
benchmarks/bench_clock_jump.py's 200 (seeds 5000 + 4 i): std 0.94 and 2 warned (1.0 %),
before 1.41 and 3 (1.5 %). The warnings left are parts whose information is one arrival's
ring, whose sampling error (a function of where the arrival falls between two 25 Hz joint
messages) no piece of the part reveals, or a mocap occlusion during a ring."""
CHANGE_FLOOR_S = 0.001
"""s: differences below this are never a change (the correlation's grid and a noise-free
recording's tiny standard error; far below a mocap frame)."""


@dataclass(frozen=True)
class Segment:
    """The clock offset ``offset_ns`` (ns) of the recording's part ``[start_ns, stop_ns)`` and
    its standard error ``std_s`` (s; ``None`` when not determined); ``offset_ns`` is ``None``
    when the part has no motion to align clocks with."""

    start_ns: int
    stop_ns: int
    offset_ns: int | None
    std_s: float | None


def _pieces(joints: JointStream, start_ns: int, stop_ns: int) -> list[tuple[int, int]]:
    """The joints' moves within ``[start_ns, stop_ns)`` (speed above :data:`STILL_FRACTION`
    of its peak), each long one cut into equal blocks of at most :data:`BLOCK_S`: the
    independent pieces of :func:`time_offset`'s standard error. ``(start, stop)`` ns each."""
    part = joints.between(start_ns, stop_ns)
    t, speed = motion_speed(part, SPEED_SPAN_S)
    if t.size < 3 or not speed.max() > 0:
        return []
    moving = speed > STILL_FRACTION * float(speed.max())
    edges = np.flatnonzero(np.diff(np.r_[0, moving.astype(np.int8), 0]))
    out = []
    t_ns = int(part.t_ns[0]) + np.round(t * 1e9).astype(np.int64)
    for a, b in zip(edges[::2], edges[1::2] - 1, strict=True):
        lo, hi = int(t_ns[a]), int(t_ns[b])
        blocks = max(int(np.ceil((hi - lo) / 1e9 / BLOCK_S)), 1)
        cuts = np.linspace(lo, hi, blocks + 1).round().astype(np.int64)
        out += list(zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True))
    return out


def segment_offsets(
    estimate: Callable[[int, int], tuple[int, float | None]], joints: JointStream,
    start_ns: int, stop_ns: int, min_pieces: int = MIN_PIECES,
    max_segments: int = MAX_SEGMENTS,
) -> list[Segment]:
    """The clock offset of each of ``K = min(max_segments, pieces / min_pieces)`` parts of
    ``[start_ns, stop_ns)`` (none when ``K < 2``), the joints' pieces (:func:`_pieces`) shared
    out evenly and the parts cut midway between two pieces, by ``estimate(lo_ns, hi_ns) ->
    (offset ns, std s)`` on the streams cut to that part (:func:`time_offset`, or
    :func:`~.sampling.rotation_offset`, with ``leverage``: a part's standard error); a part
    the estimator refuses has no offset."""
    pieces = _pieces(joints, start_ns, stop_ns)
    count = min(max_segments, len(pieces) // max(min_pieces, 1))
    if count < 2:
        return []
    groups = np.array_split(np.arange(len(pieces)), count)
    cuts = [(pieces[g[-1]][1] + pieces[h[0]][0]) // 2
            for g, h in itertools.pairwise(groups)]
    edges = [start_ns, *cuts, stop_ns]
    out = []
    for lo, hi in itertools.pairwise(edges):
        try:
            offset, std = estimate(lo, hi)
        except DataError:
            out.append(Segment(lo, hi, None, None))
            continue
        out.append(Segment(lo, hi, int(offset), std))
    return out


def offset_change(segments: Sequence[Segment], origin_ns: int) -> str | None:
    """A warning's text when two consecutive segments (with offsets and standard errors)
    disagree: ``|tau_1 - tau_2| > CHANGE_SIGMAS sqrt(s_1^2 + s_2^2)`` and above
    :data:`CHANGE_FLOOR_S`; it names the time between them (s from ``origin_ns`` and as a
    stamp) and both offsets. ``None`` when they agree."""
    known = [(s.start_ns, s.stop_ns, s.offset_ns / 1e9, s.std_s) for s in segments
             if s.offset_ns is not None and s.std_s is not None]

    def part(lo: int, hi: int, offset: float, std: float) -> str:
        return (f"{(lo - origin_ns) / 1e9:.1f}-{(hi - origin_ns) / 1e9:.1f} s: "
                f"{offset * 1e3:.1f} +- {std * 1e3:.1f} ms")

    for a, b in itertools.pairwise(known):
        gap, sigma = abs(b[2] - a[2]), float(np.hypot(a[3], b[3]))
        if gap > max(CHANGE_SIGMAS * sigma, CHANGE_FLOOR_S):
            at = (a[1] + b[0]) // 2
            return (
                f"the clock offset changes near {(at - origin_ns) / 1e9:.1f} s into the "
                f"recording (stamp {format_stamp(at)}): {part(*a)}, then {part(*b)} "
                f"({gap / max(sigma, 1e-12):.0f} sigma apart); one offset cannot align both "
                "parts: a mocap clock that jumped (a restarted driver, a time sync)? Record "
                "again, or split the recording there and solve each part"
            )
    return None

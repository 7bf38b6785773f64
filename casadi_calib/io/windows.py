"""Static windows: where every stream says the robot stands still, long enough, after settling.

Each stream votes "moving" over the interval between samples ``k`` and ``j``, ``t_j - t_k`` at
least ``span_s``, when its rate of change over that interval exceeds a threshold:

    joints  |q_j - q_k|_inf / dt > joint_speed_max          (rad/s or m/s)
    mocap   |r_j - r_k| / dt > linear_speed_max,  angle(C_k^T C_j) / dt > angular_speed_max
    force   |f_j - f_k| / dt > force_rate_max               (N/s)

Differences over a span, not neighbouring samples, keep noise from looking like motion (a
0.3 mm Vicon jitter is 60 mm/s between frames 5 ms apart but 1.5 mm/s over 0.4 s). Where a
stream's noise alone reaches a threshold (a noisier sensor than the defaults assume), its
threshold is raised to ``NOISE_SIGMAS sqrt(2) sigma / span_s``, sigma the per-message noise
from the stream's second differences, and the summary says so: motion slower than that
cannot be told from the noise. Every span overlapping a motion is flagged, so the speed-based
still stretches between moving intervals begin a span after a motion ends and end a span before
the next begins (on a minimum-jerk move's slow end the 0.01 rad/s test fires until ~0.2 s
before arrival): they are a conservative core, whose edges are then found from the data.

Edges from the data (:func:`_refine`): each stretch grows, message by message, into the moving
intervals beside it for as long as every message of every joint stream (encoders: their noise
is far below the motion, so they resolve an approach) is within ``EDGE_SIGMAS`` sigma, per
component, of the stream's reference (the median over the core); sigma is the stream's own
per-message noise (:func:`~casadi_calib.io.streams.message_sigma`), floored by
``max(quantum / sqrt(12), SIGMA_FLOOR)`` for noise-free or quantized encoders (``quantum`` the
smallest non-zero change between the core's messages: a still quantized encoder flickers by one
count, which is then admitted, and two counts are not). Ringing visible in the joints is cut
this way too. Mocap and force streams cannot resolve an approach (a 5-sigma Vicon tolerance of
1.5 mm is reached ~0.13 s before arrival on a 0.5 rad quintic at a 1 m lever, the messages
admitted then deviate by ~1/4 of it on average, and ~8 of them per edge at 60 Hz shift a
150-message mean by 0.02 mm, ~0.8 of its own sigma of 0.025 mm): they only veto, a message
beyond their ``EDGE_SIGMAS`` tolerance in the grown part cuts it there, they never grow it.
A stream without joints keeps the speed-based edges. The false-alarm rate of a tolerance of
5 sigma is ``Pr(|z| > 5) = 5.7e-7`` per component and message: over ~150 messages of 6 joints
~5e-4 per edge (a false alarm only costs the messages beyond it).

Settling from the data (:func:`_settles`): unless ``settle_s`` is given (then that much is
always left out, the fixed margin of earlier versions), a window's first ``SETTLE_TEST_S``
is left out only where it differs from the remainder by more than the noise: per stream and
component, a change in mean (``z = (m_1 - m_2) / (sigma sqrt(1/n_1 + 1/n_2))``, two-sided) or
a larger variance (``F = s_1^2 / s_2^2`` with ``n_1 - 1, n_2 - 1`` degrees of freedom, upper
tail; a floor's square added to both for noise-free encoders), each at a false-alarm rate of
``SETTLE_FALSE_ALARM`` per window shared (Bonferroni) between all its tests. A robot that
rings keeps the margin, one that does not keeps its messages. Noise correlated in time (real
Vicon) makes the test fire more often than that rate: the margin is then left out, as before.
The recording's first stretch is tested too (a recording may start just after an arrival).

A stretch is kept if ``dwell_s`` remain. A kept candidate is then dropped, with its reason, if
a stream has a gap longer than ``max(max_gap_s, 3 periods)`` in it (vicon_bridge stops
publishing an occluded model) or fewer than ``min_fill`` of its expected messages.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casadi_calib.engine.chi2 import f_quantile, normal_quantile
from casadi_calib.errors import CalibWarning, DataError, warn
from casadi_calib.io.streams import (
    FloatArray,
    IntArray,
    JointStream,
    PoseStream,
    Stream,
    WrenchStream,
    format_stamp,
    message_sigma,
    rotation_signal,
)


@dataclass(frozen=True)
class StaticConfig:
    """Thresholds and durations of static-window detection (SI units; see the module doc)."""

    joint_speed_max: float = 0.01
    linear_speed_max: float = 0.01
    angular_speed_max: float = 0.02
    force_rate_max: float = 2.0
    span_s: float = 0.4
    settle_s: float | None = None
    """Left out at each window's start; None: ``SETTLE_TEST_S`` where the data show settling."""
    dwell_s: float = 2.0
    max_gap_s: float = 0.05
    min_fill: float = 0.8
    min_messages: int = 20


@dataclass(frozen=True)
class Window:
    """A static window ``[start_ns, stop_ns)`` on the streams' common clock."""

    start_ns: int
    stop_ns: int

    @property
    def duration_s(self) -> float:
        return (self.stop_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class Rejected:
    """A candidate window that was dropped, and why."""

    start_ns: int
    stop_ns: int
    reason: str


@dataclass(frozen=True)
class WindowSearch:
    """Result of :func:`find_static_windows`: windows kept, candidates dropped, a summary."""

    windows: tuple[Window, ...]
    rejected: tuple[Rejected, ...]
    summary: str
    stretches_s: tuple[float, ...] = ()
    """Duration of every still stretch between motions (s), before the settle time."""
    config: StaticConfig = StaticConfig()
    min_dwell_s: float = 0.0
    """The shortest window that can hold ``min_messages`` of the slowest stream (s)."""

    def require(self, count: int, what: str) -> None:
        """Raise :class:`DataError` (with the summary and :meth:`allowed`) unless ``count``
        windows were found."""
        if len(self.windows) < count:
            found = "no static window" if not self.windows else f"{len(self.windows)} windows"
            raise DataError(f"{what}: {found} found, {count} needed; {self.allowed(count)}: "
                            f"{self.summary}")

    def allowed(self, count: int) -> str:
        """What the recording's stops allow for ``count`` windows: the ``[data.static]``
        ``dwell_s`` (or ``settle_s`` and ``dwell_s``) that keep the ``count``-th longest still
        stretch ``L``: ``dwell_s = L - settle_s``, rounded down to 0.01 s; when that is
        shorter than ``min_dwell_s``, ``settle_s = L - min_dwell_s`` with ``dwell_s =
        min_dwell_s``. Windows may still be dropped for gaps or missing messages."""
        longest = sorted(self.stretches_s, reverse=True)
        if len(longest) < count:
            return (f"the recording has {len(longest)} still stretches between motions: record "
                    f"at least {count} stops")
        length = longest[count - 1]

        def down(x: float) -> float:
            return math.floor(x * 100.0 + 1e-9) / 100.0

        # a data-driven settle (settle_s not given) drops at most SETTLE_TEST_S: assume it does
        settle = SETTLE_TEST_S if self.config.settle_s is None else self.config.settle_s
        need = self.min_dwell_s
        rank = f"its {count} longest still stretches last {length:.2f} s or more"
        if down(length - settle) >= need and down(length - settle) > 0:
            return (f"{rank}: they allow [data.static] dwell_s = {down(length - settle):g} "
                    f"(with settle_s = {settle:g})")
        if down(length - need) >= 0 and need > 0:
            return (f"{rank}: they allow [data.static] settle_s = {down(length - need):g} with "
                    f"dwell_s = {math.ceil(need * 100.0 - 1e-9) / 100.0:g} (the "
                    f"{self.config.min_messages} messages min_messages asks for)")
        return (f"{rank}, too short for {self.config.min_messages} messages (min_messages): "
                "record longer stops")


def _label(stream: Stream) -> str:
    return stream.topic or type(stream).__name__


NOISE_SIGMAS = 5.0
"""A rate the noise alone reaches: this many sigmas of a difference of two messages over the
span (``NOISE_SIGMAS sqrt(2) sigma / span_s``, sigma per component)."""


def _noise_floor(stream: Stream, span_s: float) -> list[float]:
    """Per criterion of :func:`_rates`, the rate its noise alone reaches over the span."""
    scale = NOISE_SIGMAS * np.sqrt(2.0) / span_s

    def largest(values: FloatArray) -> float:
        sigma = message_sigma(values)
        return scale * float(sigma.max()) if sigma.size else 0.0

    if isinstance(stream, JointStream):
        return [largest(stream.position)]
    if isinstance(stream, PoseStream):
        return [largest(stream.position), largest(rotation_signal(stream.quat_xyzw))]
    if isinstance(stream, WrenchStream):
        return [largest(stream.force)]
    raise TypeError(f"cannot detect motion in a {type(stream).__name__}")


EDGE_SIGMAS = 5.0
"""A message is still when within this many of its stream's sigmas of the window's reference,
per component (false-alarm rate 5.7e-7 per component and message: the module doc)."""
SIGMA_FLOOR = 1e-9
"""Smallest per-message sigma (rad, m, N): a noise-free signal's tolerance."""
SETTLE_TEST_S = 0.5
"""The start of a window tested for settling, and left out where it differs from the rest."""
SETTLE_FALSE_ALARM = 1e-3
"""Chance that a still window's start is taken for settling, all its tests together."""


def _signals(stream: Stream) -> FloatArray:
    """The ``(N, c)`` components edges and settling are judged on: joint positions; mocap
    position (m) and rotation vector (rad, :func:`rotation_signal`); force (N)."""
    if isinstance(stream, JointStream):
        return np.asarray(stream.position, dtype=float).reshape(len(stream), -1)
    if isinstance(stream, PoseStream):
        return np.hstack([stream.position, rotation_signal(stream.quat_xyzw)])
    if isinstance(stream, WrenchStream):
        return np.asarray(stream.force, dtype=float)
    raise TypeError(f"cannot detect motion in a {type(stream).__name__}")


@dataclass(frozen=True)
class _Still:
    """A stream's components ``x`` (N, c), and per component its per-message sigma (pooled
    over the speed-based still stretches) and floor (``max(quantum / sqrt(12),
    SIGMA_FLOOR)``); ``extends``: a joint stream, which may grow a window (module doc)."""

    t: IntArray
    x: FloatArray
    sigma: FloatArray
    floor: FloatArray
    extends: bool

    @classmethod
    def of(cls, stream: Stream, stretches: Sequence[tuple[int, int]]) -> _Still:
        t = stream.t_ns
        x = _signals(stream)
        inside = np.zeros(t.size, dtype=bool)
        for start, stop in stretches:
            inside[np.searchsorted(t, start, "left"):np.searchsorted(t, stop, "left")] = True
        c = x.shape[1]
        # second differences of three messages of one stretch; a quantum: the smallest change
        both = inside[1:] & inside[:-1]
        steps = np.abs(np.diff(x, axis=0))[both]
        quantum = np.array([float(col[col > 0].min()) if (col > 0).any() else 0.0
                            for col in steps.T]) if steps.size else np.zeros(c)
        floor = np.maximum(quantum / np.sqrt(12.0), SIGMA_FLOOR)
        triple = np.flatnonzero(inside[2:] & inside[1:-1] & inside[:-2])
        if triple.size >= 3:
            d2 = x[triple + 2] - 2.0 * x[triple + 1] + x[triple]
            sigma = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / np.sqrt(6)
        else:
            sigma = message_sigma(x) if len(x) >= 3 else np.zeros(c)
        return cls(t, x, np.maximum(sigma, floor), floor, isinstance(stream, JointStream))


def _refine(start: int, stop: int, back: int, ahead: int, still: Sequence[_Still]
            ) -> tuple[int, int]:
    """``[start, stop)`` grown towards ``back`` and ``ahead`` while every joint stream's
    messages stay within ``EDGE_SIGMAS`` sigma of its median over ``[start, stop)``, and cut
    where another stream's message in the grown part leaves its tolerance (module doc)."""
    if not any(s.extends for s in still):
        return start, stop
    lo, hi = back, ahead
    for s in still:
        i0, i1 = np.searchsorted(s.t, [start, stop], "left")
        if i1 - i0 < 3:
            return start, stop  # too few messages for a reference
        ref = np.median(s.x[i0:i1], axis=0)
        out = np.any(np.abs(s.x - ref) > EDGE_SIGMAS * s.sigma, axis=1)
        j0, j1 = np.searchsorted(s.t, [back, ahead], "left")
        before = np.flatnonzero(out[j0:i0])
        if before.size:
            lo = max(lo, int(s.t[j0 + before[-1]]) + 1)
        after = np.flatnonzero(out[i1:j1])
        if after.size:
            hi = min(hi, int(s.t[i1 + after[0]]))
    return min(lo, start), max(hi, stop)


def _settles(begin: int, stop: int, still: Sequence[_Still]) -> bool:
    """Whether ``[begin, begin + SETTLE_TEST_S)`` differs from the rest of the window by more
    than the noise, in any stream's component: mean (z-test) or variance (F-test), at
    ``SETTLE_FALSE_ALARM`` for all the tests together (module doc)."""
    split = begin + int(SETTLE_TEST_S * 1e9)
    means, spreads = [], []
    for s in still:
        i0, i1, i2 = np.searchsorted(s.t, [begin, split, stop], "left")
        n1, n2 = int(i1 - i0), int(i2 - i1)
        if n1 < 1 or n2 < 2:
            continue
        a, b = s.x[i0:i1], s.x[i1:i2]
        z = np.abs(a.mean(axis=0) - b.mean(axis=0)) / (s.sigma * np.sqrt(1 / n1 + 1 / n2))
        means.append(z)
        if n1 >= 3:
            f2 = s.floor**2
            ratio = (a.var(axis=0, ddof=1) + f2) / (b.var(axis=0, ddof=1) + f2)
            spreads.append((ratio, n1 - 1, n2 - 1))
    tests = sum(z.size for z in means) + sum(r.size for r, _, _ in spreads)
    if not tests:
        return True  # nothing to judge by: leave the margin out
    alpha = SETTLE_FALSE_ALARM / tests
    z_max = normal_quantile(1.0 - 0.5 * alpha)
    if any(bool((z > z_max).any()) for z in means):
        return True
    return any(bool((ratio > f_quantile(1.0 - alpha, d1, d2)).any())
               for ratio, d1, d2 in spreads)


def _rates(stream: Stream, span_s: float) -> list[tuple[str, float, FloatArray, IntArray]]:
    """``(what, unit, rate, [t_k, t_j])`` per criterion of one stream; see the module doc."""
    t = stream.t_ns
    j = np.searchsorted(t, t + int(span_s * 1e9), side="left")
    k = np.flatnonzero(j < t.size)
    j = j[k]
    dt = (t[j] - t[k]) / 1e9
    bounds = np.stack([t[k], t[j]], axis=1)
    if isinstance(stream, JointStream):
        speed = np.abs(stream.position[j] - stream.position[k]).max(axis=1, initial=0.0) / dt
        return [("joint speed", 0.0, speed, bounds)]
    if isinstance(stream, PoseStream):
        move = np.linalg.norm(stream.position[j] - stream.position[k], axis=1) / dt
        dot = np.abs(np.sum(stream.quat_xyzw[j] * stream.quat_xyzw[k], axis=1))
        turn = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0)) / dt
        return [
            ("mocap linear speed", 0.0, move, bounds),
            ("mocap angular speed", 1.0, turn, bounds),
        ]
    if isinstance(stream, WrenchStream):
        rate = np.linalg.norm(stream.force[j] - stream.force[k], axis=1) / dt
        return [("force rate", 0.0, rate, bounds)]
    raise TypeError(f"cannot detect motion in a {type(stream).__name__}")


def _threshold(what: str, config: StaticConfig) -> tuple[float, str]:
    return {
        "joint speed": (config.joint_speed_max, "rad/s"),
        "mocap linear speed": (config.linear_speed_max, "m/s"),
        "mocap angular speed": (config.angular_speed_max, "rad/s"),
        "force rate": (config.force_rate_max, "N/s"),
    }[what]


def _union(intervals: list[IntArray]) -> IntArray:
    """Merge ``(M, 2)`` interval arrays into sorted disjoint intervals."""
    if not intervals or not sum(len(i) for i in intervals):
        return np.zeros((0, 2), dtype=np.int64)
    every = np.concatenate(intervals)
    every = every[np.argsort(every[:, 0], kind="stable")]
    end_so_far = np.maximum.accumulate(every[:, 1])
    new = np.r_[True, every[1:, 0] > end_so_far[:-1]]
    starts = every[new, 0]
    ends = np.maximum.reduceat(every[:, 1], np.flatnonzero(new))
    return np.stack([starts, ends], axis=1)


def _check_window(stream: Stream, lo: int, hi: int, config: StaticConfig) -> str | None:
    """Reason to drop ``[lo, hi)`` for this stream, or None."""
    t = stream.t_ns
    period = float(np.median(np.diff(t))) / 1e9 if t.size > 1 else 1.0
    inside = t[(t >= lo) & (t < hi)]
    edges = np.concatenate([[lo], inside, [hi]])
    gaps = np.diff(edges) / 1e9
    worst = int(np.argmax(gaps))
    limit = max(config.max_gap_s, 3 * period)
    if gaps[worst] > limit:
        return (
            f"gap of {gaps[worst]:.3f} s (> {limit:.3f} s) in {_label(stream)} at "
            f"{format_stamp(int(edges[worst]))}"
        )
    expected = (hi - lo) / 1e9 / period
    if inside.size < max(config.min_messages, config.min_fill * expected):
        return (
            f"{inside.size} messages of {_label(stream)} (expected {expected:.0f}; at least "
            f"{max(config.min_messages, int(np.ceil(config.min_fill * expected)))} needed)"
        )
    return None


def _shared_gap(streams: Sequence[Stream], lo: int, hi: int,
                config: StaticConfig) -> tuple[int, int] | None:
    """The interval ``(start, stop)`` (ns) in which every one of two or more streams has a gap
    longer than its limit inside ``[lo, hi)`` (the recording's clock jumped, or it paused),
    or None."""
    if len(streams) < 2:
        return None
    start, stop = lo, hi
    for stream in streams:
        t = stream.t_ns
        period = float(np.median(np.diff(t))) / 1e9 if t.size > 1 else 1.0
        edges = np.concatenate([[lo], t[(t >= lo) & (t < hi)], [hi]])
        long = np.flatnonzero(np.diff(edges) / 1e9 > max(config.max_gap_s, 3 * period))
        if not long.size:
            return None
        worst = long[np.argmax(np.diff(edges)[long])]
        start, stop = max(start, int(edges[worst])), min(stop, int(edges[worst + 1]))
        if stop <= start:
            return None
    return start, stop


def find_static_windows(
    streams: Sequence[Stream], config: StaticConfig | None = None
) -> WindowSearch:
    """Static windows common to all ``streams`` (same clock), with dropped candidates and a
    summary of which threshold or duration excluded how many."""
    config = StaticConfig() if config is None else config
    streams = [s for s in streams if len(s)]
    if not streams:
        raise DataError("static-window search: no messages in the given streams")
    lo = max(int(s.t_ns[0]) for s in streams)
    hi = min(int(s.t_ns[-1]) for s in streams)
    if hi <= lo:
        raise DataError(
            "static-window search: the streams "
            f"{', '.join(_label(s) for s in streams)} do not overlap in time"
        )
    moving_parts: list[IntArray] = []
    notes = []
    for stream in streams:
        floors = _noise_floor(stream, config.span_s)
        for (what, _, rate, bounds), floor in zip(_rates(stream, config.span_s), floors,
                                                   strict=True):
            limit, unit = _threshold(what, config)
            noisy = floor > limit  # the noise alone reaches the threshold: it cannot resolve
            limit = max(limit, floor)
            flagged = bounds[rate > limit]
            moving_parts.append(flagged)
            share = float(np.mean(rate > limit)) if rate.size else 0.0
            raised = " (raised to the noise's own rate)" if noisy else ""
            notes.append(f"{_label(stream)} {what} > {limit:g} {unit}{raised} for "
                         f"{100 * share:.0f}%")
    moving = _union(moving_parts)
    cuts = np.clip(moving, lo, hi)
    starts = np.r_[lo, cuts[:, 1]]
    stops = np.r_[cuts[:, 0], hi]
    backs = np.r_[lo, cuts[:, 0]]  # how far a stretch may grow: to its motions' far ends
    aheads = np.r_[cuts[:, 1], hi]
    keep = stops > starts
    stretches = list(zip(starts[keep].tolist(), stops[keep].tolist(), strict=True))
    limits = list(zip(backs[keep].tolist(), aheads[keep].tolist(), strict=True))
    still = [_Still.of(s, stretches) for s in streams]
    windows, rejected = [], []
    jumps: list[tuple[int, int]] = []
    too_short = settled = 0
    longest = 0.0
    dwell = int(config.dwell_s * 1e9)
    previous = lo
    for (start, stop), (back, ahead) in zip(stretches, limits, strict=True):
        start, stop = _refine(start, stop, max(back, previous), ahead, still)
        previous = stop
        # a recording may start just after an arrival: its first stretch is judged too
        if config.settle_s is not None:
            begin = start + int(config.settle_s * 1e9)
        elif _settles(start, stop, still):
            begin = start + int(SETTLE_TEST_S * 1e9)
            settled += 1
        else:
            begin = start
        if stop - begin < dwell:
            too_short += 1
            longest = max(longest, (stop - begin) / 1e9)
            continue
        reasons = [r for s in streams if (r := _check_window(s, begin, stop, config)) is not None]
        if reasons:
            rejected.append(Rejected(begin, stop, "; ".join(reasons)))
            shared = _shared_gap(streams, begin, stop, config)
            if shared is not None:
                jumps.append(shared)
        else:
            windows.append(Window(begin, stop))
    settle = (f"settle {config.settle_s:g} s" if config.settle_s is not None else
              f"settling ({settled} of {len(stretches)} lost their first {SETTLE_TEST_S:g} s)")
    summary = (
        f"{len(stretches)} still stretches between motions; {too_short} shorter than dwell "
        f"{config.dwell_s:g} s after {settle}"
        + (f" (longest {max(longest, 0.0):.2f} s)" if too_short else "")
        + f"; {len(rejected)} dropped for gaps or missing messages; {len(windows)} kept. "
        + "Motion flags: "
        + ", ".join(notes)
    )
    if jumps:  # a gap of one stream is an occlusion; of every stream at once, the clock's
        start, stop = max(jumps, key=lambda j: j[1] - j[0])
        count = f"{len(jumps)} static window{'s' if len(jumps) > 1 else ''}"
        warn(f"{count} dropped for a gap that every stream ({', '.join(map(_label, streams))}) "
             f"has at the same time, the longest {(stop - start) / 1e9:.3f} s at "
             f"{format_stamp(start)}: the recording's clock jumped or the recording paused "
             "(check its time; the windows across it are not used)", CalibWarning, stacklevel=2)
    periods = [float(np.median(np.diff(s.t_ns))) / 1e9 for s in streams if len(s) > 1]
    # a window of d s holds about d / period messages: min_messages of them, and one more
    min_dwell = (config.min_messages + 1) * max(periods, default=0.0)
    return WindowSearch(tuple(windows), tuple(rejected), summary,
                        tuple((stop - start) / 1e9 for start, stop in stretches), config,
                        min_dwell)

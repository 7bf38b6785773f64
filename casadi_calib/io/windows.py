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
cannot be told from the noise. Every span
overlapping a motion is flagged, so the static stretches between moving intervals begin a span
after a motion ends and end a span before the next begins; each then loses ``settle_s`` at its
start (ringing after arrival; the recording's first stretch too, since a recording may start
just after the robot arrived) and is kept if ``dwell_s`` remain. A kept candidate is then
dropped, with its reason, if a stream has a gap longer than ``max(max_gap_s, 3 periods)`` in
it (vicon_bridge stops publishing an occluded model) or fewer than ``min_fill`` of its expected
messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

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
    settle_s: float = 0.5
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

    def require(self, count: int, what: str) -> None:
        """Raise :class:`DataError` (with the summary) unless ``count`` windows were found."""
        if len(self.windows) < count:
            found = "no static window" if not self.windows else f"{len(self.windows)} windows"
            raise DataError(f"{what}: {found} found, {count} needed: {self.summary}")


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
    keep = stops > starts
    stretches = list(zip(starts[keep].tolist(), stops[keep].tolist(), strict=True))
    windows, rejected = [], []
    jumps: list[tuple[int, int]] = []
    too_short = 0
    longest = 0.0
    settle, dwell = int(config.settle_s * 1e9), int(config.dwell_s * 1e9)
    for start, stop in stretches:
        # a recording may start just after an arrival: its first stretch settles too
        begin = start + settle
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
    summary = (
        f"{len(stretches)} still stretches between motions; {too_short} shorter than dwell "
        f"{config.dwell_s:g} s after settle {config.settle_s:g} s"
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
    return WindowSearch(tuple(windows), tuple(rejected), summary)

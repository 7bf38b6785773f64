"""Static windows at the edges of each rule: a rate equal to its threshold, gaps just under and
over three periods, fill just under and over min_fill, min_messages, streams shorter than a span,
and the messages that name what went wrong."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream, find_static_windows
from casadi_calib.io.streams import TimedStream

T0 = 1_700_000_000_000_000_000


def stamps(rate_hz: float, duration_s: float) -> np.ndarray:
    period_ns = round(1e9 / rate_hz)
    return T0 + period_ns * np.arange(round(duration_s * rate_hz), dtype=np.int64)


def still_joints(t: np.ndarray, topic: str = "/js") -> JointStream:
    return JointStream(t, ("a",), np.zeros((t.size, 1)), topic=topic)


def test_a_rate_equal_to_its_threshold_is_not_motion() -> None:
    """Motion is a rate that exceeds the threshold: 8 Hz, a span of 4 periods (0.5 s exactly),
    0.25 rad per span: exactly 0.5 rad/s, all binary fractions."""
    t = stamps(8, 20)
    q = 0.0625 * np.arange(t.size, dtype=float)
    joints = JointStream(t, ("a",), q[:, None], topic="/js")
    config = StaticConfig(joint_speed_max=0.5, span_s=0.5)
    assert len(find_static_windows([joints], config).windows) == 1
    faster = JointStream(t, ("a",), 1.25 * q[:, None], topic="/js")
    assert find_static_windows([faster], config).windows == ()


@pytest.mark.parametrize(("dropped", "kept"), [(1, True), (2, True), (3, False)])
def test_gap_limit_is_three_periods(dropped: int, kept: bool) -> None:
    """200 Hz (5 ms) with max_gap_s below 3 periods: a gap of 10 ms and 15 ms (= the limit) keep
    the window, 20 ms drops it, naming the gap, the stream and the limit."""
    t = stamps(200, 10)
    t = np.delete(t, np.arange(1000, 1000 + dropped))
    search = find_static_windows([still_joints(t)], StaticConfig(max_gap_s=0.001))
    assert (len(search.windows) == 1) is kept
    if not kept:
        (rejected,) = search.rejected
        assert rejected.reason.startswith("gap of 0.020 s (> 0.015 s) in /js at ")
        assert "1 dropped for gaps or missing messages; 0 kept" in search.summary


def test_max_gap_s_applies_above_three_periods() -> None:
    t = np.delete(stamps(200, 10), np.arange(1000, 1007))  # a 40 ms gap
    assert len(find_static_windows([still_joints(t)], StaticConfig(max_gap_s=0.045)).windows) == 1
    search = find_static_windows([still_joints(t)], StaticConfig(max_gap_s=0.035))
    assert search.windows == () and "(> 0.035 s)" in search.rejected[0].reason


@pytest.mark.parametrize(("keep_every", "kept"), [(8, True), (4, False)])
def test_fill_below_min_fill_drops_the_window(keep_every: int, kept: bool) -> None:
    """One message in keep_every missing: 87.5 % kept, 75 % dropped (min_fill 0.8); the gaps
    (2 periods) stay under the gap limit."""
    t = stamps(100, 10)
    t = t[np.arange(t.size) % keep_every != 0]
    search = find_static_windows([still_joints(t)], StaticConfig(min_fill=0.8))
    assert (len(search.windows) == 1) is kept
    if not kept:
        (rejected,) = search.rejected
        w_s = (rejected.stop_ns - rejected.start_ns) / 1e9
        expected = w_s / 0.01  # the median period is one period
        inside = int(np.sum((t >= rejected.start_ns) & (t < rejected.stop_ns)))
        assert rejected.reason == (
            f"{inside} messages of /js (expected {expected:.0f}; at least "
            f"{int(np.ceil(0.8 * expected))} needed)"
        )


def test_min_messages_on_both_sides() -> None:
    """5 Hz for 4 s: a window of 3.5 s holds 17 or 18 messages, fewer than the default 20."""
    t = stamps(5, 4)
    search = find_static_windows([still_joints(t)])
    assert search.windows == ()
    assert "at least 20 needed" in search.rejected[0].reason
    assert len(find_static_windows([still_joints(t)], StaticConfig(min_messages=10)).windows) == 1


def test_a_stream_shorter_than_a_span_flags_nothing() -> None:
    """No span fits in 0.3 s: no rate, no motion (0 %), and the stretch is too short."""
    t = stamps(200, 0.3)
    search = find_static_windows([still_joints(t)])
    assert search.windows == () and search.rejected == ()
    # nothing after the first 0.5 s to compare it with: it is left out
    assert ("1 still stretches between motions; 1 shorter than dwell 2 s after settling (1 of 1 "
            "lost their first 0.5 s)") in search.summary
    assert "joint speed > 0.01 rad/s for 0%" in search.summary


def test_summary_names_each_threshold_with_its_unit() -> None:
    t = stamps(100, 10)
    streams = [
        still_joints(t),
        PoseStream(t, np.zeros((t.size, 3)), np.tile([0.0, 0, 0, 1], (t.size, 1)), topic="/m"),
        WrenchStream(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)), topic="/ft"),
    ]
    summary = find_static_windows(streams).summary
    for part in (
        "/js joint speed > 0.01 rad/s for 0%",
        "/m mocap linear speed > 0.01 m/s for 0%",
        "/m mocap angular speed > 0.02 rad/s for 0%",
        "/ft force rate > 2 N/s for 0%",
        "1 still stretches between motions; 0 shorter than dwell 2 s after settling (0 of 1 lost "
        "their first 0.5 s); 0 dropped for gaps or missing messages; 1 kept. Motion flags: ",
    ):
        assert part in summary


def test_require_counts_and_says_what_was_found() -> None:
    t = stamps(100, 20)
    q = np.clip((t - T0) / 1e9 - 9.0, 0.0, 1.0)  # one move from 9 s to 10 s
    search = find_static_windows([JointStream(t, ("a",), q[:, None], topic="/js")])
    assert len(search.windows) == 2
    search.require(2, "arm")
    with pytest.raises(DataError) as info:
        search.require(3, "arm")
    assert search.allowed(3) == ("the recording has 2 still stretches between motions: "
                                 "record at least 3 stops")
    assert str(info.value) == f"arm: 2 windows found, 3 needed; {search.allowed(3)}: " + (
        search.summary)
    none = find_static_windows([still_joints(stamps(100, 1))])
    with pytest.raises(DataError) as info:
        none.require(1, "base")
    # one still second, 0.99 s from the first stamp to the last, less the 0.5 s settle
    assert none.allowed(1) == ("its 1 longest still stretches last 0.99 s or more: they allow "
                               "[data.static] dwell_s = 0.49 (with settle_s = 0.5)")
    assert str(info.value) == f"base: no static window found, 1 needed; {none.allowed(1)}: " + (
        none.summary)


def test_streams_without_a_topic_are_named_by_type_and_bad_input_raises() -> None:
    early, late = stamps(100, 5), stamps(100, 5) + 10 * 10**9
    pose = PoseStream(late, np.zeros((late.size, 3)), np.tile([0.0, 0, 0, 1], (late.size, 1)))
    with pytest.raises(DataError) as info:
        find_static_windows([still_joints(early), pose])
    assert str(info.value) == (
        "static-window search: the streams /js, PoseStream do not overlap in time"
    )
    with pytest.raises(DataError, match="no messages"):
        find_static_windows([still_joints(early[:0])])
    gap = np.delete(stamps(100, 10), np.arange(500, 520))
    unnamed = JointStream(gap, ("a",), np.zeros((gap.size, 1)))
    assert " in JointStream at " in find_static_windows([unnamed]).rejected[0].reason
    with pytest.raises(TypeError, match=r"^cannot detect motion in a TimedStream$"):
        find_static_windows([TimedStream(early)])  # type: ignore[list-item]

"""Static windows from several streams: nested and out-of-range motions, stretches too short,
and the summary's counts (mutmut survivors of io/windows.py)."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream, find_static_windows
from casadi_calib.io.windows import SETTLE_TEST_S

T0 = 1_700_000_000_000_000_000
RATE = 100


def stamps(start_s: float, stop_s: float) -> np.ndarray:
    n = round((stop_s - start_s) * RATE)
    return T0 + round(start_s * 1e9) + (10**9 // RATE) * np.arange(n, dtype=np.int64)


def seconds(t: np.ndarray) -> np.ndarray:
    return (t - T0) / 1e9


def ramps(t: np.ndarray, moves: list[tuple[float, float]]) -> np.ndarray:
    x = np.zeros(t.size)
    for a, b in moves:
        x += np.clip((seconds(t) - a) / (b - a), 0.0, 1.0)
    return x


def joints(start: float, stop: float, moves: list[tuple[float, float]]) -> JointStream:
    t = stamps(start, stop)
    return JointStream(t, ("a",), ramps(t, moves)[:, None], topic="/js")


def poses(start: float, stop: float, moves: list[tuple[float, float]]) -> PoseStream:
    t = stamps(start, stop)
    position = np.column_stack([ramps(t, moves), np.zeros(t.size), np.zeros(t.size)])
    return PoseStream(t, position, np.tile([0.0, 0, 0, 1], (t.size, 1)), topic="/m")


def spans(search: object) -> list[tuple[float, float]]:
    return [((w.start_ns - T0) / 1e9, (w.stop_ns - T0) / 1e9) for w in search.windows]  # type: ignore[attr-defined]


def test_a_motion_inside_another_one_from_another_stream() -> None:
    """Joints move 1.5-3 s and 10-20 s, the mocap 12-13 s (inside the joints' long move): no
    window between 13 and 20 s (the union of nested intervals keeps the outer one). The
    noise-free joints put the edges at the moves (the last message on a ramp, 2.99 s and
    19.99 s, the first on the next, 10.01 s); the first stretch, to 1.51 s, is shorter than
    the dwell; constant signals show no settling."""
    found = spans(find_static_windows([joints(0, 30, [(1.5, 3), (10, 20)]),
                                       poses(0, 30, [(12, 13)])]))
    np.testing.assert_allclose(found, [(2.99, 10.01), (19.99, 30 - 1 / RATE)], atol=1e-6)


def test_motions_outside_the_common_time_do_not_move_the_windows() -> None:
    """The joints are recorded 0-30 s and move at 1-2 s and 26-27 s, the mocap only 5-22 s: the
    one window is the mocap's span (constant signals: no settling), not stretched to the
    motions."""
    search = find_static_windows([joints(0, 30, [(1, 2), (26, 27)]), poses(5, 22, [])])
    (window,) = spans(search)
    assert window[0] == pytest.approx(5.0)
    assert window[1] == pytest.approx(22.0 - 1 / RATE)


def test_a_short_stretch_before_a_long_one_and_the_summary_counts() -> None:
    """Moves at 1-2 s, 3.6-4 s and 4.9-5.2 s: the stretches before them are too short, the one
    after is kept. The noise-free joints put the edges at the moves: the longest short one
    runs from just after the last message on the first ramp (1.99 s) to the first on the
    second (3.61 s): 1.62 s; the kept one starts after 5.19 s; constant signals: no
    settling."""
    search = find_static_windows([joints(0, 20, [(1, 2), (3.6, 4), (4.9, 5.2)])])
    (window,) = spans(search)
    assert window[0] == pytest.approx(5.19, abs=1e-6)
    s = search.summary
    head, tail = s.split(" (longest ")
    assert head == ("4 still stretches between motions; 3 shorter than dwell 2 s after settling "
                    "(0 of 4 lost their first 0.5 s)")
    longest, rest = tail.split(" s); ", 1)
    assert float(longest) == pytest.approx(1.62, abs=0.005)
    assert rest.startswith(
        "0 dropped for gaps or missing messages; 1 kept. Motion flags: /js joint speed > 0.01 "
        "rad/s for "
    ), s


def test_a_motion_at_the_start_leaves_no_empty_stretch() -> None:
    search = find_static_windows([joints(0, 20, [(0, 1)])])
    assert search.summary.startswith(
        "1 still stretches between motions; 0 shorter than dwell 2 s after settling (0 of 1 "
        "lost their first 0.5 s); "
    ), search.summary
    assert len(search.windows) == 1


def test_reasons_of_several_streams_and_the_flags_are_listed() -> None:
    t = stamps(0, 10)
    gap = np.delete(t, np.arange(500, 530))
    js = JointStream(gap, ("a",), np.zeros((gap.size, 1)), topic="/js")
    ft = WrenchStream(gap, np.zeros((gap.size, 3)), np.zeros((gap.size, 3)), topic="/ft")
    search = find_static_windows([js, ft])
    (rejected,) = search.rejected
    first, second = rejected.reason.split("; ")
    assert first.startswith("gap of 0.310 s") and " in /js at " in first
    assert second.startswith("gap of 0.310 s") and " in /ft at " in second
    assert search.summary.endswith(
        "Motion flags: /js joint speed > 0.01 rad/s for 0%, /ft force rate > 2 N/s for 0%"
    )


def test_streams_that_only_touch_do_not_overlap() -> None:
    a = joints(0, 5, [])
    b = poses(5 - 1 / RATE, 10, [])  # its first stamp is a's last
    assert a.t_ns[-1] == b.t_ns[0]
    with pytest.raises(DataError, match="do not overlap in time"):
        find_static_windows([a, b])
    with pytest.raises(DataError) as info:
        find_static_windows([joints(0, 0, [])])
    assert str(info.value) == "static-window search: no messages in the given streams"
    assert StaticConfig().settle_s is None and SETTLE_TEST_S == 0.5


def _jumped(stream: JointStream | PoseStream, at_s: float,
            jump_s: float) -> JointStream | PoseStream:
    from dataclasses import replace

    t = stream.t_ns.copy()
    t[seconds(t) >= at_s] += round(jump_s * 1e9)
    return replace(stream, t_ns=t)


def test_a_clock_jump_in_every_stream_is_a_warning() -> None:
    """Every stream's stamps jump +100 s at 15 s, inside a still stretch: its window is dropped
    (a gap) and a CalibWarning says the clock jumped (it was dropped silently); one stream's
    gap alone (an occluded Vicon model) is a dropped window only."""
    import warnings

    from casadi_calib.errors import CalibWarning

    streams = [_jumped(joints(0, 30, [(2, 3), (20, 21)]), 15, 100),
               _jumped(poses(0, 30, [(2, 3), (20, 21)]), 15, 100)]
    with pytest.warns(CalibWarning) as caught:
        search = find_static_windows(streams)
    (warning,) = caught
    assert str(warning.message) == (
        "1 static window dropped for a gap that every stream (/js, /m) has at the same time, "
        "the longest 100.010 s at 1700000014.990000000 s: the recording's clock jumped or the "
        "recording paused (check its time; the windows across it are not used)")
    assert len(search.rejected) == 1 and "gap of 100.010 s" in search.rejected[0].reason
    occluded = poses(0, 30, [(2, 3), (20, 21)])
    keep = (seconds(occluded.t_ns) < 14) | (seconds(occluded.t_ns) >= 16)
    occluded = PoseStream(occluded.t_ns[keep], occluded.position[keep],
                          occluded.quat_xyzw[keep], topic="/m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        search = find_static_windows([joints(0, 30, [(2, 3), (20, 21)]), occluded])
    assert len(search.rejected) == 1 and "gap of 2.010 s" in search.rejected[0].reason


def _stops(stop_s: float, count: int) -> list[tuple[float, float]]:
    """Moves of 1 s separated by stops of ``stop_s``, starting with a stop."""
    return [(stop_s + k * (stop_s + 1.0), (k + 1) * (stop_s + 1.0)) for k in range(count)]


def _suggested(text: str) -> dict[str, float]:
    import re

    found = re.search(r"allow \[data\.static\] ((?:settle_s|dwell_s) = [\d.]+)"
                      r"(?: with dwell_s = ([\d.]+))?", text)
    assert found, text
    key, value = found.group(1).split(" = ")
    values = {key: float(value)}
    if found.group(2):
        values["dwell_s"] = float(found.group(2))
    return values


@pytest.mark.parametrize(("stop_s", "keys"), [(2.0, {"dwell_s"}), (1.1, {"settle_s", "dwell_s"})])
def test_too_short_stops_name_the_dwell_they_allow(stop_s: float, keys: set[str]) -> None:
    """Stops of 2 s (1.1 s) between 1 s moves: no window with the default 2 s dwell; the error
    names the dwell_s (with 1.1 s stops also the settle_s) the stops allow, and a search with
    it finds every stop. A span is flagged once it overlaps a 1 m/s move by more than
    ``linear_speed_max span_s / (1 m/s)``, so a still stretch is at most the stop less
    ``span_s (1 - linear_speed_max / (1 m/s))`` at each end, plus a period at each end for the
    discrete stamps."""
    moves = _stops(stop_s, 6)
    stream = poses(0, 6 * (stop_s + 1.0) + 0.2, moves)
    search = find_static_windows([stream])
    assert not search.windows
    with pytest.raises(DataError, match="no static window found, 5 needed") as err:
        search.require(5, "test")
    values = _suggested(str(err.value))
    assert set(values) == keys
    config = StaticConfig()
    stretch = stop_s - 2 * config.span_s * (1 - config.linear_speed_max / 1.0) + 2 / RATE
    # settle_s not given: the data-driven settle drops at most SETTLE_TEST_S
    assert values.get("settle_s", SETTLE_TEST_S) + values["dwell_s"] <= stretch + 1e-9
    if "settle_s" in values:  # the 21 messages (min_messages and one) of a 100 Hz stream
        assert values["dwell_s"] == pytest.approx((config.min_messages + 1) / RATE)
    found = find_static_windows([stream], StaticConfig(**values))
    assert len(found.windows) >= 5, found.summary


def test_stops_too_short_for_the_messages_say_so() -> None:
    """Stops of 0.9 s leave stretches of about 0.1 s: too short for 20 messages at 100 Hz."""
    search = find_static_windows([poses(0, 20, _stops(0.9, 8))])
    with pytest.raises(DataError, match=r"too short for 20 messages \(min_messages\): record "
                                        "longer stops"):
        search.require(3, "test")

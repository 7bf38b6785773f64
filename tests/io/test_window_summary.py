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

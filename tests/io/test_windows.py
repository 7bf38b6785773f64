"""Static-window detection on synthetic streams: thresholds, settle, dwell, gaps, fill."""

from __future__ import annotations

import numpy as np

from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream, find_static_windows

T0 = 1_700_000_000_000_000_000


def steps(
    rate_hz: float, duration_s: float, moves: list[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and a signal that ramps by 1 during each (start, end) move, still otherwise."""
    t = np.arange(0, duration_s, 1 / rate_hz)
    x = np.zeros_like(t)
    for start, end in moves:
        x += np.clip((t - start) / (end - start), 0, 1)
    return T0 + (t * 1e9).astype(np.int64), x


def test_windows_between_moves_start_after_settling() -> None:
    t, x = steps(125, 20, [(5, 6), (12, 13)])
    joints = JointStream(t, ("a",), x[:, None], topic="/js")
    search = find_static_windows([joints], StaticConfig(settle_s=0.5, dwell_s=2.0))
    starts = [(w.start_ns - T0) / 1e9 for w in search.windows]
    stops = [(w.stop_ns - T0) / 1e9 for w in search.windows]
    assert len(search.windows) == 3
    # a move flags every span (0.4 s) that overlaps it: windows start a span plus the settle
    # time after the move ends and stop a span before the next one starts
    np.testing.assert_allclose(starts[1:], [6.9, 13.9], atol=0.02)
    np.testing.assert_allclose(stops[:2], [4.6, 11.6], atol=0.02)
    # the recording may start just after an arrival: its first stretch settles too
    assert starts[0] == 0.5


def test_every_stream_must_be_still() -> None:
    t, x = steps(125, 20, [(5, 6)])
    tv, y = steps(200, 20, [(11, 11.5)])
    joints = JointStream(t, ("a",), x[:, None], topic="/js")
    poses = PoseStream(
        tv,
        np.column_stack([0.1 * y, 0 * y, 0 * y]),
        np.tile([0.0, 0, 0, 1], (tv.size, 1)),
        topic="/vicon/x/x",
    )
    search = find_static_windows([joints, poses])
    assert len(search.windows) == 3
    assert "/vicon/x/x mocap linear speed > 0.01 m/s" in search.summary


def test_gap_and_sparse_windows_are_rejected_with_reasons() -> None:
    t, x = steps(200, 30, [(10, 11), (20, 21)])
    keep = ~(((t - T0) > 5.0e9) & ((t - T0) < 5.3e9))  # a 0.3 s occlusion in the first window
    keep &= ~(((t - T0) > 14e9) & ((t - T0) < 18e9) & (np.arange(t.size) % 3 != 0))  # 1 in 3
    wrench = WrenchStream(
        t[keep],
        np.column_stack([x, 0 * x, 0 * x])[keep] * 10,
        np.zeros((keep.sum(), 3)),
        topic="/ft",
    )
    search = find_static_windows([wrench], StaticConfig(max_gap_s=0.05))
    assert len(search.windows) == 1
    reasons = [r.reason for r in search.rejected]
    assert len(reasons) == 2
    assert "gap of 0.30" in reasons[0] and "/ft" in reasons[0]
    assert "messages of /ft" in reasons[1] or "gap" in reasons[1]


def test_noise_alone_is_not_motion() -> None:
    rng = np.random.default_rng(0)
    t = T0 + np.arange(0, 10, 1 / 200) * 1e9
    q = np.tile([0.0, 0, 0, 1], (t.size, 1)) + rng.normal(0, 5e-4, (t.size, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    poses = PoseStream(t.astype(np.int64), rng.normal(0, 3e-4, (t.size, 3)), q)
    search = find_static_windows([poses])
    assert len(search.windows) == 1 and search.windows[0].duration_s > 9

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
    # a noise-free encoder's window reaches the moves: it starts just after the last message
    # still on the ramp (5.992 s, 12.992 s at 125 Hz) plus the settle time given, and stops at
    # the first message on the next ramp (5.008 s, 12.008 s)
    np.testing.assert_allclose(starts[1:], [5.992 + 0.5, 12.992 + 0.5], atol=1e-6)
    np.testing.assert_allclose(stops[:2], [5.008, 12.008], atol=1e-6)
    # the recording may start just after an arrival: a settle time given applies to it too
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


def _still_poses(rng: np.random.Generator, sigma_p: float, sigma_r: float, hz: float,
                 seconds: float, drift: float = 0.0) -> PoseStream:
    """A still body seen by a noisy Vicon (white noise sigma_p m, sigma_r rad per axis), or one
    sliding at ``drift`` m/s."""
    t = np.arange(0, seconds, 1 / hz)
    n = t.size
    rot = rng.normal(0, sigma_r, (n, 3))
    q = np.c_[0.5 * rot, np.ones(n)]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r = rng.normal(0, sigma_p, (n, 3)) + np.outer(drift * t, [1.0, 0.0, 0.0])
    return PoseStream((T0 + t * 1e9).astype(np.int64), r, q, topic="/vicon/base")


def test_a_noisier_vicon_than_the_defaults_assume_still_finds_its_windows() -> None:
    """0.5 mm / 2 mrad per message at 100 Hz: the noise alone turns at ~25 mrad/s over the
    0.4 s span, above the default 20 mrad/s, so every span looked like motion (0 windows). The
    threshold is raised to the noise's own rate and the summary says so."""
    rng = np.random.default_rng(12)
    search = find_static_windows([_still_poses(rng, 5e-4, 2e-3, 100.0, 10.0)])
    assert len(search.windows) == 1 and search.windows[0].duration_s > 9, search.summary
    assert "angular speed" in search.summary and "raised to the noise's own rate" in (
        search.summary
    )


def test_the_noise_floor_does_not_hide_motion_above_it() -> None:
    """The raised threshold is the noise's rate, not more: a slide at 30 mm/s (6x the 0.5 mm
    noise's ~9 mm/s over the span, 3x the default 10 mm/s) is still motion, while the defaults
    stand where the noise is below them (0.3 mm / 1 mrad)."""
    rng = np.random.default_rng(13)
    moving = find_static_windows([_still_poses(rng, 5e-4, 2e-3, 100.0, 10.0, drift=0.03)])
    assert len(moving.windows) == 0
    quiet = find_static_windows([_still_poses(rng, 3e-4, 1e-3, 100.0, 10.0)])
    assert len(quiet.windows) == 1 and "raised" not in quiet.summary

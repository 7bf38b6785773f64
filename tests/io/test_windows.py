"""Static-window detection on synthetic streams: thresholds, settle, dwell, gaps, fill."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream, find_static_windows
from casadi_calib.simulate.motion import MotionProfile, Plan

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


# --- edges and settling from the data (issue 33) ---------------------------------------------

JOINT_SIGMA = 1e-5
"""Encoder noise (rad), as the simulator's."""
P_SIGMA, R_SIGMA = 3e-4, 1e-3
"""Vicon noise per message (m, rad)."""


def stops(overshoot: float, shape: str = "quintic", seed: int = 0) -> Plan:
    """Six joints through 6 random targets (steps up to 0.5 rad): 2.5 s stops, 2 s moves."""
    rng = np.random.default_rng(seed)
    targets = rng.uniform(-0.25, 0.25, (6, 6))
    profile = MotionProfile(hold_s=2.5, move_s=2.0, overshoot=overshoot, shape=shape)
    return Plan.through(targets, profile)


def record(plan: Plan, seed: int, joint_sigma: float = JOINT_SIGMA, quantum: float = 0.0,
           joint_hz: float = 125.0, vicon_hz: float = 60.0
           ) -> tuple[JointStream, PoseStream, np.ndarray, np.ndarray]:
    """Encoders and a tracked tool (position 0.8 q[:3] m, rotation q[3] about z) of ``plan``;
    also the joints' true values and the mocap's true positions."""
    rng = np.random.default_rng(seed)
    tj = np.arange(0.0, plan.duration_s, 1 / joint_hz)
    q_true = plan(tj)
    q = q_true + rng.normal(0.0, joint_sigma, q_true.shape) if joint_sigma else q_true.copy()
    if quantum:
        q = np.round(q / quantum) * quantum
    tv = np.arange(0.0, plan.duration_s, 1 / vicon_hz) + 0.3 / vicon_hz
    x = plan(tv)
    r_true = 0.8 * x[:, :3]
    angle = x[:, 3] + rng.normal(0.0, R_SIGMA, tv.size)
    quat = np.column_stack([rng.normal(0.0, R_SIGMA / 2, (tv.size, 2)), np.sin(angle / 2),
                            np.cos(angle / 2)])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    joints = JointStream(T0 + np.round(tj * 1e9).astype(np.int64), tuple("abcdef"), q,
                         topic="/js")
    tool = PoseStream(T0 + np.round(tv * 1e9).astype(np.int64),
                      r_true + rng.normal(0.0, P_SIGMA, r_true.shape), quat, topic="/tool")
    return joints, tool, q_true, r_true


def still_share(plan: Plan, stream: PoseStream | JointStream, windows: tuple) -> float:
    """Messages inside the windows over those recorded while the plan stands still (between
    arrival and departure; no ringing)."""
    s = (stream.t_ns - T0) / 1e9
    holds = plan.hold_intervals()
    still = np.zeros(s.size, bool)
    for a, b in holds:
        still |= (s >= a) & (s < b)
    inside = np.zeros(s.size, bool)
    for w in windows:
        inside |= (stream.t_ns >= w.start_ns) & (stream.t_ns < w.stop_ns)
    return float((inside & still).sum() / still.sum())


@pytest.mark.parametrize("shape", ["quintic", "trapezoid"])
def test_a_stop_without_ringing_keeps_its_still_messages(shape: str) -> None:
    """>= 90 % of a 2.5 s stop's mocap messages are kept (the speed test alone and a fixed
    0.5 s margin kept ~60 %). What comes in is still within the joints' noise: at the 5-sigma
    tolerance a quintic step of 0.5 rad in 2 s is 10 A (tau / T)^3 = 5e-5 rad from its target
    tau = 43 ms before arrival, a trapezoid A (tau / T)^2 / (2 b (1 - b)) = 5e-5 at 12 ms, so
    no admitted encoder message is more than 5 sigma + its own noise (< 5 sigma more: 1e-5 x
    5 = 5e-5, a 5-sigma draw among ~2,000 is a 1e-3 chance) off its target."""
    plan = stops(0.0, shape)
    joints, tool, q_true, _ = record(plan, seed=1)
    search = find_static_windows([joints, tool])
    assert len(search.windows) == 6, search.summary
    assert "(0 of 6 lost their first 0.5 s)" in search.summary
    assert still_share(plan, tool, search.windows) >= 0.9
    targets = plan.targets
    for w, target in zip(search.windows, targets, strict=True):
        inside = (joints.t_ns >= w.start_ns) & (joints.t_ns < w.stop_ns)
        assert np.abs(q_true[inside] - target).max() < 10 * JOINT_SIGMA
    # a fixed 0.5 s margin after the same edges (which start <= 43 ms + a period before
    # arrival) loses >= 0.45 s of each 2.5 s stop: <= 82 % kept
    fixed = find_static_windows([joints, tool], StaticConfig(settle_s=0.5))
    assert still_share(plan, tool, fixed.windows) <= 0.825


def test_a_ringing_stop_keeps_its_margin() -> None:
    """Ringing seen only by the mocap (no encoders: a tracked base): 5 % of a 0.1 m step at
    3 Hz decaying in 0.1 s, 5 mm at arrival. The speed test's core starts ~0.1 s after arrival
    (1.8 mm of ringing left, 6 sigma); its first 0.5 s differs from the rest and is left out,
    so the window starts >= 0.5 s after arrival (ringing < 5 mm e^-5 = 0.03 mm, 0.1 sigma). The
    same stop without ringing keeps its start (the core's, ~0.1 s after arrival)."""
    starts = {}
    for overshoot in (0.05, 0.0):
        plan = Plan.through([[0.0], [0.1]], MotionProfile(hold_s=4.0, move_s=2.0,
                                                          overshoot=overshoot))
        _, tool, _, _ = record(Plan(np.column_stack([plan.targets, np.zeros((2, 5))]),
                                    plan.move_s, plan.profile), seed=2)
        search = find_static_windows([tool])
        assert len(search.windows) == 2, search.summary
        starts[overshoot] = (search.windows[1].start_ns - T0) / 1e9 - plan.hold_intervals()[1, 0]
    assert starts[0.05] >= 0.5
    assert starts[0.0] < 0.45


def test_a_noise_free_and_a_quantized_encoder() -> None:
    """Noise-free: the tolerance is the floor (5e-9 rad), reached 2 (1e-9)^(1/3) = 2 ms before
    arrival on a 0.5 rad quintic: the windows start within a period (8 ms) of arrival and stop
    within one of departure. Quantized (1e-4 rad counts on 1e-5 noise): the floor is
    quantum / sqrt(12), a tolerance of 1.44 counts: a one-count flicker is still, and no
    message more than 1.44 counts + half a count of rounding from its target comes in."""
    plan = stops(0.0)
    joints, tool, q_true, _ = record(plan, seed=3, joint_sigma=0.0)
    search = find_static_windows([joints, tool])
    holds = plan.hold_intervals()
    starts = np.array([(w.start_ns - T0) / 1e9 for w in search.windows])
    ends = np.array([(w.stop_ns - T0) / 1e9 for w in search.windows])
    assert np.all(np.abs(starts[1:] - holds[1:, 0]) < 0.008 + 0.002), starts - holds[:, 0]
    assert np.all(np.abs(ends[:-1] - holds[:-1, 1]) < 0.008 + 0.002), ends - holds[:, 1]
    quantized, tool, q_true, _ = record(plan, seed=4, quantum=1e-4)
    search = find_static_windows([quantized, tool])
    assert len(search.windows) == 6, search.summary
    assert still_share(plan, tool, search.windows) >= 0.9
    for w, target in zip(search.windows, plan.targets, strict=True):
        inside = (quantized.t_ns >= w.start_ns) & (quantized.t_ns < w.stop_ns)
        assert np.abs(q_true[inside] - target).max() < 2e-4


def test_the_mocap_vetoes_what_the_joints_cannot_see() -> None:
    """Joints still all along (a base driving with the arm folded) and the tracked base moving
    0.1 m in 2 s from 4 s on: the joints alone would grow the window to the end of the
    moving interval; the mocap cuts it at its first message off the reference. Noise-free
    mocap: exactly the first message after the move starts (100 Hz: 4.01 s); with 0.3 mm
    noise, no message in the window is more than 5 sigma + 3 sigma (a 3-sigma draw the other
    way) from the still position."""
    t = np.arange(0.0, 10.0, 0.01)
    ns = T0 + np.round(t * 1e9).astype(np.int64)
    joints = JointStream(ns, ("a",), np.zeros((t.size, 1)), topic="/js")
    plan = Plan.through([[0.0], [0.1]], MotionProfile(hold_s=4.0, move_s=2.0, overshoot=0.0))
    x = plan(t)[:, 0]
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    exact = PoseStream(ns, np.column_stack([x, 0 * x, 0 * x]), quat, topic="/base")
    search = find_static_windows([joints, exact])
    assert (search.windows[0].stop_ns - T0) / 1e9 == pytest.approx(4.01, abs=1e-6)
    rng = np.random.default_rng(5)
    noisy = PoseStream(ns, np.column_stack([x, 0 * x, 0 * x]) + rng.normal(0, P_SIGMA, (t.size, 3)),
                       quat, topic="/base")
    first = find_static_windows([joints, noisy]).windows[0]
    inside = (ns >= first.start_ns) & (ns < first.stop_ns)
    assert x[inside].max() < 8 * P_SIGMA
    assert x[~inside & (t < 4.0)].size == 0 or (t[~inside & (t < 4.0)] > 3.5).all()

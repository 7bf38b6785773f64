"""The clock offset's standard error against a Monte Carlo (issue 12's known defect 2).

An arm visits 6 random configurations (3 rotation axes, the simulator's minimum-jerk moves and
its servo ringing after each arrival, ``simulate.motion.Plan``); the joints are sampled at 25 Hz
(noise-free: encoders), the tool's orientation at 50 Hz with 1 mrad per axis and a known
latency, both at jittered instants as the lab's drivers. ``rotation_offset`` (the turning speeds)
is run on fresh noise, sample instants and moves per draw. The reported variance against the
spread: ``mean(e^2) / mean(std^2)`` within the chi-square band of a variance estimated with
``draws`` dof (the reported std's own scatter averages out over the draws), and no bias beyond
4 standard errors of the mean. (The old error, the spread of 4 segments' offsets, also has
the right mean variance here; what it lacked, the shape of z's distribution, needs more draws
than a unit test affords: benchmarks/README.md, the clock offset's Monte Carlo.)"""

from __future__ import annotations

import numpy as np

from casadi_calib import lie
from casadi_calib.io.sampling import rotation_offset
from casadi_calib.io.streams import PoseStream
from casadi_calib.simulate.motion import MotionProfile, Plan
from tests.stats import variance_ratio_band

T0 = 1_700_000_000_000_000_000
LATENCY_S = 0.012
PROFILE = MotionProfile(hold_s=2.0, move_s=1.5)  # the examples' moves (scenarios.MOTION)


def _stream(t_s: np.ndarray, rotvec: np.ndarray, delay_s: float) -> PoseStream:
    quat = np.asarray(lie.rotation_to_quat_xyzw(lie.so3_exp(rotvec))).reshape(-1, 4)
    stamps = T0 + np.round((t_s + delay_s) * 1e9).astype(np.int64)
    return PoseStream(stamps, np.zeros((t_s.size, 3)), quat, "w", "t", "/mocap", "sim")


def _draw(rng: np.random.Generator, plan: Plan) -> tuple[float, float]:
    duration = plan.duration_s
    t_j = np.arange(0.0, duration, 1 / 25) + rng.uniform(-2e-4, 2e-4)
    t_m = np.arange(0.0, duration, 1 / 50) + rng.uniform(-2e-4, 2e-4, int(np.ceil(duration * 50)))
    t_m = np.sort(t_m[: np.arange(0.0, duration, 1 / 50).size])
    fk = _stream(t_j, plan(t_j), 0.0)
    C = np.asarray(lie.so3_exp(plan(t_m))).reshape(-1, 3, 3) @ np.asarray(
        lie.so3_exp(rng.normal(0.0, 1e-3, (t_m.size, 3)))).reshape(-1, 3, 3)
    tool = PoseStream(T0 + np.round((t_m + LATENCY_S) * 1e9).astype(np.int64),
                      np.zeros((t_m.size, 3)),
                      np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4),
                      "w", "t", "/mocap", "sim")
    offset, std = rotation_offset(fk, tool)
    assert std is not None
    return offset / 1e9 - LATENCY_S, std


def test_the_clock_offset_std_matches_the_monte_carlo_spread() -> None:
    rng = np.random.default_rng(71)
    draws = 30
    errors, stds = [], []
    for _ in range(draws):
        # 5 moves within 1.2 rad, at most 0.6 rad/s
        plan = Plan.through(rng.uniform(-1.2, 1.2, (6, 3)), PROFILE, 0.6)
        e, s = _draw(rng, plan)
        errors.append(e)
        stds.append(s)
    e, s = np.array(errors), np.array(stds)
    lo, hi = variance_ratio_band(draws)
    ratio = float(np.mean(e**2) / np.mean(s**2))
    assert lo < ratio < hi, (ratio, 1e3 * np.sqrt(np.mean(e**2)), 1e3 * np.sqrt(np.mean(s**2)))
    assert abs(e.mean()) < 4 * e.std(ddof=1) / np.sqrt(draws), 1e3 * e.mean()

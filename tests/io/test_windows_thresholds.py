"""Each static-window threshold exercised on both sides: steady drifts just below and just above
it, a turn in place that does not translate, a translation that does not turn.

Motion at speed v flags every span (span_s) whose rate exceeds the threshold u; for a ramp that
starts at t0 the first flagged span starts at t0 - span + span u / v (it overlaps the ramp by
span u / v), so a window before the ramp stops there and one after a ramp ending at t1 begins at
t1 + span - span u / v: mocap and force streams keep these speed-based edges; a (noise-free)
joint stream moves them to the messages next to the ramp (t0 and t1 within a period). The
signals here are noise-free and constant outside the ramps: the first 0.5 s of a window equals
the rest and is kept; a steady drift's first 0.5 s differs from the rest and is left out."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream, find_static_windows
from casadi_calib.io.streams import Stream
from casadi_calib.io.windows import SETTLE_TEST_S

T0 = 1_700_000_000_000_000_000
RATE = 200.0
DURATION = 20.0
PERIOD = 1 / RATE


def clock() -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0, DURATION, PERIOD)
    return t, T0 + np.round(t * 1e9).astype(np.int64)


def quat_z(angle: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation by ``angle`` about a tilted axis (not only z)."""
    axis = np.array([0.3, -0.4, 0.866])
    axis /= np.linalg.norm(axis)
    return np.column_stack([np.outer(np.sin(angle / 2), axis), np.cos(angle / 2)])


def drifting(criterion: str, speed: float) -> Stream:
    """A stream that changes steadily at ``speed`` (the criterion's unit) for all its length,
    still in every other criterion."""
    t, ns = clock()
    still = np.zeros_like(t)
    if criterion == "joint":
        # the fastest of three joints counts (infinity norm)
        return JointStream(ns, ("a", "b", "c"), np.column_stack([0.5 * speed * t, -speed * t,
                                                                  still]), topic="/js")
    if criterion == "linear":
        direction = np.array([0.6, 0.0, -0.8])
        return PoseStream(ns, np.outer(speed * t, direction) + [1.0, 2.0, 0.5],
                          quat_z(0.3 + still), topic="/vicon/m/m")
    if criterion == "angular":
        return PoseStream(ns, np.tile([1.0, 2.0, 0.5], (t.size, 1)), quat_z(speed * t),
                          topic="/vicon/m/m")
    if criterion == "force":
        direction = np.array([0.0, 0.8, 0.6])
        return WrenchStream(ns, np.outer(speed * t, direction) + [0.0, 0.0, -20.0],
                            np.zeros((t.size, 3)), topic="/ft")
    raise AssertionError(criterion)


THRESHOLD = {
    "joint": "joint_speed_max",
    "linear": "linear_speed_max",
    "angular": "angular_speed_max",
    "force": "force_rate_max",
}
LABEL = {
    "joint": "joint speed",
    "linear": "mocap linear speed",
    "angular": "mocap angular speed",
    "force": "force rate",
}


@pytest.mark.parametrize("scale", [1.0, 3.0], ids=["defaults", "thresholds_x3"])
@pytest.mark.parametrize("criterion", list(THRESHOLD))
def test_steady_drift_below_and_above_each_threshold(criterion: str, scale: float) -> None:
    """Guards each threshold (too loose or too tight by 25 %, not read from the config, the check
    switched off) and the angular check in particular (10x too loose, or off)."""
    default = StaticConfig()
    key = THRESHOLD[criterion]
    config = replace(default, **{key: scale * getattr(default, key)})
    limit = getattr(config, THRESHOLD[criterion])
    below = find_static_windows([drifting(criterion, 0.8 * limit)], config)
    assert len(below.windows) == 1, below.summary
    # the whole record less the first 0.5 s, whose mean differs from the rest's (the drift)
    expected = DURATION - PERIOD - SETTLE_TEST_S
    assert below.windows[0].duration_s == pytest.approx(expected, abs=1e-6)
    assert f"{LABEL[criterion]} > {limit:g}" in below.summary
    above = find_static_windows([drifting(criterion, 1.25 * limit)], config)
    assert above.windows == (), above.summary
    assert f"{LABEL[criterion]} > {limit:g} " in above.summary and "for 100%" in above.summary


def edges(stream: Stream, config: StaticConfig) -> list[tuple[float, float]]:
    search = find_static_windows([stream], config)
    return [((w.start_ns - T0) / 1e9, (w.stop_ns - T0) / 1e9) for w in search.windows]


def ramp(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    return np.clip((t - start) / (stop - start), 0.0, 1.0)


def expected_edges(start: float, stop: float, speed: float, limit: float,
                   config: StaticConfig, joints: bool = False) -> list[tuple[float, float]]:
    if joints:
        return [(0.0, start), (stop, DURATION - PERIOD)]
    overlap = config.span_s * limit / speed
    return [
        (0.0, start - config.span_s + overlap),
        (stop + config.span_s - overlap, DURATION - PERIOD),
    ]


def test_turn_in_place_splits_the_windows() -> None:
    """Guards: the angular check off, or 10x too loose: a 0.5 rad turn in place over 5 s
    (0.1 rad/s, 5x the threshold, no translation) must end one window and start another."""
    config = StaticConfig()
    t, ns = clock()
    turn = PoseStream(ns, np.tile([1.0, 2.0, 0.5], (t.size, 1)),
                      quat_z(0.2 + 0.5 * ramp(t, 8.0, 13.0)), topic="/vicon/m/m")
    found = edges(turn, config)
    np.testing.assert_allclose(
        found, expected_edges(8.0, 13.0, 0.1, config.angular_speed_max, config), atol=1.1 * PERIOD
    )
    summary = find_static_windows([turn], config).summary
    assert "mocap linear speed > 0.01 m/s for 0%" in summary


def test_translation_without_turning_splits_the_windows() -> None:
    """A 0.3 m move over 3 s (0.1 m/s, 10x the threshold) at a constant orientation."""
    config = StaticConfig()
    t, ns = clock()
    direction = np.array([0.0, 0.6, 0.8])
    move = PoseStream(ns, np.outer(0.3 * ramp(t, 8.0, 11.0), direction),
                      quat_z(0.7 + 0 * t), topic="/vicon/m/m")
    found = edges(move, config)
    np.testing.assert_allclose(
        found, expected_edges(8.0, 11.0, 0.1, config.linear_speed_max, config), atol=1.1 * PERIOD
    )
    summary = find_static_windows([move], config).summary
    assert "mocap angular speed > 0.02 rad/s for 0%" in summary


@pytest.mark.parametrize("criterion", list(THRESHOLD))
def test_a_move_of_each_kind_cuts_at_the_hand_derived_edges(criterion: str) -> None:
    """A ramp at 4x each threshold from 6 s to 9 s: the windows' edges depend on the threshold
    (span u / v of overlap), so a threshold off by a factor moves them by tens of ms."""
    config = StaticConfig()
    limit = getattr(config, THRESHOLD[criterion])
    speed = 4 * limit
    t, ns = clock()
    amount = speed * 3.0 * ramp(t, 6.0, 9.0)
    if criterion == "joint":
        stream: Stream = JointStream(ns, ("a",), amount[:, None], topic="/js")
    elif criterion == "linear":
        stream = PoseStream(ns, np.outer(amount, [1.0, 0.0, 0.0]), quat_z(0 * t))
    elif criterion == "angular":
        stream = PoseStream(ns, np.zeros((t.size, 3)), quat_z(amount))
    else:
        stream = WrenchStream(ns, np.outer(amount, [0.0, 0.0, 1.0]), np.zeros((t.size, 3)))
    np.testing.assert_allclose(
        edges(stream, config), expected_edges(6.0, 9.0, speed, limit, config,
                                              joints=criterion == "joint"), atol=1.1 * PERIOD
    )

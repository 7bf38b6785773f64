"""Interpolation (slerp, no extrapolation), clock-offset estimation, SE(3) means."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.io import (
    JointStream,
    PoseStream,
    estimate_time_offset,
    interpolate_joints,
    interpolate_poses,
    se3_mean,
)

T0 = 1_700_000_000_000_000_000


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    return np.column_stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)])


def test_slerp_follows_a_constant_rate_rotation_and_never_extrapolates() -> None:
    t = T0 + np.arange(0, 11) * 100_000_000
    yaw = 0.3 * np.arange(11)
    poses = PoseStream(t, np.column_stack([np.arange(11.0), 0 * yaw, 0 * yaw]), yaw_quat(yaw))
    query = T0 + np.array([-1, 0, 50_000_000, 333_000_000, 1_000_000_000, 1_000_000_001])
    out, valid = interpolate_poses(poses, query)
    assert valid.tolist() == [False, True, True, True, True, False]
    expected = 0.3 * (query[valid] - T0) / 100_000_000
    np.testing.assert_allclose(out.quat_xyzw, yaw_quat(expected), atol=1e-12)
    np.testing.assert_allclose(out.position[:, 0], (query[valid] - T0) / 100_000_000, atol=1e-12)


def test_slerp_takes_the_short_arc_across_the_quaternion_sign() -> None:
    t = T0 + np.array([0, 1_000_000_000])
    q = yaw_quat(np.array([0.1, 0.3]))
    q[1] *= -1  # same rotation, other hemisphere
    out, _ = interpolate_poses(PoseStream(t, np.zeros((2, 3)), q), T0 + np.array([500_000_000]))
    angle = 2 * np.arctan2(out.quat_xyzw[0, 2], out.quat_xyzw[0, 3])
    assert angle == pytest.approx(0.2, abs=1e-12) or angle == pytest.approx(0.2 - 2 * np.pi)


def test_no_interpolation_across_a_gap() -> None:
    t = T0 + np.array([0, 10, 20, 500, 510]) * 1_000_000
    poses = PoseStream(t, np.zeros((5, 3)), yaw_quat(np.zeros(5)))
    query = T0 + np.array([5, 15, 100, 505]) * 1_000_000
    _, valid = interpolate_poses(poses, query, max_gap_ns=50_000_000)
    assert valid.tolist() == [True, True, False, True]
    joints = JointStream(t, ("a",), np.arange(5.0)[:, None])
    out, valid = interpolate_joints(joints, query, max_gap_ns=50_000_000)
    np.testing.assert_allclose(out.position[:, 0], [0.5, 1.5, 3.5])


def test_time_offset_recovered_from_motion() -> None:
    rng = np.random.default_rng(4)
    offset_s = 0.0137

    def motion(t: np.ndarray) -> np.ndarray:
        return np.where(np.sin(0.7 * t) > 0, np.sin(0.7 * t) ** 2, 0.0) * np.cos(1.3 * t)

    tj = np.arange(0, 40, 1 / 125)
    tv = np.arange(0, 40, 1 / 200)
    joints = JointStream(
        T0 + (tj * 1e9).astype(np.int64),
        ("a",),
        motion(tj)[:, None] + rng.normal(0, 1e-5, (tj.size, 1)),
    )
    yaw = motion(tv)
    position = np.column_stack([yaw, 0 * yaw, 0 * yaw]) + rng.normal(0, 3e-4, (tv.size, 3))
    poses = PoseStream(T0 + ((tv + offset_s) * 1e9).astype(np.int64), position, yaw_quat(yaw))
    estimate = estimate_time_offset(joints, poses)
    # grid 1 ms with parabolic refinement; the signals are sampled every 5-8 ms
    assert estimate / 1e9 == pytest.approx(offset_s, abs=1e-3)


def test_se3_mean_of_noisy_poses_is_within_its_standard_error() -> None:
    rng = np.random.default_rng(7)
    T_true = lie.transform(lie.rpy_to_rotation(np.array([2.5, -0.4, 3.0])), np.array([1.0, 2, 3]))
    n, sigma = 400, np.array([1e-3] * 3 + [2e-3] * 3)
    xi = rng.normal(0, sigma, (n, 6))
    T = T_true @ lie.se3_exp(xi)
    mean, spread = se3_mean(T)
    error = lie.pose_error(T_true, mean)
    assert np.all(np.abs(error) < 4 * sigma / np.sqrt(n))
    # the spread estimates the per-message covariance: each variance within ~4 of its
    # standard error sqrt(2 / (n - 1)) relative
    np.testing.assert_allclose(np.sqrt(np.diag(spread)), sigma, rtol=4 * np.sqrt(0.5 / n))


def test_a_pose_stream_of_one_message_is_named_not_an_index_error() -> None:
    """One tool message (the issue's "cannot reshape array of size 9 into shape (3,0,3)", then
    an IndexError): a DataError naming the topic and the count, directly and relative to the
    base (whose span the one message misses)."""
    from casadi_calib.errors import DataError
    from casadi_calib.io.sampling import rotation_offset

    t = T0 + (np.arange(0, 10, 0.01) * 1e9).astype(np.int64)
    joints = JointStream(t, ("a",), np.sin(np.arange(t.size) / 50.0)[:, None])
    one = PoseStream(t[-1:] + 10**9, np.zeros((1, 3)), yaw_quat(np.zeros(1)), topic="/tool")
    with pytest.raises(DataError, match=r"topic /tool: 1 message to align clocks with "
                                        r"\(at least 3, and motion"):
        estimate_time_offset(joints, one)
    fk = PoseStream(t, np.zeros((t.size, 3)), yaw_quat(np.sin(np.arange(t.size) / 50.0)))
    base = PoseStream(t, np.zeros((t.size, 3)), yaw_quat(np.zeros(t.size)), topic="/base")
    with pytest.raises(DataError, match=r"topic /tool: 0 of its 1 messages within the base's "
                                        r"\(/base\) to align clocks with"):
        rotation_offset(fk, one, base)

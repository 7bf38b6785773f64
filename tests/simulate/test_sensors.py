"""simulate/sensors.py: what each simulated sensor hands its encoder (the encoders are spied
on; their bytes are tests/io/test_decode.py's), against the true signal by hand: stamps,
receive times, noise of the configured sigma (sample standard deviations within 5 of their
standard errors, ``sigma / sqrt(2 N)``), occlusions, the AR(1) noise by its recurrence."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.simulate import sensors
from casadi_calib.simulate.config import SensorModel

QUIET = SensorModel(position_noise_m=0.0, rotation_noise_rad=0.0, joint_noise_rad=0.0,
                    force_noise_n=0.0, torque_noise_nm=0.0, jitter_s=0.0,
                    occlusions_per_minute=0.0, transport_s=0.002, vicon_latency_s=0.012,
                    vicon_hz=100.0, joint_hz=50.0, wrench_hz=200.0)
START = 1_000_000_000_000


@pytest.fixture
def encoded(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The last arguments of each encoder sensors.py calls."""
    seen: dict[str, Any] = {}
    for name in ("transform_stamped", "joint_state", "wrench_stamped"):
        def spy(*args: Any, _name: str = name) -> np.ndarray:
            seen[_name] = args
            return np.zeros((len(args[0]), 1), np.uint8)
        monkeypatch.setattr(sensors.encode, name, spy)
    return seen


def _pose(t: np.ndarray) -> np.ndarray:
    """A tool turning about z at 0.5 rad/s and moving along x at 0.1 m/s."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(0.5 * t, [0.0, 0.0, 1.0])).as_matrix()
    T[:, 0, 3] = 0.1 * t
    return T


def test_stamps_and_receive_times() -> None:
    t = np.array([0.0, 0.01, 0.0200000004])
    np.testing.assert_array_equal(sensors._stamps(t, START, 0.012),
                                  START + np.array([12_000_000, 22_000_000, 32_000_000]))
    stamp = START + np.array([0, 10_000_000, 20_000_000, 20_000_001])
    rng, again = np.random.default_rng(1), np.random.default_rng(1)
    model = SensorModel(transport_s=0.002, jitter_s=1e-3)
    got = sensors._received(stamp, model, rng)
    want = stamp + np.round((0.002 + again.exponential(1e-3, 4)) * 1e9).astype(np.int64)
    np.testing.assert_array_equal(got, np.maximum.accumulate(want))
    assert np.all(np.diff(got) >= 0)
    # a later message delayed less than the one before: received no earlier than it
    np.testing.assert_array_equal(sensors._received(stamp, QUIET, rng), stamp + 2_000_000)


def test_correlated_noise_follows_its_recurrence_and_keeps_its_sigma() -> None:
    """``x_i = rho_i x_(i-1) + sqrt(1 - rho_i^2) w_i`` by hand; white for tau <= 0 or one
    message; 20000 messages 10 ms apart with tau 50 ms: the lag-1 correlation exp(-0.2)
    and the unit variance within 5 of their standard errors for an AR(1) (Bartlett's:
    ``sqrt((1 - rho^2) / N)`` for the lag-1 correlation, ``sqrt(2 (1 + rho^2) / (1 - rho^2)
    / N)`` for the variance)."""
    rng = np.random.default_rng(2)
    white = rng.normal(size=(5, 2))
    t = np.array([0.0, 0.01, 0.03, 0.04, 0.1])
    got = sensors.correlated(white, t, 0.05)
    want = np.empty_like(white)
    want[0] = white[0]
    for i in range(1, 5):
        rho = np.exp(-(t[i] - t[i - 1]) / 0.05)
        want[i] = rho * want[i - 1] + np.sqrt(1 - rho**2) * white[i]
    np.testing.assert_allclose(got, want, rtol=1e-14)
    assert sensors.correlated(white, t, 0.0) is white
    assert sensors.correlated(white, t, -1.0) is white
    one = white[:1]
    assert sensors.correlated(one, t[:1], 0.05) is one
    n = 20000
    x = sensors.correlated(rng.normal(size=(n, 1)), 0.01 * np.arange(n), 0.05)[:, 0]
    rho = np.exp(-0.2)
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1] - rho) < 5 * np.sqrt((1 - rho**2) / n)
    assert abs(x.var() - 1.0) < 5 * np.sqrt(2 * (1 + rho**2) / (1 - rho**2) / n)


def test_vicon_publishes_the_true_pose_stamped_late(encoded: dict[str, Any]) -> None:
    """Without noise or jitter: 100 Hz over 1 s, the true positions and rotations, stamps the
    latency late, received the transport after; the topic and frames of vicon_bridge."""
    rec, hidden = sensors.vicon("tool", _pose, 1.0, QUIET, START, np.random.default_rng(0),
                                cdr=False)
    t = np.arange(0.0, 1.0, 0.01)
    stamp, position, quat, frame, child, cdr = encoded["transform_stamped"]
    np.testing.assert_allclose(position, _pose(t)[:, :3, 3], atol=1e-15)
    np.testing.assert_allclose(Rotation.from_quat(quat).as_matrix(), _pose(t)[:, :3, :3],
                               atol=1e-14)
    np.testing.assert_array_equal(stamp, START + np.round((t + 0.012) * 1e9).astype(np.int64))
    assert (frame, child, cdr) == ("world", "vicon/tool/tool", False) and hidden == []
    assert rec.topic == "/vicon/tool/tool" and rec.msgtype == "geometry_msgs/msg/TransformStamped"
    np.testing.assert_array_equal(rec.stamp_ns, stamp)
    np.testing.assert_array_equal(rec.recv_ns, stamp + 2_000_000)
    assert rec.rows.shape == (100, 1)


def test_vicon_noise_occlusions_and_held_poses(encoded: dict[str, Any]) -> None:
    """Each object's sigma (``object_noise`` for the named one), forced gaps of that object,
    and held poses repeating the last published one while the model stands still."""
    noisy = SensorModel(position_noise_m=1e-3, rotation_noise_rad=2e-3, jitter_s=0.0,
                        occlusions_per_minute=0.0, vicon_hz=200.0,
                        object_noise=(("base", 5e-3, 1e-2),),
                        extra_occlusions=(("tool", 0.5, 1.0), ("base", 0.0, 9.0)))
    still = np.tile(np.eye(4), (1, 1, 1))
    sensors.vicon("tool", lambda t: np.repeat(still, len(t), axis=0), 10.0, noisy, START,
                  np.random.default_rng(3), cdr=True)
    stamp, position, quat, *_ = encoded["transform_stamped"]
    t = (stamp - START) / 1e9 - noisy.vicon_latency_s
    assert len(t) == 2000 - 100 and not np.any((t >= 0.5 - 1e-9) & (t < 1.0 - 1e-9))
    n = position.size
    assert abs(position.std() - 1e-3) < 5 * 1e-3 / np.sqrt(2 * n)
    angles = Rotation.from_quat(quat).as_rotvec()
    assert abs(angles.std() - 2e-3) < 5 * 2e-3 / np.sqrt(2 * n)
    base, hidden = sensors.vicon("base", lambda t: np.repeat(still, len(t), axis=0), 10.0,
                                noisy, START, np.random.default_rng(3), cdr=True)
    _, position, *_ = encoded["transform_stamped"]
    assert hidden == [(0.0, 9.0)] and len(position) == 200 and base.topic == "/vicon/base/base"
    assert abs(position.std() - 5e-3) < 5 * 5e-3 / np.sqrt(2 * position.size)
    held = SensorModel(position_noise_m=1e-3, rotation_noise_rad=2e-3, jitter_s=0.0,
                       occlusions_per_minute=0.0, vicon_hz=100.0, hold_still=True)

    def stop_and_go(t: np.ndarray) -> np.ndarray:
        return _pose(np.clip(t, 0.5, None))  # still for 0.5 s, then moving

    sensors.vicon("tool", stop_and_go, 1.0, held, START, np.random.default_rng(4), cdr=False)
    _, position, quat, *_ = encoded["transform_stamped"]
    np.testing.assert_array_equal(position[:51], np.repeat(position[:1], 51, axis=0))
    np.testing.assert_array_equal(quat[:51], np.repeat(quat[:1], 51, axis=0))
    assert np.all(np.linalg.norm(np.diff(position[50:], axis=0), axis=1) > 0)


def test_joint_states_and_their_velocities(encoded: dict[str, Any]) -> None:
    """Encoder noise of its sigma on the positions; the velocities the central differences of
    the true q (a quadratic: exact); stamped at the instant, received the transport later."""
    model = SensorModel(joint_noise_rad=1e-3, jitter_s=0.0, joint_hz=100.0)

    def q(t: np.ndarray) -> np.ndarray:
        return np.stack([0.5 * t**2, -t], axis=1)

    rec = sensors.joint_states(("a", "b"), q, 20.0, model, START, np.random.default_rng(5),
                               cdr=True, topic="/arm/joints")
    stamp, names, position, velocity, effort, frame, cdr = encoded["joint_state"]
    t = np.arange(0.0, 20.0, 0.01)
    np.testing.assert_array_equal(stamp, START + np.round(t * 1e9).astype(np.int64))
    assert tuple(names) == ("a", "b") and effort is None and frame == "" and cdr
    np.testing.assert_allclose(velocity, np.stack([t, -np.ones_like(t)], axis=1), atol=1e-9)
    noise = position - q(t)
    assert abs(noise.std() - 1e-3) < 5 * 1e-3 / np.sqrt(2 * noise.size)
    assert rec.topic == "/arm/joints" and rec.msgtype == "sensor_msgs/msg/JointState"
    assert np.all(rec.recv_ns - stamp >= round(model.transport_s * 1e9))


def test_a_wrench_s_torque_is_the_lever_cross_the_force(encoded: dict[str, Any]) -> None:
    def force(t: np.ndarray) -> np.ndarray:
        return np.stack([np.ones_like(t), 2 * t, -3 * np.ones_like(t)], axis=1)

    lever = np.array([0.1, -0.2, 0.05])
    rec = sensors.wrench(force, lever, 1.0, QUIET, START, np.random.default_rng(6), cdr=False)
    stamp, f, tau, frame, cdr = encoded["wrench_stamped"]
    t = np.arange(0.0, 1.0, 1 / 200.0)
    np.testing.assert_allclose(f, force(t), atol=1e-15)
    np.testing.assert_allclose(tau, np.cross(lever, force(t)), atol=1e-15)
    assert frame == "ft_sensor" and not cdr and rec.topic == "/ft_sensor/wrench"
    assert rec.msgtype == "geometry_msgs/msg/WrenchStamped"
    noisy = SensorModel(force_noise_n=0.1, torque_noise_nm=0.005, jitter_s=0.0,
                        wrench_hz=250.0)
    sensors.wrench(force, lever, 20.0, noisy, START, np.random.default_rng(7), cdr=False,
                   topic="/ft", frame_id="ft")
    stamp, f, tau, frame, _ = encoded["wrench_stamped"]
    t = (stamp - START) / 1e9
    df, dtau = f - force(t), tau - np.cross(lever, force(t))
    assert frame == "ft"
    assert abs(df.std() - 0.1) < 5 * 0.1 / np.sqrt(2 * df.size)
    assert abs(dtau.std() - 0.005) < 5 * 0.005 / np.sqrt(2 * dtau.size)

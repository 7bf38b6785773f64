"""Sample extraction at its edges: the hanging mass's load threshold, small masses, the base
rotation's joints and its minimum of windows (mutmut survivors of io/samples.py)."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io import JointStream, PoseStream, StaticConfig, WrenchStream
from casadi_calib.io.samples import base_rotation_samples, force_samples

T0 = 1_700_000_000_000_000_000
RATE = 100


def stamps(duration_s: float) -> np.ndarray:
    return T0 + (10**9 // RATE) * np.arange(round(duration_s * RATE), dtype=np.int64)


def levels(t: np.ndarray, values: list[float], step_s: float = 5.0) -> np.ndarray:
    """Piecewise-constant values, one per ``step_s``, with 0.5 s ramps between them."""
    s = (t - T0) / 1e9
    out = np.full(s.size, values[0])
    for k in range(1, len(values)):
        out += (values[k] - values[k - 1]) * np.clip((s - k * step_s) / 0.5, 0.0, 1.0)
    return out


def test_the_load_threshold_is_a_fraction_of_m_g() -> None:
    """Windows at |f| = 0.6, 0.3 and 1.0 m g with a 0.5 m g threshold (m = 0.4 kg: a mass below
    1 kg is fine): the second is dropped, and the reason gives both numbers."""
    mass, g = 0.4, 9.81
    t = stamps(15)
    fz = -mass * g * levels(t, [0.6, 0.3, 1.0])
    wrench = WrenchStream(t, np.column_stack([0 * fz, 0 * fz, fz]), np.zeros((t.size, 3)),
                          topic="/ft")
    s = force_samples(wrench, mass, config=StaticConfig(force_rate_max=0.5))
    np.testing.assert_allclose(np.linalg.norm(s.f_f, axis=1), [0.6 * mass * g, mass * g], rtol=1e-9)
    (dropped,) = [r for r in s.rejected if r.reason.startswith("unloaded")]
    assert dropped.reason == (
        f"unloaded: |f| = {0.3 * mass * g:.2f} N < 0.5 m g = {0.5 * mass * g:.2f} N"
    )
    assert s.summary.endswith("; 1 windows without the mass")
    with pytest.raises(DataError) as info:
        force_samples(wrench, 0.0)
    assert str(info.value) == "force samples: the hanging mass must be positive, not 0.0 kg"


def base_turns(t: np.ndarray, yaws: list[float]) -> PoseStream:
    yaw = levels(t, yaws)
    q = np.column_stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)])
    return PoseStream(t, np.tile([1.0, 2.0, 0.3], (t.size, 1)), q, topic="/vicon/base/base")


def test_base_rotation_windows_need_still_joints_and_three_windows() -> None:
    t = stamps(20)
    base = base_turns(t, [0.0, 1.0, 2.0, 3.0])
    assert len(base_rotation_samples(base).windows) == 4
    # the joints move 6.8-8.2 s, in the middle of the second stop (5.5-10 s): it splits into
    # two stretches too short for the 2 s dwell, 5.49-6.81 s and 8.19-10.01 s (noise-free
    # signals: the edges are the messages next to the moves)
    q = np.clip(((t - T0) / 1e9 - 6.8) / 1.4, 0.0, 1.0)
    joints = JointStream(t, ("w",), q[:, None], topic="/joint_states")
    with_joints = base_rotation_samples(base, joints)
    assert len(with_joints.windows) == 3
    np.testing.assert_allclose(with_joints.yaw, [0.0, 2.0, 3.0], atol=1e-12)
    three = base_turns(stamps(15), [0.0, 1.0, 2.0])
    assert len(base_rotation_samples(three).windows) == 3  # the default minimum is three
    with pytest.raises(DataError, match="2 windows found, 3 needed"):
        base_rotation_samples(base_turns(stamps(10), [0.0, 1.0]))


def test_arm_samples_use_the_given_config() -> None:
    from casadi_calib.io.samples import arm_samples

    t = stamps(20)
    q = levels(t, [0.0, 0.5, 1.0, 1.5])
    joints = JointStream(t, ("j1",), q[:, None], topic="/joint_states")
    tool = PoseStream(t, np.column_stack([q, 0 * q, 0 * q]), np.tile([0.0, 0, 0, 1], (t.size, 1)),
                      topic="/vicon/tool/tool")
    assert len(arm_samples(joints, tool).windows) == 4
    # the noise-free edges are the messages next to the 0.5 s ramps: stops of 4.52 s between
    # them, 5.01 s before the first and 4.5 s after the last; a dwell of 5.1 s keeps none
    with pytest.raises(DataError, match="no static window found, 3 needed"):
        arm_samples(joints, tool, config=StaticConfig(dwell_s=5.1))

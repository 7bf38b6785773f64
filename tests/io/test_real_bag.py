"""The real ROS1 bag of ../shared/data/robot_calibration (mikeferguson/robot_calibration)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from casadi_calib.io import Recording

BAG = (
    Path(__file__).resolve().parents[2]
    / ".."
    / "shared"
    / "data"
    / "robot_calibration"
    / "ubr1_calibration_poses.bag"
)
pytestmark = pytest.mark.skipif(
    not BAG.exists(), reason=f"shared data not present beside the clone: {BAG} not found"
)
ARM = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)


def test_real_joint_states_mapped_by_name() -> None:
    with Recording(BAG) as rec:
        assert rec.topics == {"calibration_joint_states": "sensor_msgs/msg/JointState"}
        arm = rec.joints("calibration_joint_states", ARM)
        everything = rec.joints("calibration_joint_states")
        received = rec.joints("calibration_joint_states", ARM[:2], stamp="receive")
    assert len(arm) == 61 and arm.names == ARM
    assert everything.names[:3] == ("base_l_wheel_joint", "base_r_wheel_joint", "elbow_flex_joint")
    assert len(everything.names) == 15
    for k, name in enumerate(ARM):
        np.testing.assert_array_equal(
            arm.position[:, k], everything.position[:, everything.names.index(name)]
        )
    # first message, read by hand with rosbags: shoulder_pan -1.27266288, elbow_flex -1.42152464
    assert arm.position[0, 0] == pytest.approx(-1.27266288, abs=1e-8)
    assert arm.position[0, 3] == pytest.approx(-1.42152464, abs=1e-8)
    assert arm.t_ns[0] == 1399949525_097469568
    assert (arm.t_ns[-1] - arm.t_ns[0]) / 1e9 == pytest.approx(617, abs=1)
    assert np.all(np.diff(received.t_ns) > 0) and received.t_ns[0] == 1399949525_104834079
    assert arm.velocity is not None and arm.velocity.shape == (61, 7)

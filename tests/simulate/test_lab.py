"""What the lab layouts share (simulate/lab.py): the quintic fade against its formula by hand,
a bag written with the lab's messages read back with rosbags and the tests' own message
definitions, the truth file's JSON, and fk_of against Pinocchio's framesForwardKinematics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import InputError
from casadi_calib.robot.model import load_urdf_string
from casadi_calib.simulate.lab import (
    fk_of,
    header,
    joint_state,
    ros1_typestore,
    save_truth,
    smooth_step,
    tf_msg,
    write_problem,
    write_ros1,
)
from casadi_calib.simulate.panda import panda_urdf
from tests.pinocchio_reference import random_pose
from tests.simulate.ros1_reference import pose_matrix, read_bag, stamp_ns


def test_smooth_step_is_the_quintic_between_its_times() -> None:
    """0 before t0, 1 after t1, s^3 (10 - 15 s + 6 s^2) with s = (t - t0) / (t1 - t0) between:
    at s = 1/4, 1/2, 3/4 by hand 0.103515625, 0.5, 0.896484375 (exact binary fractions:
    relative 1e-12 for the arithmetic)."""
    t = np.array([-1.0, 2.0, 2.75, 3.5, 4.25, 5.0, 9.0])
    np.testing.assert_allclose(smooth_step(t, 2.0, 5.0),
                               [0.0, 0.0, 0.103515625, 0.5, 0.896484375, 1.0, 1.0],
                               rtol=1e-12, atol=0)


def test_lab_messages_in_a_bag_read_back(tmp_path: Path) -> None:
    """write_ros1 writes each topic's messages by receive time whatever their order given
    (those received at the same time in the order given);
    header splits the stamp into seconds and nanoseconds, joint_state holds the names and
    positions only, tf_msg the pose (its quaternion's matrix, the textbook formula, equal to
    rounding: absolute 1e-12) and both frames; ros1_typestore knows tf2_msgs/TFMessage; a
    second write to the same path is refused, naming it."""
    store = ros1_typestore()
    T = random_pose(np.random.default_rng(3))
    t_ns = 1_700_000_123_456_789_012
    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    messages = [
        ("/tf", "tf2_msgs/msg/TFMessage", 30, TFMessage(
            transforms=[tf_msg(store, t_ns, "world", "hand", T)])),
        ("/joint_states", "sensor_msgs/msg/JointState", 10,
         joint_state(store, t_ns + 5, ("a", "b"), np.array([0.5, -1.25]))),
        ("/joint_states", "sensor_msgs/msg/JointState", 20,
         joint_state(store, t_ns + 7, ("a", "b"), [1, 2])),
        ("/joint_states", "sensor_msgs/msg/JointState", 20,  # received at the same time
         joint_state(store, t_ns + 8, ("a", "b"), [3, 4])),
    ]
    path = tmp_path / "lab.bag"
    write_ros1(path, messages, store)
    got = read_bag(path)
    assert [(m.topic, m.recv_ns) for m in got] == [("/joint_states", 10), ("/joint_states", 20),
                                                   ("/joint_states", 20), ("/tf", 30)]
    assert [stamp_ns(m.msg) - t_ns for m in got[1:3]] == [7, 8]  # in the order given
    first, second = got[0].msg, got[1].msg
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (1_700_000_123, 456_789_017)
    assert stamp_ns(second) == t_ns + 7 and first.header.frame_id == ""
    assert list(first.name) == ["a", "b"] and list(first.position) == [0.5, -1.25]
    assert list(second.position) == [1.0, 2.0]
    assert len(first.velocity) == len(first.effort) == 0
    (tf,) = got[3].msg.transforms
    assert (tf.header.frame_id, tf.child_frame_id, stamp_ns(tf)) == ("world", "hand", t_ns)
    np.testing.assert_allclose(pose_matrix(tf.transform.rotation, tf.transform.translation), T,
                               rtol=0, atol=1e-12)
    assert header(store, 2 * 10**9 - 1, "x").stamp.nanosec == 999_999_999
    with pytest.raises(InputError, match=r"lab.bag exists already; the simulator does not "
                                         r"overwrite recordings"):
        write_ros1(path, messages, store)


def test_truth_and_problem_files(tmp_path: Path) -> None:
    """save_truth: ``{"problem": <name before .truth.json>, "expected": {...}}`` and the same
    entries at the top level, arrays as nested lists, ending in a newline; write_problem
    writes the text and returns the path."""
    T = np.arange(16.0).reshape(4, 4)
    save_truth(tmp_path / "my.lab.truth.json", {"T_ba": T, "sigma": 2e-4})
    text = (tmp_path / "my.lab.truth.json").read_text()
    assert text.endswith("}\n")
    doc = json.loads(text)
    assert doc == {"problem": "my.lab", "expected": {"T_ba": T.tolist(), "sigma": 2e-4},
                   "T_ba": T.tolist(), "sigma": 2e-4}
    path = write_problem(tmp_path / "p.toml", 'kind = "arm"\n')
    assert path == tmp_path / "p.toml" and path.read_text() == 'kind = "arm"\n'


def test_fk_of_is_pinocchio_relative_to_the_base() -> None:
    """fk_of(model, frame, base)(q) = oMf[base]^-1 oMf[frame] of Pinocchio's
    framesForwardKinematics on the same URDF (rounding: absolute 1e-12)."""
    reference = pin.buildModelFromXML(panda_urdf())
    data = reference.createData()
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.4, 1.2, 0.6, 0.01, 0.03])
    pin.framesForwardKinematics(reference, data, q)
    oM = {n: data.oMf[reference.getFrameId(n)].homogeneous
          for n in ("panda_link2", "panda_hand")}
    fk = fk_of(load_urdf_string(panda_urdf()), "panda_hand", "panda_link2")
    np.testing.assert_allclose(fk(q), np.linalg.inv(oM["panda_link2"]) @ oM["panda_hand"],
                               rtol=0, atol=1e-12)

"""The ``flange`` layout (simulate/flange.py) read back from its bag: the controller's flange
poses are Pinocchio's framesForwardKinematics of the recorded joints on panda.urdf (exactly,
or with the documented right-perturbation noise), the joints dwell and move linearly between
postures within the spread, and the Vicon poses are ``T_ba T_ae T_et exp(n)`` with the
documented noise; the stamps and the problem files as the module docstring describes them."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib.simulate.flange import EE_TOPIC, write_flange
from casadi_calib.simulate.lab import T0_NS
from casadi_calib.simulate.panda import PANDA_ARM, PANDA_FINGERS, PANDA_HOME, panda_urdf
from tests.simulate.noise_reference import log6, within_sigma
from tests.simulate.ros1_reference import Message, pose_matrix, read_bag, stamp_ns

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

VICON_SIGMA = (2e-4, 5e-4)
"""m, rad: the tracker's noise per message the module documents."""


def _of(messages: list[Message], topic: str) -> list[Message]:
    return [m for m in messages if m.topic == topic]


def _flange_in_link0(model: Any, data: Any, q: np.ndarray) -> np.ndarray:
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    base = data.oMf[model.getFrameId("panda_link0")].homogeneous
    return np.asarray(np.linalg.inv(base) @ data.oMf[model.getFrameId("panda_link8")].homogeneous)


def _recording(out: Path, stops: int, period: float, joints: bool = True) -> tuple[
        np.ndarray, list[Message], list[Message], list[Message]]:
    """Times, then the joint, flange and Vicon messages; each stream every 10 ms from T0_NS
    over ``stops`` periods, received 1 ms, 1 ms + 1 ns and 3 ms after its stamp."""
    messages = read_bag(out / "flange.bag")
    t = np.arange(0.0, stops * period, 0.01)
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    streams = []
    for topic, msgtype, late in (("/joint_states", "sensor_msgs/msg/JointState", 1_000_001),
                                 (EE_TOPIC, "geometry_msgs/msg/PoseStamped", 1_000_000),
                                 ("/vicon/hand/hand", "geometry_msgs/msg/TransformStamped",
                                  3_000_000)):
        got = _of(messages, topic)
        if topic == "/joint_states" and not joints:
            assert not got
            continue
        assert {m.msgtype for m in got} == {msgtype}
        np.testing.assert_array_equal([stamp_ns(m.msg) for m in got], stamps)
        np.testing.assert_array_equal([m.recv_ns for m in got], stamps + late)
        streams.append(got)
    if not joints:
        streams.insert(0, [])
    return t, streams[0], streams[1], streams[2]


def test_flange_poses_are_the_urdf_fk_of_the_joints(tmp_path: Path) -> None:
    """Noise-free flange poses: Pinocchio's FK of each recorded joint vector to rounding
    (1e-12: a quaternion and back); the joints dwell at each posture and move linearly to
    the next over travel_s (the hand formula from the dwelled postures), every joint within
    the spread of home, the fingers at 0.04; Vicon's poses ``T_ba T_ae T_et exp(n)`` with
    the truth file's transforms, n N(0, (0.2 mm, 0.5 mrad)); panda.urdf, the truth and both
    problem files as documented."""
    model = pin.buildModelFromXML(panda_urdf())
    data = model.createData()
    problem = write_flange(tmp_path, joints=True, stops=2, dwell_s=0.3, travel_s=0.2)
    assert problem == tmp_path / "flange.toml"
    assert (tmp_path / "panda.urdf").read_text() == panda_urdf()
    t, joints, flange, vicon = _recording(tmp_path, 2, 0.5)
    assert all(tuple(m.msg.name) == (*PANDA_ARM, *PANDA_FINGERS) for m in joints)
    q = np.array([m.msg.position for m in joints])
    np.testing.assert_array_equal(q[:, 7:], 0.04)
    first, second = q[0, :7], q[-1, :7]
    assert np.all(np.abs(np.array([first, second]) - PANDA_HOME) <= 0.6)
    assert np.abs(second - first).max() > 0.05
    u = np.clip((t - 0.5) / 0.2, 0.0, 1.0)[:, None]
    np.testing.assert_allclose(q[:, :7], first * (1 - u) + second * u, rtol=1e-12, atol=1e-15)
    for m, qk in zip(flange, q, strict=True):
        assert m.msg.header.frame_id == "panda_link0"
        T = pose_matrix(m.msg.pose.orientation, m.msg.pose.position)
        np.testing.assert_allclose(T, _flange_in_link0(model, data, qk), rtol=0, atol=1e-12)

    truth = json.loads((tmp_path / "flange.truth.json").read_text())
    assert truth["problem"] == "flange" and set(truth["expected"]) == {"T_ba", "T_et"}
    T_ba, T_et = np.asarray(truth["T_ba"]), np.asarray(truth["T_et"])
    xi = []
    for m, qk in zip(vicon, q, strict=True):
        assert (m.msg.header.frame_id, m.msg.child_frame_id) == ("world", "vicon/hand/hand")
        T_wt = pose_matrix(m.msg.transform.rotation, m.msg.transform.translation)
        xi.append(log6(np.linalg.inv(T_ba @ _flange_in_link0(model, data, qk) @ T_et) @ T_wt))
    within_sigma(np.array(xi), VICON_SIGMA)

    spec = tomllib.loads(problem.read_text())
    assert spec["data"] == {"bags": ["flange.bag"], "ee_topic": EE_TOPIC,
                            "tool_topic": "/vicon/hand/hand", "time_offset": 0}
    assert spec["robot"] == {"arm_base": "panda_link0", "ee": "panda_link8",
                             "base_frame": "world", "tool_frame": "vicon_hand"}
    assert spec["kind"] == "arm" and spec["description"].startswith("an arm recorded as")
    spec = tomllib.loads((tmp_path / "flange_joints.toml").read_text())
    assert spec["data"] == {"bags": ["flange.bag"], "joints_topic": "/joint_states",
                            "tool_topic": "/vicon/hand/hand", "time_offset": 0}
    assert spec["robot"] == {"arm_base": "panda_link0", "ee": "panda_link8",
                             "urdf": "panda.urdf", "joints": list(PANDA_ARM),
                             "fixed_joints": dict.fromkeys(PANDA_FINGERS, 0.04),
                             "tool_frame": "vicon_hand"}
    assert spec["kind"] == "arm"


def test_flange_noise_is_a_right_perturbation_and_the_spread_per_joint(tmp_path: Path) -> None:
    """``ee_sigma``: each flange pose is FK(q) exp(n_e), n_e N(0, ee_sigma) in the flange's
    frame (k-sigma on 150 draws a half); ``spread`` one per joint bounds each joint's
    distance from home; another seed draws other postures, the same seed the same
    recording."""
    model = pin.buildModelFromXML(panda_urdf())
    data = model.createData()
    spread = np.array([0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    write_flange(tmp_path, seed=4, joints=True, stops=5, dwell_s=0.06, travel_s=0.04,
                 ee_sigma=(1e-3, 2e-3), spread=spread)
    _, joints, flange, _ = _recording(tmp_path, 5, 0.1)
    q = np.array([m.msg.position for m in joints])
    assert np.all(np.abs(q[:, :7] - PANDA_HOME) <= spread)
    postures = q[9::10, :7]  # each period's last sample: its posture, dwelled
    assert len(postures) == 5 and np.all(np.abs(np.diff(postures, axis=0)).max(axis=1) > 0)
    xi = [log6(np.linalg.inv(_flange_in_link0(model, data, qk))
                @ pose_matrix(m.msg.pose.orientation, m.msg.pose.position))
          for m, qk in zip(flange, q, strict=True)]
    within_sigma(np.array(xi), (1e-3, 2e-3))
    other, again = tmp_path / "other", tmp_path / "again"
    for folder in (other, again):
        folder.mkdir()
        write_flange(folder, seed=5, stops=1, dwell_s=0.02, travel_s=0.01)
    _, none, flange5, vicon5 = _recording(other, 1, 0.03, joints=False)
    assert not none and not (other / "flange_joints.toml").exists()
    _, _, flange5_again, vicon5_again = _recording(again, 1, 0.03, joints=False)
    for a, b in ((flange5, flange5_again), (vicon5, vicon5_again)):  # the seed's recording
        np.testing.assert_array_equal(  # the same arithmetic on the same draws: equal numbers
            [pose_matrix(m.msg.pose.orientation, m.msg.pose.position) if m.topic == EE_TOPIC
             else pose_matrix(m.msg.transform.rotation, m.msg.transform.translation) for m in a],
            [pose_matrix(m.msg.pose.orientation, m.msg.pose.position) if m.topic == EE_TOPIC
             else pose_matrix(m.msg.transform.rotation, m.msg.transform.translation) for m in b])
    T0 = pose_matrix(flange[0].msg.pose.orientation, flange[0].msg.pose.position)
    T5 = pose_matrix(flange5[0].msg.pose.orientation, flange5[0].msg.pose.position)
    assert np.abs(T0 - T5).max() > 1e-3  # seed 4's first posture is not seed 5's

"""What the lab layouts (:mod:`.layouts`, :mod:`.markers`) share: the recording's clock origin,
the bundled UR10's home, ROS1 messages written into a bag, the truth and problem files, and
the quintic fade of their motions."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.outputs.json_data import dumps
from casadi_calib.robot.kinematics import pinocchio_pose

FloatArray = np.ndarray
T0_NS = 1_700_000_000 * 10**9
"""The recording's first stamp (ns)."""
UR10_HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
"""rad: the bundled UR10's configuration the snapshot and markers layouts move about."""


def smooth_step(t: FloatArray, t0: float, t1: float) -> FloatArray:
    """0 before ``t0``, 1 after ``t1``, C2-smooth between (a quintic)."""
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return np.asarray(s**3 * (10 - 15 * s + 6 * s**2))


def ros1_typestore() -> Any:
    """ROS1 Noetic's types, with tf2_msgs/TFMessage (which rosbags' Noetic store lacks)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                      "tf2_msgs/msg/TFMessage"))
    return store


def write_ros1(path: Path, messages: Sequence[tuple[str, str, int, Any]], store: Any) -> None:
    """``(topic, msgtype, receive ns, message)`` into a new ROS1 bag, by receive time."""
    if path.exists():
        raise InputError(f"{path} exists already; the simulator does not overwrite recordings")
    connections: dict[str, Any] = {}
    with Writer(path) as writer:
        for topic, msgtype, recv, msg in sorted(messages, key=lambda m: m[2]):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], recv, store.serialize_ros1(msg, msgtype))


def header(store: Any, t_ns: int, frame: str) -> Any:
    """A std_msgs/Header stamped ``t_ns`` (ns) in ``frame``."""
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    return Header(seq=0, stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame)


def joint_state(store: Any, t_ns: int, names: Sequence[str], q: FloatArray) -> Any:
    """A sensor_msgs/JointState of positions ``q`` (rad; m for prismatic joints)."""
    return store.types["sensor_msgs/msg/JointState"](
        header=header(store, t_ns, ""), name=list(names), position=np.asarray(q, float),
        velocity=np.zeros(0), effort=np.zeros(0))


def save_truth(path: Path, truth: dict[str, Any]) -> None:
    """The transforms (and numbers) the layout's problem should find, as JSON lists, in the
    format ``casadi-calib simulate KIND`` writes (``simulate/scenarios.py``) and the report's
    truth table reads: ``{"problem": <layout>, "expected": {name: value}}``; the same entries
    also at the top level, where the layouts' earlier readers take them."""
    values = {k: np.asarray(v) for k, v in truth.items()}
    problem = path.name.removesuffix(".truth.json")
    path.write_text(dumps({"problem": problem, "expected": values, **values}) + "\n")


def write_problem(path: Path, text: str) -> Path:
    """The layout's problem file; returns its path."""
    path.write_text(text)
    return path


def tf_msg(store: Any, t_ns: int, parent: str, child: str, T: FloatArray) -> Any:
    """A TransformStamped of ``T`` (4x4, child in parent) at ``t_ns``."""
    ts = store.types
    q = np.asarray(lie.rotation_to_quat_xyzw(T[:3, :3])).ravel()
    return ts["geometry_msgs/msg/TransformStamped"](
        header=header(store, t_ns, parent), child_frame_id=child,
        transform=ts["geometry_msgs/msg/Transform"](
            translation=ts["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=ts["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])),
    )


def fk_of(model: Any, frame: str, base: str) -> Callable[[FloatArray], FloatArray]:
    """``q -> T_base,frame`` (4x4) by Pinocchio."""
    return lambda q: np.asarray(pinocchio_pose(model, frame, q, base=base))

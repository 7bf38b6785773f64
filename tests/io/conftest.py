"""Small bags written in the test with rosbags' own serializers and writers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

FORMATS = ("ros1", "sqlite3", "mcap")
Message = tuple[str, str, int, Any]
"""(topic, message type, receive time ns, message object of that format's typestore)."""


@cache
def store(fmt: str) -> Any:
    """The typestore of a format; ROS1 Noetic's lacks tf2_msgs, so it is added here."""
    if fmt != "ros1":
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    return ts


def write(path: Path, fmt: str, messages: Sequence[Message]) -> Path:
    """A bag at ``path`` (``.bag`` for ROS1, a directory otherwise) holding ``messages``."""
    ts = store(fmt)
    if fmt == "ros1":
        with Writer1(path) as w1:
            c1: dict[tuple[str, str], Any] = {}
            for topic, kind, t, msg in messages:
                if (topic, kind) not in c1:
                    c1[(topic, kind)] = w1.add_connection(topic, kind, typestore=ts)
                w1.write(c1[(topic, kind)], t, ts.serialize_ros1(msg, kind))
        return path
    plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w2:
        c2: dict[tuple[str, str], Any] = {}
        for topic, kind, t, msg in messages:
            if (topic, kind) not in c2:
                c2[(topic, kind)] = w2.add_connection(topic, kind, typestore=ts)
            w2.write(c2[(topic, kind)], t, ts.serialize_cdr(msg, kind))
    return path


class Builder:
    """Message objects for one format (ROS1 headers carry a seq, ROS2 ones do not)."""

    def __init__(self, fmt: str) -> None:
        self.fmt = fmt
        self.types = store(fmt).types

    def header(self, t_ns: int, frame: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)
        )
        extra = {"seq": 0} if self.fmt == "ros1" else {}
        return self.types["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id=frame)

    def transform(
        self,
        t_ns: int,
        p: Sequence[float],
        q: Sequence[float],
        frame: str = "world",
        child: str = "vicon/obj/obj",
    ) -> Any:
        T = self.types
        tr = T["geometry_msgs/msg/Transform"](
            T["geometry_msgs/msg/Vector3"](*map(float, p)),
            T["geometry_msgs/msg/Quaternion"](*map(float, q)),
        )
        return T["geometry_msgs/msg/TransformStamped"](self.header(t_ns, frame), child, tr)

    def pose(self, t_ns: int, p: Sequence[float], q: Sequence[float], frame: str = "map") -> Any:
        T = self.types
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*map(float, p)),
            T["geometry_msgs/msg/Quaternion"](*map(float, q)),
        )
        return T["geometry_msgs/msg/PoseStamped"](self.header(t_ns, frame), pose)

    def pose_with_covariance(self, t_ns: int, p: Sequence[float], q: Sequence[float]) -> Any:
        T = self.types
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*map(float, p)),
            T["geometry_msgs/msg/Quaternion"](*map(float, q)),
        )
        return T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            self.header(t_ns, "map"), T["geometry_msgs/msg/PoseWithCovariance"](pose, np.ones(36))
        )

    def odometry(self, t_ns: int, p: Sequence[float], q: Sequence[float]) -> Any:
        T = self.types
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*map(float, p)),
            T["geometry_msgs/msg/Quaternion"](*map(float, q)),
        )
        zero = T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)
        twist = T["geometry_msgs/msg/Twist"](zero, zero)
        return T["nav_msgs/msg/Odometry"](
            self.header(t_ns, "odom"),
            "base_link",
            T["geometry_msgs/msg/PoseWithCovariance"](pose, np.arange(36.0)),
            T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)),
        )

    def wrench(self, t_ns: int, f: Sequence[float], tau: Sequence[float]) -> Any:
        T = self.types
        w = T["geometry_msgs/msg/Wrench"](
            T["geometry_msgs/msg/Vector3"](*map(float, f)),
            T["geometry_msgs/msg/Vector3"](*map(float, tau)),
        )
        return T["geometry_msgs/msg/WrenchStamped"](self.header(t_ns, "ft"), w)

    def joints(
        self, t_ns: int, names: Sequence[str], q: Sequence[float], v: Sequence[float] = ()
    ) -> Any:
        return self.types["sensor_msgs/msg/JointState"](
            self.header(t_ns, ""),
            list(names),
            np.asarray(q, float),
            np.asarray(v, float),
            np.zeros(0),
        )

    def tf(self, transforms: Sequence[Any]) -> Any:
        return self.types["tf2_msgs/msg/TFMessage"](list(transforms))


@pytest.fixture(params=FORMATS)
def fmt(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def bag(tmp_path: Path, fmt: str) -> Callable[[Sequence[Message]], Path]:
    """Write messages into a fresh bag of the parametrised format."""
    count = iter(range(1000))

    def make(messages: Sequence[Message]) -> Path:
        suffix = ".bag" if fmt == "ros1" else ""
        return write(tmp_path / f"rec{next(count)}{suffix}", fmt, messages)

    return make

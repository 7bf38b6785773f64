"""A simulated ROS1 bag read back with rosbags and message definitions written here (ROS1
Noetic's, tf2_msgs/TFMessage and vicon_bridge's Marker/Markers as that package defines them),
not the simulator's: the tests' independent view of what a recording holds."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VICON_BRIDGE = {
    "vicon_bridge/msg/Marker": "string marker_name\nstring subject_name\nstring segment_name\n"
                               "geometry_msgs/Point translation\nbool occluded\n",
    "vicon_bridge/msg/Markers": "Header header\nuint32 frame_number\n"
                                "vicon_bridge/Marker[] markers\n",
}


class Message(NamedTuple):
    topic: str
    msgtype: str
    recv_ns: int
    msg: Any


@lru_cache(maxsize=1)
def reference_store() -> Any:
    """Built once: read_bag only deserializes with it."""
    store = get_typestore(Stores.ROS1_NOETIC)
    types = get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                               "tf2_msgs/msg/TFMessage")
    for name, text in VICON_BRIDGE.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def read_bag(path: Path, thin: dict[str, int] | None = None) -> list[Message]:
    """Every message of the bag in the order stored (by receive time); of a topic in ``thin``
    only every n-th message deserialized (the others' ``msg`` None): a test's time."""
    store = reference_store()
    every = thin or {}
    seen: dict[str, int] = {}
    out = []
    with Reader(path) as reader:
        for c, t, raw in reader.messages():
            k = seen[c.topic] = seen.get(c.topic, -1) + 1
            keep = k % every.get(c.topic, 1) == 0
            out.append(Message(c.topic, c.msgtype, t,
                               store.deserialize_ros1(raw, c.msgtype) if keep else None))
    return out


def stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


def quat_matrix(q: Any) -> np.ndarray:
    """The rotation of a geometry_msgs Quaternion (x, y, z, w), by the textbook formula."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(rotation: Any, translation: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_matrix(rotation)
    T[:3, 3] = [translation.x, translation.y, translation.z]
    return T

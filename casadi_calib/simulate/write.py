"""Writing simulated recordings: ROS1 ``.bag``, ROS2 sqlite3 or mcap, plus ground-truth JSON.

Messages of all topics are merged by receive time, as a recorder would have written them.
ROS1 bags use the Noetic message definitions, ROS2 bags Humble's (rosbag2 format version 9).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from casadi_calib.errors import InputError
from casadi_calib.outputs.json_data import dumps
from casadi_calib.simulate.sensors import Recorded

Format = Literal["ros1", "sqlite3", "mcap"]
FORMATS: tuple[Format, ...] = ("ros1", "sqlite3", "mcap")


def bag_path(out_dir: Path, name: str, fmt: Format) -> Path:
    """Where a recording named ``name`` goes: ``name.bag`` (ROS1) or a ``name_<fmt>`` bag dir."""
    if fmt not in FORMATS:
        raise InputError(f"unknown bag format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return out_dir / (f"{name}.bag" if fmt == "ros1" else f"{name}_{fmt}")


def write_bag(path: Path, fmt: Format, topics: Sequence[Recorded]) -> Path:
    """Write the topics' messages to a new bag at ``path`` (which must not exist)."""
    if path.exists():
        raise InputError(f"{path} exists already; the simulator does not overwrite recordings")
    recv = np.concatenate([r.recv_ns for r in topics])
    which = np.concatenate([np.full(r.recv_ns.size, k) for k, r in enumerate(topics)])
    row = np.concatenate([np.arange(r.recv_ns.size) for r in topics])
    order = np.argsort(recv, kind="stable")
    if fmt == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as writer1:
            conns1 = [writer1.add_connection(r.topic, r.msgtype, typestore=store) for r in topics]
            for i in order:
                k = which[i]
                writer1.write(conns1[k], int(recv[i]), topics[k].rows[row[i]].tobytes())
        return path
    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as writer2:
        conns2 = [writer2.add_connection(r.topic, r.msgtype, typestore=store) for r in topics]
        for i in order:
            k = which[i]
            writer2.write(conns2[k], int(recv[i]), topics[k].rows[row[i]].tobytes())
    return path


def write_truth(path: Path, truth: dict[str, Any]) -> Path:
    """Ground truth as indented JSON (matrices as nested lists, times in ns, lengths in m)."""
    path.write_text(dumps(truth) + "\n")
    return path

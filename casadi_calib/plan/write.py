"""The plan's files: ``poses.yaml``, ``poses.csv`` and the poses as ``sensor_msgs/JointState``
messages in a ROS1 bag (``poses.bag``) and a ROS2 bag (``poses_ros2/``, sqlite3), one message
a pose one second apart, as capture tools that replay joint states take them.

Everything is written into a temporary folder beside ``DIR`` and moved into place at the end, so
a failure leaves nothing partial: ``DIR`` holds the old plan or the new one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import yaml_text
from casadi_calib.outputs.folders import process_umask
from casadi_calib.plan.arm import Plan, summary_rows

FILES = ("poses.yaml", "poses.csv", "poses.bag", "poses_ros2")
JOINT_STATE = "sensor_msgs/msg/JointState"


def _scale(unit: str) -> tuple[float, str]:
    return (1e3, "mm") if unit == "m" else (float(np.degrees(1.0)), "deg")


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def plan_yaml(plan: Plan, source: str) -> str:
    """``poses.yaml``: joints, poses (rad, m), the predicted 1-sigma per free component (mm,
    deg) after the planned poses, and against the number of poses."""
    std = {}
    for label, unit, s in zip(plan.labels, plan.units, plan.std, strict=True):
        factor, name = _scale(unit)
        std[label] = {"value": factor * float(s), "unit": name}
    curve = [{"poses": int(size),
              **{k: float(v) for k, v in summary_rows(plan.labels, plan.units, std_n).items()}}
             for size, std_n in plan.curve.items()]
    header = (f"# casadi-calib plan of {source}\n"
              "# path_length: rad (m), the largest joint move, summed; home and poses: rad (m),\n"
              "# the poses in the order to visit them; predicted_std: 1-sigma after the poses,\n"
              "# mm (positions), deg (angles); predicted_std_vs_poses: the best set of each\n"
              "# size (larger: plan + more)\n")
    return header + yaml_text({
        "criterion": plan.criterion,
        "candidates": int(plan.candidates),
        "path_length": float(plan.path_length),
        "joints": list(plan.joints),
        "home": _floats(plan.home),
        "poses": [_floats(q) for q in plan.q],
        "predicted_std": std,
        "predicted_std_vs_poses": curve,
    })


def plan_csv(plan: Plan) -> str:
    """``poses.csv``: a header ``pose, <joints>`` and one row per pose (rad, m)."""
    rows = ["pose," + ",".join(plan.joints)]
    rows += [f"{k + 1}," + ",".join(repr(float(v)) for v in q) for k, q in enumerate(plan.q)]
    return "\n".join(rows) + "\n"


def _stamps(n: int) -> list[int]:
    return [(k + 1) * 1_000_000_000 for k in range(n)]


def write_joint_bags(folder: Path, plan: Plan, topic: str) -> None:
    """``poses.bag`` (ROS1 Noetic) and ``poses_ros2`` (ROS2 Humble, sqlite3): one JointState
    per pose at t = 1, 2, ... s."""
    store1 = get_typestore(Stores.ROS1_NOETIC)
    store2 = get_typestore(Stores.ROS2_HUMBLE)
    stamps = _stamps(len(plan.q))
    with Writer1(folder / "poses.bag") as w1:
        conn1 = w1.add_connection(topic, JOINT_STATE, typestore=store1)
        for seq, (t, q) in enumerate(zip(stamps, plan.q, strict=True)):
            msg = _joint_state(store1, t, plan.joints, q, seq)
            w1.write(conn1, t, store1.serialize_ros1(msg, JOINT_STATE))
    with Writer2(folder / "poses_ros2", version=9, storage_plugin=StoragePlugin.SQLITE3) as w2:
        conn2 = w2.add_connection(topic, JOINT_STATE, typestore=store2)
        for t, q in zip(stamps, plan.q, strict=True):
            msg = _joint_state(store2, t, plan.joints, q, None)
            w2.write(conn2, t, store2.serialize_cdr(msg, JOINT_STATE))


def _joint_state(store: object, t: int, names: Sequence[str], q: np.ndarray,
                 seq: int | None) -> object:
    types = store.types  # type: ignore[attr-defined]
    stamp = types["builtin_interfaces/msg/Time"](sec=t // 1_000_000_000,
                                                  nanosec=t % 1_000_000_000)
    header_type = types["std_msgs/msg/Header"]
    header = (header_type(seq=seq, stamp=stamp, frame_id="") if seq is not None
              else header_type(stamp=stamp, frame_id=""))
    empty = np.zeros(0, dtype=np.float64)
    return types[JOINT_STATE](header=header, name=list(names),
                              position=np.asarray(q, dtype=np.float64), velocity=empty,
                              effort=empty)


def write_plan(out: Path, plan: Plan, source: str, topic: str) -> list[Path]:
    """Write the plan's files into ``out`` (created with its missing parents, as ``solve``,
    ``simulate`` and ``export`` create theirs; files of an earlier plan replaced), all or
    none; returns their paths."""
    out = Path(out)
    parent = out.parent
    if out.exists() and not out.is_dir():
        raise InputError(f"cannot write into {out}: it is a file")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # a file where a folder should be, no permission
        raise InputError(f"cannot write {out}: cannot create the folder {parent}: "
                         f"{err.strerror or err}") from err
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    os.chmod(tmp, 0o777 & ~process_umask())  # mkdtemp's 0700 would outlive the rename
    try:
        (tmp / "poses.yaml").write_text(plan_yaml(plan, source), encoding="utf-8")
        (tmp / "poses.csv").write_text(plan_csv(plan), encoding="utf-8")
        write_joint_bags(tmp, plan, topic)
        if not out.exists():
            tmp.rename(out)
            return [out / f for f in FILES]
        for name in FILES:
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            (tmp / name).replace(target)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)
    return [out / f for f in FILES]

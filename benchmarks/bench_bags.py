"""Reading speed and peak memory of casadi_calib's bag reader next to rosbags on a >= 500 MB bag.

Run: ``python benchmarks/bench_bags.py [--minutes 40] [--format ros1|sqlite3|mcap] [--repeats 3]``.

Generates a recording of a calibration session into a temporary directory (never the repo):
two Vicon objects at 200 Hz (TransformStamped), joint states of 11 joints at 125 Hz, a
force-torque sensor at 500 Hz (WrenchStamped) and compressed camera images at 5 Hz that nobody
requests. Then, each in a fresh process so that peak memory is its own, it times:

- ``rosbags raw (all)``: ``reader.messages()`` over every connection, bytes not deserialized;
- ``rosbags raw (requested)``: the same over the four requested topics: the floor;
- ``rosbags deserialize``: ``reader.deserialize`` of every requested message;
- ``casadi_calib``: ``Recording.read`` of the four topics (6 of the 11 joints by name) into
  numpy streams.

Prints a table of messages/s (of the messages each method handles) and peak resident memory
(``VmHWM``) above the process's memory after imports.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REQUESTED = ("/vicon/base/base", "/vicon/tool/tool", "/joint_states", "/ft_sensor/wrench")
JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
ALL_JOINTS = (
    *JOINTS,
    "front_left_wheel",
    "front_right_wheel",
    "rear_left_wheel",
    "rear_right_wheel",
    "gripper_finger_joint",
)
T0 = 1_700_000_000_000_000_000
CHUNK_S = 30.0


def _peak_mb() -> float:
    """Peak resident memory of this process (MB).

    ``VmHWM`` rather than ``ru_maxrss``: Linux carries ``ru_maxrss`` over ``exec`` from the
    process that forked, so a child would report its parent's peak."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def generate(path: Path, fmt: str, minutes: float) -> int:
    """Write the benchmark recording; returns the number of messages."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    from casadi_calib.simulate import encode

    cdr = fmt != "ros1"
    store = get_typestore(Stores.ROS2_HUMBLE if cdr else Stores.ROS1_NOETIC)
    kinds = {
        "/vicon/base/base": "geometry_msgs/msg/TransformStamped",
        "/vicon/tool/tool": "geometry_msgs/msg/TransformStamped",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/ft_sensor/wrench": "geometry_msgs/msg/WrenchStamped",
        "/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    }
    image = store.types["sensor_msgs/msg/CompressedImage"]
    header = store.types["std_msgs/msg/Header"]
    stamp_type = store.types["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(0)
    if cdr:
        plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
        writer: Writer1 | Writer2 = Writer2(path, version=9, storage_plugin=plugin)
    else:
        writer = Writer1(path)
    count = 0
    with writer:
        conns = {t: writer.add_connection(t, k, typestore=store) for t, k in kinds.items()}
        for start in np.arange(0.0, minutes * 60.0, CHUNK_S):
            batches: list[tuple[str, Any, Any]] = []
            for topic, hz in (("/vicon/base/base", 200), ("/vicon/tool/tool", 200)):
                t = start + np.arange(0, CHUNK_S, 1 / hz)
                ns = T0 + (t * 1e9).astype(np.int64)
                q = rng.normal(size=(t.size, 4))
                q /= np.linalg.norm(q, axis=1, keepdims=True)
                name = topic.split("/")[2]
                batches.append(
                    (
                        topic,
                        ns,
                        encode.transform_stamped(
                            ns,
                            rng.normal(size=(t.size, 3)),
                            q,
                            "world",
                            f"vicon/{name}/{name}",
                            cdr,
                        ),
                    )
                )
            t = start + np.arange(0, CHUNK_S, 1 / 125)
            ns = T0 + (t * 1e9).astype(np.int64)
            q = rng.normal(size=(t.size, len(ALL_JOINTS)))
            batches.append(
                (
                    "/joint_states",
                    ns,
                    encode.joint_state(ns, ALL_JOINTS, q, 0.1 * q, 0.01 * q, "", cdr),
                )
            )
            t = start + np.arange(0, CHUNK_S, 1 / 500)
            ns = T0 + (t * 1e9).astype(np.int64)
            f = rng.normal(size=(t.size, 6))
            batches.append(
                (
                    "/ft_sensor/wrench",
                    ns,
                    encode.wrench_stamped(ns, f[:, :3], f[:, 3:], "ft_sensor", cdr),
                )
            )
            t = start + np.arange(0, CHUNK_S, 1 / 5)
            frames = []
            for s in t:
                ns1 = T0 + int(s * 1e9)
                stamp = stamp_type(sec=ns1 // 10**9, nanosec=ns1 % 10**9)
                h = (
                    header(stamp=stamp, frame_id="camera")
                    if cdr
                    else header(seq=0, stamp=stamp, frame_id="camera")
                )
                msg = image(h, "jpeg", rng.integers(0, 255, 10_000, dtype=np.uint8))
                raw = (
                    store.serialize_cdr(msg, kinds["/camera/image_raw/compressed"])
                    if cdr
                    else store.serialize_ros1(msg, kinds["/camera/image_raw/compressed"])
                )
                frames.append(np.frombuffer(bytes(raw), np.uint8))
            ns = T0 + (t * 1e9).astype(np.int64)
            batches.append(("/camera/image_raw/compressed", ns, frames))
            recv = np.concatenate([b[1] for b in batches]) + 1_000_000
            which = np.concatenate([np.full(b[1].size, k) for k, b in enumerate(batches)])
            row = np.concatenate([np.arange(b[1].size) for b in batches])
            for i in np.argsort(recv, kind="stable"):
                topic, _, rows = batches[which[i]]
                writer.write(conns[topic], int(recv[i]), bytes(rows[row[i]]))
            count += recv.size
    return count


def run(method: str, path: Path) -> dict[str, float]:
    """One method in this process: time, messages handled, memory."""
    from rosbags.highlevel import AnyReader

    from casadi_calib.io import JointTopic, PoseTopic, Recording, WrenchTopic

    base = _peak_mb()
    start = time.perf_counter()
    count = 0
    if method == "casadi_calib":
        with Recording(path, progress=False) as rec:
            streams = rec.read(
                {
                    "base": PoseTopic(REQUESTED[0]),
                    "tool": PoseTopic(REQUESTED[1]),
                    "q": JointTopic(REQUESTED[2], JOINTS),
                    "f": WrenchTopic(REQUESTED[3]),
                }
            )
        count = sum(len(s) for s in streams.values())
    else:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if method == "raw_all" or c.topic in REQUESTED]
            if method == "deserialize":
                for c, _, raw in reader.messages(conns):
                    reader.deserialize(raw, c.msgtype)
                    count += 1
            else:
                for _ in reader.messages(conns):
                    count += 1
    elapsed = time.perf_counter() - start
    return {"seconds": elapsed, "messages": count, "base_mb": base, "peak_mb": _peak_mb()}


LABELS = {
    "raw_all": "rosbags raw (all)",
    "raw": "rosbags raw (requested)",
    "deserialize": "rosbags deserialize",
    "casadi_calib": "casadi_calib Recording.read",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=40.0, help="recording length")
    parser.add_argument("--format", choices=("ros1", "sqlite3", "mcap"), default="ros1")
    parser.add_argument("--keep", action="store_true", help="keep the generated bag")
    parser.add_argument("--repeats", type=int, default=3, help="runs per method (best kept)")
    parser.add_argument("--bag-in", type=Path, help="measure this existing bag instead")
    parser.add_argument("--run", choices=tuple(LABELS), help=argparse.SUPPRESS)
    parser.add_argument("--bag", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        print(json.dumps(run(args.run, args.bag)))
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    path = tmp / ("session.bag" if args.format == "ros1" else "session")
    try:
        t = time.perf_counter()
        if args.bag_in:
            path = args.bag_in
            total = 0
        else:
            total = generate(path, args.format, args.minutes)
        size = (
            path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.iterdir())
        )
        if args.bag_in:
            print(f"measuring {path}: {size / 1e6:.0f} MB")
        else:
            print(
                f"generated {path} ({args.format}): {size / 1e6:.0f} MB, {total} messages, "
                f"{args.minutes:g} min of recording, in {time.perf_counter() - t:.0f} s"
            )
        for f in [path] if path.is_file() else list(path.iterdir()):
            with f.open("rb") as handle:  # warm the page cache: no method reads a cold disk
                while handle.read(1 << 24):
                    pass
        best: dict[str, dict[str, float]] = {}
        for _ in range(args.repeats):  # rounds interleave the methods: load changes hit all
            for method in LABELS:
                out = subprocess.run(
                    [sys.executable, __file__, "--run", method, "--bag", str(path)],
                    check=True,
                    capture_output=True,
                    text=True,
                ).stdout
                r = json.loads(out)
                if method not in best or r["seconds"] < best[method]["seconds"]:
                    best[method] = r
        print(f"best of {args.repeats} runs each, in fresh processes")
        print(f"{'method':<30} {'messages':>10} {'seconds':>8} {'msg/s':>10} {'peak MB':>8}")
        for method, label in LABELS.items():
            r = best[method]
            print(
                f"{label:<30} {r['messages']:>10.0f} {r['seconds']:>8.2f} "
                f"{r['messages'] / r['seconds']:>10.0f} {r['peak_mb'] - r['base_mb']:>8.0f}"
            )
    finally:
        if args.keep:
            print(f"kept {path}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

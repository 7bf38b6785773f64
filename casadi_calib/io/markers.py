"""Point measurements: one tracked position per message, for ``[options] measurement = "point"``.

Two message types carry them:

- ``geometry_msgs/PointStamped``: ``point`` in metres, in the frame ``header.frame_id``;
- ``vicon_bridge/msg/Markers`` (vicon_bridge's ``/vicon/markers``): ``markers[]``, each with
  ``marker_name``, ``subject_name``, ``segment_name``, ``translation`` in MILLIMETRES and
  ``occluded``. The marker is the one named ``marker`` (``marker_name``, or
  ``subject_name/marker_name``), or, without a name, the only unlabelled (empty
  ``marker_name``), unoccluded marker of the message. A message where the marker is occluded
  or missing is skipped; one with several unlabelled markers and no name is an error.

ROS1 bags carry each topic's message definition in its connection header: rosbags registers
``vicon_bridge/msg/Markers`` from it, so no ROS installation is needed. The positions are
returned as a :class:`~casadi_calib.io.streams.PoseStream` with identity rotations, so static
windows, sampling and averaging treat them as poses that never turn.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from casadi_calib.errors import DataError
from casadi_calib.io.bags import Recording
from casadi_calib.io.streams import PoseStream, where

POINT_TYPES = ("geometry_msgs/msg/PointStamped", "vicon_bridge/msg/Markers")
MM = 1e-3


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _marker(msg: Any, name: str | None, at: str) -> tuple[float, float, float] | None:
    """The position (m) of the chosen marker of one Markers message, None when not seen."""
    if name is not None:
        for m in msg.markers:
            full = f"{m.subject_name}/{m.marker_name}"
            if name in (m.marker_name, full):
                if m.occluded:
                    return None
                p = m.translation
                return MM * p.x, MM * p.y, MM * p.z
        return None
    free = [m for m in msg.markers if not m.marker_name and not m.occluded]
    if len(free) > 1:
        raise DataError(f"{at}: {len(free)} unlabelled, unoccluded markers; name the tool's "
                        'with [data] tool_marker = "name"')
    if not free:
        return None
    p = free[0].translation
    return MM * p.x, MM * p.y, MM * p.z


def read_points(
    rec: Recording, topic: str, marker: str | None = None, *, stamp: str = "header",
    stamps: str = "strict", notes: list[str] | None = None,
) -> PoseStream:
    """The positions on ``topic`` (PointStamped, m; Markers, mm -> m) as a stream of poses with
    identity rotations; see the module docstring for which marker is read."""
    conns = [c for c in rec.reader.connections if c.topic == topic]
    if not conns:
        listing = ", ".join(f"{n} ({k})" for n, k in sorted(rec.topics.items()))
        raise DataError(f"{rec.source}: no topic {topic}; the recording has: {listing}")
    kind = conns[0].msgtype
    if kind not in POINT_TYPES:
        raise DataError(f"{rec.source}: topic {topic} has type {kind}; expected "
                        f"{' or '.join(POINT_TYPES)} for a point measurement")
    t: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    frame = ""
    try:
        messages = list(rec.reader.messages(connections=conns))
    except Exception as err:  # rosbags raises plain errors on damaged files
        raise DataError(f"{rec.source}: cannot read topic {topic}: {err}") from err
    for index, (conn, t_recv, raw) in enumerate(messages):
        try:
            msg: Any = rec.reader.deserialize(raw, conn.msgtype)
        except Exception as err:  # rosbags' serde errors: corrupt bytes
            raise DataError(f"{where(rec.source, topic, index)}: corrupt {kind} message: "
                            f"{err}") from err
        t_ns = _stamp(msg) if stamp == "header" else int(t_recv)
        if kind == "geometry_msgs/msg/PointStamped":
            p = (msg.point.x, msg.point.y, msg.point.z)
        else:
            found = _marker(msg, marker, where(rec.source, topic, index, t_ns))
            if found is None:
                continue
            p = found
        frame = frame or msg.header.frame_id
        t.append(t_ns)
        xyz.append(p)
    if not t:
        what = f"marker {marker!r}" if marker else "an unlabelled, unoccluded marker"
        raise DataError(f"{rec.source}: topic {topic}: no message with {what}")
    quat = np.zeros((len(t), 4))
    quat[:, 3] = 1.0
    stream = PoseStream(np.asarray(t, np.int64), np.asarray(xyz, float), quat, frame,
                        marker or "marker", topic, rec.source)
    if stamps == "repair":
        stream, note = stream.repaired()
        if note and notes is not None:
            notes.append(note)
    return stream.validated()

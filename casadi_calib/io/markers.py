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

Several markers on the tool (``[data] tool_markers``): :func:`read_marker_set` reads each named
marker of one Markers topic as its own stream. vicon_bridge lists every marker of a tracked
subject in every message, an occluded one flagged ``occluded``: such a message is skipped for
that marker (counted in a note); a named marker that a message does not list at all, or that
no message lists, is an error naming the topic, the marker and the message.
"""

from __future__ import annotations

from collections.abc import Iterator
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


def _messages(rec: Recording, topic: str) -> tuple[list[Any], str]:
    """The topic's connections' raw messages and its message type, checked."""
    conns = [c for c in rec.reader.connections if c.topic == topic]
    if not conns:
        listing = ", ".join(f"{n} ({k})" for n, k in sorted(rec.topics.items()))
        raise DataError(f"{rec.source}: no topic {topic}; the recording has: {listing}")
    kind = conns[0].msgtype
    if kind not in POINT_TYPES:
        raise DataError(f"{rec.source}: topic {topic} has type {kind}; expected "
                        f"{' or '.join(POINT_TYPES)} for a point measurement")
    try:
        return list(rec.reader.messages(connections=conns)), kind
    except Exception as err:  # rosbags raises plain errors on damaged files
        raise DataError(f"{rec.source}: cannot read topic {topic}: {err}") from err


def _decoded(rec: Recording, topic: str, messages: list[Any], kind: str,
             stamp: str) -> Iterator[tuple[int, Any, int]]:
    """Each message of ``topic`` decoded: its index, the message and its stamp (ns; the
    header's, or the bag's receive time with ``stamp = "receive"``); a corrupt one is an error
    naming the topic and index."""
    for index, (conn, t_recv, raw) in enumerate(messages):
        try:
            msg: Any = rec.reader.deserialize(raw, conn.msgtype)
        except Exception as err:  # rosbags' serde errors: corrupt bytes
            raise DataError(f"{where(rec.source, topic, index)}: corrupt {kind} message: "
                            f"{err}") from err
        yield index, msg, _stamp(msg) if stamp == "header" else int(t_recv)


def _stream(rec: Recording, topic: str, t: list[int], xyz: list[Any], frame: str, name: str,
            stamps: str, notes: list[str] | None) -> PoseStream:
    quat = np.zeros((len(t), 4))
    quat[:, 3] = 1.0
    stream = PoseStream(np.asarray(t, np.int64), np.asarray(xyz, float).reshape(-1, 3), quat,
                        frame, name, topic, rec.source)
    if stamps == "repair":
        stream, note = stream.repaired()
        if note and notes is not None:
            notes.append(note)
    return stream.validated()


def read_marker_set(
    rec: Recording, topic: str, names: list[str] | tuple[str, ...], *, stamp: str = "header",
    stamps: str = "strict", notes: list[str] | None = None,
) -> list[PoseStream]:
    """The positions (m) of each named marker (``marker_name`` or ``subject/marker``) of the
    ``vicon_bridge/msg/Markers`` messages on ``topic``, one stream per name in ``names``'
    order; ``notes`` gets how many messages each marker was occluded in. Errors (module
    docstring): a name no message lists, or that one message does not list."""
    messages, kind = _messages(rec, topic)
    if kind != "vicon_bridge/msg/Markers":
        raise DataError(f"{rec.source}: topic {topic} has type {kind}: data.tool_markers "
                        "names markers of a vicon_bridge/msg/Markers topic (several "
                        "PointStamped topics: data.tool_topics = [...])")
    t: list[list[int]] = [[] for _ in names]
    xyz: list[list[tuple[float, float, float]]] = [[] for _ in names]
    occluded = [0] * len(names)
    listed: set[str] = set()  # subject/marker, for the messages
    labels: set[str] = set()  # every name a marker answers to: marker_name, subject/marker
    missing: tuple[int, int, str, list[str]] | None = None
    frame = ""
    for index, msg, t_ns in _decoded(rec, topic, messages, kind, stamp):
        frame = frame or msg.header.frame_id
        here: dict[str, Any] = {}
        for m in msg.markers:
            for label in (m.marker_name, f"{m.subject_name}/{m.marker_name}"):
                if m.marker_name:
                    here.setdefault(label, m)
        listed.update(f"{m.subject_name}/{m.marker_name}" for m in msg.markers
                      if m.marker_name)
        labels.update(here)
        for k, name in enumerate(names):
            m = here.get(name)
            if m is None:
                if missing is None:
                    missing = (index, t_ns, name, sorted(
                        f"{m.subject_name}/{m.marker_name}" for m in msg.markers
                        if m.marker_name))
                continue
            if m.occluded:
                occluded[k] += 1
                continue
            p = m.translation
            t[k].append(t_ns)
            xyz[k].append((MM * p.x, MM * p.y, MM * p.z))
    seen = ", ".join(sorted(listed)) or "no labelled marker"
    for k, name in enumerate(names):
        if name not in labels:
            raise DataError(f"{rec.source}: topic {topic}: no message lists marker {name!r} "
                            f"(data.tool_markers); the topic's markers: {seen}")
        if not t[k]:
            raise DataError(f"{rec.source}: topic {topic}: marker {name!r} is occluded in "
                            "every message: leave it out of data.tool_markers")
    if missing is not None:
        index, t_ns, name, there = missing
        raise DataError(f"{where(rec.source, topic, index, t_ns)}: marker {name!r} of "
                        f"data.tool_markers is not listed (the message lists: "
                        f"{', '.join(there) or 'no labelled marker'}); vicon_bridge lists "
                        "every marker of a tracked subject, occluded ones flagged: record the "
                        "subject throughout, or leave the marker out")
    for k, name in enumerate(names):
        if occluded[k] and notes is not None:
            notes.append(f"{rec.source}: topic {topic}: marker {name!r} occluded in "
                         f"{occluded[k]} of {len(messages)} messages (skipped)")
    return [_stream(rec, topic, t[k], xyz[k], frame, name, stamps, notes)
            for k, name in enumerate(names)]


def read_points(
    rec: Recording, topic: str, marker: str | None = None, *, stamp: str = "header",
    stamps: str = "strict", notes: list[str] | None = None,
) -> PoseStream:
    """The positions on ``topic`` (PointStamped, m; Markers, mm -> m) as a stream of poses with
    identity rotations; see the module docstring for which marker is read."""
    messages, kind = _messages(rec, topic)
    t: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    frame = ""
    for index, msg, t_ns in _decoded(rec, topic, messages, kind, stamp):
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
    return _stream(rec, topic, t, xyz, frame, marker or "marker", stamps, notes)

"""Per-topic collectors: buffer raw messages in bounded batches, decode, append to arrays.

A collector never holds more than one batch of raw bytes (``BATCH_BYTES``) besides its decoded
output, so memory is bounded by the size of the requested streams, not of the bag. Batches are
decoded by :mod:`casadi_calib.io.decode`; rows it cannot vouch for go through rosbags'
deserializer one by one, which is also where corrupt bytes are reported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from casadi_calib.errors import DataError
from casadi_calib.io.decode import (
    Batch,
    JointTemplate,
    decode_fixed,
    decode_template,
    joint_template,
    match_template,
)
from casadi_calib.io.streams import (
    FloatArray,
    IntArray,
    JointStream,
    PoseStream,
    WrenchStream,
    where,
)

BATCH_MESSAGES = 1 << 14
BATCH_BYTES = 4 << 20
MAX_TEMPLATES = 8
"""JointState layouts remembered per topic; beyond that, messages are deserialized singly."""

Raw = bytes | memoryview
Deserialize = Callable[[Raw, str, int, int], Any]
"""``(raw, msgtype, index in topic, receive time) -> message``; raises DataError when corrupt."""


_Stream = TypeVar("_Stream", PoseStream, JointStream, WrenchStream)


def _checked(stream: _Stream, notes: list[str] | None) -> _Stream:
    """``stream.validated()``, after dropping out-of-order stamps when ``notes`` is given."""
    if notes is not None:
        stream, note = stream.repaired()
        if note:
            notes.append(note)
    return stream.validated()


class Columns:
    """Growable arrays with a common row count, preallocated to the expected message count."""

    def __init__(self, capacity: int, widths: dict[str, tuple[type, int]]) -> None:
        self.size = 0
        self.arrays: dict[str, NDArray[Any]] = {
            name: np.empty((max(capacity, 1), width) if width else (max(capacity, 1),), dtype)
            for name, (dtype, width) in widths.items()
        }

    def extend(self, **arrays: NDArray[Any]) -> None:
        n = next(iter(arrays.values())).shape[0]
        capacity = next(iter(self.arrays.values())).shape[0]
        if self.size + n > capacity:
            grow = max(2 * capacity, self.size + n)
            for name, old in self.arrays.items():
                new = np.empty((grow, *old.shape[1:]), old.dtype)
                new[: self.size] = old[: self.size]
                self.arrays[name] = new
        for name, values in arrays.items():
            self.arrays[name][self.size : self.size + n] = values
        self.size += n

    def result(self) -> dict[str, NDArray[Any]]:
        """The filled rows; copied when they use less than half the allocation (a read
        bounded by time fills a fraction of what the topic's message count reserved)."""
        capacity = next(iter(self.arrays.values())).shape[0]
        if 2 * self.size < capacity:
            return {name: a[: self.size].copy() for name, a in self.arrays.items()}
        return {name: a[: self.size] for name, a in self.arrays.items()}


class Collector:
    """Buffers one topic's raw messages and decodes them a batch at a time.

    The reading loop appends ``(raw, receive time)`` to ``pending`` itself and calls
    :meth:`flush` when ``len(pending) == batch``: one list append per message is all the Python
    work a message costs before the batch is decoded with numpy. A reader that has the
    messages laid out already (:mod:`.ros1`: a chunk's bytes) hands over a batch of ``batch``
    messages to :meth:`feed` instead."""

    def __init__(self, topic: str, msgtype: str, cdr: bool, deserialize: Deserialize) -> None:
        self.topic, self.msgtype, self.cdr = topic, msgtype, cdr
        self.deserialize = deserialize
        self.pending: list[tuple[Raw, int]] = []
        self.batch = 4096
        self.flushed = 0

    def flush(self) -> None:
        if self.pending:
            raws = [raw for raw, _ in self.pending]
            recv = np.fromiter((t for _, t in self.pending), np.int64, len(self.pending))
            self.feed(Batch.from_raw(raws), recv)
        self.pending.clear()  # the same list: the reading loop holds on to it

    def feed(self, batch: Batch, recv: IntArray) -> None:
        """Decode a batch of this topic's next messages (receive times ``recv``)."""
        self.decode(batch, recv)
        self.flushed += len(batch)
        # Later batches hold about BATCH_BYTES of raw data, at most BATCH_MESSAGES messages.
        mean_size = max(float(batch.sizes.mean()), 1.0)
        self.batch = int(min(BATCH_MESSAGES, max(1024, BATCH_BYTES // mean_size)))

    def decode(self, batch: Batch, recv: IntArray) -> None:
        raise NotImplementedError


def fixed_fields(msgtype: str, msg: Any) -> tuple[int, list[float], str, str]:
    """Stamp (ns), doubles, frame id and child frame id of a deserialized fixed-layout message."""
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    child = str(getattr(msg, "child_frame_id", ""))
    if msgtype == "geometry_msgs/msg/WrenchStamped":
        f, m = msg.wrench.force, msg.wrench.torque
        return stamp, [f.x, f.y, f.z, m.x, m.y, m.z], msg.header.frame_id, child
    if msgtype == "geometry_msgs/msg/TransformStamped":
        p, q = msg.transform.translation, msg.transform.rotation
    else:
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        p, q = pose.position, pose.orientation
    return stamp, [p.x, p.y, p.z, q.x, q.y, q.z, q.w], msg.header.frame_id, child


class FixedCollector(Collector):
    """Header stamp and float64 block of TransformStamped, PoseStamped, WrenchStamped, Odometry."""

    def __init__(
        self, topic: str, msgtype: str, cdr: bool, deserialize: Deserialize, capacity: int
    ) -> None:
        super().__init__(topic, msgtype, cdr, deserialize)
        width = 6 if msgtype == "geometry_msgs/msg/WrenchStamped" else 7
        self.columns = Columns(
            capacity, {"stamp": (np.int64, 0), "recv": (np.int64, 0), "values": (float, width)}
        )
        self.frame_id: str | None = None
        self.child_frame_id = ""

    def decode(self, batch: Batch, recv: IntArray) -> None:
        decoded = decode_fixed(batch, self.msgtype, self.cdr)
        stamp, values = decoded.stamp_ns, decoded.values
        if self.frame_id is None and decoded.ok[0]:
            self.frame_id, self.child_frame_id = decoded.frame_id, decoded.child_frame_id
        for i in np.flatnonzero(~decoded.ok):
            msg = self.deserialize(batch.raw(int(i)), self.msgtype, self.flushed + i,
                                  int(recv[i]))
            stamp[i], values[i], frame, child = fixed_fields(self.msgtype, msg)
            if self.frame_id is None and i == 0:
                self.frame_id, self.child_frame_id = frame, child
        self.columns.extend(stamp=stamp, recv=recv, values=values)

    def stream(
        self, header: bool, source: str, wrench: bool, notes: list[str] | None = None
    ) -> PoseStream | WrenchStream:
        """The collected messages as a validated stream (header stamps or receive times);
        with ``notes`` (``stamps = "repair"``) out-of-order stamps are dropped and noted."""
        cols = self.columns.result()
        if cols["stamp"].size == 0:
            raise DataError(f"{source}: topic {self.topic} has no messages")
        t = cols["stamp"] if header else cols["recv"]
        values, frame = cols["values"], self.frame_id or ""
        if wrench:
            return _checked(
                WrenchStream(t, values[:, :3], values[:, 3:], frame, self.topic, source), notes
            )
        child = self.child_frame_id
        return _checked(
            PoseStream(t, values[:, :3], values[:, 3:], frame, child, self.topic, source), notes
        )


class JointCollector(Collector):
    """JointState positions (and velocities) mapped by name to the requested order."""

    def __init__(
        self,
        topic: str,
        cdr: bool,
        deserialize: Deserialize,
        capacity: int,
        names: tuple[str, ...] | None,
        source: str,
    ) -> None:
        super().__init__(topic, "sensor_msgs/msg/JointState", cdr, deserialize)
        self.names = names
        self.source = source
        self.templates: list[tuple[JointTemplate, NDArray[np.int64]]] = []
        self.has_velocity = True
        self.columns: Columns | None = None
        self.capacity = capacity

    def columns_for(self, present: tuple[str, ...], index: int, t_ns: int) -> NDArray[np.int64]:
        """Indices of the requested joints among a message's names, or a DataError."""
        if len(set(present)) != len(present):
            twice = sorted({name for name in present if present.count(name) > 1})
            raise DataError(
                f"{where(self.source, self.topic, index, t_ns)}: the message names joints more "
                f"than once: {', '.join(twice)}"
            )
        if self.names is None:
            self.names = present
        lookup = {name: i for i, name in reversed(list(enumerate(present)))}
        missing = [name for name in self.names if name not in lookup]
        if missing:
            raise DataError(
                f"{where(self.source, self.topic, index, t_ns)}: joints missing from the "
                f"message: {', '.join(missing)} (it has: {', '.join(present) or 'no joints'})"
            )
        return np.array([lookup[name] for name in self.names], dtype=np.int64)

    def decode(self, batch: Batch, recv: IntArray) -> None:
        n = len(batch)
        stamp = np.zeros(n, dtype=np.int64)
        parts: list[tuple[NDArray[np.int64], FloatArray, FloatArray | None]] = []

        def take(
            rows: NDArray[np.int64], template: JointTemplate, cols: NDArray[np.int64]
        ) -> NDArray[np.int64]:
            hit = match_template(batch, rows, template)
            if hit.any():
                t, pos, vel = decode_template(batch, rows[hit], template, self.cdr)
                stamp[rows[hit]] = t
                parts.append((rows[hit], pos[:, cols], None if vel is None else vel[:, cols]))
            return rows[~hit]

        remaining = np.arange(n, dtype=np.int64)
        for template, cols in self.templates:
            remaining = take(remaining, template, cols)
        while remaining.size:
            first = int(remaining[0])
            new = None
            if len(self.templates) < MAX_TEMPLATES:
                new = joint_template(batch.raw(first), self.cdr)
            if new is not None:
                t0 = decode_template(batch, remaining[:1], new, self.cdr)[0]
                cols = self.columns_for(new.names, self.flushed + first, int(t0[0]))
                self.templates.append((new, cols))
                remaining = take(remaining, new, cols)
            if remaining.size and int(remaining[0]) == first:
                stamp[first], pos1, vel1 = self.deserialize_one(batch, first, int(recv[first]))
                parts.append((remaining[:1], pos1[None], None if vel1 is None else vel1[None]))
                remaining = remaining[1:]
        width = len(self.names or ())
        position = np.empty((n, width))
        velocity = np.empty((n, width))
        for rows, pos, vel in parts:
            position[rows] = pos
            if vel is None:
                self.has_velocity = False
            else:
                velocity[rows] = vel
        if self.columns is None:
            self.columns = Columns(
                self.capacity,
                {
                    "stamp": (np.int64, 0),
                    "recv": (np.int64, 0),
                    "position": (float, width),
                    "velocity": (float, width),
                },
            )
        self.columns.extend(stamp=stamp, recv=recv, position=position, velocity=velocity)

    def stream(
        self, header: bool, source: str, wrench: bool = False, notes: list[str] | None = None
    ) -> JointStream:
        """The collected messages as a validated stream (header stamps or receive times)."""
        if self.columns is None:
            raise DataError(f"{source}: topic {self.topic} has no messages")
        cols = self.columns.result()
        t = cols["stamp"] if header else cols["recv"]
        velocity = cols["velocity"] if self.has_velocity else None
        names = tuple(self.names or ())
        return _checked(JointStream(t, names, cols["position"], velocity, self.topic, source),
                        notes)

    def deserialize_one(self, batch: Batch, row: int,
                        t_recv: int) -> tuple[int, FloatArray, FloatArray | None]:
        index = self.flushed + row
        msg = self.deserialize(batch.raw(row), self.msgtype, index, t_recv)
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        present = tuple(str(name) for name in msg.name)
        position = np.asarray(msg.position, dtype=float)
        if position.shape[0] != len(present):
            raise DataError(
                f"{where(self.source, self.topic, index, stamp)}: {len(present)} joint names "
                f"but {position.shape[0]} positions"
            )
        cols = self.columns_for(present, index, stamp)
        velocity = np.asarray(msg.velocity, dtype=float)
        return stamp, position[cols], velocity[cols] if velocity.shape[0] == len(present) else None


@dataclass
class EdgeSeries:
    """One edge ``T_pc`` of the TF tree: parent {p}, child {c}; rows as recorded."""

    static: bool
    stamp: list[int] = field(default_factory=list)
    recv: list[int] = field(default_factory=list)
    values: list[list[float]] = field(default_factory=list)


class TfCollector(Collector):
    """tf2_msgs/TFMessage: every transform appended to its edge's series (deserialized)."""

    def __init__(
        self,
        topic: str,
        cdr: bool,
        deserialize: Deserialize,
        static: bool,
        edges: dict[tuple[str, str], EdgeSeries],
    ) -> None:
        super().__init__(topic, "tf2_msgs/msg/TFMessage", cdr, deserialize)
        self.static = static
        self.edges = edges

    def decode(self, batch: Batch, recv: IntArray) -> None:
        kind = "geometry_msgs/msg/TransformStamped"
        for i in range(len(batch)):
            msg = self.deserialize(batch.raw(i), self.msgtype, self.flushed + i, int(recv[i]))
            for transform in msg.transforms:
                stamp, values, parent, child = fixed_fields(kind, transform)
                key = (parent.lstrip("/"), child.lstrip("/"))
                series = self.edges.setdefault(key, EdgeSeries(static=self.static))
                series.stamp.append(stamp)
                series.recv.append(int(recv[i]))
                series.values.append(values)

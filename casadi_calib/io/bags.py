"""Reading recordings: ROS1 ``.bag`` files, ROS2 sqlite3 and mcap bags, through rosbags.

One or several files make one recording (several ROS1 bags split by ``rosbag record --split``, or
ROS2 bag directories / ``.db3`` / ``.mcap`` files); messages are merged by receive time. Only the
requested topics are read, in one pass, a bounded batch at a time (:mod:`.collect`). Times are
int64 nanoseconds: the header stamp by default (when the sensor saw the world), or the bag's
receive time (``stamp="receive"``).

ROS1 files are opened by :class:`~casadi_calib.io.ros1_reader.Ros1Reader` (what rosbags'
``AnyReader`` does for them, without importing ``rosbags.highlevel`` and so ``rosbags.rosbag2``:
this module's import 25 ms instead of 46), each file's index read with numpy
(:class:`~casadi_calib.io.ros1.IndexedReader`: 1 ms instead of rosbags' 43 ms for a 263 s arm
recording); ROS2 bags by ``AnyReader``, imported when one is opened.

Every problem with the input raises :class:`~casadi_calib.errors.DataError` with a one-line
message naming the file, the topic and, where it applies, the message. Whatever the readers raise
on a damaged file (rosbags' own errors, but also ``struct.error``, ``OverflowError``,
``MemoryError``, ...) is translated here with ``raise ... from err``.

    with Recording(["calib.bag"]) as rec:
        streams = rec.read({"tool": PoseTopic("/vicon/tool/tool"),
                            "q": JointTopic("/joint_states", names=arm_joints)})
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from difflib import get_close_matches
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Connection

from casadi_calib.errors import CalibError, DataError, InputError
from casadi_calib.io import ros1
from casadi_calib.io.collect import (
    Collector,
    EdgeSeries,
    FixedCollector,
    JointCollector,
    Raw,
    TfCollector,
)
from casadi_calib.io.decode import Batch
from casadi_calib.io.paths import unreadable
from casadi_calib.io.progress import Progress
from casadi_calib.io.requests import (
    POSE_TYPES,
    JointTopic,
    PoseTopic,
    Request,
    TfLookup,
    WrenchTopic,
    request_key,
)
from casadi_calib.io.ros1_reader import Ros1Reader
from casadi_calib.io.streams import (
    JointStream,
    PoseStream,
    Stream,
    WrenchStream,
    format_stamp,
    where,
)
from casadi_calib.io.tf import lookup

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

StampSource = Literal["header", "receive"]
Part = tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]
"""Messages of one topic in a buffer: the buffer, their starts, sizes and receive times."""
_S = TypeVar("_S", PoseStream, JointStream, WrenchStream)
PathLike = str | Path

def _part(run: ros1.Run, rows: NDArray[np.int64]) -> Part:
    """The messages ``rows`` of a ROS1 chunk's run: in the chunk's bytes when they are a
    quarter of them or more, else copied out, so that a batch waiting for a sparse topic's
    messages never keeps whole chunks alive (a collector's batch holds about BATCH_BYTES of
    its topic: at most four times that of chunks)."""
    start, size = run.start[rows], run.size[rows]
    total = int(size.sum())
    if 4 * total >= run.buf.size:
        return run.buf, start, size, run.time[rows]
    offset = np.zeros(rows.size, dtype=np.int64)
    np.cumsum(size[:-1], out=offset[1:])
    index = np.repeat(start - offset, size) + np.arange(total)
    return run.buf[index], offset, size, run.time[rows]


def _unreadable(err: BaseException) -> str:
    """A reader's exception in one line, with its type (a damaged file gives rosbags' own
    errors, but also ``struct.error``, ``OverflowError``, ``MemoryError``, ``KeyError``, ...)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _ros2_reader(paths: Sequence[Path]) -> AnyReader:
    """rosbags' ``AnyReader`` of ROS2 bags, imported here: ``rosbags.highlevel`` imports
    ``rosbags.rosbag2`` (sqlite3, ruamel.yaml, mcap), which a ROS1 recording never needs."""
    from rosbags.highlevel import AnyReader  # ROS2 only: see above

    return AnyReader(paths)


def _as_paths(paths: PathLike | Sequence[PathLike]) -> list[Path]:
    if isinstance(paths, (str, Path)):
        return [Path(paths)]
    return [Path(p) for p in paths]


class Recording:
    """One recording made of one or several bag files; use as a context manager."""

    def __init__(
        self, paths: PathLike | Sequence[PathLike], *, progress: bool | None = None
    ) -> None:
        self.paths = _as_paths(paths)
        self.source = ", ".join(str(p) for p in self.paths) or "(no files)"
        self.progress = progress
        self._reader: Ros1Reader | AnyReader | None = None
        self.notes: list[str] = []
        """What ``read(..., stamps="repair")`` dropped, one line per topic or TF edge."""
        if not self.paths:
            raise DataError("no bag files given")
        for path in self.paths:
            reason = unreadable(path)
            if reason == "no such file":
                raise DataError(f"{path}: no such file or directory")
            if reason is not None:  # a FIFO would block the reader for ever
                raise DataError(f"{path}: cannot read the recording: "
                                f"{'it ' if reason.startswith('is ') else ''}{reason}")
        ros1 = [p.suffix == ".bag" for p in self.paths]
        if any(ros1) and not all(ros1):
            raise DataError(
                f"{self.source}: a recording is either ROS1 .bag files or ROS2 bags, not both"
            )

    def __enter__(self) -> Recording:
        self.open()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def open(self) -> None:
        """Open the files and read their indexes; a corrupt or truncated file raises here."""
        try:
            is_ros1 = self.paths[0].suffix == ".bag"  # all are, or none (__init__)
            reader = (Ros1Reader(self.paths, ros1.IndexedReader) if is_ros1
                      else _ros2_reader(self.paths))
            reader.open()
        except CalibError:
            raise
        except Exception as err:  # whatever a damaged file makes the reader raise
            raise DataError(
                f"{self.source}: cannot read the recording (corrupt, truncated or not a bag?): "
                f"{_unreadable(err)}"
            ) from err
        self._reader = reader

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            try:
                reader.close()
            except Exception as err:  # whatever a damaged file makes the reader raise
                raise DataError(
                    f"{self.source}: error closing the recording: {_unreadable(err)}"
                ) from err

    @property
    def reader(self) -> Ros1Reader | AnyReader:
        """The open recording's reader: :class:`Ros1Reader` for ROS1 files, ``AnyReader``
        for ROS2 bags."""
        if self._reader is None:
            raise DataError(f"{self.source}: the recording is not open (use 'with Recording')")
        return self._reader

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type (ROS2 spelling, e.g. ``geometry_msgs/msg/PoseStamped``)."""
        return {name: info.msgtype or "(mixed types)" for name, info in self.reader.topics.items()}

    @property
    def is_ros2(self) -> bool:
        return bool(self.reader.is2)

    def _connections(
        self, topic: str, allowed: Sequence[str], optional: bool = False
    ) -> list[Connection]:
        connections = [c for c in self.reader.connections if c.topic == topic]
        if not connections:
            if optional:
                return []
            topics = self.topics
            if not topics:
                raise DataError(f"{self.source}: the recording is empty (no topics, no messages)")
            listing = ", ".join(f"{name} ({kind})" for name, kind in sorted(topics.items()))
            close = get_close_matches(topic, list(topics), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise DataError(f"{self.source}: no topic {topic}{hint}; the recording has: {listing}")
        kinds = sorted({c.msgtype for c in connections})
        if len(kinds) > 1:
            raise DataError(
                f"{self.source}: topic {topic} carries several types: {', '.join(kinds)}"
            )
        for connection in connections:
            if connection.msgtype not in allowed:
                raise DataError(
                    f"{self.source}: topic {topic} has type {connection.msgtype}; expected "
                    f"{' or '.join(allowed)}"
                )
        return connections

    def _deserialize(self, topic: str) -> Any:
        reader = self.reader

        def deserialize(raw: Raw, msgtype: str, index: int, t_ns: int) -> Any:
            try:
                return reader.deserialize(bytes(raw), msgtype)
            except Exception as err:  # whatever damaged bytes make the deserializer raise
                raise DataError(
                    f"{where(self.source, topic, index)} (received {format_stamp(t_ns)}): "
                    f"corrupt {msgtype} message: {_unreadable(err)}"
                ) from err

        return deserialize

    def read(
        self,
        requests: Mapping[str, Request],
        *,
        stamp: StampSource = "header",
        start_ns: int | None = None,
        stop_ns: int | None = None,
        stamps: Literal["strict", "repair"] = "strict",
    ) -> dict[str, Stream]:
        """Read all requested streams in one pass over the files.

        ``requests`` maps a name of the caller's choice to what to read; the result maps the
        same names to :class:`PoseStream`, :class:`JointStream` or :class:`WrenchStream`.
        ``start_ns``/``stop_ns`` bound the receive time (bag time) of the messages read.
        ``stamps="repair"`` drops messages whose stamp does not increase instead of refusing
        the topic, and says so in :attr:`notes` (one line per topic)."""
        if stamp not in ("header", "receive"):
            raise InputError(f"stamp must be 'header' or 'receive', not {stamp!r}")
        by_topic, tf_edges, connections = self._collectors(requests)
        planned = None
        if len(self.reader.readers) == 1:
            planned = ros1.plan(self.reader.readers[0], connections, start_ns, stop_ns)
        if planned is not None:
            try:
                self._pump_runs(planned, connections, by_topic)
            except ros1.Unusual:  # read again, from the start, by rosbags (which names it)
                by_topic, tf_edges, connections = self._collectors(requests)
                planned = None
        if planned is None:
            self._pump(connections, by_topic, self._messages(connections, start_ns, stop_ns))
        notes = self.notes if stamps == "repair" else None
        return {
            name: self._finish(request, by_topic, tf_edges, stamp, notes)
            for name, request in requests.items()
        }

    def _collectors(self, requests: Mapping[str, Request]) -> tuple[
            dict[str, Collector], dict[str, dict[tuple[str, str], EdgeSeries]], list[Connection]]:
        """Per topic requested its collector (empty), the TF edges its TF collectors fill,
        and the connections to read."""
        cdr = self.is_ros2
        by_topic: dict[str, Collector] = {}
        asked: dict[str, tuple[object, ...]] = {}
        tf_edges: dict[str, dict[tuple[str, str], EdgeSeries]] = {}
        connections: list[Connection] = []
        for request in requests.values():
            topics = request.topics if isinstance(request, TfLookup) else (request.topic,)
            for topic in topics:
                key = request_key(request)
                if asked.setdefault(topic, key) != key:
                    raise InputError(
                        f"{self.source}: topic {topic} requested twice in different ways "
                        f"({asked[topic]} and {key}); request it once and select afterwards"
                    )
            if isinstance(request, TfLookup):
                found = []
                for topic in request.topics:
                    conns = self._connections(topic, ("tf2_msgs/msg/TFMessage",), optional=True)
                    if conns and topic not in by_topic:
                        edges = tf_edges.setdefault(topic, {})
                        static = topic.endswith("_static")
                        by_topic[topic] = TfCollector(
                            topic, cdr, self._deserialize(topic), static, edges
                        )
                        connections += conns
                    found += conns
                if not found:
                    self._connections(request.topics[0], ("tf2_msgs/msg/TFMessage",))
                continue
            if request.topic in by_topic:
                continue
            allowed = {
                PoseTopic: POSE_TYPES,
                JointTopic: ("sensor_msgs/msg/JointState",),
                WrenchTopic: ("geometry_msgs/msg/WrenchStamped",),
            }[type(request)]
            conns = self._connections(request.topic, allowed)
            connections += conns
            capacity = sum(c.msgcount for c in conns)
            deserialize = self._deserialize(request.topic)
            if isinstance(request, JointTopic):
                names = None if request.names is None else tuple(request.names)
                by_topic[request.topic] = JointCollector(
                    request.topic, cdr, deserialize, capacity, names, self.source
                )
            else:
                by_topic[request.topic] = FixedCollector(
                    request.topic, conns[0].msgtype, cdr, deserialize, capacity
                )
        return by_topic, tf_edges, connections

    def _messages(
        self, connections: list[Connection], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[Connection, int, Raw]]:
        readers = self.reader.readers
        read: dict[str, int] = {}  # messages yielded per topic
        last = ""
        try:
            if len(readers) == 1:
                # One file needs no merge by time: skipping AnyReader's heapq merge saves ~15%.
                messages = readers[0].messages(connections, start=start_ns, stop=stop_ns)
            else:
                messages = self.reader.messages(connections, start=start_ns, stop=stop_ns)
            for message in messages:
                last = message[0].topic
                read[last] = read.get(last, 0) + 1
                yield message
        except CalibError:
            raise
        except Exception as err:  # whatever a damaged file makes the reader raise
            after = f" after topic {last}: message {read[last] - 1}" if last else ""
            raise DataError(
                f"{self.source}: cannot read messages (corrupt or truncated file?){after}: "
                f"{_unreadable(err)}"
            ) from err

    def _pump(
        self,
        connections: list[Connection],
        by_topic: dict[str, Collector],
        messages: Iterator[tuple[Connection, int, Raw]],
    ) -> None:
        """Each message to its topic's collector, decoded a batch at a time."""
        total = sum(c.msgcount for c in connections)
        progress = Progress(total, f"reading {self.paths[0].name}", enabled=self.progress)
        slots = {id(c): (by_topic[c.topic].pending, by_topic[c.topic]) for c in connections}
        done = 0
        if connections:
            for connection, t_ns, raw in messages:
                try:
                    batch, sink = slots[id(connection)]
                except KeyError:  # a reader that yields copies of its connections
                    sink = by_topic[connection.topic]
                    batch = sink.pending
                    slots[id(connection)] = (batch, sink)
                batch.append((raw, t_ns))
                if len(batch) >= sink.batch:
                    done += len(batch)
                    self._flush(sink)
                    progress.update(done)
        for collector in by_topic.values():
            done += len(collector.pending)
            self._flush(collector)
        progress.close(done)

    def _pump_runs(self, planned: ros1.Plan, connections: list[Connection],
                   by_topic: dict[str, Collector]) -> None:
        """:meth:`_pump` of a ROS1 file's planned messages (:func:`.ros1.runs`), with no
        Python work per message: each collector's batches end where :meth:`_pump` ends them
        (at its ``batch`` messages) and are decoded in the same order (within a chunk's run,
        by the place of their last message), so the same batches give the same streams and
        the same errors."""
        total = sum(c.msgcount for c in connections)
        progress = Progress(total, f"reading {self.paths[0].name}", enabled=self.progress)
        sinks = list(by_topic.values())
        sink_of = np.array([sinks.index(by_topic[c.topic]) for c in planned.connections],
                           dtype=np.int64)
        waiting: list[list[Part]] = [[] for _ in sinks]
        count = [0] * len(sinks)
        done = 0
        for run in ros1.runs(planned):
            which = sink_of[run.conn]
            rows = [np.flatnonzero(which == k) for k in range(len(sinks))]
            taken = [0] * len(sinks)
            while True:  # the batches that end within this run, by their last message
                ends = [(int(r[last]), k) for k, r in enumerate(rows)
                        if (last := taken[k] + sinks[k].batch - count[k] - 1) < r.size]
                if not ends:
                    break
                k = min(ends)[1]
                stop = taken[k] + sinks[k].batch - count[k]
                waiting[k].append(_part(run, rows[k][taken[k]:stop]))
                done += count[k] + stop - taken[k]
                taken[k], count[k] = stop, 0
                self._flush(sinks[k], waiting[k])
                waiting[k] = []
                progress.update(done)
            for k, r in enumerate(rows):
                if taken[k] < r.size:
                    waiting[k].append(_part(run, r[taken[k]:]))
                    count[k] += r.size - taken[k]
        for k, sink in enumerate(sinks):
            done += count[k]
            if waiting[k]:
                self._flush(sink, waiting[k])
        progress.close(done)

    def _flush(self, collector: Collector, parts: list[Part] | None = None) -> None:
        """Decode a collector's batch (its pending messages, or ``parts``: messages in
        buffers); a decoder tripping on damaged bytes names the batch."""
        first = collector.flushed
        count = len(collector.pending) if parts is None else sum(p[3].size for p in parts)
        try:
            if parts is None:
                collector.flush()
            else:
                batch = Batch.from_parts([p[:3] for p in parts])
                collector.feed(batch, np.concatenate([p[3] for p in parts]))
        except CalibError:
            raise
        except Exception as err:  # damaged bytes that no decoder check caught
            collector.pending.clear()
            raise DataError(
                f"{where(self.source, collector.topic)}: messages {first} to {first + count - 1}:"
                f" corrupt {collector.msgtype} messages: {_unreadable(err)}"
            ) from err

    def _finish(
        self,
        request: Request,
        by_topic: dict[str, Collector],
        tf_edges: dict[str, dict[tuple[str, str], EdgeSeries]],
        stamp: StampSource,
        notes: list[str] | None = None,
    ) -> Stream:
        if isinstance(request, TfLookup):
            gap = None if request.max_gap_s is None else int(request.max_gap_s * 1e9)
            return lookup(
                {e: s for t in request.topics for e, s in tf_edges.get(t, {}).items()},
                request.frame,
                request.reference,
                stamp=stamp,
                source=self.source,
                max_gap_ns=gap,
                notes=notes,
            )
        collector = by_topic[request.topic]
        if not isinstance(collector, (JointCollector, FixedCollector)):
            raise TypeError(f"topic {request.topic} was collected as {type(collector).__name__}")
        wrench = isinstance(request, WrenchTopic)
        return collector.stream(stamp == "header", self.source, wrench, notes)

    def _one(self, request: Request, kind: type[_S], stamp: StampSource) -> _S:
        result = self.read({"stream": request}, stamp=stamp)["stream"]
        if not isinstance(result, kind):
            raise TypeError(f"expected a {kind.__name__}, read a {type(result).__name__}")
        return result

    def poses(self, topic: str, *, stamp: StampSource = "header") -> PoseStream:
        """Shorthand for reading one pose topic."""
        return self._one(PoseTopic(topic), PoseStream, stamp)

    def joints(
        self, topic: str, names: Sequence[str] | None = None, *, stamp: StampSource = "header"
    ) -> JointStream:
        """Shorthand for reading one JointState topic, mapped by name to ``names``."""
        return self._one(JointTopic(topic, names), JointStream, stamp)

    def wrenches(self, topic: str, *, stamp: StampSource = "header") -> WrenchStream:
        """Shorthand for reading one WrenchStamped topic."""
        return self._one(WrenchTopic(topic), WrenchStream, stamp)

    def transform(
        self,
        frame: str,
        reference: str,
        *,
        stamp: StampSource = "header",
        topics: tuple[str, ...] = ("/tf", "/tf_static"),
    ) -> PoseStream:
        """``T_pc`` of ``frame`` {c} in ``reference`` {p} composed along the TF tree over time."""
        return self._one(TfLookup(frame, reference, topics), PoseStream, stamp)

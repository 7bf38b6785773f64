"""A ROS1 file's message records found by numpy (:mod:`casadi_calib.io.ros1`) against rosbags'
own reader, which the package used alone before: the same streams to the bit (every array's
bytes), the same notes and the same error text, on bags written by rosbags' writer in small
and large chunks, compressed or not, with several publishers on a topic, chunks out of time
order, batch ends within and across chunks, and damaged bytes."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1 import Writer as Writer1

from casadi_calib.errors import CalibError
from casadi_calib.io import JointTopic, PoseTopic, Recording, TfLookup, WrenchTopic, ros1
from tests.io.conftest import Builder, store

T0 = 1_700_000_000_000_000_000
TS = "geometry_msgs/msg/TransformStamped"
JS = "sensor_msgs/msg/JointState"
Entry = tuple[str, str, int, bytes, str]
"""(topic, message type, receive time ns, serialized message, publisher)."""


def _write(path: Path, entries: Sequence[Entry], chunk_bytes: int = 1 << 20,
           compression: str = "none") -> Path:
    writer = Writer1(path)
    writer.chunk_threshold = chunk_bytes
    if compression != "none":
        writer.set_compression(Writer1.CompressionFormat[compression.upper()])
    with writer:
        connections: dict[tuple[str, str], Any] = {}
        for topic, kind, t, raw, caller in entries:
            key = (topic, caller)
            if key not in connections:
                connections[key] = writer.add_connection(topic, kind, typestore=store("ros1"),
                                                         callerid=caller)
            writer.write(connections[key], t, raw)
    return path


def _serialized(msg: Any, kind: str) -> bytes:
    return bytes(store("ros1").serialize_ros1(msg, kind))


@cache
def _arm_entries(n: int) -> list[Entry]:
    """``n`` tool poses at 50 Hz and joint states at 25 Hz (their names' order changing
    half way, a velocity-less stretch: the joint decoder's templates and its rosbags rows),
    wrenches and a TF pair: more than a batch (4096 messages) of the poses."""
    b = Builder("ros1")
    out: list[Entry] = []
    for i in range(n):
        t = T0 + i * 20_000_000
        out.append(("/vicon/tool/tool", TS, t + 3, _serialized(
            b.transform(t, [0.001 * i, 0.2, -0.1], [0.0, 0.0, np.sin(i / 50), np.cos(i / 50)]),
            TS), "/vicon"))
        if i % 2 == 0:
            names = ["a", "b", "c"] if i < n // 2 else ["c", "a", "b"]
            q = [0.01 * i, -0.02 * i, 0.5][:: 1 if i < n // 2 else -1]
            v = [] if n // 4 < i < n // 3 else [0.1, 0.2, 0.3]
            out.append(("/joint_states", JS, t + 7, _serialized(b.joints(t, names, q, v), JS),
                        "/driver"))
        if i % 10 == 0:
            out.append(("/ft", "geometry_msgs/msg/WrenchStamped", t + 9, _serialized(
                b.wrench(t, [1, 2, 3 + i], [0.1, 0.2, 0.3]), "geometry_msgs/msg/WrenchStamped"),
                "/ft"))
        if i % 25 == 0:
            tf = b.tf([b.transform(t, [i, 0, 0], [0, 0, 0, 1], "odom", "base")])
            out.append(("/tf", "tf2_msgs/msg/TFMessage", t + 11,
                        _serialized(tf, "tf2_msgs/msg/TFMessage"), "/tf"))
    return out


REQUESTS = {
    "tool": PoseTopic("/vicon/tool/tool"),
    "q": JointTopic("/joint_states", ["a", "b", "c"]),
    "ft": WrenchTopic("/ft"),
    "base": TfLookup("base", "odom"),
}


def _outcome(path: Path, fast: bool, monkeypatch: pytest.MonkeyPatch,
             requests: dict[str, Any] | None = None, **options: Any) -> dict[str, Any]:
    """What reading gives (every stream's arrays as bytes and its frames, the notes) or the
    error's text; with ``fast`` whether the runs were read and one was refused (Unusual)."""
    seen = {"runs": 0, "unusual": 0}
    real_runs = ros1.runs

    def runs(p: ros1.Plan) -> Iterator[ros1.Run]:
        try:
            for run in real_runs(p):
                seen["runs"] += 1
                yield run
        except ros1.Unusual:
            seen["unusual"] += 1
            raise

    with monkeypatch.context() as patch:
        patch.setattr(ros1, "runs", runs)
        if not fast:
            patch.setattr(ros1, "plan", lambda *args: None)
        out: dict[str, Any] = {}
        try:
            with Recording(path, progress=False) as rec:
                streams = rec.read(requests or REQUESTS, **options)
                out["notes"] = list(rec.notes)
        except CalibError as err:
            out["error"] = str(err)
            streams = {}
    for name, stream in streams.items():
        out[name] = {k: (v.dtype.str, v.shape, v.tobytes()) if isinstance(v, np.ndarray) else v
                     for k, v in vars(stream).items()}
    out["seen"] = seen
    return out


def _same(path: Path, monkeypatch: pytest.MonkeyPatch, **options: Any) -> dict[str, Any]:
    fast = _outcome(path, True, monkeypatch, **options)
    slow = _outcome(path, False, monkeypatch, **options)
    assert slow["seen"] == {"runs": 0, "unusual": 0}
    seen = fast.pop("seen")
    slow.pop("seen")
    assert fast == slow
    return seen


@pytest.mark.parametrize(("chunk_bytes", "compression"),
                         [(1 << 20, "none"), (40_000, "none"), (40_000, "lz4")])
def test_streams_are_rosbags_to_the_bit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        chunk_bytes: int, compression: str) -> None:
    """Batches of 4096 poses then more (within a chunk, and across chunks of 40 kB)."""
    path = _write(tmp_path / "arm.bag", _arm_entries(4500), chunk_bytes, compression)
    seen = _same(path, monkeypatch)
    assert seen["runs"] >= 1 and seen["unusual"] == 0
    if compression == "none" and chunk_bytes < 1 << 20:  # bounds: the runs' entries cut
        bounded = _same(path, monkeypatch, start_ns=T0 + 10**9 + 3, stop_ns=T0 + 60 * 10**9,
                        stamp="receive")
        assert bounded["runs"] >= 1 and bounded["unusual"] == 0


@pytest.mark.parametrize("interleaved", [False, True])
def test_publishers_on_one_topic_and_chunks_out_of_time_order(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, interleaved: bool) -> None:
    """Two publishers of one topic (equal receive times: rosbags yields the first
    connection's first) and times out of order across small chunks: the later half written
    first (the chunk holding both halves' ends read twice), or three passes interleaved
    (a run a message: rosbags' reader, no plan)."""
    b = Builder("ros1")
    entries: list[Entry] = []
    for i in range(300):
        if interleaved:
            t = T0 + (i % 100) * 10_000_000 + (i // 100) * 3_000_000
        else:
            t = T0 + ((i + 150) % 300) * 10_000_000
        for caller, x in (("/one", 1.0), ("/two", 2.0)):
            entries.append(("/v", TS, t, _serialized(b.transform(t + int(x), [x, i, 0],
                                                                 [0, 0, 0, 1]), TS), caller))
    path = _write(tmp_path / "two.bag", entries, chunk_bytes=20_000)
    with Reader(path) as reader:
        chunks = len(reader.chunks)
        planned = ros1.plan(reader, reader.connections, None, None)
    seen = _same(path, monkeypatch, requests={"v": PoseTopic("/v")}, stamps="repair")
    if interleaved:
        assert planned is None and seen["runs"] == 0
    else:
        assert chunks > 3 and seen == {"runs": chunks + 1, "unusual": 0}


def test_a_plan_only_for_rosbags_reader_and_its_own_messages(tmp_path: Path) -> None:
    path = _write(tmp_path / "arm.bag", _arm_entries(20))
    with Reader(path) as reader:
        p = ros1.plan(reader, reader.connections, None, None)
        assert p is not None and p.time.size == sum(len(v) for v in reader.indexes.values())
        assert np.all(np.diff(p.time) >= 0)
        assert ros1.plan(object(), reader.connections, None, None) is None
        reader.messages = reader.messages  # type: ignore[method-assign]
        assert ros1.plan(reader, reader.connections, None, None) is None


def test_damaged_records_read_as_rosbags_reads_them(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A byte changed in a record's header length, its fields (op, conn, time), its data's
    length and its data, and in a chunk's size: the fast reader refuses the run
    (``Unusual``) or reads what rosbags reads, and the outcome (streams or the one-line
    error, with its topic and message index) is rosbags' own."""
    entries = [e for e in _arm_entries(40) if e[0] in ("/vicon/tool/tool", "/joint_states")]
    original = _write(tmp_path / "arm.bag", entries, chunk_bytes=3_000)
    data = original.read_bytes()
    requests = {"tool": REQUESTS["tool"], "q": REQUESTS["q"]}
    with Reader(original) as reader:
        places = []
        for entry in (reader.indexes[c.id][2] for c in reader.connections):
            at = reader.chunks[entry.chunk_pos].datapos + entry.offset
            header = int.from_bytes(data[at:at + 4], "little")
            places += [at, at + 4 + 7, at + 4 + 13, at + 4 + header - 5, at + 4 + header - 1,
                       at + 4 + header + 2, at + 8 + header + 13]
        places.append(reader.chunks[entry.chunk_pos].datapos - 2)  # the chunk's data size
    refused = 0
    for k, place in enumerate(places):
        damaged = bytearray(data)
        damaged[place] ^= 0x5A
        path = tmp_path / f"damaged_{k}.bag"
        path.write_bytes(bytes(damaged))
        refused += _same(path, monkeypatch, requests=requests)["unusual"]
    assert refused >= len(places) // 2


def test_a_sparse_topics_messages_are_copied_out_of_their_chunk() -> None:
    """A run's messages that are under a quarter of its chunk are copied out (a batch
    waiting for a sparse topic keeps no chunk alive); a dense topic's stay in the chunk."""
    from casadi_calib.io.bags import _part

    buf = np.arange(1000, dtype=np.int64).astype(np.uint8)
    run = ros1.Run(buf, np.zeros(4, np.int64), np.arange(4, dtype=np.int64) * 7,
                   np.array([10, 300, 620, 900]), np.array([5, 8, 150, 100]))
    sparse = _part(run, np.array([0, 1]))
    assert sparse[0].size == 13 and sparse[1].tolist() == [0, 5] and sparse[2].tolist() == [5, 8]
    assert sparse[0].tobytes() == buf[10:15].tobytes() + buf[300:308].tobytes()
    assert sparse[3].tolist() == [0, 7]
    dense = _part(run, np.array([1, 2, 3]))
    assert dense[0] is buf and dense[1].tolist() == [300, 620, 900]


def _rosbags_index(path: Path) -> dict[str, Any]:
    """rosbags' own reader: its connections (id to message count), index and messages, or
    the error it raises (its type)."""
    try:
        with Reader(path) as reader:
            return {"connections": [c[:6] for c in reader.connections],
                    "indexes": {c.id: list(reader.indexes[c.id]) for c in reader.connections},
                    "messages": [(c.id, t, bytes(raw)) for c, t, raw in reader.messages()]}
    except Exception as err:
        return {"error": type(err).__name__}


def _indexed(path: Path) -> dict[str, Any]:
    """:func:`_rosbags_index` read through :class:`ros1.IndexedReader`."""
    try:
        with ros1.IndexedReader(path) as reader:
            return {"connections": [c[:6] for c in reader.connections],
                    "indexes": {c.id: list(reader.indexes[c.id]) for c in reader.connections},
                    "messages": [(c.id, t, bytes(raw)) for c, t, raw in reader.messages()]}
    except Exception as err:
        return {"error": type(err).__name__}


@pytest.mark.parametrize(("chunk_bytes", "compression"),
                         [(1 << 20, "none"), (3_000, "none"), (3_000, "lz4")])
def test_the_numpy_index_is_rosbags_index(tmp_path: Path, chunk_bytes: int,
                                          compression: str) -> None:
    """:class:`ros1.IndexedReader` against rosbags' reader on one chunk and on many, with
    equal times on two publishers of a topic and within one connection, and chunks out of
    time order: the same
    connections and message counts, the same ``IndexData`` lists (what rosbags' ``messages``
    reads), the same messages, and the same plan (times, chunks, offsets, connections,
    runs) from :meth:`~ros1.IndexedReader.entries` as from rosbags' lists."""
    b = Builder("ros1")
    entries = [e for e in _arm_entries(300) if e[0] != "/tf"]
    for i in range(200):
        t = T0 + ((i + 100) % 200) * 10_000_000
        for caller in ("/one", "/two"):
            entries.append(("/v", TS, t, _serialized(b.transform(t, [i, 0, 0], [0, 0, 0, 1]),
                                                     TS), caller))
        for k in range(2):  # equal times within one connection: kept in the records' order
            entries.append(("/w", TS, t, _serialized(b.transform(t, [i, k, 0], [0, 0, 0, 1]),
                                                     TS), "/w"))
    path = _write(tmp_path / "many.bag", entries, chunk_bytes, compression)
    expected = _rosbags_index(path)
    assert "error" not in expected and len(expected["messages"]) == len(entries)
    assert _indexed(path) == expected
    with Reader(path) as theirs, ros1.IndexedReader(path) as ours:
        assert (len(theirs.chunks) > 10) == (chunk_bytes < 1 << 20)
        for connections, start, stop in ((theirs.connections, None, None),
                                         (theirs.connections[1:3], T0 + 10**9, T0 + 3 * 10**9)):
            mine = [c for c in ours.connections if c.id in {x.id for x in connections}]
            want = ros1.plan(theirs, connections, start, stop)
            got = ros1.plan(ours, mine, start, stop)
            if want is None:  # chunks out of time order: a run a few messages
                assert got is None and chunk_bytes < 1 << 20
                continue
            assert got is not None and got.runs == want.runs
            for name in ("time", "chunk", "offset", "conn"):
                assert np.array_equal(getattr(got, name), getattr(want, name)), name


def test_a_damaged_index_record_is_refused_or_read_as_rosbags_reads_it(tmp_path: Path) -> None:
    """Each byte of the second chunk's first index data record changed in turn (its header
    length, fields, data length and first entries): where rosbags' reader refuses the file,
    the numpy index refuses it too; where rosbags reads it, the numpy index reads the same
    or refuses it. rosbags reads the fields' places in the first record's header and reads
    every later header at those places, so a damaged length, name or ``op`` there goes
    unseen, and a ``conn`` changed files the entries under a connection the bag does not
    declare (its messages lost); the numpy index parses each header and refuses both
    (``ReaderError``)."""
    entries = [e for e in _arm_entries(30) if e[0] in ("/vicon/tool/tool", "/joint_states")]
    original = _write(tmp_path / "arm.bag", entries, chunk_bytes=2_000)
    data = original.read_bytes()
    with Reader(original) as reader:
        chunk = reader.chunk_infos[1]
        start = chunk.pos
        reader.bio.seek(start)
        reader.read_chunk()
        index_at = reader.bio.tell()
    size = int.from_bytes(data[index_at:index_at + 4], "little")
    entries_size = int.from_bytes(data[index_at + 4 + size:index_at + 8 + size], "little")
    refused = same = stricter = 0
    for place in range(index_at, index_at + 8 + size + min(entries_size, 36)):
        damaged = bytearray(data)
        damaged[place] ^= 0x5A
        path = tmp_path / "damaged.bag"
        path.write_bytes(bytes(damaged))
        theirs, ours = _rosbags_index(path), _indexed(path)
        if "error" in theirs:
            assert "error" in ours, place
            refused += 1
        elif "error" in ours:
            assert ours["error"] == "ReaderError" and place < index_at + 4 + size, place
            stricter += 1
        else:
            assert ours == theirs, place
            same += 1
    assert refused > 10 and stricter > 10 and refused + stricter + same == 8 + size + 36


@pytest.mark.parametrize(("field", "value", "message"), [
    (b"conn=", 7, "index data of connection {}, which the bag does not declare"),
    (b"ver=", 2, "IDXDATA version 2 is not supported."),
])
def test_an_index_record_rosbags_reads_on_trust_is_refused(
        tmp_path: Path, field: bytes, value: int, message: str) -> None:
    """The second chunk's first index data record naming a connection the bag does not
    declare, or of another version: rosbags reads the fields of every record after the first
    at the first one's places and takes them on trust (an undeclared connection's entries are
    filed away, its messages lost; a version is checked once, in the first record), and reads
    the bag; the numpy index refuses it, naming what is wrong."""
    entries = [e for e in _arm_entries(30) if e[0] in ("/vicon/tool/tool", "/joint_states")]
    original = _write(tmp_path / "arm.bag", entries, chunk_bytes=2_000)
    data = bytearray(original.read_bytes())
    with Reader(original) as reader:
        reader.bio.seek(reader.chunk_infos[1].pos)
        reader.read_chunk()
        index_at = reader.bio.tell()
        declared = len(reader.connections)
    size = int.from_bytes(data[index_at:index_at + 4], "little")
    header = bytes(data[index_at + 4:index_at + 4 + size])
    at = index_at + 4 + header.index(field) + len(field)
    number = declared + value if field == b"conn=" else value
    data[at:at + 4] = number.to_bytes(4, "little")
    path = tmp_path / "trusted.bag"
    path.write_bytes(bytes(data))
    theirs = _rosbags_index(path)
    assert "error" not in theirs
    if field == b"conn=":
        assert len(theirs["messages"]) < len(entries)
    with pytest.raises(ReaderError) as info:
        ros1.IndexedReader(path).open()
    assert str(info.value) == message.format(number)

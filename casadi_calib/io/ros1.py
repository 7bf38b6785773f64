"""A ROS1 bag's message records found in their chunks with numpy, as rosbags reads them.

rosbags' ROS1 reader parses each message record's header in Python (its fields, ``op``,
``conn``, ``time``): about 4 us a message, most of what reading a recording costs once the
messages are decoded by numpy (:mod:`.decode`). A record is

    header_len u32 | header: fields (len u32 | name=value) | data_len u32 | data

and the message records of one connection have one header layout: the same fields in the
same order, the same bytes but for the 8 of the time. So the first record of a connection,
parsed as rosbags parses it, is a template: every record the index points at whose header
has the template's length and bytes, its time field equal to the index's time, is a message
of that connection with its data at ``offset + 4 + header_len + 4``. A run of the index
entries that lie in one chunk is checked at once and handed over as the chunk's bytes with
the messages' places in it (:class:`Run`): no Python work per message. When a record is not
plainly so (another header layout, a connection record where the index points, a length
beyond the chunk, a chunk that does not decompress), :class:`Unusual` is raised before that
run is handed over, and the caller reads the recording again with rosbags' reader, which
names the damage as it always has. The messages are the same bytes, in the same order.

The index. rosbags' ``Reader.open`` reads each chunk's index records into one ``IndexData``
tuple a message (about 1.2 us each: 40 ms of the 33,000 messages of a 263 s arm recording,
at every open). :class:`IndexedReader` is rosbags' reader with the index records' bytes kept
at open and read with numpy instead (:meth:`IndexedReader.entries`); rosbags' own
``messages`` gets its ``IndexData`` lists, made on first use per connection.

Order: rosbags' ``Reader.messages`` merges the connections' indexes (each sorted by time
alone) with ``heapq.merge``, which yields equal times in the order of the connections: the
entries of all connections in the connections' order, stably sorted by time, are that order.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1.reader import IndexData

IntArray = NDArray[np.int64]

MAX_RUNS_PER_MESSAGE = 1 / 32
"""Runs of entries in one chunk per message (beyond the first 16) above which rosbags' reader
is used: chunks whose times interleave. A run costs numpy's overhead, ~0.1 ms, rosbags ~4 us
a message."""


class Unusual(Exception):
    """A record this reader does not vouch for: read the recording with rosbags' reader."""


INDEX_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])
"""An index data record's entry (ROS bag format 2.0): the message's time, seconds and
nanoseconds, and its record's offset in the chunk's uncompressed bytes."""

Entries = tuple[IntArray, IntArray, IntArray]
"""A connection's index: per message its time (ns), its chunk's position in the file and its
offset in the chunk, sorted by time (stably: equal times in the order of the records)."""


class IndexedReader(Reader):
    """rosbags' ROS1 ``Reader``, its index read with numpy.

    ``Reader.open`` calls :meth:`read_index_data` once per chunk and connection (the same
    signature in rosbags 0.10 and 0.11); this one keeps the record's entries as bytes, and
    :meth:`open` turns them into :data:`Entries` per connection, as rosbags would sort its
    ``IndexData`` (by time alone, stably). ``indexes`` (what rosbags' ``messages`` reads) and
    the connections' message counts are then as rosbags' reader makes them."""

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self._records: dict[int, list[tuple[int, bytes]]] = {}
        self._entries: dict[int, Entries] = {}

    def open(self) -> None:
        self._records = {}
        super().open()
        unknown = set(self._records) - {c.id for c in self.connections}
        if unknown:  # rosbags files them under a connection no topic has: messages lost
            self.close()
            raise ReaderError(f"index data of connection {min(unknown)}, which the bag does "
                              "not declare")
        entries = {c.id: self._sorted(c.id) for c in self.connections}
        self._records = {}
        self._entries = entries
        self.indexes = _IndexLists(entries)
        self.connections = [c._replace(msgcount=int(entries[c.id][0].size))
                            for c in self.connections]

    def entries(self, conn_id: int) -> Entries:
        """The connection's index (:data:`Entries`)."""
        return self._entries[conn_id]

    def read_index_data(self, pos: int, indexes: Any) -> None:
        """Read the index data record at the file's position (of the chunk at ``pos``): its
        header's fields ``op`` (4), ``ver`` (1), ``conn`` and ``count``, then ``count``
        entries of :data:`INDEX_ENTRY`, kept for :meth:`open`. ``ReaderError`` when the
        record is not one (rosbags asserts instead)."""
        bio = self.bio
        assert bio is not None
        head = bio.read(4)
        size = int.from_bytes(head, "little")
        header = bio.read(size)
        if len(head) != 4 or len(header) != size:
            raise ReaderError("an index data record beyond the end of the file")
        fields: dict[bytes, bytes] = {}
        at = 0
        while at + 4 <= size:
            length = int.from_bytes(header[at:at + 4], "little")
            name, sep, value = header[at + 4:at + 4 + length].partition(b"=")
            if not sep or at + 4 + length > size:
                raise ReaderError("an index data record's header does not parse")
            fields[name] = value
            at += 4 + length
        op, ver, conn, count = (fields.get(k, b"") for k in (b"op", b"ver", b"conn", b"count"))
        if op != b"\x04" or len(ver) != 4 or len(conn) != 4 or len(count) != 4:
            raise ReaderError("not an index data record where the chunk's index lies")
        if int.from_bytes(ver, "little") != 1:
            raise ReaderError(f"IDXDATA version {int.from_bytes(ver, 'little')} is not "
                              "supported.")
        n = int.from_bytes(count, "little")
        length_bytes = bio.read(4)
        data = bio.read(int.from_bytes(length_bytes, "little"))
        if len(length_bytes) != 4 or len(data) != n * INDEX_ENTRY.itemsize:
            raise ReaderError(f"an index data record of {n} entries holds {len(data)} bytes")
        self._records.setdefault(int.from_bytes(conn, "little"), []).append((pos, data))

    def _sorted(self, conn_id: int) -> Entries:
        records = self._records.get(conn_id, [])
        table = np.frombuffer(b"".join(data for _, data in records), dtype=INDEX_ENTRY)
        time = table["sec"].astype(np.int64) * 1_000_000_000 + table["nsec"]
        chunk = np.repeat(np.array([pos for pos, _ in records], dtype=np.int64),
                          [len(data) // INDEX_ENTRY.itemsize for _, data in records])
        order = np.argsort(time, kind="stable")
        return time[order], chunk[order], table["offset"].astype(np.int64)[order]


class _IndexLists(dict[int, list[Any]]):
    """``Reader.indexes`` of an :class:`IndexedReader`: per connection id the sorted list of
    ``IndexData`` rosbags' ``messages`` reads, made from the numpy index when first asked."""

    def __init__(self, entries: dict[int, Entries]) -> None:
        super().__init__()
        self._from = entries

    def __missing__(self, conn_id: int) -> list[Any]:
        time, chunk, offset = self._from[conn_id]
        made = [IndexData(*row) for row in zip(time.tolist(), chunk.tolist(),
                                               offset.tolist(), strict=True)]
        self[conn_id] = made
        return made

    def values(self) -> Any:  # rosbags' messages() of every connection
        return [self[c] for c in self._from]


@dataclass(frozen=True)
class Template:
    """The header of a connection's message records: its bytes ``reference`` (length
    ``size``), ``mask`` the bytes that must equal them (all but the time's), and the time's
    place in the header (``time_at``: seconds u32, then nanoseconds u32)."""

    size: int
    reference: NDArray[np.uint8]
    mask: NDArray[np.bool_]
    time_at: int


@dataclass(frozen=True)
class Plan:
    """The index entries to read, in rosbags' order: per entry the time (ns), chunk
    position, offset in the chunk and connection (an index into ``connections``); ``runs``
    the ``[lo, hi)`` slices of consecutive entries in one chunk."""

    reader: Reader
    connections: tuple[Connection, ...]
    time: IntArray
    chunk: IntArray
    offset: IntArray
    conn: IntArray
    runs: list[tuple[int, int]]


def plan(reader: Any, connections: Sequence[Connection], start_ns: int | None,
         stop_ns: int | None) -> Plan | None:
    """The entries of ``connections`` with ``start_ns <= time < stop_ns`` (rosbags'
    bounds) in a rosbags ROS1 ``Reader``; ``None`` when ``reader`` is not one, or not one
    whose ``messages`` is rosbags' own (what :func:`runs` stands in for), or its chunks
    interleave in time (:data:`MAX_RUNS_PER_MESSAGE`): ``reader.messages`` then."""
    if type(reader) not in (Reader, IndexedReader) or "messages" in vars(reader):
        return None
    if isinstance(reader, IndexedReader):
        parts = [reader.entries(c.id) for c in connections]
        flat = np.stack([np.concatenate([p[k] for p in parts]) if parts else
                         np.zeros(0, np.int64) for k in range(3)], axis=1)
        counts = [p[0].size for p in parts]
    else:
        try:
            lists = [reader.indexes[c.id] for c in connections]
            counts = [len(entries) for entries in lists]
            flat = np.fromiter(itertools.chain.from_iterable(
                itertools.chain.from_iterable(lists)), np.int64, 3 * sum(counts)).reshape(-1, 3)
        except (AttributeError, KeyError, TypeError, ValueError, OverflowError):
            return None
    conn = np.repeat(np.arange(len(connections), dtype=np.int64), counts)
    order = np.argsort(flat[:, 0], kind="stable")
    time = flat[order, 0]
    keep = np.ones(time.size, dtype=bool)
    if start_ns is not None:
        keep &= time >= start_ns
    if stop_ns is not None:
        keep &= time < stop_ns
    order = order[keep]
    chunk = flat[order, 1]
    edges = np.flatnonzero(np.diff(chunk)) + 1 if chunk.size else np.zeros(0, np.int64)
    if edges.size + 1 > max(16, MAX_RUNS_PER_MESSAGE * chunk.size):
        return None
    bounds = [0, *edges.tolist(), int(chunk.size)]
    return Plan(reader, tuple(connections), flat[order, 0], chunk, flat[order, 2],
                conn[order], list(itertools.pairwise(bounds)) if chunk.size else [])


@dataclass(frozen=True)
class Run:
    """Consecutive planned entries in one chunk: its records ``buf``, per entry the
    connection (an index into the plan's), the time (ns) and where its data lie in ``buf``."""

    buf: NDArray[np.uint8]
    conn: IntArray
    time: IntArray
    start: IntArray
    size: IntArray


def runs(p: Plan) -> Iterator[Run]:
    """The planned entries a chunk's run at a time (in rosbags' order); raises
    :class:`Unusual` at a run with a record it does not vouch for, before yielding it."""
    templates: dict[int, Template] = {}
    current, data = -1, b""
    for lo, hi in p.runs:
        try:
            position = int(p.chunk[lo])
            if position != current:
                data, current = _chunk(p.reader, position), position
            start, size = _records(data, p, lo, hi, templates)
        except Unusual:
            raise
        except Exception as err:  # whatever damaged bytes make the checks raise
            raise Unusual(str(err)) from err
        yield Run(np.frombuffer(data, dtype=np.uint8), p.conn[lo:hi], p.time[lo:hi], start,
                  size)


def _chunk(reader: Reader, position: int) -> bytes:
    """A chunk's records, decompressed (as rosbags reads them)."""
    header = reader.chunks[position]
    bio = reader.bio
    if bio is None:
        raise Unusual("the reader is closed")
    bio.seek(header.datapos)
    raw = bio.read(header.datasize)
    if len(raw) != header.datasize:
        raise Unusual(f"chunk at {position}: {len(raw)} of {header.datasize} bytes")
    return bytes(header.decompressor(raw))


def _u32(buf: NDArray[np.uint8], at: IntArray) -> IntArray:
    """Little-endian uint32 at each offset (offsets checked to leave 4 bytes)."""
    return buf[at[:, None] + np.arange(4)].copy().view("<u4").reshape(-1).astype(np.int64)


def _records(data: bytes, p: Plan, lo: int, hi: int,
             templates: dict[int, Template]) -> tuple[IntArray, IntArray]:
    """Start and size of the data of entries ``lo:hi`` (one chunk's); :class:`Unusual`
    unless every record is its connection's template with the index's time."""
    buf = np.frombuffer(data, dtype=np.uint8)
    offset, conn, time = p.offset[lo:hi], p.conn[lo:hi], p.time[lo:hi]
    if int(offset.max()) + 4 > buf.size:
        raise Unusual("an index offset beyond its chunk")
    header_size = _u32(buf, offset)
    header_at = offset + 4
    for c in np.unique(conn).tolist():
        rows = np.flatnonzero(conn == c)
        if c not in templates:
            first = int(offset[rows[0]])
            templates[c] = _template(data, first, int(p.connections[c].id))
        template = templates[c]
        if np.any(header_size[rows] != template.size):
            raise Unusual("a message record's header differs in length")
        at = header_at[rows]
        if int(at.max()) + template.size + 4 > buf.size:
            raise Unusual("a message record's header beyond its chunk")
        headers = buf[at[:, None] + np.arange(template.size)]
        fixed = template.mask
        if not np.array_equal(headers[:, fixed],
                              np.broadcast_to(template.reference[fixed], (rows.size,
                                                                           int(fixed.sum())))):
            raise Unusual("a message record's header differs from its connection's")
        t = template.time_at
        stamp = headers[:, t:t + 8].copy().view("<u4").astype(np.int64)
        if np.any(stamp[:, 0] * 1_000_000_000 + stamp[:, 1] != time[rows]):
            raise Unusual("a message record's time differs from the index's")
    size_at = header_at + header_size
    data_size = _u32(buf, size_at)
    start = size_at + 4
    if np.any(start + data_size > buf.size):
        raise Unusual("a message's data beyond its chunk")
    return start, data_size


def _template(data: bytes, offset: int, conn_id: int) -> Template:
    """The header of the message record at ``offset``, parsed field by field as rosbags'
    ``Header.read`` does; :class:`Unusual` unless it is a message record (``op`` 2) of
    connection ``conn_id`` with an 8-byte time and each field once."""
    size = int.from_bytes(data[offset:offset + 4], "little")
    header = data[offset + 4:offset + 4 + size]
    if len(header) != size:
        raise Unusual("a message record's header beyond its chunk")
    fields: dict[bytes, tuple[int, bytes]] = {}
    pos = 0
    while pos < size:
        length = int.from_bytes(header[pos:pos + 4], "little")
        pos += 4
        if pos + length > size:
            raise Unusual("a header field beyond its header")
        name, sep, value = header[pos:pos + length].partition(b"=")
        if not sep or name in fields:
            raise Unusual("a header field that does not parse")
        name.decode()
        fields[name] = (pos + len(name) + 1, value)
        pos += length
    op, conn, time = (fields.get(k, (0, b""))[1] for k in (b"op", b"conn", b"time"))
    if op != b"\x02" or conn != conn_id.to_bytes(4, "little") or len(time) != 8:
        raise Unusual("not a message record of its connection")
    mask = np.ones(size, dtype=bool)
    time_at = fields[b"time"][0]
    mask[time_at:time_at + 8] = False
    return Template(size, np.frombuffer(header, dtype=np.uint8), mask, time_at)

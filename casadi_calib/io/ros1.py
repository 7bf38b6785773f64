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
from rosbags.rosbag1 import Reader

IntArray = NDArray[np.int64]

MAX_RUNS_PER_MESSAGE = 1 / 32
"""Runs of entries in one chunk per message (beyond the first 16) above which rosbags' reader
is used: chunks whose times interleave. A run costs numpy's overhead, ~0.1 ms, rosbags ~4 us
a message."""


class Unusual(Exception):
    """A record this reader does not vouch for: read the recording with rosbags' reader."""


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
    if type(reader) is not Reader or "messages" in vars(reader):
        return None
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

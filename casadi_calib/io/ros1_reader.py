"""ROS1 ``.bag`` recordings opened as rosbags' ``AnyReader`` opens them, without its import.

``rosbags.highlevel`` (AnyReader) imports ``rosbags.rosbag2`` and with it sqlite3, ruamel.yaml
and the mcap reader, all for ROS2 bags, which a ROS1 recording never needs: with AnyReader
:mod:`casadi_calib.io.bags` took 46 ms to import (``python -X importtime``, cumulative), with
this reader 25 ms (medians of 9 new processes, 2 shared cores), and ``casadi-calib verify`` of
an arm problem 1.28 s against 1.21 s (median of 9 alternating runs each). ROS1 bags are what
labs record and what verify reads. :class:`Ros1Reader` does for ROS1 files what ``AnyReader``
does for them (rosbags 0.11's ``anyreader.py``), with only ``rosbags.rosbag1``,
``rosbags.typesys`` (which imports ``rosbags.serde``) and ``rosbags.interfaces`` imported:

- one ``rosbags.rosbag1.Reader`` (or a subclass, ``reader=``) per file (``readers``; several
  files are a split recording), opened together and closed together;
- a typestore (``typestore``) registered from the connections' message definitions
  (``get_types_from_msg``), each type's md5 (``typestore.generate_msgdef(t)[1]``) checked
  against its connection's ``digest``;
- ``connections`` (every file's, in file order), ``topics`` (one ``TopicInfo`` per name, the
  files' merged), ``start_time``, ``end_time``, ``duration``, ``message_count``, ``is2``
  (False), ``deserialize`` and ``messages`` (the files' merged by receive time with
  ``heapq.merge``, as AnyReader merges them; equal times of several files in file order).

Errors are AnyReader's: a ``rosbags.rosbag1.ReaderError`` or ``TypesysError`` while opening,
a ``SerdeError`` while deserializing, a hash mismatch, become :class:`AnyReaderError` with the
same arguments; anything else (``struct.error``, ``OverflowError``, ...) passes through. So
:class:`~casadi_calib.io.bags.Recording`'s one-line messages, which name the exception's type,
read as they did with AnyReader.

Where it is not AnyReader: no ``default_typestore`` (a ROS1 connection always carries its
definition); equal receive times in several files come in file order, not in the order of the
readers' memory addresses; and on rosbags 0.10 it does what 0.11's AnyReader does (0.10's
checked no md5 and let a ``TypesysError`` through).

rosbags 0.10 (the supported floor) gives a connection's ``msgdef`` as its text, 0.11 as a
``MessageDefinition`` (``format``, ``data``): :func:`definition` reads both.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable, Collection, Generator, Sequence
from contextlib import ExitStack, suppress
from heapq import merge
from itertools import groupby
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import Connection, TopicInfo
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


class AnyReaderError(Exception):
    """What ``rosbags.highlevel.AnyReader`` raises for a damaged ROS1 file, under its name:
    :class:`~casadi_calib.io.bags.Recording`'s messages name the exception's type
    (``...: AnyReaderError: Header could not be read from file.``) and stay as they were."""


def definition(connection: Connection) -> str | None:
    """The message definition text of a connection, None when it carries none (rosbags 0.11:
    a ``MessageDefinition`` of format ``NONE``; 0.10: an empty text). A ROS1 connection's
    definition is always in the ``.msg`` format."""
    msgdef: Any = connection.msgdef
    if isinstance(msgdef, str):
        return msgdef or None
    return None if msgdef.format.name == "NONE" else str(msgdef.data)


def _no_definition() -> Any:
    """The ``msgdef`` of a topic whose connections' definitions differ, as AnyReader's
    ``topics`` gives it (rosbags 0.11: an empty ``MessageDefinition`` of format ``NONE``;
    0.10: None)."""
    try:
        from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat  # >= 0.11
    except ImportError:  # rosbags 0.10
        return None
    return MessageDefinition(MessageDefinitionFormat.NONE, "")


class Ros1Reader:
    """One or several ROS1 ``.bag`` files (a split recording) read as one: rosbags'
    ``AnyReader`` for ROS1 (module docstring). Use ``open``/``close`` or ``with``."""

    is2 = False
    """Never a ROS2 bag (``AnyReader.is2``): messages are ROS1-serialized."""

    def __init__(self, paths: Sequence[Path], reader: Callable[[Path], Reader] = Reader) -> None:
        """``reader`` makes each file's reader: rosbags' ``Reader``, or a subclass of it such
        as :class:`~casadi_calib.io.ros1.IndexedReader`."""
        if not paths:
            raise AnyReaderError("Must call with at least one path.")
        if missing := [x for x in paths if not x.exists()]:
            raise FileNotFoundError(f"The following paths are missing: {missing!r}")
        self.paths = paths
        self.stack: ExitStack | None = None
        self.connections: list[Connection] = []
        self.typestore: Typestore = get_typestore(Stores.EMPTY)
        try:
            self.readers = [reader(x) for x in paths]
        except ReaderError as err:
            raise AnyReaderError(*err.args) from None

    def _check_open(self) -> None:
        if not self.stack:
            raise AnyReaderError("Ros1Reader is not open.")

    def open(self) -> None:
        """Open every file and register its message types; a damaged file raises here (and
        the files opened so far are closed)."""
        if self.stack:
            raise AnyReaderError("Ros1Reader is already open.")
        self.stack = ExitStack()
        try:
            self._open()
        except BaseException as err:
            with suppress(Exception):
                self.close()
            if isinstance(err, (ReaderError, TypesysError)):
                raise AnyReaderError(*err.args) from None
            raise

    def _open(self) -> None:
        assert self.stack is not None
        for reader in self.readers:
            self.stack.enter_context(reader)
        connections = [c for reader in self.readers for c in reader.connections]
        typs: dict[str, Any] = {}
        digests: dict[str, str] = {}
        defined = [(c, text) for c in connections if (text := definition(c)) is not None]
        if connections and not defined:
            raise AnyReaderError("Bag contains no type definitions.")
        for connection, text in defined:
            typs.update(get_types_from_msg(text, connection.msgtype))
            if connection.digest:
                digests[connection.msgtype] = connection.digest
        typestore = get_typestore(Stores.EMPTY)
        typestore.register(typs)
        for msgtype, digest in digests.items():
            if (have := typestore.generate_msgdef(msgtype)[1]) != digest:
                raise AnyReaderError(f"Message type {msgtype!r} hash mismatch {have} != {digest}")
        self.connections = connections
        self.typestore = typestore

    def close(self) -> None:
        """Close every file."""
        self._check_open()
        stack, self.stack = self.stack, None
        assert stack is not None
        self.connections.clear()
        self.typestore = get_typestore(Stores.EMPTY)
        stack.close()

    def __enter__(self) -> Ros1Reader:
        self.open()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def duration(self) -> int:
        """Nanoseconds from the earliest message to just after the latest."""
        self._check_open()
        return self.end_time - self.start_time

    @property
    def start_time(self) -> int:
        """Receive time (ns) of the earliest message of all files."""
        self._check_open()
        return min(x.start_time for x in self.readers)

    @property
    def end_time(self) -> int:
        """Receive time (ns) just after the latest message of all files."""
        self._check_open()
        return max(x.end_time for x in self.readers)

    @property
    def message_count(self) -> int:
        self._check_open()
        return sum(x.message_count for x in self.readers)

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Per topic name, by name, its files' ``TopicInfo`` merged: the one message type and
        definition if they agree (else None and no definition), the counts summed, the
        connections in file order."""
        self._check_open()
        items = sorted((x for reader in self.readers for x in reader.topics.items()),
                       key=operator.itemgetter(0))
        merged = {}
        for name, group in groupby(items, key=operator.itemgetter(0)):
            infos = [info for _, info in group]
            msgtypes = {x.msgtype for x in infos}
            msgdefs = {x.msgdef for x in infos}
            merged[name] = TopicInfo(
                msgtypes.pop() if len(msgtypes) == 1 else None,
                msgdefs.pop() if len(msgdefs) == 1 else _no_definition(),
                sum(x.msgcount for x in infos),
                functools.reduce(operator.iadd, (x.connections for x in infos), []),
            )
        return merged

    def deserialize(self, rawdata: bytes, typ: str) -> object:
        """A ROS1-serialized message of type ``typ`` as a message object."""
        try:
            return self.typestore.deserialize_ros1(rawdata, typ)
        except SerdeError as err:
            raise AnyReaderError(*err.args) from None

    def messages(
        self, connections: Collection[Connection] = (), start: int | None = None,
        stop: int | None = None,
    ) -> Generator[tuple[Connection, int, bytes], None, None]:
        """``(connection, receive time ns, raw bytes)`` of ``connections`` (all when empty)
        with ``start <= time < stop``, the files' merged by time with ``heapq.merge``, as
        AnyReader merges them; equal times across files come in file order (AnyReader's come
        in the order of its readers' ``id``, their memory addresses)."""
        self._check_open()
        if connections:
            generators = [
                reader.messages(connections=conns, start=start, stop=stop)
                for reader in self.readers
                if (conns := [c for c in connections if c.owner is reader])
            ]
        else:
            generators = [reader.messages(start=start, stop=stop) for reader in self.readers]
        yield from merge(*generators, key=operator.itemgetter(1))

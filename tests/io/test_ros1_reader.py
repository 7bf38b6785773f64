"""io/ros1_reader: ROS1 bags opened without rosbags.highlevel, as rosbags' AnyReader opens them.

What is checked: the command plus a ROS1 recording import neither ``rosbags.rosbag2`` nor
``rosbags.highlevel`` (a new process) while ROS2 recordings still read through AnyReader; a
split recording's connections, topics, times, messages and decoded fields against what the
test wrote (and against AnyReader); the errors of damaged files, a wrong md5 and conflicting
definitions as the same one-line DataError AnyReader gave (AnyReader, rosbags' own reader of
these files, is the independent computation); rosbags 0.10's text ``msgdef``."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.serde import SerdeError

from casadi_calib.errors import CalibError, DataError
from casadi_calib.io import JointTopic, PoseTopic, Recording, WrenchTopic, bags, ros1_reader
from casadi_calib.io.ros1 import IndexedReader
from casadi_calib.io.ros1_reader import AnyReaderError, Ros1Reader, definition
from tests.io.conftest import Builder, Message, store, write

T0 = 1_700_000_000_000_000_000
TS = "geometry_msgs/msg/TransformStamped"
JS = "sensor_msgs/msg/JointState"
WS = "geometry_msgs/msg/WrenchStamped"
REQUESTS = {
    "tool": PoseTopic("/vicon/tool/tool"),
    "q": JointTopic("/joint_states", ["a", "b"]),
    "ft": WrenchTopic("/ft"),
}


def _messages(fmt: str, times: range) -> list[Message]:
    """Three topics; message i at receive time T0 + 10 ms i (+1, +2 ns), position x = 0.1 i."""
    b = Builder(fmt)
    out: list[Message] = []
    for i in times:
        t = T0 + i * 10_000_000
        out.append(("/vicon/tool/tool", TS, t, b.transform(t, [0.1 * i, 0, 0], [0, 0, 0, 1])))
        out.append(("/joint_states", JS, t + 1, b.joints(t, ["a", "b"], [0.01 * i, -0.02 * i])))
        out.append(("/ft", WS, t + 2, b.wrench(t, [1, 2, i], [0.1, 0.2, 0.3])))
    return out


INDEX_REFUSED = re.compile(r"^[^\n]*: cannot read the recording \(corrupt, truncated or not a "
                           r"bag\?\): AnyReaderError: [^\n]*(index data|IDXDATA)[^\n]*$")
"""The one line of a recording whose index data record :class:`~casadi_calib.io.ros1.
IndexedReader` refuses (rosbags' own error, raised at open, under AnyReader's name)."""


def _outcome(paths: list[Path], monkeypatch: pytest.MonkeyPatch,
             anyreader: bool) -> tuple[str | None, dict[str, Any] | None]:
    """Reading ``REQUESTS`` through Recording: the error's text, or the streams; with
    ``anyreader`` by rosbags' AnyReader (and its rosbags ``Reader`` per file, not
    :class:`~casadi_calib.io.ros1.IndexedReader`) as Recording opened ROS1 files before."""
    with monkeypatch.context() as patch:
        if anyreader:
            patch.setattr(bags, "Ros1Reader", lambda paths, reader: AnyReader(paths))
        try:
            with Recording(paths, progress=False) as rec:
                return None, rec.read(REQUESTS)
        except CalibError as err:
            return str(err), None


def _same_outcome(paths: list[Path], monkeypatch: pytest.MonkeyPatch) -> str | None:
    """The outcome with Ros1Reader is AnyReader's: the same error text, or streams with the
    same times and values (the same bytes decoded: equal, not close)."""
    error, streams = _outcome(paths, monkeypatch, anyreader=False)
    expected_error, expected = _outcome(paths, monkeypatch, anyreader=True)
    if error != expected_error and error is not None and INDEX_REFUSED.search(error):
        # IndexedReader parses every index data record's header; rosbags reads each at the
        # first record's places, so it reads on (or fails later) where the numpy index
        # refuses the file (tests/io/test_ros1.py flips each byte of a record)
        return error
    assert error == expected_error
    if expected is not None:
        assert streams is not None and streams.keys() == expected.keys()
        for name, stream in expected.items():
            for field in ("t_ns", "position", "quat_xyzw", "force", "torque"):
                if hasattr(stream, field):
                    np.testing.assert_array_equal(getattr(streams[name], field),
                                                  getattr(stream, field), err_msg=field)
    return error


def test_the_command_reading_a_ros1_bag_imports_no_rosbag2(tmp_path: Path) -> None:
    """A new process: the command's modules and a ROS1 recording read through Recording leave
    rosbags.rosbag2 and rosbags.highlevel unimported (~60 ms of a new process)."""
    path = write(tmp_path / "r.bag", "ros1", _messages("ros1", range(4)))
    code = ("import json, sys, casadi_calib.cli; from casadi_calib.io import Recording\n"
            f"with Recording({str(path)!r}) as rec: x = rec.poses('/vicon/tool/tool').position\n"
            "print(json.dumps(x[:, 0].tolist()))\n"
            "print([m for m in ('rosbags.rosbag2', 'rosbags.highlevel') if m in sys.modules])")
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60, env=env, cwd=root)
    read, imported = run.stdout.strip().splitlines()
    # 0.1 i written as float64, read back and printed by json (repr): the same double
    assert json.loads(read) == [0.1 * i for i in range(4)]
    assert imported == "[]"


@pytest.mark.parametrize("fmt", ["sqlite3", "mcap"])
def test_a_ros2_recording_still_reads_through_anyreader(tmp_path: Path, fmt: str) -> None:
    path = write(tmp_path / "r", fmt, _messages(fmt, range(5)))
    with Recording(path) as rec:
        assert rec.is_ros2 and type(rec.reader) is AnyReader
        streams = rec.read(REQUESTS)
    # 0.1 i written as float64 and read back: the same double
    np.testing.assert_array_equal(streams["tool"].position[:, 0], [0.1 * i for i in range(5)])
    np.testing.assert_array_equal(streams["tool"].t_ns, [T0 + i * 10_000_000 for i in range(5)])


def _split(tmp_path: Path, later: int = 0) -> list[Path]:
    """Messages 0-5 in a.bag, 3-8 in b.bag, ``later`` ns later (times interleave across the
    files, or are equal), a /only topic in b.bag alone."""
    b = Builder("ros1")
    first = write(tmp_path / "a.bag", "ros1", _messages("ros1", range(0, 6)))
    extra = [("/only", "std_msgs/msg/String", T0 + 5, b.types["std_msgs/msg/String"]("x"))]
    shifted = [(topic, kind, t + later, msg) for topic, kind, t, msg in _messages(
        "ros1", range(3, 9))]
    for _, _, _, msg in shifted:
        msg.header.stamp.nanosec += later
    second = write(tmp_path / "b.bag", "ros1", shifted + extra)
    return [first, second]


def test_a_split_recording_is_what_was_written(tmp_path: Path) -> None:
    paths = _split(tmp_path)
    with Ros1Reader(paths) as reader:
        assert not reader.is2 and [r.path for r in reader.readers] == paths
        assert [(c.topic, c.owner) for c in reader.connections] == (
            [(t, reader.readers[0]) for t in ("/vicon/tool/tool", "/joint_states", "/ft")]
            + [(t, reader.readers[1]) for t in ("/vicon/tool/tool", "/joint_states", "/ft",
                                                 "/only")])
        topics = reader.topics
        assert list(topics) == sorted(["/vicon/tool/tool", "/joint_states", "/ft", "/only"])
        assert {n: (i.msgtype, i.msgcount, len(i.connections)) for n, i in topics.items()} == {
            "/vicon/tool/tool": (TS, 12, 2), "/joint_states": (JS, 12, 2), "/ft": (WS, 12, 2),
            "/only": ("std_msgs/msg/String", 1, 1)}
        assert reader.message_count == 37
        assert reader.start_time == T0
        assert reader.end_time == T0 + 8 * 10_000_000 + 2 + 1  # just after the last
        assert reader.duration == reader.end_time - T0
        tool = topics["/vicon/tool/tool"].connections
        messages = list(reader.messages(tool))
        # merged by time: 0, 1, 2, then 3-5 from each file (a.bag's first), then 6-8
        index = [0, 1, 2, 3, 3, 4, 4, 5, 5, 6, 7, 8]
        assert [t for _, t, _ in messages] == [T0 + i * 10_000_000 for i in index]
        assert [c.owner for c, _, _ in messages] == [reader.readers[0]] * 4 + [
            reader.readers[1], reader.readers[0]] * 2 + [reader.readers[1]] * 4
        decoded = [reader.deserialize(raw, c.msgtype) for c, _, raw in messages]
        assert [m.transform.translation.x for m in decoded] == [0.1 * i for i in index]
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in decoded] == [
            T0 + i * 10_000_000 for i in index]
        everything = list(reader.messages())
        assert len(everything) == 37
        times = [t for _, t, _ in everything]
        assert times == sorted(times)


def test_a_split_recording_is_anyreaders(tmp_path: Path) -> None:
    """Field by field what AnyReader gives for the same files (owners compared by file)."""
    paths = _split(tmp_path)
    with Ros1Reader(paths) as mine, AnyReader(paths) as theirs:
        def row(c: Any) -> tuple[Any, ...]:
            return (*c[:7], c.owner.path)

        assert [row(c) for c in mine.connections] == [row(c) for c in theirs.connections]
        assert {n: (*i[:3], [row(c) for c in i.connections]) for n, i in mine.topics.items()} \
            == {n: (*i[:3], [row(c) for c in i.connections]) for n, i in theirs.topics.items()}
        for name in ("start_time", "end_time", "duration", "message_count"):
            assert getattr(mine, name) == getattr(theirs, name), name
        files = {path: k for k, path in enumerate(paths)}

        def by_file(rows: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
            """Equal times of several files in file order (AnyReader's: by id(reader))."""
            return sorted(rows, key=lambda r: (r[1], files[r[0][-1]]))

        for connections in ((), mine.connections[1::2]):
            wanted = [c for c in theirs.connections if row(c) in map(row, connections)]
            got = [(row(c), t, raw) for c, t, raw in mine.messages(connections)]
            expected = [(row(c), t, raw) for c, t, raw in theirs.messages(wanted)]
            assert len(got) == (37 if not connections else 18)
            assert got == by_file(got) == by_file(expected)
        assert mine.typestore.fielddefs == theirs.typestore.fielddefs


def test_receive_time_bounds_over_split_files(tmp_path: Path) -> None:
    """``start <= t < stop`` (rosbags' half-open bounds) over both files."""
    paths = _split(tmp_path)
    start, stop = T0 + 4 * 10_000_000, T0 + 6 * 10_000_000 + 1
    with Ros1Reader(paths) as reader:
        tool = reader.topics["/vicon/tool/tool"].connections
        for connections in ((), tool):
            times = [t for _, t, _ in reader.messages(connections, start=start, stop=stop)]
            expected = [T0 + i * 10_000_000 for i in (4, 4, 5, 5)] + [T0 + 6 * 10_000_000]
            if not connections:  # the other two topics' messages at t + 1 and t + 2 ns
                expected = sorted(t + k for t in expected for k in range(3) if t + k < stop)
            assert times == expected


def test_a_topic_of_two_types_in_two_files(tmp_path: Path) -> None:
    """The topic's merged TopicInfo has no one type and no one definition, as AnyReader's."""
    b = Builder("ros1")
    first = write(tmp_path / "a.bag", "ros1", [("/v", TS, T0, b.transform(T0, [0, 0, 0],
                                                                         [0, 0, 0, 1]))])
    second = write(tmp_path / "b.bag", "ros1", [
        ("/v", "geometry_msgs/msg/PoseStamped", T0 + 1, b.pose(T0, [0, 0, 0], [0, 0, 0, 1]))])
    with Ros1Reader([first, second]) as mine, AnyReader([first, second]) as theirs:
        info, expected = mine.topics["/v"], theirs.topics["/v"]
    assert info.msgtype is None and info.msgcount == 2 and len(info.connections) == 2
    assert info.msgdef == expected.msgdef and info.msgdef.format.name == "NONE"
    assert info.msgdef.data == ""


def test_indexed_readers_give_the_same_messages(tmp_path: Path) -> None:
    paths = _split(tmp_path)
    with Ros1Reader(paths) as plain, Ros1Reader(paths, IndexedReader) as indexed:
        assert all(type(r) is IndexedReader for r in indexed.readers)
        assert [c[:7] for c in indexed.connections] == [c[:7] for c in plain.connections]
        got = [(c[:7], t, raw) for c, t, raw in indexed.messages()]
        assert len(got) == 37 and got == [(c[:7], t, raw) for c, t, raw in plain.messages()]


def test_a_recording_of_split_files_reads_as_with_anyreader(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Times interleaving across the files: the same streams; equal times in both files: the
    same error (header stamps that do not increase)."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert _same_outcome(_split(tmp_path / "a", later=1000), monkeypatch) is None
    error = _same_outcome(_split(tmp_path / "b"), monkeypatch)
    assert error is not None and "\n" not in error


@cache
def _original() -> Path:
    """An intact ROS1 bag (written once per test session)."""
    folder = Path(tempfile.mkdtemp(prefix="ros1-reader-"))
    return write(folder / "rec.bag", "ros1", _messages("ros1", range(12)))


damage = st.tuples(
    st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)),
             min_size=0, max_size=4),
    st.one_of(st.none(), st.floats(0.0, 1.0, exclude_max=True)),
)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=damage)
def test_a_damaged_bag_gives_anyreaders_error_or_streams(
        monkeypatch: pytest.MonkeyPatch, change: tuple[list[tuple[float, int]], float | None]
) -> None:
    flips, cut = change
    data = bytearray(_original().read_bytes())
    for where, mask in flips:
        data[int(where * len(data))] ^= mask
    if cut is not None:
        data = data[: int(cut * len(data))]
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "rec.bag"
        copy.write_bytes(bytes(data))
        error = _same_outcome([copy], monkeypatch)
    assert error is None or "\n" not in error


@pytest.mark.parametrize("cut", [0.1, 0.5, 0.9, 0.999])
def test_a_truncated_bag_is_anyreaders_one_line(tmp_path: Path, cut: float,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    copy = tmp_path / "rec.bag"
    data = _original().read_bytes()
    copy.write_bytes(data[: int(cut * len(data))])
    error = _same_outcome([copy], monkeypatch)
    assert error is not None and error.startswith(f"{copy}: cannot read") and "\n" not in error


def _one_connection(path: Path, msgtype: str, msgdef: str, md5sum: str, raw: bytes) -> Path:
    """A bag of one message on /vicon/tool/tool with the given definition and md5."""
    with Writer(path) as writer:
        conn = writer.add_connection("/vicon/tool/tool", msgtype, msgdef=msgdef, md5sum=md5sum)
        writer.write(conn, T0, raw)
    return path


def test_a_wrong_md5_is_a_hash_mismatch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ts = store("ros1")
    text, real = ts.generate_msgdef(TS)  # the Noetic definition and its md5 (rosbags')
    raw = bytes(ts.serialize_ros1(Builder("ros1").transform(T0, [0, 0, 0], [0, 0, 0, 1]), TS))
    path = _one_connection(tmp_path / "md5.bag", TS, text, "0" * 32, raw)
    # AnyReader's text of rosbags 0.11, written out: 0.10's AnyReader checked no md5
    error, _ = _outcome([path], monkeypatch, anyreader=False)
    assert error == (f"{path}: cannot read the recording (corrupt, truncated or not a bag?): "
                     f"AnyReaderError: Message type {TS!r} hash mismatch {real} != {'0' * 32}")


def test_a_malformed_definition_is_one_line(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    path = _one_connection(tmp_path / "def.bag", "pkg/msg/C", "int32[ x", "1" * 32, b"")
    # AnyReader's text of rosbags 0.11, written out: 0.10's let the TypesysError through
    error, _ = _outcome([path], monkeypatch, anyreader=False)
    # rosbags' TypesysError over three lines (the text's repr, the column, the line) in one;
    # 0.10 gives the text's repr alone
    assert error is not None and "\n" not in error and error.startswith(
        f"{path}: cannot read the recording (corrupt, truncated or not a bag?): "
        "AnyReaderError: Could not parse: 'MSG: pkg/msg/C\\nint32[ x'")
    assert error.endswith(("' 15 int32[ x", "int32[ x'"))


def test_an_empty_bag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "empty.bag"
    with Writer(path):
        pass
    with Ros1Reader([path]) as reader:
        assert reader.connections == [] and reader.topics == {} and reader.message_count == 0
        assert list(reader.messages()) == []
    assert _same_outcome([path], monkeypatch) == (
        f"{path}: the recording is empty (no topics, no messages)")


def test_open_and_close_once(tmp_path: Path) -> None:
    path = write(tmp_path / "r.bag", "ros1", _messages("ros1", range(2)))
    reader = Ros1Reader([path])
    with pytest.raises(AnyReaderError) as info:
        _ = reader.topics
    assert info.value.args == ("Ros1Reader is not open.",)
    reader.open()
    with pytest.raises(AnyReaderError) as info:
        reader.open()
    assert info.value.args == ("Ros1Reader is already open.",)
    assert reader.readers[0].bio is not None
    reader.close()
    assert reader.readers[0].bio is None and reader.connections == []
    with pytest.raises(AnyReaderError, match="not open"):
        reader.close()
    with pytest.raises(AnyReaderError, match="at least one path"):
        Ros1Reader([])
    with pytest.raises(FileNotFoundError, match="missing"):
        Ros1Reader([tmp_path / "none.bag"])


def test_connections_without_definitions(tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """rosbags 0.10's empty ``msgdef`` on every connection (0.11 always has a definition):
    AnyReader's refusal, without its advice (a default typestore) that does not apply."""
    path = write(tmp_path / "r.bag", "ros1", _messages("ros1", range(1)))
    monkeypatch.setattr(ros1_reader, "definition", lambda connection: None)
    with pytest.raises(DataError) as info, Recording(path):
        pass
    assert str(info.value) == (f"{path}: cannot read the recording (corrupt, truncated or not a "
                               "bag?): AnyReaderError: Bag contains no type definitions.")


def test_a_damaged_second_file_closes_the_first(tmp_path: Path) -> None:
    good = write(tmp_path / "a.bag", "ros1", _messages("ros1", range(2)))
    bad = tmp_path / "b.bag"
    bad.write_bytes(good.read_bytes()[:100])
    reader = Ros1Reader([good, bad])
    with pytest.raises(AnyReaderError):
        reader.open()
    assert [r.bio for r in reader.readers] == [None, None] and reader.stack is None


def test_the_definition_of_rosbags_0_10_and_0_11(tmp_path: Path) -> None:
    """rosbags 0.10 gives ``msgdef`` as the text ('' for none), 0.11 a MessageDefinition."""
    path = write(tmp_path / "r.bag", "ros1", _messages("ros1", range(1)))
    with Ros1Reader([path]) as reader:
        connection = reader.connections[0]
    text = connection.msgdef.data
    assert text.startswith("std_msgs/Header header") and definition(connection) == text
    assert definition(connection._replace(msgdef=text)) == text
    assert definition(connection._replace(msgdef="")) is None
    none = type(connection.msgdef)(type(connection.msgdef.format).NONE, "")
    assert definition(connection._replace(msgdef=none)) is None


def test_a_serde_error_is_anyreaders(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rosbags' ROS1 deserializers raise no SerdeError today (their serializers do); one
    would be AnyReader's AnyReaderError with its arguments, as AnyReader.deserialize gives."""
    path = write(tmp_path / "r.bag", "ros1", _messages("ros1", range(1)))

    def failing(rawdata: bytes, typ: str) -> object:
        raise SerdeError("Unexpected array length")

    with Ros1Reader([path]) as reader:
        monkeypatch.setattr(reader.typestore, "deserialize_ros1", failing)
        with pytest.raises(AnyReaderError) as info:
            reader.deserialize(b"", TS)
    assert info.value.args == ("Unexpected array length",)

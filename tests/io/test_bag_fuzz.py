"""Damaged bags: flipped bytes and truncations of small bags written by rosbags' writers.

Whatever the damage, reading ends in the package's own error (a :class:`CalibError`, one line)
or in streams; never in a reader's exception (``OverflowError``, ``MemoryError``,
``struct.error``, ...) or a crash."""

from __future__ import annotations

import shutil
import tempfile
from functools import cache
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from casadi_calib.errors import CalibError
from casadi_calib.io import JointTopic, PoseTopic, Recording, WrenchTopic
from tests.io.conftest import FORMATS, Builder, Message, write

T0 = 1_700_000_000_000_000_000
REQUESTS = {
    "tool": PoseTopic("/vicon/tool/tool"),
    "q": JointTopic("/joint_states", ["a", "b"]),
    "ft": WrenchTopic("/ft"),
}


def _messages(fmt: str) -> list[Message]:
    b = Builder(fmt)
    out: list[Message] = []
    for i in range(12):
        t = T0 + i * 10_000_000
        out.append(("/vicon/tool/tool", "geometry_msgs/msg/TransformStamped", t,
                    b.transform(t, [0.1 * i, 0, 0], [0, 0, 0, 1])))
        out.append(("/joint_states", "sensor_msgs/msg/JointState", t + 1,
                    b.joints(t, ["a", "b"], [0.01 * i, -0.02 * i])))
        out.append(("/ft", "geometry_msgs/msg/WrenchStamped", t + 2,
                    b.wrench(t, [1, 2, 3], [0.1, 0.2, 0.3])))
    return out


@cache
def _original(fmt: str) -> Path:
    """The intact bag of a format (written once per test session)."""
    folder = Path(tempfile.mkdtemp(prefix=f"fuzz-{fmt}-"))
    return write(folder / ("rec.bag" if fmt == "ros1" else "rec"), fmt, _messages(fmt))


def _storage(path: Path) -> Path:
    """The file holding the messages: the .bag itself, or a ROS2 bag's .db3 / .mcap."""
    if path.is_file():
        return path
    return next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))


def _read(path: Path) -> None:
    with Recording(path, progress=False) as rec:
        rec.read(REQUESTS)


def test_the_intact_bags_read() -> None:
    for fmt in FORMATS:
        _read(_original(fmt))


damage = st.tuples(
    st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)),
             min_size=0, max_size=4),
    st.one_of(st.none(), st.floats(0.0, 1.0, exclude_max=True)),
)


@pytest.mark.parametrize("fmt", FORMATS)
@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(change=damage)
def test_damaged_bag_gives_the_package_error_or_streams(
    fmt: str, change: tuple[list[tuple[float, int]], float | None]
) -> None:
    flips, cut = change
    original = _original(fmt)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / original.name
        if original.is_dir():
            shutil.copytree(original, copy)
        else:
            shutil.copy(original, copy)
        storage = _storage(copy)
        data = bytearray(storage.read_bytes())
        for where, mask in flips:
            data[int(where * len(data))] ^= mask
        if cut is not None:
            data = data[: int(cut * len(data))]
        storage.write_bytes(bytes(data))
        try:
            _read(copy)
        except CalibError as err:
            assert "\n" not in str(err), str(err)


@pytest.mark.parametrize("error", [OverflowError("int too big to convert"), MemoryError()])
@pytest.mark.parametrize("fmt", FORMATS)
def test_any_reader_exception_becomes_one_data_error(fmt: str, error: Exception) -> None:
    from collections.abc import Iterator
    from typing import Any

    from casadi_calib.errors import DataError

    path = _original(fmt)

    def messages(*args: Any, **kwargs: Any) -> Iterator[Any]:
        yield from list(intact(*args, **kwargs))[:5]
        raise error

    with Recording(path, progress=False) as rec:
        reader = rec.reader.readers[0]
        intact = reader.messages
        reader.messages = messages  # type: ignore[method-assign]
        with pytest.raises(DataError) as info:
            rec.read(REQUESTS)
    text = str(info.value)
    assert text.startswith(f"{path}: cannot read messages") and "\n" not in text
    assert "after topic /joint_states: message 1" in text and type(error).__name__ in text

"""Bad input: each case is one DataError line naming the file, topic and message at fault."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io import JointStream, JointTopic, PoseTopic, Recording, find_static_windows
from tests.io.conftest import Builder, Message, write

MakeBag = Callable[[Sequence[Message]], Path]
T0 = 1_700_000_000_000_000_000
TS = "geometry_msgs/msg/TransformStamped"


def one_line_error(call: Callable[[], object], *needles: str) -> str:
    with pytest.raises(DataError) as info:
        call()
    text = str(info.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, f"{needle!r} not in {text!r}"
    return text


def poses_bag(
    bag: MakeBag,
    fmt: str,
    quats: Sequence[Sequence[float]],
    stamps: Sequence[int] | None = None,
    positions: Sequence[Sequence[float]] = (),
) -> Path:
    b = Builder(fmt)
    stamps = stamps if stamps is not None else [T0 + i * 5_000_000 for i in range(len(quats))]
    positions = positions or [[0.0, 0.0, 0.0]] * len(quats)
    return bag(
        [
            ("/vicon/obj/obj", TS, T0 + i * 5_000_000, b.transform(t, p, q))
            for i, (t, p, q) in enumerate(zip(stamps, positions, quats, strict=True))
        ]
    )


def read_poses(path: Path) -> Callable[[], object]:
    def call() -> object:
        with Recording(path) as rec:
            return rec.poses("/vicon/obj/obj")

    return call


def test_missing_file(tmp_path: Path) -> None:
    one_line_error(lambda: Recording(tmp_path / "nope.bag"), "nope.bag", "no such file")


@pytest.mark.parametrize("cut", [0.5, 0.97])
def test_truncated_bag(tmp_path: Path, fmt: str, cut: float) -> None:
    b = Builder(fmt)
    msgs: list[Message] = [
        ("/vicon/obj/obj", TS, T0 + i, b.transform(T0 + i, [i, 0, 0], [0, 0, 0, 1]))
        for i in range(2000)
    ]
    path = write(tmp_path / ("rec.bag" if fmt == "ros1" else "rec"), fmt, msgs)
    files = [path] if path.is_file() else [p for p in path.iterdir() if p.suffix != ".yaml"]
    for f in files:
        size = f.stat().st_size
        with open(f, "r+b") as handle:
            handle.truncate(int(size * cut))
    one_line_error(read_poses(path), str(path))


def test_garbage_file(tmp_path: Path) -> None:
    path = tmp_path / "garbage.bag"
    path.write_bytes(os.urandom(5000))
    one_line_error(read_poses(path), "garbage.bag", "cannot read")
    mcap = tmp_path / "garbage.mcap"
    mcap.write_bytes(b"\x89MCAP0\r\n" + os.urandom(5000))
    one_line_error(read_poses(mcap), "garbage.mcap")


def test_empty_bag(bag: MakeBag) -> None:
    one_line_error(read_poses(bag([])), "empty")


def test_missing_topic_lists_the_topics(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag(
        [
            ("/vicon/tool/tool", TS, T0, b.transform(T0, [0, 0, 0], [0, 0, 0, 1])),
            ("/joint_states", "sensor_msgs/msg/JointState", T0, b.joints(T0, ["a"], [0])),
        ]
    )
    one_line_error(
        read_poses(path),
        "no topic /vicon/obj/obj",
        "/vicon/tool/tool (geometry_msgs/msg/TransformStamped)",
        "/joint_states (sensor_msgs/msg/JointState)",
        "did you mean /vicon/tool/tool",
    )


def test_wrong_message_type(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag([("/vicon/obj/obj", "sensor_msgs/msg/JointState", T0, b.joints(T0, ["a"], [0]))])
    one_line_error(
        read_poses(path),
        "/vicon/obj/obj",
        "sensor_msgs/msg/JointState",
        "geometry_msgs/msg/TransformStamped",
    )


@pytest.mark.parametrize(
    ("q", "what"), [([0, 0, 0, 0], "zero quaternion"), ([0, 0, 0, 2], "non-unit quaternion")]
)
def test_bad_quaternion(bag: MakeBag, fmt: str, q: list[float], what: str) -> None:
    path = poses_bag(bag, fmt, [[0, 0, 0, 1], [0, 0, 0, 1], q, q])
    one_line_error(
        read_poses(path), str(path), "/vicon/obj/obj", "message 2", what, "(2 such messages"
    )


def test_nan_values(bag: MakeBag, fmt: str) -> None:
    path = poses_bag(bag, fmt, [[0, 0, 0, 1]] * 3, positions=[[0, 0, 0], [0, np.nan, 0], [0, 0, 0]])
    one_line_error(read_poses(path), "/vicon/obj/obj", "message 1", "non-finite position")


@pytest.mark.parametrize(
    ("stamps", "what"), [([0, 5, 3, 8], "decreasing stamp"), ([0, 5, 5, 8], "duplicate stamp")]
)
def test_bad_stamps(bag: MakeBag, fmt: str, stamps: list[int], what: str) -> None:
    path = poses_bag(bag, fmt, [[0, 0, 0, 1]] * 4, stamps=[T0 + s * 1_000_000 for s in stamps])
    text = one_line_error(read_poses(path), "/vicon/obj/obj", "message 2", what)
    assert "1700000000.003000000 s" in text or "1700000000.005000000 s" in text


def test_joint_names_missing(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag(
        [
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                T0 + i,
                b.joints(T0 + i, ["a", "b"] if i != 3 else ["a"], [0, 0] if i != 3 else [0]),
            )
            for i in range(5)
        ]
    )

    def call() -> object:
        with Recording(path) as rec:
            return rec.read({"q": JointTopic("/joint_states", ["b", "a"])})

    one_line_error(
        call, "/joint_states", "message 3", "joints missing from the message: b", "it has: a"
    )
    with Recording(path) as rec, pytest.raises(DataError, match="shoulder"):
        rec.read({"q": JointTopic("/joint_states", ["shoulder"])})


@pytest.mark.parametrize("requested", [["b", "a"], ["a"], None])
def test_duplicate_joint_name(bag: MakeBag, fmt: str, requested: list[str] | None) -> None:
    b = Builder(fmt)
    path = bag(
        [
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                T0 + i,
                b.joints(T0 + i, ["a", "b"] if i != 2 else ["a", "b", "a"], [0.0] * (2 + (i == 2))),
            )
            for i in range(4)
        ]
    )

    def call() -> object:
        with Recording(path) as rec:
            return rec.read({"q": JointTopic("/joint_states", requested)})

    one_line_error(call, "/joint_states", "message 2", "names joints more than once: a")


def test_no_static_window_says_what_excluded_the_candidates() -> None:
    t = T0 + np.arange(0, 10_000_000_000, 8_000_000)
    moving = JointStream(t, ("a",), np.sin(np.arange(t.size) / 50.0)[:, None], topic="/js")
    search = find_static_windows([moving])
    text = one_line_error(
        lambda: search.require(1, "test.bag: arm"),
        "test.bag",
        "no static window",
        "/js joint speed > 0.01 rad/s for",
    )
    still = JointStream(
        t, ("a",), np.where(np.arange(t.size) % 300 < 200, 0.0, 1.0)[:, None], topic="/js"
    )
    short = find_static_windows([still])
    assert len(short.windows) == 0
    assert "shorter than dwell 2 s after settle 0.5 s" in short.summary
    assert text


def test_pose_topic_with_unknown_type_in_bag_is_named(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag([("/s", "std_msgs/msg/String", T0, b.types["std_msgs/msg/String"]("x"))])

    def call() -> object:
        with Recording(path) as rec:
            return rec.read({"p": PoseTopic("/s")})

    one_line_error(call, "/s", "std_msgs/msg/String")


def test_corrupt_message_bytes(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Writer1

    from tests.io.conftest import store

    b = Builder("ros1")
    good = bytes(store("ros1").serialize_ros1(b.transform(T0, [0, 0, 0], [0, 0, 0, 1]), TS))
    broken = good[:12] + (10_000).to_bytes(4, "little") + good[16:]  # frame_id "length" 10 kB
    path = tmp_path / "broken.bag"
    with Writer1(path) as writer:
        conn = writer.add_connection("/vicon/obj/obj", TS, typestore=store("ros1"))
        for i, raw in enumerate([good, good, broken, good]):
            writer.write(conn, T0 + i, raw)
    one_line_error(
        read_poses(path),
        "broken.bag",
        "/vicon/obj/obj",
        "message 2",
        "corrupt geometry_msgs/msg/TransformStamped",
    )


def test_a_fifo_or_a_symlink_loop_is_refused_before_it_is_opened(tmp_path: Path) -> None:
    """A FIFO given as a bag would block the reader for ever: refused by its type, unopened;
    a symbolic-link loop is named too."""
    os.mkfifo(tmp_path / "fifo.bag")
    with pytest.raises(DataError) as info:
        Recording(tmp_path / "fifo.bag")
    assert str(info.value) == (f"{tmp_path / 'fifo.bag'}: cannot read the recording: it is a "
                               "FIFO, not a regular file")
    (tmp_path / "loop.bag").symlink_to(tmp_path / "loop.bag")
    with pytest.raises(DataError) as info:
        Recording(tmp_path / "loop.bag")
    assert str(info.value) == (f"{tmp_path / 'loop.bag'}: cannot read the recording: Too many "
                               "levels of symbolic links")

"""Reading streams from ROS1, ROS2 sqlite3 and mcap bags written with rosbags."""

from __future__ import annotations

import copy
import io
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.errors import DataError, InputError
from casadi_calib.io import (
    JointTopic,
    PoseStream,
    PoseTopic,
    Recording,
    TfLookup,
    WrenchStream,
    WrenchTopic,
)
from casadi_calib.io.progress import Progress
from tests.io.conftest import Builder, Message

MakeBag = Callable[[Sequence[Message]], Path]
T0 = 1_700_000_000_000_000_000
TS = "geometry_msgs/msg/TransformStamped"


def unit(q: Sequence[float]) -> list[float]:
    a = np.asarray(q, float)
    return list(a / np.linalg.norm(a))


def test_fixed_layout_topics(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    rng = np.random.default_rng(1)
    p, q = rng.normal(size=(50, 3)), rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    msgs: list[Message] = []
    for i in range(50):
        t = T0 + i * 5_000_000
        msgs.append(("/vicon/obj/obj", TS, t + 1_000_000, b.transform(t, p[i], q[i])))
        msgs.append(("/pose", "geometry_msgs/msg/PoseStamped", t + 2, b.pose(t, p[i], q[i])))
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t + 3, b.odometry(t, p[i], q[i])))
        msgs.append(
            (
                "/amcl",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                t + 3,
                b.pose_with_covariance(t, p[i], q[i]),
            )
        )
        msgs.append(("/ft", "geometry_msgs/msg/WrenchStamped", t + 4, b.wrench(t, p[i], -p[i])))
        msgs.append(
            ("/camera", "std_msgs/msg/String", t + 5, b.types["std_msgs/msg/String"]("x" * 100))
        )
    path = bag(msgs)
    with Recording(path) as rec:
        assert rec.topics["/camera"] == "std_msgs/msg/String"
        s = rec.read(
            {
                "v": PoseTopic("/vicon/obj/obj"),
                "p": PoseTopic("/pose"),
                "o": PoseTopic("/odom"),
                "a": PoseTopic("/amcl"),
                "f": WrenchTopic("/ft"),
            }
        )
        recv = rec.poses("/vicon/obj/obj", stamp="receive")
    for key in "vpoa":
        stream = s[key]
        assert isinstance(stream, PoseStream)
        np.testing.assert_array_equal(stream.t_ns, T0 + np.arange(50) * 5_000_000)
        np.testing.assert_allclose(stream.position, p, rtol=0, atol=0)
        np.testing.assert_allclose(stream.quat_xyzw, q, rtol=0, atol=1e-15)
    assert s["v"].frame_id == "world" and s["v"].child_frame_id == "vicon/obj/obj"
    assert s["o"].child_frame_id == "base_link"
    np.testing.assert_array_equal(recv.t_ns, T0 + np.arange(50) * 5_000_000 + 1_000_000)
    wrench = s["f"]
    np.testing.assert_array_equal(wrench.force, p)
    np.testing.assert_array_equal(wrench.torque, -p)


def test_joint_states_mapped_by_name_even_when_the_order_changes(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    names = ["c", "a", "b", "gripper"]
    msgs: list[Message] = []
    for i in range(30):
        order = names if i < 10 else (names[::-1] if i < 20 else names[1:] + names[:1])
        value = {n: 10 * i + k for k, n in enumerate(names)}
        msgs.append(
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                T0 + i,
                b.joints(
                    T0 + i,
                    order,
                    [value[n] for n in order],
                    [-value[n] for n in order] if i != 25 else (),
                ),
            )
        )
    with Recording(bag(msgs)) as rec:
        joints = rec.joints("/joint_states", ["a", "b"])
        everything = rec.joints("/joint_states")
    assert joints.names == ("a", "b")
    np.testing.assert_array_equal(joints.position[:, 0], 10 * np.arange(30) + 1)
    np.testing.assert_array_equal(joints.position[:, 1], 10 * np.arange(30) + 2)
    assert joints.velocity is None  # one message came without velocities
    assert everything.names == tuple(names)


def test_joint_velocities_kept_when_always_present(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    msgs: list[Message] = [
        (
            "/js",
            "sensor_msgs/msg/JointState",
            T0 + i,
            b.joints(T0 + i, ["x", "y"], [i, 2 * i], [0.5, 1.5]),
        )
        for i in range(5)
    ]
    with Recording(bag(msgs)) as rec:
        joints = rec.joints("/js", ["y"])
    assert joints.velocity is not None
    np.testing.assert_array_equal(joints.velocity[:, 0], 1.5)


def test_tf_tree_composed_over_time(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    # world -> base (dynamic, 100 Hz), base -> arm (static), arm -> tool (dynamic, 20 Hz)
    C_ba = lie.rpy_to_rotation(np.array([0.1, -0.2, 0.3]))
    q_ba = lie.rotation_to_quat_xyzw(C_ba)
    msgs: list[Message] = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            T0,
            b.tf([b.transform(T0, [0.1, 0.2, 0.3], q_ba, "base", "arm")]),
        )
    ]
    for i in range(101):
        t = T0 + i * 10_000_000
        yaw = 0.01 * i
        q = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
        msgs.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t,
                b.tf([b.transform(t, [0.01 * i, 0, 0], q, "/world", "base")]),
            )
        )
        if i % 5 == 0:
            msgs.append(
                (
                    "/tf",
                    "tf2_msgs/msg/TFMessage",
                    t + 1,
                    b.tf([b.transform(t, [0, 0, 0.5 + 0.001 * i], [0, 0, 0, 1], "arm", "tool")]),
                )
            )
    with Recording(bag(msgs)) as rec:
        T = rec.transform("tool", "world")
        inverse = rec.read({"x": TfLookup("world", "tool")})["x"]
    np.testing.assert_array_equal(T.t_ns, T0 + np.arange(0, 101, 5) * 10_000_000)
    i = np.arange(0, 101, 5)
    yaw = 0.01 * i
    T_wb = lie.transform(
        lie.rpy_to_rotation(np.column_stack([0 * yaw, 0 * yaw, yaw])),
        np.column_stack([0.01 * i, 0 * i, 0 * i]),
    )
    T_ba = lie.transform(C_ba, np.array([0.1, 0.2, 0.3]))
    T_at = lie.transform(
        np.broadcast_to(np.eye(3), (i.size, 3, 3)), np.column_stack([0 * i, 0 * i, 0.5 + 0.001 * i])
    )
    expected = T_wb @ T_ba @ T_at
    np.testing.assert_allclose(T.matrices(), expected, atol=1e-12)
    assert isinstance(inverse, PoseStream)
    np.testing.assert_allclose(
        inverse.matrices() @ expected, np.broadcast_to(np.eye(4), expected.shape), atol=1e-12
    )


def test_several_files_make_one_recording(tmp_path: Path) -> None:
    from tests.io.conftest import write

    b = Builder("ros1")
    parts = []
    for k in range(3):
        msgs: list[Message] = [
            ("/v", TS, T0 + 10 * i, b.transform(T0 + 10 * i, [i, 0, 0], [0, 0, 0, 1]))
            for i in range(5 * k, 5 * k + 5)
        ]
        parts.append(write(tmp_path / f"part_{k}.bag", "ros1", msgs))
    with Recording(parts[::-1]) as rec:
        poses = rec.poses("/v")
    np.testing.assert_array_equal(poses.position[:, 0], np.arange(15))


def test_progress_bar_draws_only_after_the_delay() -> None:
    out = io.StringIO()
    bar = Progress(100, "reading x.bag", enabled=True, delay_s=0.0, stream=out)
    bar.update(50)
    bar.close(100)
    assert "100.0%" in out.getvalue() and "reading x.bag" in out.getvalue()
    quiet = io.StringIO()
    late = Progress(100, "reading x.bag", enabled=True, delay_s=60.0, stream=quiet)
    late.update(50)
    late.close(100)
    assert quiet.getvalue() == ""
    assert Progress(1, "x", stream=io.StringIO()).enabled is False  # not a terminal


def test_unit_quaternions_are_normalised(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    q = np.array([0.1, 0.2, 0.3, 0.9])
    q = q / np.linalg.norm(q) * (1 + 5e-4)
    with Recording(bag([("/v", TS, T0, b.transform(T0, [0, 0, 0], q))])) as rec:
        poses = rec.poses("/v")
    assert abs(np.linalg.norm(poses.quat_xyzw[0]) - 1) < 1e-15
    assert pytest.approx(unit(q)) == poses.quat_xyzw[0].tolist()


def test_a_topic_is_requested_one_way(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag([("/js", "sensor_msgs/msg/JointState", T0, b.joints(T0, ["x", "y"], [1, 2]))])
    with Recording(path) as rec:
        same = rec.read({"a": JointTopic("/js", ["x"]), "b": JointTopic("/js", ("x",))})
        assert same["a"].names == same["b"].names == ("x",)
        with pytest.raises(InputError, match="requested twice"):
            rec.read({"a": JointTopic("/js", ["x"]), "b": JointTopic("/js", ["y"])})
        with pytest.raises(InputError, match="stamp must be"):
            rec.read({"a": JointTopic("/js")}, stamp="bag")  # type: ignore[arg-type]


def test_receive_time_bounds(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag(
        [("/v", TS, T0 + 10 * i, b.transform(T0 + i, [i, 0, 0], [0, 0, 0, 1])) for i in range(10)]
    )
    with Recording(path) as rec:
        part = rec.read({"v": PoseTopic("/v")}, start_ns=T0 + 30, stop_ns=T0 + 70)["v"]
    np.testing.assert_array_equal(part.t_ns, T0 + np.arange(3, 7))


def _poses(b: Builder, stamps: Sequence[int]) -> list[Message]:
    """One TransformStamped per header stamp, received 10 ns apart, x = its index."""
    return [("/v", TS, T0 + 10 * i, b.transform(t, [i, 0, 0], [0, 0, 0, 1]))
            for i, t in enumerate(stamps)]


def test_a_topic_of_two_types_is_refused(tmp_path: Path) -> None:
    from tests.io.conftest import write

    b = Builder("ros1")
    path = write(tmp_path / "r.bag", "ros1", [
        ("/v", TS, T0, b.transform(T0, [0, 0, 0], [0, 0, 0, 1])),
        ("/v", "geometry_msgs/msg/PoseStamped", T0 + 1, b.pose(T0, [0, 0, 0], [0, 0, 0, 1]))])
    with Recording(path) as rec, pytest.raises(DataError) as info:
        rec.poses("/v")
    assert str(info.value) == (f"{path}: topic /v carries several types: "
                               "geometry_msgs/msg/PoseStamped, geometry_msgs/msg/TransformStamped")


def test_a_tf_tree_on_its_static_topic_alone_and_on_no_topic(tmp_path: Path) -> None:
    from tests.io.conftest import write

    b = Builder("ros1")
    path = write(tmp_path / "r.bag", "ros1", [
        ("/tf_static", "tf2_msgs/msg/TFMessage", T0,
         b.tf([b.transform(T0, [0.1, 0.2, 0.3], [0, 0, 0, 1], "base", "arm")]))])
    with Recording(path) as rec:
        T = rec.transform("arm", "base")
        np.testing.assert_array_equal(T.position, [[0.1, 0.2, 0.3]])
        with pytest.raises(DataError) as info:
            rec.transform("arm", "base", topics=("/tf",))
    # no "did you mean": difflib's ratio of /tf to /tf_static is 2 * 3 / 13 = 0.46 < 0.6
    assert str(info.value) == (f"{path}: no topic /tf; the recording has: /tf_static "
                               "(tf2_msgs/msg/TFMessage)")


def test_receive_time_bounds_over_several_files(tmp_path: Path) -> None:
    from tests.io.conftest import write

    b = Builder("ros1")
    messages = _poses(b, [T0 + i for i in range(10)])
    parts = [write(tmp_path / f"p{k}.bag", "ros1", messages[5 * k: 5 * k + 5]) for k in (0, 1)]
    with Recording(parts) as rec:
        part = rec.read({"v": PoseTopic("/v")}, start_ns=T0 + 30, stop_ns=T0 + 70)["v"]
    np.testing.assert_array_equal(part.position[:, 0], [3, 4, 5, 6])


def test_wrenches_are_read_by_their_shorthand(bag: MakeBag, fmt: str) -> None:
    b = Builder(fmt)
    path = bag([("/ft", "geometry_msgs/msg/WrenchStamped", T0 + 5,
                 b.wrench(T0, [1, 2, 3], [4, 5, 6]))])
    with Recording(path) as rec:
        w = rec.wrenches("/ft")
        late = rec.wrenches("/ft", stamp="receive")
    assert isinstance(w, WrenchStream)
    np.testing.assert_array_equal(w.force, [[1, 2, 3]])
    np.testing.assert_array_equal(w.torque, [[4, 5, 6]])
    assert w.t_ns.tolist() == [T0] and late.t_ns.tolist() == [T0 + 5]


def test_repaired_stamps_of_a_pose_topic_are_noted(tmp_path: Path) -> None:
    from tests.io.conftest import write

    path = write(tmp_path / "r.bag", "ros1", _poses(Builder("ros1"), [T0, T0 + 2, T0 + 1, T0 + 3]))
    with Recording(path) as rec:
        poses = rec.read({"v": PoseTopic("/v")}, stamps="repair")["v"]
        (note,) = rec.notes
    assert poses.t_ns.tolist() == [T0, T0 + 2, T0 + 3]
    assert note.startswith(f"{path}: topic /v: message 2 ")
    assert note.endswith(": stamps repaired: dropped 1 of 4 messages (0 duplicate, 1 decreasing "
                         "stamps; the first at message 2)")


class _Failing:
    """A reader yielding ``good`` messages of a real one, then raising ``ValueError``."""

    def __init__(self, real: object, good: int) -> None:
        self.real, self.good = real, good

    def messages(self, connections: object, start: object = None,
                 stop: object = None) -> Iterator[tuple[object, int, bytes]]:
        for k, message in enumerate(self.real.messages(connections, start=start, stop=stop)):
            if k == self.good:
                raise ValueError("boom")
            yield message


class _Copying:
    """A reader yielding copies of its connections (rosbags' own keep them)."""

    def __init__(self, real: object) -> None:
        self.real = real

    def messages(self, connections: object, start: object = None,
                 stop: object = None) -> Iterator[tuple[object, int, bytes]]:
        for connection, t, raw in self.real.messages(connections, start=start, stop=stop):
            yield copy.copy(connection), t, raw


@pytest.mark.parametrize(("good", "after"), [(0, ""), (2, " after topic /v: message 1")])
def test_a_reader_failing_mid_file_names_the_last_message_read(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, good: int, after: str) -> None:
    from tests.io.conftest import write

    path = write(tmp_path / "r.bag", "ros1", _poses(Builder("ros1"), [T0 + i for i in range(4)]))
    with Recording(path) as rec:
        monkeypatch.setattr(rec.reader, "readers", [_Failing(rec.reader.readers[0], good)])
        with pytest.raises(DataError) as info:
            rec.poses("/v")
    assert str(info.value) == (f"{path}: cannot read messages (corrupt or truncated file?)"
                               f"{after}: ValueError: boom")


def test_copies_of_the_connections_reach_their_topic(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.io.conftest import write

    path = write(tmp_path / "r.bag", "ros1", _poses(Builder("ros1"), [T0 + i for i in range(4)]))
    with Recording(path) as rec:
        monkeypatch.setattr(rec.reader, "readers", [_Copying(rec.reader.readers[0])])
        poses = rec.poses("/v")
    np.testing.assert_array_equal(poses.position[:, 0], [0, 1, 2, 3])


def test_a_batch_that_fails_to_decode_is_named_by_its_messages(tmp_path: Path) -> None:
    class Collector:
        topic, msgtype, flushed = "/v", "geometry_msgs/msg/PoseStamped", 5
        pending = [(b"", 0)] * 3

        def flush(self) -> None:
            raise ValueError("bad")

    (tmp_path / "r.bag").write_bytes(b"")
    collector = Collector()
    with pytest.raises(DataError) as info:
        Recording(tmp_path / "r.bag")._flush(collector)  # type: ignore[arg-type]
    assert str(info.value) == (f"{tmp_path / 'r.bag'}: topic /v: messages 5 to 7: corrupt "
                               "geometry_msgs/msg/PoseStamped messages: ValueError: bad")
    assert collector.pending == []

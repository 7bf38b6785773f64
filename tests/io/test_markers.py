"""io/markers.py: several named markers of vicon_bridge Markers messages (mm), read from small
ROS1 bags written here; the expected positions are the written millimetres / 1000."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io.bags import Recording
from casadi_calib.io.markers import read_marker_set
from casadi_calib.simulate.lab import T0_NS, header, write_ros1
from casadi_calib.simulate.markers import _store

TOPIC = "/vicon/markers"


def _bag(path: Path, frames: list[list[tuple[str, str, tuple[float, float, float], bool]]]
         ) -> Path:
    """One Markers message per frame, 10 ms apart; each marker (subject, name, mm, occluded)."""
    store = _store()
    ts = store.types
    Marker, Point = ts["vicon_bridge/msg/Marker"], ts["geometry_msgs/msg/Point"]
    messages: list[tuple[str, str, int, Any]] = []
    for i, frame in enumerate(frames):
        t_ns = T0_NS + i * 10_000_000
        markers = [Marker(marker_name=n, subject_name=s, segment_name=s,
                          translation=Point(x=p[0], y=p[1], z=p[2]), occluded=o)
                   for s, n, p, o in frame]
        messages.append((TOPIC, "vicon_bridge/msg/Markers", t_ns + 1000,
                         ts["vicon_bridge/msg/Markers"](header=header(store, t_ns, "world"),
                                                        frame_number=i, markers=markers)))
    write_ros1(path, messages, store)
    return path


def _frame(i: int, occluded: str = "", drop: str = "") -> list[Any]:
    out = [("tool", "a", (1000.0 + i, 2.0, 3.0), occluded == "a"),
           ("tool", "b", (-5.0, 400.0 + i, 7.5), occluded == "b"),
           ("wand", "w1", (0.0, 0.0, 0.0), False),
           ("", "", (9.0, 9.0, 9.0), False)]
    return [m for m in out if m[1] != drop]


def test_each_named_marker_is_its_own_stream_in_metres(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i, occluded="b" if i in (2, 3) else "")
                                     for i in range(6)])
    notes: list[str] = []
    with Recording([path]) as rec:
        a, b = read_marker_set(rec, TOPIC, ["a", "tool/b"], notes=notes)
    assert a.position.shape == (6, 3) and b.position.shape == (4, 3)
    np.testing.assert_allclose(a.position, [[1.0 + 1e-3 * i, 2e-3, 3e-3] for i in range(6)],
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.position[:, 1], [0.4, 0.401, 0.404, 0.405], rtol=0, atol=1e-15)
    assert list((b.t_ns - T0_NS) // 10_000_000) == [0, 1, 4, 5]  # occluded frames skipped
    np.testing.assert_array_equal(a.quat_xyzw, np.tile([0.0, 0.0, 0.0, 1.0], (6, 1)))
    assert notes == [f"{path}: topic {TOPIC}: marker 'tool/b' occluded in 2 of 6 messages "
                     "(skipped)"]


def test_a_subject_name_with_a_slash_keeps_its_marker_names(tmp_path: Path) -> None:
    """A subject ``robot/tool`` (a name vicon_bridge passes on as given): its marker ``a`` is
    found by ``a`` and by ``robot/tool/a``, the positions as written (mm to m by hand).
    Splitting ``robot/tool/a`` at its first slash took ``tool/a`` for the marker's name and
    refused ``a`` as never listed."""
    frames = [[("robot/tool", "a", (1000.0 + i, 2.0, 3.0), False)] for i in range(4)]
    path = _bag(tmp_path / "m.bag", frames)
    with Recording([path]) as rec:
        a, full = read_marker_set(rec, TOPIC, ["a", "robot/tool/a"])
    expected = [[1.0 + 1e-3 * i, 2e-3, 3e-3] for i in range(4)]
    np.testing.assert_allclose(a.position, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(full.position, expected, rtol=0, atol=1e-15)


def test_a_marker_never_listed_names_the_topics_markers(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i) for i in range(3)])
    with Recording([path]) as rec, pytest.raises(DataError) as err:
        read_marker_set(rec, TOPIC, ["a", "tool_c"])
    assert str(err.value) == (f"{path}: topic {TOPIC}: no message lists marker 'tool_c' "
                              "(data.tool_markers); the topic's markers: tool/a, tool/b, "
                              "wand/w1")


def test_a_marker_missing_from_one_message_names_it(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i, drop="b" if i == 2 else "") for i in range(4)])
    with Recording([path]) as rec, pytest.raises(DataError) as err:
        read_marker_set(rec, TOPIC, ["a", "b"])
    text = str(err.value)
    assert text.startswith(f"{path}: topic {TOPIC}: message 2 (stamp ")
    assert "marker 'b' of data.tool_markers is not listed (the message lists: tool/a, " in text
    assert "\n" not in text and "leave the marker out" in text


def test_a_marker_always_occluded_and_a_wrong_type(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i, occluded="a") for i in range(3)])
    with Recording([path]) as rec, pytest.raises(DataError, match=r"marker 'a' is occluded "
                                                 r"in every message: leave it out"):
        read_marker_set(rec, TOPIC, ["a", "b"])
    with Recording([path]) as rec, pytest.raises(DataError, match=r"no topic /x; the "
                                                 r"recording has: /vicon/markers"):
        read_marker_set(rec, "/x", ["a"])


def test_read_points_takes_a_named_or_the_one_unlabelled_marker(tmp_path: Path) -> None:
    from casadi_calib.io.markers import read_points

    free_marker = ("", "", (9.0, 9.0, 9.0), False)  # unlabelled (`_frame` drops it)
    path = _bag(tmp_path / "m.bag", [[*_frame(i, occluded="a" if i == 1 else ""), free_marker]
                                     for i in range(3)])
    with Recording([path]) as rec:
        a = read_points(rec, TOPIC, "a")
        b = read_points(rec, TOPIC, "tool/b", stamp="receive")
        free = read_points(rec, TOPIC)
    np.testing.assert_allclose(a.position, [[1.0, 2e-3, 3e-3], [1.002, 2e-3, 3e-3]],
                               rtol=0, atol=1e-15)
    assert list(a.t_ns - T0_NS) == [0, 20_000_000]  # the occluded frame skipped
    assert (a.frame_id, a.child_frame_id, a.topic) == ("world", "a", TOPIC)
    np.testing.assert_allclose(b.position, [[-5e-3, 0.4 + 1e-3 * i, 7.5e-3] for i in range(3)],
                               rtol=0, atol=1e-15)
    assert list(b.t_ns - T0_NS) == [1000, 10_001_000, 20_001_000]  # receive times
    np.testing.assert_allclose(free.position, np.full((3, 3), 9e-3), rtol=0, atol=1e-15)
    assert free.child_frame_id == "marker"
    np.testing.assert_array_equal(free.quat_xyzw, np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))


def test_read_points_refuses_two_unlabelled_markers_and_a_marker_never_seen(
        tmp_path: Path) -> None:
    from casadi_calib.io.markers import read_points

    two = _bag(tmp_path / "two.bag", [[*_frame(0), ("", "", (1.0, 1.0, 1.0), False),
                                       ("", "", (2.0, 1.0, 1.0), False)]])
    with Recording([two]) as rec, pytest.raises(DataError) as err:
        read_points(rec, TOPIC)
    assert str(err.value) == (f"{two}: topic {TOPIC}: message 0 (stamp 1700000000.000000000 s): "
                              "2 unlabelled, unoccluded markers; name the tool's with [data] "
                              'tool_marker = "name"')
    path = _bag(tmp_path / "m.bag", [_frame(i, occluded="a") for i in range(2)])
    with Recording([path]) as rec:
        with pytest.raises(DataError) as err:
            read_points(rec, TOPIC, "a")
        assert str(err.value) == f"{path}: topic {TOPIC}: no message with marker 'a'"
        with pytest.raises(DataError) as err:
            read_points(rec, TOPIC, "zz")
        assert str(err.value) == f"{path}: topic {TOPIC}: no message with marker 'zz'"
    lone = _bag(tmp_path / "lone.bag", [[("tool", "a", (1.0, 2.0, 3.0), False)]])
    with Recording([lone]) as rec, pytest.raises(DataError) as err:
        read_points(rec, TOPIC)
    assert str(err.value) == (f"{lone}: topic {TOPIC}: no message with an unlabelled, "
                              "unoccluded marker")


def test_a_marker_set_with_receive_stamps(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i) for i in range(2)])
    with Recording([path]) as rec:
        (a,) = read_marker_set(rec, TOPIC, ["tool/a"], stamp="receive")
    assert list(a.t_ns - T0_NS) == [1000, 10_001_000]
    assert (a.frame_id, a.child_frame_id) == ("world", "tool/a")


def test_point_stamped_topics_and_the_wrong_types(tmp_path: Path) -> None:
    from casadi_calib.io.markers import read_points
    from tests.io.conftest import Builder, write

    b = Builder("ros1")
    T = b.types
    point = T["geometry_msgs/msg/PointStamped"](b.header(T0_NS, "world"),
                                                T["geometry_msgs/msg/Point"](0.5, -1.0, 2.0))
    path = write(tmp_path / "p.bag", "ros1", [
        ("/p", "geometry_msgs/msg/PointStamped", T0_NS + 5, point),
        ("/x", "geometry_msgs/msg/TransformStamped", T0_NS + 6,
         b.transform(T0_NS, [0, 0, 0], [0, 0, 0, 1]))])
    with Recording([path]) as rec:
        p = read_points(rec, "/p")  # only /p's messages, not /x's
        np.testing.assert_array_equal(p.position, [[0.5, -1.0, 2.0]])
        assert p.t_ns.tolist() == [T0_NS] and p.frame_id == "world"
        with pytest.raises(DataError) as err:
            read_points(rec, "/x")
        assert str(err.value) == (f"{path}: topic /x has type geometry_msgs/msg/"
                                  "TransformStamped; expected geometry_msgs/msg/PointStamped or "
                                  "vicon_bridge/msg/Markers for a point measurement")
        with pytest.raises(DataError) as err:
            read_marker_set(rec, "/p", ["a"])
        assert str(err.value) == (f"{path}: topic /p has type geometry_msgs/msg/PointStamped: "
                                  "data.tool_markers names markers of a vicon_bridge/msg/Markers "
                                  "topic (several PointStamped topics: data.tool_topics = [...])")


def test_a_marker_set_reads_header_stamps_past_an_occluded_marker(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [_frame(i, occluded="b" if i == 1 else "")
                                     for i in range(3)])
    with Recording([path]) as rec:
        b, a = read_marker_set(rec, TOPIC, ["tool/b", "a"])
    assert list(a.t_ns - T0_NS) == [0, 10_000_000, 20_000_000]  # header stamps, a in each
    assert list(b.t_ns - T0_NS) == [0, 20_000_000]


def test_a_marker_set_of_a_topic_without_labelled_markers(tmp_path: Path) -> None:
    path = _bag(tmp_path / "m.bag", [[("", "", (1.0, 2.0, 3.0), False)]])
    with Recording([path]) as rec, pytest.raises(DataError) as err:
        read_marker_set(rec, TOPIC, ["a"])
    assert str(err.value) == (f"{path}: topic {TOPIC}: no message lists marker 'a' "
                              "(data.tool_markers); the topic's markers: no labelled marker")

"""io/collect.py: the collectors' batch sizes and the JointState messages left to rosbags'
deserializer (more layouts than templates, damaged bytes), each in a small ROS1 bag written in
the test, values and messages against what was written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer

from casadi_calib.errors import DataError
from casadi_calib.io import Recording
from casadi_calib.io.collect import BATCH_BYTES, BATCH_MESSAGES, FixedCollector
from tests.io.conftest import Builder, store, write

T0 = 1_700_000_000_000_000_000
JS = "sensor_msgs/msg/JointState"
TS = "geometry_msgs/msg/TransformStamped"


def raw_bag(path: Path, raws: list[bytes], step_ns: int = 500_000_000) -> Path:
    """A ROS1 bag of JointState messages given as bytes, received ``step_ns`` apart."""
    with Writer(path) as w:
        connection = w.add_connection("/js", JS, typestore=store("ros1"))
        for k, raw in enumerate(raws):
            w.write(connection, T0 + k * step_ns, raw)
    return path


def test_later_batches_hold_about_four_megabytes() -> None:
    b = Builder("ros1")
    for frame, expected in (("w", None), ("w" * 8000, 1024)):
        raw = bytes(store("ros1").serialize_ros1(b.transform(T0, [0, 0, 0], [0, 0, 0, 1],
                                                             frame), TS))
        collector = FixedCollector("/v", TS, False, lambda *a: None, 2)
        collector.pending.extend([(raw, T0), (raw, T0 + 1)])
        collector.flush()
        # 4 MiB // the message's size, within [1024, 16384] messages
        size = len(raw)
        assert collector.batch == (expected or min(16384, 4194304 // size))
        assert (BATCH_BYTES, BATCH_MESSAGES) == (4194304, 16384)
        assert collector.flushed == 2 and collector.pending == []


def test_an_empty_frame_id_stays_empty(tmp_path: Path) -> None:
    b = Builder("ros1")
    path = write(tmp_path / "r.bag", "ros1", [("/v", TS, T0, b.transform(T0, [0, 0, 0],
                                                                        [0, 0, 0, 1], ""))])
    with Recording(path) as rec:
        assert rec.poses("/v").frame_id == ""


@pytest.mark.parametrize(("names", "has"), [(["b"], "b"), ([], "no joints")])
def test_joints_missing_from_a_message_are_named_with_its_stamp(
        tmp_path: Path, names: list[str], has: str) -> None:
    b = Builder("ros1")
    path = write(tmp_path / "r.bag", "ros1",
                 [("/js", JS, T0 + 5, b.joints(T0, names, [1.0] * len(names)))])
    with Recording(path) as rec, pytest.raises(DataError) as info:
        rec.joints("/js", ["a"])
    assert str(info.value) == (f"{path}: topic /js: message 0 (stamp 1700000000.000000000 s): "
                               f"joints missing from the message: a (it has: {has})")


def test_layouts_beyond_the_templates_are_deserialized(tmp_path: Path) -> None:
    """Nine layouts (``a`` beside nine other names): the ninth goes to rosbags (8 templates)."""
    b = Builder("ros1")
    messages = [("/js", JS, T0 + k, b.joints(T0 + k, ["a", f"x{k}"], [0.1 * k, 5.0],
                                             [k, 0.0])) for k in range(9)]
    path = write(tmp_path / "r.bag", "ros1", messages)
    with Recording(path) as rec:
        q = rec.joints("/js", ["a"])
    np.testing.assert_array_equal(q.t_ns, T0 + np.arange(9))
    np.testing.assert_array_equal(q.position[:, 0], 0.1 * np.arange(9))
    assert q.velocity is not None
    np.testing.assert_array_equal(q.velocity[:, 0], np.arange(9))


def test_names_and_positions_of_different_counts_are_refused(tmp_path: Path) -> None:
    b = Builder("ros1")
    msg = b.joints(T0, ["a", "b"], [1.0])
    path = raw_bag(tmp_path / "r.bag", [bytes(store("ros1").serialize_ros1(msg, JS))])
    with Recording(path) as rec, pytest.raises(DataError) as info:
        rec.joints("/js")
    assert str(info.value) == (f"{path}: topic /js: message 0 (stamp 1700000000.000000000 s): "
                               "2 joint names but 1 positions")


def test_damaged_joint_bytes_are_named_with_their_receive_time(tmp_path: Path) -> None:
    b = Builder("ros1")
    good = bytes(store("ros1").serialize_ros1(b.joints(T0, ["a"], [1.0]), JS))
    path = raw_bag(tmp_path / "r.bag", [good, good[:-12]])
    with Recording(path) as rec, pytest.raises(DataError) as info:
        rec.joints("/js")
    assert str(info.value).startswith(
        f"{path}: topic /js: message 1 (received 1700000000.500000000 s): corrupt {JS} message: ")


def test_a_receive_time_is_printed_to_the_nanosecond(tmp_path: Path) -> None:
    """1700000000.001000001 s is no float64: ``t / 1e9`` printed 1700000000.000999928 s."""
    b = Builder("ros1")
    good = bytes(store("ros1").serialize_ros1(b.joints(T0, ["a"], [1.0]), JS))
    path = raw_bag(tmp_path / "r.bag", [good, good[:-12]], step_ns=1_000_001)
    with Recording(path) as rec, pytest.raises(DataError) as info:
        rec.joints("/js")
    assert f"message 1 (received 1700000000.001000001 s): corrupt {JS}" in str(info.value)

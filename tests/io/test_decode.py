"""Bulk encoders and decoders against rosbags' serializers, byte for byte and value for value."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from casadi_calib.io import decode
from casadi_calib.simulate import encode
from tests.io.conftest import Builder, store

names_st = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\0"), max_size=12)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
stamps = st.integers(min_value=0, max_value=2**31 - 1).map(lambda s: s * 1_000_000_000 + 7)


def serialize(fmt: str, msg: object, kind: str) -> bytes:
    ts = store(fmt)
    return bytes(ts.serialize_ros1(msg, kind) if fmt == "ros1" else ts.serialize_cdr(msg, kind))


@settings(max_examples=40, deadline=None)
@given(
    fmt=st.sampled_from(["ros1", "cdr"]),
    frame=names_st,
    child=names_st,
    values=st.lists(finite, min_size=7, max_size=7),
    stamp=stamps,
)
def test_transform_stamped_matches_rosbags(
    fmt: str, frame: str, child: str, values: list[float], stamp: int
) -> None:
    cdr = fmt == "cdr"
    b = Builder("ros1" if not cdr else "sqlite3")
    msg = b.transform(stamp, values[:3], values[3:], frame, child)
    reference = serialize(b.fmt, msg, "geometry_msgs/msg/TransformStamped")
    rows = encode.transform_stamped(
        np.array([stamp]), np.array([values[:3]]), np.array([values[3:]]), frame, child, cdr
    )
    assert rows[0].tobytes() == reference
    decoded = decode.decode_fixed(
        decode.Batch.from_raw([reference, reference]), "geometry_msgs/msg/TransformStamped", cdr
    )
    assert decoded.ok.all()
    assert (decoded.stamp_ns == stamp).all()
    np.testing.assert_array_equal(decoded.values[0], values)
    assert (decoded.frame_id, decoded.child_frame_id) == (frame, child)


@settings(max_examples=30, deadline=None)
@given(
    fmt=st.sampled_from(["ros1", "cdr"]),
    names=st.lists(names_st, max_size=6),
    with_velocity=st.booleans(),
    seed=st.integers(0, 1000),
)
def test_joint_state_matches_rosbags(
    fmt: str, names: list[str], with_velocity: bool, seed: int
) -> None:
    cdr = fmt == "cdr"
    b = Builder("ros1" if not cdr else "sqlite3")
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(3, len(names)))
    v = rng.normal(size=(3, len(names))) if with_velocity else None
    stamps_ns = np.array([1, 2, 3]) * 1_000_000_000 + 11
    rows = encode.joint_state(stamps_ns, names, q, v, None, "", cdr)
    raws = []
    for i in range(3):
        msg = b.joints(int(stamps_ns[i]), names, q[i], v[i] if v is not None else ())
        if not cdr:
            msg.header.seq = i
        raws.append(serialize(b.fmt, msg, "sensor_msgs/msg/JointState"))
        assert rows[i].tobytes() == raws[i]
    template = decode.joint_template(raws[0], cdr)
    assert template is not None and template.names == tuple(names)
    batch = decode.Batch.from_raw(raws)
    rows_all = np.arange(3)
    assert decode.match_template(batch, rows_all, template).all()
    t, pos, vel = decode.decode_template(batch, rows_all, template, cdr)
    np.testing.assert_array_equal(t, stamps_ns)
    np.testing.assert_array_equal(pos, q)
    if with_velocity and names:
        assert vel is not None
        np.testing.assert_array_equal(vel, v)
    else:
        assert vel is None


def test_other_layouts_do_not_match_a_template() -> None:
    rows = encode.joint_state(np.array([5, 6]), ["a", "b"], np.ones((2, 2)), cdr=False)
    other = encode.joint_state(np.array([7]), ["b", "a"], np.ones((1, 2)), cdr=False)
    template = decode.joint_template(rows[0].tobytes(), False)
    assert template is not None
    batch = decode.Batch.from_raw([rows[0].tobytes(), other[0].tobytes(), rows[1].tobytes()])
    hit = decode.match_template(batch, np.arange(3), template)
    assert hit.tolist() == [True, False, True]


def test_unvouched_messages_are_left_to_rosbags() -> None:
    kind = "geometry_msgs/msg/PoseStamped"
    good = encode.pose_stamped(np.array([3]), np.zeros((1, 3)), np.eye(4)[3:], "map", True)
    good_b = good[0].tobytes()
    big_endian = b"\x00\x00" + good_b[2:]
    truncated = good_b[:-8]
    decoded = decode.decode_fixed(
        decode.Batch.from_raw([good_b, big_endian, truncated]), kind, True
    )
    assert decoded.ok.tolist() == [True, False, False]


def test_wrench_and_pose_stamped_match_rosbags() -> None:
    for fmt, cdr in (("ros1", False), ("sqlite3", True)):
        b = Builder(fmt)
        wrench = serialize(
            fmt, b.wrench(9, [1, 2, 3], [4, 5, 6]), "geometry_msgs/msg/WrenchStamped"
        )
        rows = encode.wrench_stamped(
            np.array([9]), np.array([[1.0, 2, 3]]), np.array([[4.0, 5, 6]]), "ft", cdr
        )
        assert rows[0].tobytes() == wrench
        pose = serialize(fmt, b.pose(9, [1, 2, 3], [0, 0, 0, 1]), "geometry_msgs/msg/PoseStamped")
        rows = encode.pose_stamped(
            np.array([9]), np.array([[1.0, 2, 3]]), np.array([[0.0, 0, 0, 1]]), "map", cdr
        )
        assert rows[0].tobytes() == pose
        odom = serialize(fmt, b.odometry(9, [1, 2, 3], [0, 0, 0, 1]), "nav_msgs/msg/Odometry")
        decoded = decode.decode_fixed(decode.Batch.from_raw([odom]), "nav_msgs/msg/Odometry", cdr)
        assert decoded.ok.all()
        np.testing.assert_array_equal(decoded.values[0], [1, 2, 3, 0, 0, 0, 1])
        assert decoded.child_frame_id == "base_link"


def test_cdr_stamps_before_1970_are_negative_seconds() -> None:
    """CDR's ``sec`` is an int32: -2 s + 5 ns is stored as ``2**32 - 2`` and read back as -2."""
    b = Builder("sqlite3")
    t = -2 * 1_000_000_000 + 5
    pose = serialize("sqlite3", b.pose(t, [1, 2, 3], [0, 0, 0, 1]),
                     "geometry_msgs/msg/PoseStamped")
    assert int.from_bytes(pose[4:8], "little") == 2**32 - 2  # the stored bits, by hand
    decoded = decode.decode_fixed(decode.Batch.from_raw([pose]), "geometry_msgs/msg/PoseStamped",
                                  True)
    assert decoded.ok.all() and decoded.stamp_ns.tolist() == [t]
    joints = serialize("sqlite3", b.joints(t, ["a"], [0.5]), "sensor_msgs/msg/JointState")
    template = decode.joint_template(joints, True)
    assert template is not None
    stamp, position, _ = decode.decode_template(decode.Batch.from_raw([joints]), np.arange(1),
                                                template, True)
    assert stamp.tolist() == [t] and position.tolist() == [[0.5]]


def test_a_template_is_matched_across_its_chunks_of_4096_messages() -> None:
    n = 5000
    rows = encode.joint_state(np.arange(n) + 1, ["a", "b"], np.ones((n, 2)), cdr=True)
    other = encode.joint_state(np.array([7]), ["b", "a"], np.ones((1, 2)), cdr=True)
    raws = [r.tobytes() for r in rows]
    raws[4500] = other[0].tobytes()  # in the second chunk, same size, other names
    template = decode.joint_template(raws[0], True)
    assert template is not None
    hit = decode.match_template(decode.Batch.from_raw(raws), np.arange(n), template)
    assert np.flatnonzero(~hit).tolist() == [4500]

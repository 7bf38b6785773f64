"""io/streams.py on its own: streams built in the test, each value against numpy or a hand
computation and each message against the text written by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.errors import DataError
from casadi_calib.io.streams import (
    JointStream,
    PoseStream,
    WrenchStream,
    format_stamp,
    message_sigma,
)


def joints(t_ns: list[int]) -> JointStream:
    n = len(t_ns)
    return JointStream(np.array(t_ns, dtype=np.int64), ("a",), np.arange(n, dtype=float)[:, None],
                       topic="/js", source="r.bag")


def refused(stream: object) -> str:
    with pytest.raises(DataError) as info:
        stream.validated()  # type: ignore[attr-defined]
    return str(info.value)


def test_a_stamp_is_printed_as_exact_seconds_either_side_of_zero() -> None:
    assert format_stamp(3_000_000_007) == "3.000000007 s"
    assert format_stamp(-1_500_000_000) == "-1.500000000 s"


def test_between_keeps_start_and_leaves_out_stop() -> None:
    s = joints([10, 20, 30, 40])
    assert s.between(20, 40).t_ns.tolist() == [20, 30]
    assert s.between(None, 30).t_ns.tolist() == [10, 20]
    assert s.between(20).t_ns.tolist() == [20, 30, 40]
    assert s.between(25, None).position[:, 0].tolist() == [2.0, 3.0]


def test_a_duplicate_stamp_is_repaired_and_counted_as_one() -> None:
    repaired, note = joints([10, 20, 20, 30]).repaired()
    assert repaired.t_ns.tolist() == [10, 20, 30]
    assert note == ("r.bag: topic /js: message 2 (stamp 0.000000020 s): stamps repaired: dropped "
                    "1 of 4 messages (1 duplicate, 0 decreasing stamps; the first at message 2)")


def test_a_duplicate_stamp_is_refused_naming_the_one_before() -> None:
    assert refused(joints([10, 20, 20])) == (
        "r.bag: topic /js: message 2 (stamp 0.000000020 s): duplicate stamp after 0.000000020 s "
        '(1 such messages); stamps must strictly increase: give [data] stamps = "repair" to '
        'drop those messages (counted in a warning), or [data] stamp = "receive" if the '
        "publisher's header stamps are unreliable")


def test_non_finite_values_are_named_by_their_field() -> None:
    t = np.array([10, 20], dtype=np.int64)
    pose = PoseStream(t, np.array([[0.0, 0, 0], [math.nan, 0, 0]]), np.tile([0.0, 0, 0, 1], (2, 1)),
                      topic="/v", source="r.bag")
    assert refused(pose) == ("r.bag: topic /v: message 1 (stamp 0.000000020 s): non-finite "
                             "position [nan, 0.0, 0.0] (1 such messages)")
    wrench = WrenchStream(t, np.array([[math.inf, 0, 0], [0.0, 0, 0]]), np.zeros((2, 3)),
                          topic="/ft", source="r.bag")
    assert refused(wrench) == ("r.bag: topic /ft: message 0 (stamp 0.000000010 s): non-finite "
                               "force [inf, 0.0, 0.0] (1 such messages)")


def test_a_zero_quaternion_is_named_with_its_stamp() -> None:
    pose = PoseStream(np.array([10, 20], dtype=np.int64), np.zeros((2, 3)),
                      np.array([[0.0, 0, 0, 1], [0.0, 0, 0, 0]]), topic="/v", source="r.bag")
    assert refused(pose) == ("r.bag: topic /v: message 1 (stamp 0.000000020 s): zero quaternion "
                             "(x, y, z, w) = [0.0, 0.0, 0.0, 0.0] with norm 0 (1 such messages; "
                             "tolerance 0.001)")


def test_an_inverted_stream_holds_the_inverse_matrices() -> None:
    rotations = Rotation.from_rotvec([[0.3, -0.2, 0.5], [-1.0, 0.4, 0.1]])
    position = np.array([[0.1, 0.2, 0.3], [-0.5, 1.0, 2.0]])
    pose = PoseStream(np.array([1, 2], dtype=np.int64), position, rotations.as_quat(), "w", "c")
    inverse = pose.inverted()
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = rotations.as_matrix(), position
    expected = np.linalg.inv(T)
    np.testing.assert_allclose(inverse.position, expected[:, :3, 3], atol=1e-14)
    np.testing.assert_allclose(Rotation.from_quat(inverse.quat_xyzw).as_matrix(),
                               expected[:, :3, :3], atol=1e-14)
    assert (inverse.frame_id, inverse.child_frame_id) == ("c", "w")


def test_message_sigma_is_each_column_s_mad_of_second_differences() -> None:
    """Column 0 ``[0, 1, 0, 0, 0, 1]``: second differences ``[-2, 1, 0, 1]``, median 0.5,
    absolute deviations ``[2.5, 0.5, 0.5, 0.5]``, median 0.5; column 1 is ten times it."""
    x = np.array([0.0, 1, 0, 0, 0, 1])
    sigma = message_sigma(np.column_stack([x, 10 * x]))
    expected = 1.4826 * 0.5 / math.sqrt(6.0)
    np.testing.assert_allclose(sigma, [expected, 10 * expected], rtol=1e-15)
    short = message_sigma(np.ones((2, 3)))
    assert short.shape == (3,) and not short.any()

"""kinds/arm_records.py: the arm's estimates in result.json's order, each marker's offset under
its own name (issue 27: several markers), against data written out by hand."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from casadi_calib.kinds.arm_records import ArmArrays, ArmEstimates
from casadi_calib.records.estimates import NamesEstimate, TransformEstimate, VectorEstimate

T_BA = np.array([[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, -0.25], [0.0, 0.0, 1.0, 0.125],
                 [0.0, 0.0, 0.0, 1.0]])


def test_each_marker_offset_is_an_estimate_after_T_ba() -> None:
    """T_ba, then the markers in their order, then dq and dq_held; the headline in mm."""
    a = VectorEstimate(("x", "y", "z"), (0.012, -0.034, 0.165), (1e-4, 1e-4, None), "m")
    b = VectorEstimate(("x", "y", "z"), (-0.02, 0.0, 0.1), (2e-4, 2e-4, 2e-4), "m")
    dq = VectorEstimate(("elbow_joint",), (0.001,), (1e-4,), "rad")
    e = ArmEstimates(TransformEstimate.of(T_BA, np.zeros(6)), None,
                     {"r_e_tool_a": a, "r_e_tool_b": b}, dq, NamesEstimate(("wrist_3_joint",)))
    assert e.names() == ("T_ba", "r_e_tool_a", "r_e_tool_b", "dq", "dq_held")
    doc = e.to_json()
    assert list(doc) == ["T_ba", "r_e_tool_a", "r_e_tool_b", "dq", "dq_held"]
    assert doc["r_e_tool_a"] == {"value": {"x": 0.012, "y": -0.034, "z": 0.165},
                                 "std": {"x": 1e-4, "y": 1e-4, "z": None}, "unit": "m"}
    assert doc["dq_held"] == ["wrist_3_joint"]
    assert list(e.units()) == list(doc)
    assert e.headline() == ("T_ba xyz [+500.0, -250.0, +125.0] mm; "
                            "marker r_e_tool_a [+12.0, -34.0, +165.0] mm; "
                            "marker r_e_tool_b [-20.0, +0.0, +100.0] mm")


def test_poses_have_no_markers() -> None:
    e = ArmEstimates(TransformEstimate.of(T_BA, np.zeros(6)),
                     TransformEstimate.of(np.eye(4), np.zeros(6)))
    assert e.names() == ("T_ba", "T_et")
    assert e.headline() == ("T_ba xyz [+500.0, -250.0, +125.0] mm; "
                            "T_et xyz [+0.0, +0.0, +0.0] mm")


def _pose(rotvec: list[float], xyz: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = xyz
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    """``[R^T, -R^T p]`` by hand."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def test_the_picture_puts_the_recorded_tool_in_the_base_frame() -> None:
    """{b}, {a} = T_ba, the first sample's {t} = T_wb,0^-1 T_wt,0 and {e} = {t} T_et^-1, the
    tool positions T_wb,i^-1 T_wt,i in {b}; without a base the world is {b}; nothing to draw
    without arm samples (or with none)."""
    T_et = _pose([0.1, -0.2, 0.3], [0.03, -0.02, 0.11])
    T_wb = np.stack([_pose([0.0, 0.0, 0.4], [2.0, 1.0, 0.0]),
                     _pose([0.0, 0.0, -0.3], [1.5, 0.5, 0.0])])
    T_wt = np.stack([_pose([0.5, 0.1, -0.2], [2.3, 1.4, 0.9]),
                     _pose([-0.1, 0.6, 0.2], [1.2, 0.2, 1.1])])
    e = ArmEstimates(TransformEstimate.of(T_BA, np.zeros(6)),
                     TransformEstimate.of(T_et, np.zeros(6)))
    samples: Any = SimpleNamespace(T_wt=T_wt)
    arrays = ArmArrays(samples, T_wb, None, None, math.inf, None)
    picture = e.picture({"arm": arrays})
    assert picture is not None and picture.frame == "{b}" and picture.views == ("xy", "xz")
    names = [name for name, _ in picture.frames]
    assert names == ["{b}", "{a}", "{e}", "{t}"]
    T_bt0 = _inverse(T_wb[0]) @ T_wt[0]
    expected = [np.eye(4), T_BA, T_bt0 @ _inverse(T_et), T_bt0]
    for (_, got), want in zip(picture.frames, expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    ((label, points),) = picture.points
    assert label == "tool positions"
    want_points = [_inverse(T_wb[i])[:3, :3] @ T_wt[i, :3, 3] + _inverse(T_wb[i])[:3, 3]
                   for i in range(2)]
    np.testing.assert_allclose(points, want_points, rtol=0, atol=1e-14)
    assert picture.caption == (
        "{b} the base, {a} the calibrated mount T_ba; {t} the first sample's recorded tool and "
        "{e} its flange through the calibrated T_et; dots: every sample's recorded tool "
        "position in {b}.")
    # no base: the recorded poses are drawn as they are; no tool transform: no {e}, {t}
    no_base = e.picture({"arm": ArmArrays(samples, None, None, None, math.inf, None)})
    assert no_base is not None
    np.testing.assert_allclose(no_base.points[0][1], T_wt[:, :3, 3], rtol=0, atol=0)
    np.testing.assert_allclose(no_base.frames[3][1], T_wt[0], rtol=0, atol=0)
    markers = ArmEstimates(TransformEstimate.of(T_BA, np.zeros(6))).picture({"arm": arrays})
    assert markers is not None and [n for n, _ in markers.frames] == ["{b}", "{a}"]
    assert e.picture({}) is None and e.picture({"arm": samples}) is None
    empty: Any = SimpleNamespace(T_wt=np.zeros((0, 4, 4)))
    flat: Any = SimpleNamespace(T_wt=np.eye(4))
    for other in (empty, flat):
        assert e.picture({"arm": ArmArrays(other, None, None, None, math.inf, None)}) is None

"""kinds/arm_records.py: the arm's estimates in result.json's order, each marker's offset under
its own name (issue 27: several markers), against data written out by hand."""

from __future__ import annotations

import numpy as np

from casadi_calib.kinds.arm_records import ArmEstimates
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

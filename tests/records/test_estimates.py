"""records/estimates.py: each estimate's result.json data and units against data written out
by hand (a quarter turn about z: rpy (0, 0, pi/2), quaternion (0, 0, sin 45, cos 45))."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from casadi_calib.records.estimates import (
    Estimates,
    NamesEstimate,
    NumberEstimate,
    PlacementsEstimate,
    QuaternionEstimate,
    ReductionEstimate,
    ScalarEstimate,
    TransformEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)

QUARTER_TURN = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, -0.2], [0.0, 0.0, 1.0, 0.3],
                         [0.0, 0.0, 0.0, 1.0]])
H = math.sqrt(0.5)
TRANSFORM_UNITS = {
    "xyz": "m", "rpy": "rad (URDF: R = Rz(yaw) Ry(pitch) Rx(roll))",
    "quat_xyzw": "1 (x, y, z, w)", "matrix": "m (last column), 1 (rotation)",
    "std": "1 sigma of xi = (x, y, z: m; rx, ry, rz: rad), T = T_hat exp(xi)"}


def test_a_transform_is_written_with_its_angles_quaternion_and_sigmas() -> None:
    """Undetermined sigmas (inf, nan) become None; a URDF origin is marked."""
    T = TransformEstimate.of(QUARTER_TURN, [1e-3, 2e-3, np.inf, 0.0, np.nan, 0.01])
    got = T.to_json()
    assert got["xyz"] == pytest.approx([0.1, -0.2, 0.3], abs=1e-15)
    assert got["rpy"] == pytest.approx([0.0, 0.0, math.pi / 2], abs=1e-12)
    assert got["quat_xyzw"] == pytest.approx([0.0, 0.0, H, H], abs=1e-12)
    assert got["matrix"] == QUARTER_TURN.tolist()
    assert got["std"] == {"x": 1e-3, "y": 2e-3, "z": None, "rx": 0.0, "ry": None, "rz": 0.01}
    assert "urdf_origin" not in got and T.units() == TRANSFORM_UNITS
    assert T.std_of("rz") == 0.01 and T.xyz.tolist() == [0.1, -0.2, 0.3]
    origin = TransformEstimate.of(QUARTER_TURN, np.zeros(6), urdf_origin=True).to_json()
    assert list(origin)[-1] == "urdf_origin" and origin["urdf_origin"] is True
    # a placement's right perturbation from its URDF origin (issue 34), after urdf_origin
    xi = [4e-4, -1.3e-3, 2.5e-3, 1e-3, -3e-3, 0.0]
    moved = TransformEstimate.of(QUARTER_TURN, np.zeros(6), urdf_origin=True,
                                 perturbation=np.array(xi)).to_json()
    assert list(moved)[-2:] == ["urdf_origin", "perturbation"]
    assert moved["perturbation"] == {"x": 4e-4, "y": -1.3e-3, "z": 2.5e-3, "rx": 1e-3,
                                     "ry": -3e-3, "rz": 0.0}


def test_vectors_and_scalars_carry_their_unit() -> None:
    v = VectorEstimate.of(np.array([[0.5], [-0.25]]), [0.01, np.inf], "m", ("x", "y"))
    assert v.to_json() == {"value": {"x": 0.5, "y": -0.25}, "std": {"x": 0.01, "y": None},
                           "unit": "m"}
    assert v.units() == {"value": "m", "std": "m (1 sigma)"}
    assert v.component("y") == (-0.25, None)
    with pytest.raises(ValueError, match="2 names, 1 values and 2 sigmas"):
        VectorEstimate(("x", "y"), (1.0,), (None, None), "m")
    s = ScalarEstimate(0.2, None, "rad")
    assert s.to_json() == {"value": 0.2, "std": None, "unit": "rad"}
    assert s.units() == {"value": "rad", "std": "rad (1 sigma)"}


def test_zero_pose_quaternion_number_names_and_reduction() -> None:
    zero = ZeroPoseEstimate((0.1, 0.2, 0.3), (0.0, 0.0, H, H), (None,) * 6)
    assert zero.to_json() == {"position": [0.1, 0.2, 0.3], "orientation_xyzw": [0.0, 0.0, H, H],
                              "std": dict.fromkeys(("x", "y", "z", "rx", "ry", "rz"))}
    assert zero.units() == {"position": "m", "orientation_xyzw": "1 (x, y, z, w)",
                            "std": "1 sigma (x, y, z: m; rx, ry, rz: rad)"}
    assert QuaternionEstimate((0.0, 0.0, 0.0, 1.0)).to_json() == [0.0, 0.0, 0.0, 1.0]
    assert NumberEstimate(-0.02).to_json() == -0.02 and NumberEstimate(1.0).units() == "1"
    # result.json has always given a list's unit as a quaternion's, dq_held's too
    held = NamesEstimate(("wrist_3_joint",))
    assert held.to_json() == ["wrist_3_joint"] and held.units() == "1 (quaternion x, y, z, w)"
    reduction = ReductionEstimate(("a", "b"), ("c", "d"), ("b",), (), {"a": {"c": -1.0}},
                                  held_uncertain={"d": 0.25})
    assert reduction.to_json() == {"retained": ["a", "b"], "held": ["c", "d"],
                                   "undetermined_by_data": ["b"], "held_by_data": [],
                                   "held_uncertain": {"d": 0.25},
                                   "combinations": {"a": {"c": -1.0}}}
    # result.json's order (issue 34's held_uncertain before the combinations)
    assert list(reduction.to_json()) == ["retained", "held", "undetermined_by_data",
                                         "held_by_data", "held_uncertain", "combinations"]
    assert ReductionEstimate((), (), (), (), {}).to_json()["held_uncertain"] == {}
    joint = TransformEstimate.of(np.eye(4), np.zeros(6), urdf_origin=True)
    placements = PlacementsEstimate({"elbow_joint": joint})
    assert placements.to_json() == {"elbow_joint": joint.to_json()}
    assert placements.units() == "1"


@dataclass(frozen=True)
class Example(Estimates):
    theta: ScalarEstimate
    r: VectorEstimate | None = None
    zero: ZeroPoseEstimate | None = None


def test_estimates_list_what_was_estimated_in_field_order() -> None:
    """None is not estimated: left out of entries, result.json and the units."""
    theta = ScalarEstimate(0.1, 0.01, "rad")
    zero = ZeroPoseEstimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 6)
    e = Example(theta, zero=zero)
    assert [name for name, _ in e.entries()] == ["theta", "zero"] == list(e.names())
    assert e.to_json() == {"theta": theta.to_json(), "zero": zero.to_json()}
    assert e.units() == {"theta": theta.units(), "zero": zero.units()}
    assert Estimates().to_json() == {} and Estimates().headline() == ""


def test_an_integer_transform_is_kept_and_written_as_floats() -> None:
    """``T`` is a float array whatever it was given as: an integer identity's matrix is
    written ``1.0``/``0.0`` in result.json (as every other matrix), not ``1``/``0``."""
    T = TransformEstimate.of(np.eye(4, dtype=np.int64), [1, 2, 3, 4, 5, 6])
    assert T.T.dtype == np.float64
    matrix = T.to_json()["matrix"]
    assert json.dumps(matrix) == json.dumps(np.eye(4).tolist())
    assert all(type(v) is float for row in matrix for v in row)

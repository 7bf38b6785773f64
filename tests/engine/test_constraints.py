"""engine/constraints: named targets read as plain data (their fields and their refusals, each
one line), the constrained quantity of an SE(3), SO(3) or vector block (translation by index,
roll-pitch-yaw against scipy's extrinsic x-y-z angles) and the bounds broadcast to the
quantity's size. No solve: the expressions are evaluated on numeric values
(tests/engine/test_solve.py solves with constraints)."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.engine.constraints import Constraint, select
from casadi_calib.errors import InputError

RPY = (0.3, -0.4, 1.2)
"""rad: a rotation away from gimbal lock, so scipy's angles are the URDF ones."""


def _transform() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", RPY).as_matrix()  # extrinsic x-y-z: URDF's rpy
    T[:3, 3] = (0.1, -0.2, 0.72)
    return T


@pytest.mark.parametrize(("keys", "lower", "upper"), [
    ({"equals": 0.72}, 0.72, 0.72),
    ({"lower": -0.5}, -0.5, np.inf),
    ({"upper": 2.0}, -np.inf, 2.0),
    ({"lower": 1.0, "upper": 1.0}, 1.0, 1.0),
])
def test_a_named_constraint_is_its_target_and_bounds(keys: dict[str, float], lower: float,
                                                     upper: float) -> None:
    c = Constraint.named("T_ba.z", **keys)
    assert (c.name, c.target, c.function) == ("T_ba.z", "T_ba.z", None)
    assert (c.lower, c.upper) == (lower, upper)
    assert type(c.lower) is float and type(c.upper) is float


@pytest.mark.parametrize(("target", "keys", "message"), [
    ("T_baz", {"equals": 1.0}, "constraint target 'T_baz' must read 'block.component'"),
    ("T.b.z", {"equals": 1.0}, "constraint target 'T.b.z' must read 'block.component'"),
    (".z", {"equals": 1.0}, "constraint target '.z' must read 'block.component'"),
    ("T.", {"equals": 1.0}, "constraint target 'T.' must read 'block.component'"),
    ("T.z", {"equals": 1.0, "lower": 0.0}, "constraint T.z: give equals, or lower and/or upper"),
    ("T.z", {"equals": 1.0, "upper": 2.0}, "constraint T.z: give equals, or lower and/or upper"),
    ("T.z", {}, "constraint T.z: needs equals, lower or upper"),
    ("T.z", {"lower": 2.0, "upper": 1.0}, "constraint T.z: lower 2.0 is above upper 1.0"),
    ("T.z", {"lower": float("nan")}, "constraint T.z: lower nan is above upper inf"),
])
def test_a_named_constraint_refuses_what_it_cannot_read(target: str, keys: dict[str, float],
                                                        message: str) -> None:
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        Constraint.named(target, **keys)


def test_the_components_of_an_se3_block() -> None:
    """x, y, z the translation's entries; roll, pitch, yaw scipy's extrinsic x-y-z angles."""
    T = _transform()
    names = ("x", "y", "z", "rx", "ry", "rz")
    for i, component in enumerate(("x", "y", "z")):
        assert float(select(ca.DM(T), names, component, "T.c")) == T[i, 3]
    for angle, component in zip(RPY, ("roll", "pitch", "yaw"), strict=True):
        assert float(select(ca.DM(T), names, component, "T.c")) == pytest.approx(angle, abs=1e-12)
    with pytest.raises(InputError, match=re.escape(
            "constraint T.rx: an SE(3) block has components ['x', 'y', 'z', 'roll', 'pitch', "
            "'yaw'], not 'rx'")):
        select(ca.DM(T), names, "rx", "T.rx")


def test_the_components_of_an_so3_and_a_vector_block() -> None:
    C = _transform()[:3, :3]
    for angle, component in zip(RPY, ("roll", "pitch", "yaw"), strict=True):
        assert float(select(ca.DM(C), ("rx", "ry", "rz"), component, "C.c")) == pytest.approx(
            angle, abs=1e-12)
    with pytest.raises(InputError, match=re.escape(
            "constraint C.x: an SO(3) block has components ['roll', 'pitch', 'yaw'], not 'x'")):
        select(ca.DM(C), ("rx", "ry", "rz"), "x", "C.x")
    v = ca.DM([0.5, -1.5, 2.5])
    assert [float(select(v, ("a", "b", "c"), n, "v." + n)) for n in "abc"] == [0.5, -1.5, 2.5]
    with pytest.raises(InputError, match=re.escape(
            "constraint v.d: components are ['a', 'b', 'c'], not 'd'")):
        select(v, ("a", "b", "c"), "d", "v.d")


def test_the_expression_is_a_column_of_the_named_or_computed_quantity() -> None:
    """A named target reads its block's component; a function's value is reshaped to one
    column (column-major, CasADi's order); an unknown block is named with the blocks there."""
    T, v = _transform(), ca.DM([[1.0, 3.0], [2.0, 4.0]])
    values, names = {"T": ca.DM(T), "v": v}, {"T": ("x",) * 6, "v": ("a", "b", "c", "d")}
    out = Constraint.named("T.y", equals=0.0).expression(values, names)
    assert out.shape == (1, 1) and float(out) == T[1, 3]
    out = Constraint("sum", lambda values: values["v"] * 2).expression(values, names)
    assert out.shape == (4, 1) and np.asarray(out).ravel().tolist() == [2.0, 4.0, 6.0, 8.0]
    with pytest.raises(InputError, match=re.escape(
            "constraint W.z: unknown block 'W'; blocks are ['T', 'v']")):
        Constraint.named("W.z", equals=0.0).expression(values, names)
    with pytest.raises(InputError, match=r"^constraint empty: needs a function or a target$"):
        Constraint("empty").expression(values, names)


def test_bounds_broadcast_to_the_quantity_and_are_checked() -> None:
    lo, hi = Constraint("c", lower=-1.0, upper=np.array([1.0, 2.0, 3.0])).bounds(3)
    assert lo.tolist() == [-1.0, -1.0, -1.0] and hi.tolist() == [1.0, 2.0, 3.0]
    lo[0] = hi[0] = 5.0  # copies: writable, and the constraint's own bounds unchanged
    lo, hi = Constraint("c").bounds(2)
    assert lo.tolist() == [-np.inf] * 2 and hi.tolist() == [np.inf] * 2
    for lower, upper in ((0.0, np.array([1.0, -1.0])), (np.nan, 1.0), (0.0, np.nan)):
        with pytest.raises(InputError, match=r"^constraint c: bounds .* are not ordered$"):
            Constraint("c", lower=lower, upper=upper).bounds(2)

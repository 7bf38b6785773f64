"""Parameter blocks (engine/parameters.py) on numbers: each kind's value at a perturbation, its
inverse, its components and its description, against scipy's matrix exponential and rotations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from casadi_calib.engine.parameters import Block, SE3Block, SO3Block, VectorBlock
from casadi_calib.errors import InputError


def hat3(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def hat6(xi: np.ndarray) -> np.ndarray:
    """The 4x4 twist matrix of ``xi = [v; w]``: ``exp`` of it is the rigid motion."""
    out = np.zeros((4, 4))
    out[:3, :3], out[:3, 3] = hat3(xi[3:]), xi[:3]
    return out


def rotation(seed: int) -> np.ndarray:
    return Rotation.random(random_state=seed).as_matrix()


def transform(seed: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation(seed), np.random.default_rng(seed).normal(size=3)
    return T


@pytest.mark.parametrize("side", ["right", "left"])
def test_an_se3_block_moves_its_nominal_by_the_exponential_on_its_side(side: str) -> None:
    """``T = T0 expm(xi^)`` (right) or ``expm(xi^) T0`` (left), scipy's matrix exponential;
    :meth:`local` gives ``xi`` back."""
    block = SE3Block("T_ab", side=side)  # type: ignore[arg-type]
    T0, xi = transform(1), np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.6])
    step = expm(hat6(xi))
    expected = T0 @ step if side == "right" else step @ T0
    np.testing.assert_allclose(block.retract(T0, xi), expected, atol=1e-12)
    back = np.asarray(block.local(ca.DM(T0), ca.DM(expected))).ravel()
    np.testing.assert_allclose(back, xi, atol=1e-12)


@pytest.mark.parametrize("side", ["right", "left"])
def test_an_so3_block_moves_its_nominal_about_its_own_axes_on_its_side(side: str) -> None:
    """``C = C0 expm(w^)`` (right) or ``expm(w^) C0`` (left), ``w`` holding the block's axes
    only (here x and z: ``w = (a, 0, b)``); :meth:`local` gives ``(a, b)`` back."""
    block = SO3Block("C_ab", axes=("rz", "rx"), side=side)  # type: ignore[arg-type]
    assert block.names == ("rx", "rz") and block.units == ("rad", "rad")
    C0, xi = rotation(2), np.array([0.3, -0.7])
    step = expm(hat3(np.array([0.3, 0.0, -0.7])))
    expected = C0 @ step if side == "right" else step @ C0
    np.testing.assert_allclose(block.retract(C0, xi), expected, atol=1e-12)
    back = np.asarray(block.local(ca.DM(C0), ca.DM(expected))).ravel()
    np.testing.assert_allclose(back, xi, atol=1e-12)
    # a full tangent step (all three axes) on the same side, and its inverse
    delta = np.array([0.1, 0.2, -0.3])
    full = expm(hat3(delta))
    moved = C0 @ full if side == "right" else full @ C0
    np.testing.assert_allclose(np.asarray(block.step(ca.DM(C0), ca.DM(delta))), moved,
                               atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(block.step_log(ca.DM(C0), ca.DM(moved))).ravel(), delta, atol=1e-12
    )


def test_fixed_components_are_held_on_every_kind() -> None:
    """``fixed`` names components held at 0: the free indices are the others, in order."""
    cases: list[tuple[Block, tuple[str, ...], tuple[int, ...]]] = [
        (SE3Block("T", fixed=("rz", "x")), ("x", "rz"), (1, 2, 3, 4)),
        (SO3Block("C", fixed=("rz",)), ("rz",), (0, 1)),
        (SO3Block("D", axes=("rx", "ry"), fixed=("rx",)), ("rx",), (1,)),
        (VectorBlock("p", np.zeros(3), names=("a", "b", "c"), fixed=("b",)), ("b",), (0, 2)),
    ]
    for block, fixed, free in cases:
        assert block.fixed == fixed and block.free == free, block.name


def test_descriptions_hold_the_value_its_rpy_and_its_quaternion() -> None:
    """What results and output files print: the matrix, roll-pitch-yaw (scipy's extrinsic
    x-y-z angles: ``R = Rz Ry Rx``) and the quaternion (x, y, z, w) with ``w >= 0``."""
    T = transform(3)
    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    quat = quat if quat[3] >= 0 else -quat
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    se3 = SE3Block("T").describe(T)
    assert set(se3) == {"matrix", "xyz", "rpy", "quat_xyzw"}
    np.testing.assert_allclose(se3["matrix"], T, atol=0)
    np.testing.assert_allclose(se3["xyz"], T[:3, 3], atol=0)
    np.testing.assert_allclose(se3["rpy"], rpy, atol=1e-12)
    np.testing.assert_allclose(se3["quat_xyzw"], quat, atol=1e-12)
    so3 = SO3Block("C").describe(T[:3, :3])
    assert set(so3) == {"matrix", "rpy", "quat_xyzw"}
    np.testing.assert_allclose(so3["matrix"], T[:3, :3], atol=0)
    np.testing.assert_allclose(so3["rpy"], rpy, atol=1e-12)
    np.testing.assert_allclose(so3["quat_xyzw"], quat, atol=1e-12)
    vec = VectorBlock("p", np.zeros(2), names=("a", "b")).describe(np.array([1.5, -2.0]))
    assert vec == {"value": {"a": 1.5, "b": -2.0}}


def test_bounds_are_kept_per_component_on_every_kind() -> None:
    """Bounds given as a mapping or a full sequence; the others are infinite."""
    vec = VectorBlock("p", np.zeros(3), names=("a", "b", "c"), lower=[-1, -2, -3],
                      upper={"b": 5.0})
    np.testing.assert_array_equal(vec.lower, [-1.0, -2.0, -3.0])
    np.testing.assert_array_equal(vec.upper, [np.inf, 5.0, np.inf])
    so3 = SO3Block("C", axes=("ry",), lower={"ry": -0.1}, upper=[0.2])
    np.testing.assert_array_equal(so3.lower, [-0.1])
    np.testing.assert_array_equal(so3.upper, [0.2])
    se3 = SE3Block("T", lower={"z": -0.5}, upper={"rz": 0.5})
    np.testing.assert_array_equal(se3.lower, [-np.inf, -np.inf, -0.5] + [-np.inf] * 3)
    np.testing.assert_array_equal(se3.upper, [np.inf] * 5 + [0.5])


def test_a_vector_of_the_wrong_size_or_not_finite_is_named_in_one_line() -> None:
    with pytest.raises(InputError, match=r"^block p: nominal value must be 2 finite numbers, "
                                         r"got \[1.0, nan\]$"):
        VectorBlock("p", [1.0, np.nan])
    block = VectorBlock("p", [1.0, 2.0])
    with pytest.raises(InputError, match=r"^block p: value must be 2 finite numbers, got "
                                         r"\[1, 2, 3\]$"):
        block.flatten([1, 2, 3])

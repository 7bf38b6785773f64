"""casadi_calib.lie's own functions (the package's ``__init__``): the inverse, the product, the
pose error, the homogeneous transform and the checked transforms, on numpy (one matrix and a
batch), SX and DM, each against numpy's inverse, Pinocchio's log6 or the matrix by hand; and
their refusals, each naming the function."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib import lie
from casadi_calib.errors import InputError


def _poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def _evaluated(expr: ca.SX, symbol: ca.SX, value: np.ndarray) -> np.ndarray:
    return np.asarray(ca.Function("f", [symbol], [expr])(value), dtype=float)


def test_the_inverse_on_numpy_sx_and_dm_is_numpy_s() -> None:
    T = _poses(3, 1)
    np.testing.assert_allclose(lie.se3_inverse(T[0]), np.linalg.inv(T[0]), atol=1e-14)
    np.testing.assert_allclose(lie.se3_inverse(T), np.linalg.inv(T), atol=1e-14)
    assert lie.se3_inverse(T[0])[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    X = ca.SX.sym("T", 4, 4)
    inverse = lie.se3_inverse(X)
    assert isinstance(inverse, ca.SX) and inverse.shape == (4, 4)
    np.testing.assert_allclose(_evaluated(inverse, X, T[1]), np.linalg.inv(T[1]), atol=1e-14)
    dm = lie.se3_inverse(ca.DM(T[2]))
    assert isinstance(dm, ca.DM)
    np.testing.assert_allclose(np.asarray(dm), np.linalg.inv(T[2]), atol=1e-14)


def test_the_inverse_names_itself_when_it_refuses() -> None:
    with pytest.raises(InputError, match=r"^se3_inverse: expected shape \(4, 4\) or \(N, 4, "
                                         r"4\), got \(3, 3\)$"):
        lie.se3_inverse(np.eye(3))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match=r"^se3_inverse: input contains non-finite values"):
        lie.se3_inverse(bad)
    skew = np.eye(4)
    skew[3, 0] = 1.0
    with pytest.raises(InputError, match=r"^se3_inverse: matrix at index 0 is not homogeneous"):
        lie.se3_inverse(skew)


def test_the_product_and_the_pose_error() -> None:
    """``T1 T2 T3`` as numpy's matmul (floats, whatever the inputs' type); ``log(T1^-1 T2)``
    as Pinocchio's ``log6`` of ``T1^-1 T2`` ([v; w]), on one pair and a batch."""
    T = _poses(4, 2)
    np.testing.assert_allclose(lie.se3_compose(T[0], T[1], T[2]), T[0] @ T[1] @ T[2],
                               atol=1e-14)
    shift = np.eye(4, dtype=np.int64)
    shift[0, 3] = 2
    both = lie.se3_compose(shift, shift)
    assert both.dtype == np.float64 and both[0, 3] == 4.0
    X, Y = ca.SX.sym("X", 4, 4), ca.SX.sym("Y", 4, 4)
    product = ca.Function("f", [X, Y], [lie.se3_compose(X, Y)])(T[0], T[1])
    np.testing.assert_allclose(np.asarray(product), T[0] @ T[1], atol=1e-14)
    with pytest.raises(InputError, match=r"^se3_compose: needs at least one transform$"):
        lie.se3_compose()
    with pytest.raises(InputError, match=r"^se3_compose: expected shape .* got \(3, 3\)$"):
        lie.se3_compose(T[0], np.eye(3))

    def log6(A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return np.asarray(pin.log6(pin.SE3(np.linalg.inv(A) @ B)).vector)
    np.testing.assert_allclose(lie.pose_error(T[0], T[1]), log6(T[0], T[1]), atol=1e-12)
    np.testing.assert_allclose(lie.pose_error(T[:2], T[2:]),
                               [log6(T[0], T[2]), log6(T[1], T[3])], atol=1e-12)
    e, J = lie.pose_error_and_left_jacobian_inverse(T[0], T[1])
    np.testing.assert_allclose(e, log6(T[0], T[1]), atol=1e-12)
    np.testing.assert_allclose(J, lie.se3_left_jacobian_inverse(e), atol=1e-15)


def test_a_transform_from_a_rotation_and_a_translation() -> None:
    """``[[C, r], [0, 0, 0, 1]]`` by hand: one, a batch of three, SX (evaluated) and DM."""
    T = _poses(3, 3)
    C, r = T[:, :3, :3], T[:, :3, 3]
    np.testing.assert_array_equal(lie.transform(C[0], r[0]), T[0])
    np.testing.assert_array_equal(lie.transform(C, r), T)
    np.testing.assert_array_equal(lie.transform(C[0], list(r[0])), T[0])
    Cs, rs = ca.SX.sym("C", 3, 3), ca.SX.sym("r", 3)
    f = ca.Function("f", [Cs, rs], [lie.transform(Cs, rs)])
    np.testing.assert_array_equal(np.asarray(f(C[1], r[1])), T[1])
    dm = lie.transform(ca.DM(C[2]), ca.DM(r[2]))
    assert isinstance(dm, ca.DM)
    np.testing.assert_array_equal(np.asarray(dm), T[2])
    mixed = lie.transform(ca.DM(C[2]), r[2])  # a DM rotation with a numpy translation
    assert isinstance(mixed, ca.DM)
    np.testing.assert_array_equal(np.asarray(mixed), T[2])
    other = lie.transform(C[2], ca.DM(r[2]))
    assert isinstance(other, ca.DM)
    np.testing.assert_array_equal(np.asarray(other), T[2])
    sx = lie.transform(Cs, r[0])  # SX rotation, numpy translation
    assert isinstance(sx, ca.SX)
    np.testing.assert_array_equal(np.asarray(ca.Function("g", [Cs], [sx])(C[0])), T[0])


def test_checked_transforms_name_what_they_are() -> None:
    T = _poses(2, 4)
    np.testing.assert_array_equal(lie.as_transforms(T, "T_wt", 2), T)
    bad = T.copy()
    bad[1, 0, 0] = np.inf
    with pytest.raises(InputError, match=r"^T_wt: input contains non-finite values"):
        lie.as_transforms(bad, "T_wt")
    skew = T.copy()
    skew[1, 3, 0] = 0.5
    with pytest.raises(InputError, match=r"^T_wt: matrix at index 1 is not homogeneous"):
        lie.as_transforms(skew, "T_wt")
    assert lie.as_transforms(skew, "T_wt", rigid=False) is not None

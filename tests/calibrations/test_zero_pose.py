"""calibrations/zero_pose.py and calibrations/base.py against Pinocchio and finite differences
(cheap: no solve). Covariances are checked by propagating through the numerical Jacobian of
the map, ``J = d log(f(x)^-1 f(x exp(eps e_j))) / d eps`` (central differences, Pinocchio's
exp6/log6), so ``Cov = J Sigma J^T`` is computed without the formulas under test."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations.base import base_zero_pose
from casadi_calib.calibrations.base_centre import BaseCentre
from casadi_calib.calibrations.base_yaw import BaseYaw
from casadi_calib.calibrations.zero_pose import (
    ZeroPose,
    adjoint,
    apply_zero_pose,
    check_covariance,
    recorded_to_raw,
    rezeroed_covariance,
    zero_pose,
)
from casadi_calib.errors import InputError
from tests.pinocchio_reference import exp6 as _exp
from tests.pinocchio_reference import inverse as _inv
from tests.pinocchio_reference import log6 as _log
from tests.pinocchio_reference import random_pose

H = 1e-6




def _jacobian(f: Callable[[np.ndarray], np.ndarray], n: int) -> np.ndarray:
    """d log(f(0)^-1 f(eps)) / d eps (6 x n), central differences."""
    f0_inv = _inv(f(np.zeros(n)))
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = H
        cols.append((_log(f0_inv @ f(e)) - _log(f0_inv @ f(-e))) / (2 * H))
    return np.column_stack(cols)


def _random_cov(rng: np.random.Generator, n: int = 6, scale: float = 1e-4) -> np.ndarray:
    A = scale * rng.normal(size=(n, n))
    return A @ A.T + scale**2 * np.eye(n)


def test_adjoint_is_pinocchios_action_matrix() -> None:
    rng = np.random.default_rng(0)
    T = random_pose(rng)
    expected = pin.SE3(T[:3, :3], T[:3, 3]).action  # motion [v; w]
    np.testing.assert_allclose(adjoint(T), expected, atol=1e-14)


def test_zero_pose_is_the_inverse_times_the_active_one_and_its_covariance() -> None:
    rng = np.random.default_rng(1)
    T_vr, Z0 = random_pose(rng), random_pose(rng, 0.5)
    Z = zero_pose(T_vr, active_zero_pose=Z0)
    np.testing.assert_allclose(Z.T, _inv(T_vr) @ Z0, atol=1e-12)
    np.testing.assert_array_equal(Z.covariance, np.zeros((6, 6)))
    np.testing.assert_allclose(zero_pose(T_vr).T, _inv(T_vr), atol=1e-12)
    Sigma = _random_cov(rng)
    J = _jacobian(lambda x: zero_pose(T_vr @ _exp(x), active_zero_pose=Z0).T, 6)
    Zc = zero_pose(T_vr, Sigma, active_zero_pose=Z0)
    np.testing.assert_allclose(Zc.covariance, J @ Sigma @ J.T, rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(Zc.T, Z.T, atol=1e-15)


def test_zero_pose_properties_are_pinocchio_and_scipy_values() -> None:
    rng = np.random.default_rng(2)
    T = random_pose(rng)
    cov = np.diag([4e-6, 9e-6, 1e-6, -1e-20, 2.5e-5, 1e-4])  # a rounding-negative variance
    Z = ZeroPose(T, cov)
    position = Z.position
    np.testing.assert_array_equal(position, T[:3, 3])
    position[0] = 99.0
    assert Z.T[0, 3] == T[0, 3]  # a copy
    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w
    q_z = Z.orientation_xyzw
    np.testing.assert_allclose(q_z * np.sign(q_z[3]), q * np.sign(q[3]), atol=1e-12)
    np.testing.assert_allclose(Z.std, [2e-3, 3e-3, 1e-3, 0.0, 5e-3, 1e-2], rtol=1e-12)


def test_covariance_checks_name_the_fault() -> None:
    ok = _random_cov(np.random.default_rng(3))
    np.testing.assert_array_equal(check_covariance(ok, 6, "c"), ok)
    assert check_covariance([[1, 0], [0, 1]], 2, "c").dtype == float
    with pytest.raises(InputError, match=r"^c must be a symmetric \(6, 6\) matrix, got shape "
                                         r"\(5, 5\)$"):
        check_covariance(np.eye(5), 6, "c")
    skew = ok.copy()
    skew[0, 1] *= 1 + 1e-6
    with pytest.raises(InputError, match=r"^c must be symmetric$"):
        check_covariance(skew, 6, "c")
    near = ok.copy()
    near[0, 1] *= 1 + 1e-12  # below the relative tolerance 1e-9
    check_covariance(near, 6, "c")
    with pytest.raises(InputError, match=r"^c must be finite and positive semi-definite$"):
        check_covariance(np.diag([1.0, -1e-3]), 2, "c")
    # NaN is unequal to itself: once reported as "must be a symmetric (2, 2) matrix, got shape
    # (2, 2)"
    with pytest.raises(InputError, match=r"^c must be finite and positive semi-definite$"):
        check_covariance(np.full((2, 2), np.nan), 2, "c")
    with pytest.raises(InputError, match="finite"):
        check_covariance(np.diag([1.0, np.inf]), 2, "c")
    # rounding: an eigenvalue of -1e-13 on a unit scale is zero, -1e-11 is not
    check_covariance(np.diag([1.0, -1e-13]), 2, "c")
    check_covariance(np.diag([0.5, -1e-13]), 2, "c")  # the scale is at least 1
    check_covariance(np.diag([100.0, -1e-11]), 2, "c")  # ... or the largest entry
    with pytest.raises(InputError, match="positive"):
        check_covariance(np.diag([1.0, -1e-11]), 2, "c")
    with pytest.raises(InputError, match="positive"):
        check_covariance(np.diag([0.5, -2e-12]), 2, "c")


def test_raw_and_published_poses() -> None:
    rng = np.random.default_rng(4)
    T = np.stack([random_pose(rng) for _ in range(3)])
    Z0, Z = random_pose(rng, 0.3), random_pose(rng, 0.3)
    np.testing.assert_allclose(recorded_to_raw(T, Z0), T @ Z0, atol=1e-12)
    np.testing.assert_allclose(recorded_to_raw(T[0], Z0), T[0] @ Z0, atol=1e-12)
    np.testing.assert_allclose(apply_zero_pose(T, Z), T @ _inv(Z), atol=1e-12)
    np.testing.assert_allclose(apply_zero_pose(T[1], ZeroPose(Z, np.zeros((6, 6)))),
                               T[1] @ _inv(Z), atol=1e-12)
    with pytest.raises(InputError, match=r"^recorded poses must be \(4, 4\) or \(N, 4, 4\), "
                                         r"got \(3, 3\)$"):
        recorded_to_raw(np.eye(3), Z0)
    with pytest.raises(InputError, match=r"^raw poses must be \(4, 4\) or \(N, 4, 4\), got "
                                         r"\(2, 4\)$"):
        apply_zero_pose(np.zeros((2, 4)), Z)
    with pytest.raises(InputError, match="active_zero_pose"):
        recorded_to_raw(T, np.eye(3))
    with pytest.raises(InputError, match="zero pose"):
        apply_zero_pose(T, np.eye(3))


@pytest.mark.parametrize("active", [False, True])
def test_rezeroed_covariance_is_the_jacobian_of_the_rezeroing(active: bool) -> None:
    rng = np.random.default_rng(5)
    T = random_pose(rng)
    Z0 = random_pose(rng, 0.4) if active else None
    Z = random_pose(rng, 0.4)
    M = (np.eye(4) if Z0 is None else Z0) @ _inv(Z)
    J = _jacobian(lambda x: T @ _exp(x) @ M, 6)
    S = np.stack([_random_cov(rng), _random_cov(rng)])
    out = rezeroed_covariance(S, ZeroPose(Z, np.eye(6)), Z0)
    np.testing.assert_allclose(out, J @ S @ J.T, rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(rezeroed_covariance(S[0], Z, Z0), J @ S[0] @ J.T, rtol=1e-6,
                               atol=1e-13)
    with pytest.raises(InputError, match=r"^covariances must be \(6, 6\) or \(N, 6, 6\), got "
                                         r"\(5, 5\)$"):
        rezeroed_covariance(np.eye(5), Z, Z0)
    with pytest.raises(InputError, match="Z_0"):
        rezeroed_covariance(S, Z, np.eye(3))
    with pytest.raises(InputError, match="zero pose"):
        rezeroed_covariance(S, np.eye(3), Z0)


def _centre(r: np.ndarray, cov: np.ndarray) -> BaseCentre:
    return BaseCentre(None, r, cov, np.zeros(2), r, 1.0, True)  # type: ignore[arg-type]


def _yaw(theta: float, std: float) -> BaseYaw:
    return BaseYaw(None, theta, std, theta, ())  # type: ignore[arg-type]


def _T_vb(r: np.ndarray, theta: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", theta).as_matrix()
    T[:3, 3] = r
    return T


@pytest.mark.parametrize("active", [False, True])
def test_base_zero_pose_from_centre_and_yaw(active: bool) -> None:
    """Z = T_vb^-1 Z_0 with T_vb = [C_z(theta), r]; its covariance the Jacobian of that map in
    (r, theta) times the centre's and the yaw's (independent) covariances; an undetermined
    (infinite) height of the centre contributes nothing."""
    rng = np.random.default_rng(6)
    r, theta = np.array([0.12, -0.07, 0.3]), 0.4
    Z0 = random_pose(rng, 0.3) if active else None
    cov_r = np.array([[4e-6, 1e-6, 0.0], [1e-6, 9e-6, 0.0], [0.0, 0.0, np.inf]])
    std = 2e-3
    Z = base_zero_pose(_centre(r, cov_r), _yaw(theta, std), active_zero_pose=Z0)
    Z0m = np.eye(4) if Z0 is None else Z0
    np.testing.assert_allclose(Z.T, _inv(_T_vb(r, theta)) @ Z0m, atol=1e-12)

    def f(x: np.ndarray) -> np.ndarray:
        return _inv(_T_vb(r + np.r_[x[:2], 0.0], theta + x[2])) @ Z0m

    J = _jacobian(f, 3)
    Sigma = np.zeros((3, 3))
    Sigma[:2, :2], Sigma[2, 2] = cov_r[:2, :2], std**2
    np.testing.assert_allclose(Z.covariance, J @ Sigma @ J.T, rtol=1e-6, atol=1e-13)
    assert np.all(np.isfinite(Z.covariance))


def test_zero_pose_errors_name_their_argument() -> None:
    rng = np.random.default_rng(7)
    T = random_pose(rng)
    with pytest.raises(InputError, match=r"^T_vr must have shape \(4, 4\), got \(2, 4, 4\)$"):
        zero_pose(np.stack([T, T]))  # one pose, not a batch
    with pytest.raises(InputError, match=r"^active_zero_pose must have shape \(4, 4\), got "
                                         r"\(3, 3\)$"):
        zero_pose(T, active_zero_pose=np.eye(3))
    with pytest.raises(InputError, match=r"^covariance of T_vr must be a symmetric \(6, 6\) "):
        zero_pose(T, np.eye(5))
    with pytest.raises(InputError, match=r"^active_zero_pose must have shape"):
        recorded_to_raw(T, np.eye(3))
    with pytest.raises(InputError, match=r"^Z_0 must have shape"):
        rezeroed_covariance(np.eye(6), T, np.eye(3))
    with pytest.raises(InputError, match=r"^zero pose must have shape"):
        apply_zero_pose(T, np.eye(3))

"""The used base's zero-pose error in an arm result (``kinds/arm_samples.zero_pose_variances``,
``ArmKind.shared_variances``): the variance ``casadi-calib verify`` leaves out of the combined
sigma when the old and the new result used one solve of the same base recordings."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.zero_pose import ZeroPose
from casadi_calib.engine import Noise, Problem, Residual, SE3Block
from casadi_calib.kinds.arm_samples import zero_pose_variances
from casadi_calib.kinds.base_centre import BaseExports


def _hat(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _adjoint_by_hand(T: np.ndarray) -> np.ndarray:
    """``Ad(T)`` for twists ``[v; w]``: ``[[C, r^ C], [0, C]]`` (``T exp(xi) T^-1 =
    exp(Ad xi)``, written out here rather than taken from the package)."""
    C, r = T[:3, :3], T[:3, 3]
    return np.block([[C, _hat(r) @ C], [np.zeros((3, 3)), C]])


@pytest.fixture(scope="module")
def free_T_ba() -> tuple[Any, np.ndarray]:
    """A fit of ``T_ba`` alone (every component free, no prior) to 40 noisy poses: the fit
    absorbs a systematic error of its poses whole, ``P H E = E``."""
    rng = np.random.default_rng(11)
    T = np.asarray(lie.se3_exp(np.r_[0.3, -0.04, 0.55, 0.01, -0.02, 1.5]))
    residual = Residual("pose", ("T_ba",), 16, 6,
                        lambda v, d: lie.pose_error(v["T_ba"], ca.reshape(d, 4, 4)),
                        Noise(sigma=[3e-4] * 3 + [1e-3] * 3))
    xi = rng.normal(size=(40, 6)) * np.r_[[3e-4] * 3, [1e-3] * 3]
    poses = T @ np.asarray(lie.se3_exp(xi)).reshape(40, 4, 4)
    result = Problem([SE3Block("T_ba", np.eye(4))], [residual], backend="vm").solve(
        {"pose": poses.transpose(0, 2, 1).reshape(40, 16)})
    return result, result["T_ba"].value


def test_a_free_T_ba_carries_the_zero_poses_error_through_its_adjoint(
        free_T_ba: tuple[Any, np.ndarray]) -> None:
    """Unconstrained, ``T_ba`` moves by ``J d`` for a zero-pose error ``d`` (``J =
    Ad(T_ba^-1 Z)``), so the variance it shares with any other result of the same zero pose
    is ``diag(J S J^T)`` (straight arithmetic on the fit's own gain: rtol 1e-9, the fit's
    ``P H`` equal to the identity to its solve's rounding)."""
    rng = np.random.default_rng(11)
    result, T_ba = free_T_ba
    Z = np.asarray(lie.se3_exp(np.r_[0.04, -0.025, 0.32, 0.0, 0.0, 0.035]))
    A = rng.normal(size=(6, 6))
    S = A @ A.T * 1e-9
    uses: Any = {"base": BaseExports(zero_pose=ZeroPose(Z, S))}
    got = zero_pose_variances(result, uses, T_ba)
    J = _adjoint_by_hand(np.linalg.inv(T_ba) @ Z)
    expected = np.diag(J @ S @ J.T)
    labels = [f"T_ba.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")]
    np.testing.assert_allclose([got[label] for label in labels], expected, rtol=1e-9)
    # the same variance the solve adds to T_ba's covariance (with_zero_pose_error's)
    widened = result.with_systematic(np.eye(6) @ J, S)
    np.testing.assert_allclose(np.diag(widened.covariance) - np.diag(result.covariance),
                               expected, rtol=1e-9)


def test_no_zero_pose_error_to_share_without_a_base_or_its_covariance(
        free_T_ba: tuple[Any, np.ndarray]) -> None:
    result, T_ba = free_T_ba
    Z = np.eye(4)
    unknown: Any = {"base": BaseExports(zero_pose=ZeroPose(Z, np.full((6, 6), np.nan)))}
    none: Any = {"base": BaseExports(zero_pose=ZeroPose(Z, np.zeros((6, 6))))}
    assert zero_pose_variances(result, {}, T_ba) == {}
    assert zero_pose_variances(result, unknown, T_ba) == {}
    assert zero_pose_variances(result, none, T_ba) == {}

"""io/averaging: one sample per static window, against numpy and Pinocchio. The joints' and
forces' means, standard deviations, covariances and standard errors against numpy's over the
messages in ``[start, stop)``; the SE(3) mean of poses built as ``T0 exp(+-xi_k)`` (Pinocchio's
exp6), which is ``T0`` exactly, and their spread ``sum xi xi^T / (n - 1)``; the pooled noise's
labels, counts and period; the refusals (a window of one message, no poses)."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io.averaging import (
    force_means,
    joint_means,
    pose_means,
    se3_mean,
    se3_mean_deviations,
)
from casadi_calib.io.streams import JointStream, PoseStream, WrenchStream
from casadi_calib.io.windows import Window

PERIOD_NS = 10_000_000
WINDOWS = (Window(0, 100_000_000), Window(200_000_000, 260_000_000))
"""Messages 0-9 and 20-25 (a window holds its start, not its stop)."""


def _t(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64) * PERIOD_NS


def test_joint_means_are_numpys_over_each_windows_messages() -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(size=(30, 2)) * [1e-3, 2e-3] + [0.5, -1.0]
    joints = JointStream(_t(30), ("j1", "j2"), q, topic="/joints", source="rec.bag")
    got = joint_means(joints, WINDOWS)
    for w, rows in enumerate((np.arange(0, 10), np.arange(20, 26))):
        np.testing.assert_allclose(got.q[w], q[rows].mean(axis=0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.std[w], np.std(q[rows], axis=0, ddof=1), rtol=1e-12)
    assert got.n.tolist() == [10, 6] and got.n.dtype == np.int64
    assert got.noise.labels == ("j1", "j2") and got.noise.n.tolist() == [10, 6]
    assert got.noise.period_s == pytest.approx(0.01, rel=1e-12)


def test_force_means_their_covariance_and_standard_error() -> None:
    rng = np.random.default_rng(2)
    force, torque = rng.normal(size=(30, 3)) + [0, 0, -9.81], rng.normal(size=(30, 3)) * 0.1
    wrenches = WrenchStream(_t(30), force, torque, topic="/ft", source="rec.bag")
    got = force_means(wrenches, WINDOWS)
    for w, rows in enumerate((np.arange(0, 10), np.arange(20, 26))):
        f = force[rows]
        d = f - f.mean(axis=0)
        cov = d.T @ d / (len(rows) - 1)
        np.testing.assert_allclose(got.f[w], f.mean(axis=0), rtol=0, atol=1e-14)
        np.testing.assert_allclose(got.tau[w], torque[rows].mean(axis=0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.cov[w], cov, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got.stderr[w], np.sqrt(np.diag(cov) / len(rows)), rtol=1e-12)
    assert got.n.tolist() == [10, 6]
    assert got.noise.labels == ("fx", "fy", "fz") and got.noise.n.tolist() == [10, 6]
    assert got.noise.period_s == pytest.approx(0.01, rel=1e-12)


def _poses(T0: np.ndarray, xi: np.ndarray) -> np.ndarray:
    return np.array([T0 @ pin.exp6(pin.Motion(x)).homogeneous for x in xi])


def test_pose_means_are_the_centre_of_symmetric_deviations() -> None:
    """``T0 exp(+-xi_k)``: ``log(T0^-1 T_i) = +-xi_k`` sum to zero, so the Karcher mean is T0
    and the spread ``sum_k 2 xi_k xi_k^T / (n - 1)``."""
    rng = np.random.default_rng(3)
    T0 = pin.exp6(pin.Motion(np.array([0.5, -0.2, 1.0, 0.3, -0.7, 2.0]))).homogeneous
    xi = rng.normal(size=(5, 6)) * [1e-3, 1e-3, 1e-3, 2e-3, 2e-3, 2e-3]
    xi = np.concatenate([xi, -xi])  # 10 messages in the first window
    T1 = T0 @ pin.exp6(pin.Motion(np.r_[0.1, 0, 0, 0, 0, 0])).homogeneous
    d = np.concatenate([xi[:3], -xi[:3]])  # 6 messages in the second window
    filler = _poses(T0, np.ones((10, 6)))  # outside the windows: far from both means
    T = np.concatenate([_poses(T0, xi), filler, _poses(T1, d), filler[:4]])
    quat = np.array([pin.Quaternion(M[:3, :3]).coeffs() for M in T])  # x, y, z, w
    poses = PoseStream(_t(30), T[:, :3, 3].copy(), quat, topic="/tool", source="rec.bag")
    got = pose_means(poses, WINDOWS)
    np.testing.assert_allclose(got.T[0], T0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.cov[0], xi.T @ xi / 9, rtol=1e-8, atol=1e-18)
    np.testing.assert_allclose(got.T[1], T1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.cov[1], d.T @ d / 5, rtol=1e-8, atol=1e-18)
    assert got.n.tolist() == [10, 6]
    assert got.noise.labels == ("x", "y", "z", "rx", "ry", "rz")
    assert got.noise.period_s == pytest.approx(0.01, rel=1e-12)
    assert got.cov_of_mean.shape == (2, 6, 6)


def test_se3_mean_of_one_pose_is_itself_with_no_spread() -> None:
    T0 = pin.exp6(pin.Motion(np.array([0.5, -0.2, 1.0, 0.3, -0.7, 2.0]))).homogeneous
    mean, spread = se3_mean(T0[None])
    np.testing.assert_allclose(mean, T0, rtol=0, atol=1e-15)
    assert np.array_equal(spread, np.zeros((6, 6)))
    mean, xi = se3_mean_deviations(np.stack([T0, T0]))
    np.testing.assert_allclose(mean, T0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(xi, 0.0, rtol=0, atol=1e-15)
    with pytest.raises(DataError, match=r"^cannot average zero poses$"):
        se3_mean(np.zeros((0, 4, 4)))


def test_no_windows_give_no_samples_and_a_noise_of_nothing() -> None:
    joints = JointStream(_t(30), ("j1", "j2"), np.zeros((30, 2)))
    got = joint_means(joints, ())
    assert got.q.shape == (0, 2) and got.std.shape == (0, 2) and got.n.shape == (0,)
    assert got.noise.cov.shape == (2, 2) and np.all(np.isnan(got.noise.cov))
    assert got.noise.labels == ("j1", "j2") and got.noise.n.size == 0
    assert got.noise.n_eff.size == 0 and got.noise.rho.tolist() == [1.0]


def test_a_window_of_one_message_is_refused_naming_its_stream() -> None:
    joints = JointStream(_t(30), ("j1",), np.zeros((30, 1)), topic="/joints", source="rec.bag")
    with pytest.raises(DataError, match="^" + re.escape(
            "rec.bag: topic /joints: 1 messages in the static window 0.050-0.060 s; at least 2 "
            "needed") + "$"):
        joint_means(joints, (Window(50_000_000, 60_000_000),))


def test_the_mean_of_a_wide_spread_is_iterated_to_the_karcher_mean() -> None:
    """Deviations of 0.4 rad and 0.3 m, not symmetric, from the first pose: one step of
    ``mean_i log(T^-1 T_i)`` is off by the spread's second order; the result must satisfy the
    mean's definition, ``sum_i log6(T^-1 T_i) = 0`` (Pinocchio's log6), to 1e-12."""
    rng = np.random.default_rng(5)
    T0 = pin.exp6(pin.Motion(np.array([0.5, -0.2, 1.0, 0.3, -0.7, 2.0]))).homogeneous
    T = _poses(T0, rng.normal(size=(12, 6)) * [0.3, 0.3, 0.3, 0.4, 0.4, 0.4] + 0.2)
    mean, xi = se3_mean_deviations(T)
    logs = np.array([pin.log6(np.linalg.inv(mean) @ Ti).vector for Ti in T])
    np.testing.assert_allclose(logs.mean(axis=0), 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xi, logs, rtol=0, atol=1e-12)


def _one_set_at_a_time(T: np.ndarray, max_iter: int = 20,
                       tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """The iteration of se3_mean_deviations written for one set (as it was before the sets
    were iterated together)."""
    from casadi_calib import lie

    mean = T[0]
    for _ in range(max_iter):
        xi = np.asarray(lie.se3_log(np.asarray(lie.se3_inverse(mean)) @ T)).reshape(-1, 6)
        step = xi.mean(axis=0)
        mean = mean @ np.asarray(lie.se3_exp(step))
        if np.linalg.norm(step) < tol:
            break
    return mean, np.asarray(lie.se3_log(np.asarray(lie.se3_inverse(mean)) @ T)).reshape(-1, 6)


def test_sets_iterated_together_give_each_sets_own_numbers() -> None:
    """se3_means_deviations: sets that converge after different numbers of steps (spreads of
    1e-6 to 0.3 rad, a set of one pose, one of identical poses) give, to the bit, what each
    set iterated alone gives."""
    from casadi_calib.io.averaging import se3_means_deviations

    rng = np.random.default_rng(21)
    T0 = pin.exp6(pin.Motion(np.array([0.3, -1.2, 0.5, 0.4, -0.2, 1.1]))).homogeneous
    sets = [np.array([T0 @ pin.exp6(pin.Motion(rng.normal(0, s, 6))).homogeneous
                      for _ in range(n)]) for s, n in ((1e-6, 40), (0.3, 25), (0.05, 1),
                                                       (0.01, 133))]
    sets.append(np.array([T0] * 7))
    together = se3_means_deviations(sets)
    assert len(together) == len(sets) and se3_means_deviations([]) == []
    for (mean, xi), T in zip(together, sets, strict=True):
        alone = _one_set_at_a_time(T)
        assert np.array_equal(mean, alone[0]) and np.array_equal(xi, alone[1])

"""calibrations/chain.py and calibrations/hand_eye.py against Pinocchio, finite differences and
scipy (cheap: no solve)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations.chain import planar_base, planar_base_columns, residual_covariance
from casadi_calib.calibrations.hand_eye import (
    LEVER_SIGMAS,
    START_ADVICE,
    mean_transform,
    project_rotation,
    solve_ax_yb,
    top_rows,
    weakest_rotation_axis,
)
from casadi_calib.errors import DataError, InputError
from tests.pinocchio_reference import exp6 as _exp
from tests.pinocchio_reference import inverse as _inv
from tests.pinocchio_reference import log6 as _log
from tests.pinocchio_reference import random_pose

H = 1e-6




def _cov(rng: np.random.Generator, scale: float = 1e-3) -> np.ndarray:
    A = scale * rng.normal(size=(6, 6))
    return A @ A.T + scale**2 * np.eye(6)


def test_residual_covariance_is_the_residuals_jacobian() -> None:
    """r = log(T_pred^-1 T_wt), T_pred = T_wb M with M = T_wb^-1 T_wt (zero residual): its
    Jacobians in the right perturbations of T_wt and T_wb by central differences."""
    rng = np.random.default_rng(0)
    n = 3
    T_wb = np.stack([random_pose(rng) for _ in range(n)])
    T_wt = np.stack([random_pose(rng) for _ in range(n)])
    S_t = np.stack([_cov(rng) for _ in range(n)])
    S_b = np.stack([_cov(rng) for _ in range(n)])
    S_t_before = S_t.copy()
    expected = []
    for i in range(n):
        M = _inv(T_wb[i]) @ T_wt[i]
        J_t = np.zeros((6, 6))
        J_b = np.zeros((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = H

            def r(T_b: np.ndarray, T_t: np.ndarray) -> np.ndarray:
                return _log(_inv(T_b @ M) @ T_t)  # noqa: B023

            J_t[:, j] = (r(T_wb[i], T_wt[i] @ _exp(e)) - r(T_wb[i], T_wt[i] @ _exp(-e))) / (2 * H)
            J_b[:, j] = (r(T_wb[i] @ _exp(e), T_wt[i]) - r(T_wb[i] @ _exp(-e), T_wt[i])) / (2 * H)
        expected.append(J_t @ S_t[i] @ J_t.T + J_b @ S_b[i] @ J_b.T)
    out = residual_covariance(T_wb, T_wt, S_t, S_b)
    np.testing.assert_allclose(out, np.stack(expected), rtol=1e-6, atol=1e-14)
    np.testing.assert_array_equal(S_t, S_t_before)  # the caller's covariances are not changed
    np.testing.assert_array_equal(out, out.transpose(0, 2, 1))
    # no base covariance: the tool's alone; one (6, 6) for every sample
    np.testing.assert_allclose(residual_covariance(T_wb, T_wt, S_t), S_t, rtol=1e-12)
    shared = residual_covariance(T_wb, T_wt, S_t[0], S_b[1])
    np.testing.assert_allclose(shared[1], expected[1] - S_t[1] + S_t[0], rtol=1e-6, atol=1e-14)
    assert shared.shape == (3, 6, 6)


def test_residual_covariance_is_symmetrised() -> None:
    S = np.diag([1.0, 2, 3, 4, 5, 6])
    S[0, 1] = 0.1  # asymmetric on input: the mean of it and its transpose is returned
    T = np.eye(4)[None]
    out = residual_covariance(T, T, S)
    assert out[0, 0, 1] == out[0, 1, 0] == pytest.approx(0.05, abs=1e-15)
    assert out[0, 2, 2] == 3.0


def test_residual_covariance_refuses_bad_shapes() -> None:
    T = np.stack([np.eye(4)] * 2)
    with pytest.raises(InputError, match=r"^cov_T_wt must be finite \(6, 6\) or \(2, 6, 6\); got "
                                         r"shape \(3, 6, 6\)$"):
        residual_covariance(T, T, np.zeros((3, 6, 6)))
    with pytest.raises(InputError, match=r"^cov_T_wb must be finite"):
        residual_covariance(T, T, np.eye(6), np.full((6, 6), np.nan))
    with pytest.raises(InputError, match=r"^T_wb must have shape \(2, 4, 4\), got \(1, 4, 4\)$"):
        residual_covariance(T[:1], T, np.eye(6), np.eye(6))
    with pytest.raises(InputError, match=r"^T_wt must have shape \('?N'?, 4, 4\), got \(4, 4\)$"):
        residual_covariance(T, T[0], np.eye(6))
    # integer covariances are read as floats (the base's term is added to the tool's)
    eye = np.eye(6, dtype=int)
    out = residual_covariance(T, T, eye, eye)
    np.testing.assert_allclose(out, np.broadcast_to(2 * np.eye(6), (2, 6, 6)), atol=1e-15)


def test_planar_base_is_a_yaw_and_a_position() -> None:
    q = np.array([[1.0, -2.0, 0.3], [0.0, 0.5, -3.0]])
    T = planar_base(q)
    for i in range(2):
        expected = np.eye(4)
        expected[:3, :3] = Rotation.from_euler("z", q[i, 2]).as_matrix()
        expected[:2, 3] = q[i, :2]
        np.testing.assert_allclose(T[i], expected, atol=1e-15)
    with pytest.raises(InputError, match=r"^q_b must be finite \(N, 3\) planar coordinates x, y, "
                                         r"yaw; got \(3,\)$"):
        planar_base([1.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"got \(1, 2\)"):
        planar_base([[1.0, 2.0]])
    with pytest.raises(InputError, match="finite"):
        planar_base([[1.0, np.nan, 0.0]])


def test_project_rotation_is_the_nearest_rotation() -> None:
    rng = np.random.default_rng(1)
    R = Rotation.random(random_state=2).as_matrix()
    M = 2.5 * R + 1e-3 * rng.normal(size=(3, 3))
    U, _ = polar(M)  # the nearest orthogonal matrix; a rotation here (det M > 0)
    np.testing.assert_allclose(project_rotation(M), U, atol=1e-12)
    # a reflection: the nearest rotation maximises trace(R^T M) over SO(3)
    F = R @ np.diag([1.0, 1.0, -1.0]) @ np.diag([3.0, 2.0, 1.0])
    P = project_rotation(F)
    assert np.linalg.det(P) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(P @ P.T, np.eye(3), atol=1e-12)
    others = Rotation.random(2000, random_state=3).as_matrix()
    assert np.trace(P.T @ F) >= np.einsum("nij,ij->n", others, F).max()
    np.testing.assert_allclose(P, R, atol=1e-12)  # the flip lands on the smallest singular value


def test_mean_transform_is_the_chordal_mean() -> None:
    R0 = Rotation.random(random_state=4)
    turns = [Rotation.from_rotvec([0.0, 0.0, a]) for a in (0.2, -0.2, 0.5, -0.5)]
    T = np.zeros((4, 4, 4))
    for i, t in enumerate(turns):
        T[i, :3, :3] = (R0 * t).as_matrix()
        T[i, :3, 3] = [i, 2.0 * i, -1.0]
        T[i, 3, 3] = 1.0
    mean = mean_transform(T)
    np.testing.assert_allclose(mean[:3, :3], R0.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(mean[:3, 3], [1.5, 3.0, -1.0], atol=1e-12)
    np.testing.assert_array_equal(mean[3], [0, 0, 0, 1])


def test_weakest_rotation_axis_against_a_search_over_the_sphere() -> None:
    """``min_a mean_i |(C_i - mean C) a|^2`` over unit ``a`` by a dense search (Fibonacci
    sphere), against the eigen-solution."""
    n = 40000
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (3 - np.sqrt(5)) * k
    dirs = np.column_stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z])
    C = Rotation.from_rotvec([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 0], [0.1, 0.1, 0]]).as_matrix()
    D = C - C.mean(axis=0)
    rms = np.sqrt(np.mean(np.sum(np.einsum("nij,mj->nmi", D, dirs) ** 2, axis=2), axis=0))
    axis, value = weakest_rotation_axis(C)
    best = dirs[np.argmin(rms)]
    assert value == pytest.approx(rms.min(), rel=1e-3)
    assert abs(axis @ best) == pytest.approx(1.0, abs=1e-3)
    assert value > 0.01
    # about one axis: that axis stays fixed
    Cz = Rotation.from_rotvec(np.outer([0.0, 0.4, 1.0], [0, 0, 1])).as_matrix()
    axis, value = weakest_rotation_axis(Cz)
    assert abs(axis[2]) == pytest.approx(1.0, abs=1e-9)
    assert value == pytest.approx(0.0, abs=1e-7)
    assert LEVER_SIGMAS == 10.0


def _ax_yb(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    X, Y = random_pose(rng), random_pose(rng)
    A = np.stack([random_pose(rng) for _ in range(n)])
    B = np.stack([_inv(Y) @ a @ X for a in A])  # A X = Y B
    return X, Y, A, B


@pytest.mark.parametrize("n", [3, 20])
def test_solve_ax_yb_recovers_exact_transforms(n: int) -> None:
    X, Y, A, B = _ax_yb(np.random.default_rng(5 + n), n)
    X_hat, Y_hat = solve_ax_yb(A, B)
    np.testing.assert_allclose(X_hat, X, atol=1e-9)
    np.testing.assert_allclose(Y_hat, Y, atol=1e-9)


def test_solve_ax_yb_refuses_one_axis() -> None:
    rng = np.random.default_rng(6)
    X, Y = random_pose(rng), random_pose(rng)
    A = np.stack([np.eye(4)] * 5)
    A[:, :3, :3] = Rotation.from_rotvec(np.outer(np.linspace(0, 1, 5), [0, 0, 1])).as_matrix()
    A[:, :3, 3] = rng.normal(size=(5, 3))
    B = np.stack([_inv(Y) @ a @ X for a in A])
    with pytest.raises(DataError, match=r"^the closed-form start needs samples whose orientations "
                                        r"differ about two axes: record samples"):
        solve_ax_yb(A, B)
    _, _, A1, B1 = _ax_yb(rng, 1)
    with pytest.raises(DataError, match="two axes"):
        solve_ax_yb(A1, B1)
    assert START_ADVICE.startswith("record samples that rotate the tool about two axes")


def test_planar_base_columns_are_the_planar_poses_column_major() -> None:
    rng = np.random.default_rng(8)
    q_b = np.column_stack([rng.uniform(-2, 2, (50, 2)), rng.uniform(-np.pi, np.pi, 50)])
    T = planar_base(q_b)
    assert np.array_equal(planar_base_columns(q_b), T.transpose(0, 2, 1).reshape(50, 16))
    out = np.full((50, 16), np.nan)
    assert planar_base_columns(q_b, out=out) is out and np.array_equal(out, T.transpose(
        0, 2, 1).reshape(50, 16))
    with pytest.raises(InputError, match="q_b must be finite"):
        planar_base_columns(q_b[:, :2])
    with pytest.raises(InputError, match="q_b has 50 rows for 49 samples"):
        planar_base_columns(q_b, out=np.empty((49, 16)))


def test_top_rows_are_the_prepared_samples_layout() -> None:
    """The arm's closed-form start reads the prepared samples' top 3x4 rows (column-major) in
    place: :func:`top_rows` makes the same rows from (N, 4, 4) transforms, and ``_poses``
    turns them back, to the bit."""
    from casadi_calib.calibrations.arm import _poses

    T = np.stack([random_pose(np.random.default_rng(i)) for i in range(20)])
    top = top_rows(T)
    assert top.shape == (20, 12) and np.array_equal(_poses(top), T)
    assert np.array_equal(top[:, :9].reshape(20, 3, 3).transpose(0, 2, 1), T[:, :3, :3])
    assert np.array_equal(top[:, 9:], T[:, :3, 3])

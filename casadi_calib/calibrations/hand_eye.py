"""The closed-form start of the arm calibration: the robot-world/hand-eye problem
``A_i X = Y B_i`` solved linearly (Shah 2013) from its normal equations, with the check that the
samples rotate about two axes (the start is undetermined otherwise)."""

from __future__ import annotations

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import DataError

START_ADVICE = (
    "record samples that rotate the tool about two axes, or start from the nominal: give "
    "[parameters.T_ba] and [parameters.T_et] xyz/rpy and [options] start = \"nominal\" "
    "(in Python: initial=\"nominal\" or a mapping)"
)
"""What to do when the closed-form start cannot be computed (a problem file can do it)."""


def project_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``M`` (Frobenius norm)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return np.asarray(U @ D @ Vt)


def mean_transform(T: np.ndarray) -> np.ndarray:
    """Chordal mean of transforms: projected mean rotation, mean translation."""
    return np.asarray(
        lie.transform(project_rotation(T[:, :3, :3].sum(axis=0)), T[:, :3, 3].mean(0))
    )


LEVER_SIGMAS = 10.0
"""The arm's orientations must turn every direction by this many orientation-noise sigmas
(RMS about their mean) for the closed-form start."""


def rotation_rows(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotations of transforms ``T`` (N, 4, 4) as contiguous rows (N, 9), row-major
    (entry ``3 r + c`` of row n is ``C_n[r, c]``), and their translations (N, 3) (m)."""
    n = len(T)
    return np.ascontiguousarray(T[:, :3, :3]).reshape(n, 9), np.ascontiguousarray(T[:, :3, 3])


def weakest_rotation_axis(C: np.ndarray) -> tuple[np.ndarray, float]:
    """Direction ``a`` that the rotations ``C_i`` (N, 3, 3, or rows (N, 9) as
    :func:`rotation_rows`) move least, and the RMS of ``|(C_i - mean C) a|`` (rad). Rotations
    about two or more axes move every direction; about one axis they leave it fixed; all
    equal, every direction. Computed on the noise-free kinematics, where a rank test on the
    measured poses would take noise for information.

    ``a`` is the eigenvector of the smallest eigenvalue of ``S = mean_i (C_i - M)^T (C_i - M)
    = mean_i C_i^T C_i - M^T M`` (M the mean rotation), the sums read off one 9 x 9 product of
    the rows (a BLAS call; strided (N, 3, 3) reductions are 10-50x slower); the RMS is the
    square root of that eigenvalue."""
    rows = np.ascontiguousarray(C).reshape(-1, 9)
    n = len(rows)
    mean = (np.ones(n) @ rows / n).reshape(3, 3)
    gram = (rows.T @ rows).reshape(3, 3, 3, 3)  # [r, c, r', c']: sum_n C_n[r, c] C_n[r', c']
    S = np.einsum("kikj->ij", gram) / n - mean.T @ mean
    lam, V = np.linalg.eigh(0.5 * (S + S.T))
    return V[:, 0], float(np.sqrt(max(lam[0], 0.0)))


def solve_ax_yb(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear solution (Shah 2013) of ``A_i X = Y B_i`` for X, Y; A, B are (N, 4, 4)
    (:func:`solve_ax_yb_rows`)."""
    return solve_ax_yb_rows(*rotation_rows(A), *rotation_rows(B))


def solve_ax_yb_rows(
    R_A: np.ndarray, t_A: np.ndarray, R_B: np.ndarray, t_B: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear solution (Shah 2013) of ``A_i X = Y B_i`` for X, Y (4 x 4), from the rotations
    of A and B as contiguous rows (N, 9) and their translations (N, 3) (:func:`rotation_rows`).

    The stacked system ``K v = 0``, ``K_i = [I kron R_Ai, -(R_Bi^T kron I)]`` (9N x 18), is
    solved through its normal matrix ``K^T K`` (18 x 18), summed in closed form:
    ``[[I kron sum R_Ai^T R_Ai, -sum R_Bi^T kron R_Ai^T], [(its transpose), sum R_Bi R_Bi^T kron
    I]]``; its
    eigenvector of the smallest eigenvalue is K's right singular vector of the smallest singular
    value. The translations likewise, from the 6 x 6 normal equations of
    ``R_Ai t_X - t_Y = R_Y t_Bi - t_Ai``. Linear in N, vectorised.

    Raises :class:`DataError` when the rotations do not determine the solution."""
    n = len(R_A)
    eye = np.eye(3)
    # Every sum below is one BLAS product of contiguous (N, 9) arrays (row n: R_n row-major,
    # entry 3r + c): numpy's strided (N, 3, 3) views and reductions are 10-50x slower.
    # sum_n kron(R_Bn^T, R_An^T)[3i + k, 3j + l] = sum_n R_Bn[j, i] R_An[l, k]
    cross = (R_B.T @ R_A).reshape(3, 3, 3, 3).transpose(1, 3, 0, 2).reshape(9, 9)
    AtA = np.einsum("kikj->ij", (R_A.T @ R_A).reshape(3, 3, 3, 3))  # sum R_An^T R_An
    BBt = np.einsum("ikjk->ij", (R_B.T @ R_B).reshape(3, 3, 3, 3))  # sum R_Bn R_Bn^T
    KtK = np.empty((18, 18))
    KtK[:9, :9] = np.kron(eye, AtA)
    KtK[:9, 9:] = -cross
    KtK[9:, :9] = -cross.T
    KtK[9:, 9:] = np.kron(BBt, eye)
    lam, V = np.linalg.eigh(KtK)
    s = np.sqrt(np.clip(lam[::-1], 0.0, None))
    if n < 2 or s[-2] < 1e-6 * s[0]:
        raise DataError(
            "the closed-form start needs samples whose orientations differ about two axes: "
            + START_ADVICE
        )
    v = V[:, 0]
    R_X = v[:9].reshape(3, 3, order="F")
    R_Y = v[9:].reshape(3, 3, order="F")
    det = np.linalg.det(R_X)
    scale = np.sign(det) * abs(det) ** (1.0 / 3.0)
    R_X, R_Y = project_rotation(R_X / scale), project_rotation(R_Y / scale)
    rhs = t_B @ np.ascontiguousarray(R_Y.T)
    rhs -= t_A
    sum_A = R_A.sum(axis=0).reshape(3, 3)
    MtM = np.block([[AtA, -sum_A.T], [-sum_A, n * eye]])
    A_t_rhs = np.einsum("rcr->c", (R_A.T @ rhs).reshape(3, 3, 3))  # sum R_An^T rhs_n
    Mtr = np.concatenate([A_t_rhs, -rhs.sum(axis=0)])
    t = np.linalg.solve(MtM, Mtr)
    return np.asarray(lie.transform(R_X, t[:3])), np.asarray(lie.transform(R_Y, t[3:]))

"""The closed-form start of the arm calibration: the robot-world/hand-eye problem
``A_i X = Y B_i`` solved linearly (Shah 2013) from its normal equations, with the check that the
samples rotate about two axes (the start is undetermined otherwise)."""

from __future__ import annotations

from dataclasses import dataclass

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
(RMS about their mean) for the closed-form start (:func:`solve_ax_yb`)."""
START_ROTATION_RMS = 0.01
"""rad: the arm's orientations (noise-free kinematics) must turn every direction by this much
(RMS about their mean, :func:`weakest_axis`) for the closed-form start of the arm. An absolute
threshold, not a multiple of the given orientation sigma: the test is on the kinematics, where
a one-axis motion leaves a direction fixed to rounding (1e-15 rad); a large given sigma (0.1
rad) refused data turning 0.56 rad RMS. It equals ``LEVER_SIGMAS`` times the default 1 mrad."""


def top_rows(T: np.ndarray) -> np.ndarray:
    """The top 3x4 rows of transforms ``T`` (N, 4, 4), column-major, as rows (N, 12): entry
    ``3 c + r`` of row n is ``C_n[r, c]`` (c < 3), entries 9-11 the translation (m). The
    compiled samples of the arm hold their poses so (:mod:`.arm`)."""
    return np.ascontiguousarray(T[:, :3, :].transpose(0, 2, 1)).reshape(len(T), 12)


def weakest_axis(mean: np.ndarray) -> tuple[np.ndarray, float]:
    """Direction ``a`` that rotations with mean ``M`` (3 x 3, their entrywise mean) move
    least, and the RMS of ``|(C_i - M) a|`` (rad). Rotations about two or more axes move every
    direction; about one axis they leave it fixed; all equal, every direction. Computed on the
    noise-free kinematics, where a rank test on the measured poses would take noise for
    information.

    ``a`` is the eigenvector of the smallest eigenvalue of ``S = mean_i (C_i - M)^T (C_i - M)
    = I - M^T M`` (``C_i^T C_i = I`` for rotations); the RMS is the square root of that
    eigenvalue."""
    S = np.eye(3) - mean.T @ mean
    lam, V = np.linalg.eigh(0.5 * (S + S.T))
    return V[:, 0], float(np.sqrt(max(lam[0], 0.0)))


def weakest_rotation_axis(C: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`weakest_axis` of rotations ``C`` (N, 3, 3)."""
    return weakest_axis(np.asarray(C, dtype=float).mean(axis=0))


def solve_ax_yb(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear solution (Shah 2013) of ``A_i X = Y B_i`` for X, Y; A, B are (N, 4, 4)
    (:func:`solve_ax_yb_sums`)."""
    return solve_ax_yb_sums(pair_sums(top_rows(A), top_rows(B)))


@dataclass(frozen=True)
class PairSums:
    """What the closed form of ``A_i X = Y B_i`` needs of the samples: their number ``n``;
    ``P`` (9, 15), ``P[p, q] = sum_i vecR_Ai[p] [t_Ai, top_Bi][q]`` (``vecR`` column-major,
    ``p = 3 c + r``; :func:`top_rows`); ``sum_A``, ``sum_B`` (12) the sums of the top rows.
    Sums of products of the entries, so they can be summed anywhere the samples pass (the
    arm's compiled prepare pass, :attr:`.arm.ArmCalibrator`)."""

    n: int
    P: np.ndarray
    sum_A: np.ndarray
    sum_B: np.ndarray


def pair_sums(top_A: np.ndarray, top_B: np.ndarray) -> PairSums:
    """:class:`PairSums` of the top rows (N, 12) of A and B (any row stride), in two BLAS
    products and the rows' column sums."""
    n = len(top_A)
    R_A = top_A[:, :9]
    P = np.empty((9, 15))
    P[:, :3] = R_A.T @ top_A[:, 9:12]
    P[:, 3:] = R_A.T @ top_B
    ones = np.ones(n)
    return PairSums(n, P, ones @ top_A, ones @ top_B)


def solve_ax_yb_sums(sums: PairSums) -> tuple[np.ndarray, np.ndarray]:
    """Linear solution (Shah 2013) of ``A_i X = Y B_i`` for X, Y (4 x 4) from the samples'
    :class:`PairSums`.

    The stacked system ``K v = 0``, ``K_i = [I kron R_Ai, -(R_Bi^T kron I)]`` (9N x 18),
    ``v = [vec R_X, vec R_Y]`` (column-major), is solved through its normal matrix ``K^T K``
    (18 x 18), summed in closed form. For rotations ``R^T R = R R^T = I``, so it is
    ``[[N I, -S], [-S^T, N I]]`` with ``S = sum R_Bi^T kron R_Ai^T``; its eigenvector of the
    smallest eigenvalue is K's right singular vector of the smallest singular value. The
    translations likewise, from the 6 x 6 normal equations of ``R_Ai t_X - t_Y = R_Y t_Bi -
    t_Ai``: ``[[N I, -sum R_Ai^T], [-sum R_Ai, N I]] [t_X, t_Y] = [sum R_Ai^T (R_Y t_Bi - t_Ai),
    -(R_Y sum t_Bi - sum t_Ai)]``, every sum read off P and the rows' sums. Linear in N.

    Raises :class:`DataError` when the rotations do not determine the solution."""
    n, P = sums.n, sums.P
    eye = np.eye(3)
    # S[3i + k, 3j + l] = sum_n R_Bn[j, i] R_An[l, k] = P[3k + l, 3 + 3i + j]
    S = P[:, 3:12].reshape(3, 3, 3, 3).transpose(2, 0, 3, 1).reshape(9, 9)
    KtK = np.empty((18, 18))
    KtK[:9, :9] = KtK[9:, 9:] = n * np.eye(9)
    KtK[:9, 9:] = -S
    KtK[9:, :9] = -S.T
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
    # (sum R_An^T R_Y t_Bn)[c] = sum_{r, j} R_Y[r, j] P[3c + r, 12 + j]
    A_t_rhs = np.einsum("rj,crj->c", R_Y, P[:, 12:15].reshape(3, 3, 3))
    A_t_rhs -= np.einsum("crr->c", P[:, :3].reshape(3, 3, 3))  # sum R_An^T t_An
    sum_R_A = sums.sum_A[:9].reshape(3, 3, order="F")
    MtM = np.block([[n * eye, -sum_R_A.T], [-sum_R_A, n * eye]])
    Mtr = np.concatenate([A_t_rhs, sums.sum_A[9:12] - R_Y @ sums.sum_B[9:12]])
    t = np.linalg.solve(MtM, Mtr)
    return np.asarray(lie.transform(R_X, t[:3])), np.asarray(lie.transform(R_Y, t[3:]))

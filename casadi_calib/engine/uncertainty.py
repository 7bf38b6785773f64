"""Covariance and identifiability of a least-squares solution, from its Gauss-Newton matrices.

With the whitened Jacobian ``J`` of the data residuals and ``J_p`` of the priors at the solution
(in perturbation coordinates re-centred there), the covariance of the free components is

    Sigma = Z (Z^T (J^T J + J_p^T J_p) Z)^-1 Z^T

where the columns of ``Z`` span the directions that the active constraints (equalities, active
inequalities, bounds at the solution) leave free. Decisions about rank are made on the
column-equilibrated matrix (each column of ``J`` scaled to unit norm), so metres and radians do not
decide them; a singular value of the equilibrated, constraint-reduced ``J`` below
``rank_tolerance`` times the largest one marks a direction the data cannot determine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# A direction's components are named when they carry at least this share of its largest weight.
_NAMING_SHARE = 0.1


@dataclass(frozen=True)
class NullDirection:
    """A combination of parameter components that the data cannot determine."""

    components: tuple[tuple[str, float], ...]
    relative_singular_value: float
    prior_only: bool

    def describe(self) -> str:
        names = [f"{label} ({weight:+.2f})" for label, weight in self.components]
        what = names[0] if len(names) == 1 else " and ".join([", ".join(names[:-1]), names[-1]])
        verb = "is" if len(names) == 1 else "move together and are"
        tail = "determined by the prior only" if self.prior_only else "not determined by the data"
        return f"{what} {verb} {tail} (relative singular value {self.relative_singular_value:.1e})"


@dataclass(frozen=True)
class Identifiability:
    """What the data determine: singular values of the whitened data Jacobian and null spaces."""

    labels: tuple[str, ...]
    singular_values: np.ndarray
    relative_singular_values: np.ndarray
    rank: int
    free_directions: int
    rank_tolerance: float
    null_directions: tuple[NullDirection, ...] = field(default=())

    @property
    def determined(self) -> bool:
        """True when the data, priors and constraints determine every free component."""
        return not any(not d.prior_only for d in self.null_directions)

    def messages(self) -> list[str]:
        return [d.describe() for d in self.null_directions]

    def as_dict(self) -> dict[str, object]:
        return {
            "singular_values": self.singular_values.tolist(),
            "relative_singular_values": self.relative_singular_values.tolist(),
            "rank": self.rank,
            "free_directions": self.free_directions,
            "rank_tolerance": self.rank_tolerance,
            "determined": self.determined,
            "null_directions": [
                {
                    "components": dict(d.components),
                    "prior_only": d.prior_only,
                    "relative_singular_value": d.relative_singular_value,
                    "text": d.describe(),
                }
                for d in self.null_directions
            ],
        }


def _null_space(A: np.ndarray, n: int) -> np.ndarray:
    """Orthonormal basis (n, k) of the null space of A (rows, n)."""
    if A.shape[0] == 0:
        return np.eye(n)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    rank = int(np.sum(s > 1e-10 * max(1.0, s.max() if s.size else 0.0)))
    return Vt[rank:].T


def analyse(
    labels: list[str],
    H_data: np.ndarray,
    H_prior: np.ndarray,
    G_active: np.ndarray,
    rank_tolerance: float = 1e-6,
    H_rank: np.ndarray | None = None,
    B_data: np.ndarray | None = None,
) -> tuple[np.ndarray, Identifiability]:
    """Covariance (n, n) of the free components and the identifiability report.

    ``H_rank``, when given (J^T J on noise-free samples), decides the rank and the null
    directions instead of ``H_data``; the covariance still comes from ``H_data``.

    ``B_data``, when given (a robust loss: the sum of the samples' gradient outer products),
    makes the covariance the M-estimator's sandwich ``A^-1 B A^-1`` (Huber 1967), with
    ``A = H_data + H_prior`` the loss's Hessian and ``B = B_data + H_prior``; without it
    ``B = A`` and the covariance is ``A^-1``. (Inverting the robust-weighted ``J^T J`` alone
    overstates a Huber fit's spread on clean 6-D residuals by about 25 %.)

    ``G_active`` (k, n) holds the Jacobians of the active constraints (bounds as unit rows).
    Components along undetermined directions get infinite variance."""
    n = H_data.shape[0]
    H_decide = H_data if H_rank is None else H_rank
    diag = np.diag(H_decide).copy()
    # A column below the rank threshold on its own is not magnified past it: equilibrating it
    # to unit norm would blow its rounding noise up into couplings with the others.
    floor = rank_tolerance**2 * max(float(diag.max()) if diag.size else 0.0, 0.0)
    diag = np.maximum(diag, floor)
    scale = np.where(diag > 0, 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0)), 1.0)
    S = np.diag(scale)
    Z = _null_space(G_active @ S, n)
    Hd = Z.T @ (S @ H_decide @ S) @ Z
    Hp = Z.T @ (S @ H_prior @ S) @ Z
    lam_d, U = np.linalg.eigh(0.5 * (Hd + Hd.T))
    lam_d = np.clip(lam_d[::-1], 0.0, None)
    U = U[:, ::-1]
    s_rel_all = np.sqrt(lam_d / lam_d[0]) if lam_d.size and lam_d[0] > 0 else np.zeros_like(lam_d)
    rank = int(np.sum(s_rel_all > rank_tolerance))
    lam_max = lam_d[0] if lam_d.size else 0.0
    null_dirs = []
    for k in range(rank, lam_d.size):
        v = U[:, k]
        direction = Z @ v
        prior_curvature = float(v @ Hp @ v)
        prior_only = (lam_max > 0 and prior_curvature > rank_tolerance**2 * lam_max) or (
            lam_max == 0 and prior_curvature > 0
        )
        weights = direction / np.abs(direction).max()
        named = tuple(
            (labels[i], float(weights[i]))
            for i in np.argsort(-np.abs(weights))
            if abs(weights[i]) >= _NAMING_SHARE
        )
        null_dirs.append(NullDirection(named, float(s_rel_all[k]), bool(prior_only)))

    # Covariance from the measured data (and priors), on the directions found determined.
    undetermined = [
        U[:, k] for k, d in zip(range(rank, lam_d.size), null_dirs, strict=True) if not d.prior_only
    ]
    Q = _null_space(np.array(undetermined).reshape(-1, Z.shape[1]), Z.shape[1])
    ZQ = Z @ Q
    H_total = ZQ.T @ (S @ (H_data + H_prior) @ S) @ ZQ
    lam_t, V = np.linalg.eigh(0.5 * (H_total + H_total.T))
    keep = lam_t > rank_tolerance**2 * max(lam_t.max() if lam_t.size else 0.0, 1e-300)
    Vk = V[:, keep]
    cov_y = ZQ @ Vk @ np.diag(1.0 / lam_t[keep]) @ Vk.T @ ZQ.T
    if B_data is not None:
        cov_y = cov_y @ (S @ (B_data + H_prior) @ S) @ cov_y
        cov_y = 0.5 * (cov_y + cov_y.T)
    covariance = S @ cov_y @ S
    for direction in [Z @ u for u in undetermined] + [ZQ @ v for v in V[:, ~keep].T]:
        involved = np.abs(direction) >= _NAMING_SHARE * np.abs(direction).max()
        # Undetermined: infinite variance, undefined correlation with everything else.
        covariance[involved, :] = np.nan
        covariance[:, involved] = np.nan
        covariance[involved, involved] = np.inf
    singular = np.sqrt(np.clip(np.linalg.eigvalsh(0.5 * (H_data + H_data.T)), 0, None))[::-1]
    report = Identifiability(
        tuple(labels),
        singular,
        s_rel_all,
        rank,
        int(Z.shape[1]),
        rank_tolerance,
        tuple(null_dirs),
    )
    return covariance, report

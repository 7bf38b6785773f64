"""The base-parameter reduction: which of the candidate parameters the data can determine, which
are held at their nominal values, and which combination each retained one stands for.

From the whitened Jacobian ``J`` (rows: residual components over configurations, and the
whitened prior rows ``1/sigma`` of the parameters that have a prior; columns: the candidate
parameters) a Householder QR with column pivoting picks a base set (Golub & Van Loan, "Matrix
Computations", 4th ed., sec. 5.4.2). Columns are first scaled to unit norm, so the pivot
``|R_kk|`` of a column is its *relative pivot*: the sine of its angle to the span of the columns
taken before it (a column's 1-sigma is at least ``1 / (|J_k| |R_kk|)``). The order:

1. the ``first`` columns (the frames ``T_ba``, ``T_et``), pivoted among themselves, all kept;
2. the others by largest relative pivot, ties (within :data:`TIE`) to the lower ``rank`` (joint
   offsets before placements), while the largest is at least ``tolerance``;
3. the columns left that carry a prior are kept anyway (their prior rows determine them).

The rest are held. Each held column ``J_h`` is, to the tolerance, a combination of the retained
ones, ``J_h = sum_i c_ih J_i`` (least squares on the data rows), so the data determine
``beta_i = theta_i + sum_h c_ih theta_h``: :attr:`Reduction.combinations` lists the ``c_ih``
above :data:`COEFFICIENT` (units of ``theta_i`` per unit of ``theta_h``).

At random configurations (noise-free, :data:`CONFIGURATIONS` of them, seeded) the held columns are
the structural dependencies of the model (:data:`STRUCTURAL_TOLERANCE`); at the recorded
configurations the same QR of the retained columns finds what those data leave undetermined
(:data:`POOR_TOLERANCE`).

After a solve, :func:`above_limits` picks which retained parameters to hold because their 1-sigma
exceeds a limit (the data determine them, but not to a useful precision).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

CONFIGURATIONS = 48
"""Random configurations the structural reduction evaluates the Jacobian at."""
STRUCTURAL_TOLERANCE = 1e-6
"""Relative pivot below which a column is a combination of the others at random configurations
(exact dependencies give ~1e-13, the weakest independent columns of the bundled arms ~1e-2)."""
POOR_TOLERANCE = 1e-3
"""Relative pivot below which recorded configurations leave a retained parameter undetermined:
its 1-sigma is then over 1000 times what the data would give it alone."""
TIE = 1e-6
"""Relative pivots within this (relative) of the largest count as a tie."""
COEFFICIENT = 1e-6
"""Combination coefficients at or below this (absolute) are left out of the report."""


@dataclass(frozen=True)
class Reduction:
    """The outcome of the reduction, by label (``"T_ba.rz"``, ``"dq.elbow_joint"``,
    ``"P_shoulder_lift_joint.x"``): ``retained`` (estimated), ``held`` (structurally absorbed,
    fixed at nominal on purpose), ``poor`` (retained but undetermined by the recorded
    configurations), ``combinations``: retained label -> {held label -> c_ih};
    ``held_by_data``: of ``held``, those held because the recorded configurations do not
    determine them (not structurally); ``held_uncertain``: of ``held``, those held because a
    solve gave them a 1-sigma above their limit."""

    retained: tuple[str, ...] = ()
    held: tuple[str, ...] = ()
    poor: tuple[str, ...] = ()
    combinations: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    held_by_data: tuple[str, ...] = ()
    held_uncertain: Mapping[str, float] = field(default_factory=dict)
    """Of ``held``, those held because their 1-sigma in a solve exceeded their limit: label ->
    that 1-sigma (m or rad) when it was picked (:func:`above_limits`)."""


def pivoted_qr(
    J: np.ndarray,
    first: Sequence[int] = (),
    rank: Sequence[int] | None = None,
    tolerance: float = STRUCTURAL_TOLERANCE,
    keep: Sequence[int] = (),
) -> tuple[list[int], np.ndarray]:
    """Columns of ``J`` taken by the pivoted QR (module docstring), in order, and their
    relative pivots. ``first``: columns taken first, all of them; ``rank``: per column, lower
    wins a tie; ``keep``: columns taken (last) even below ``tolerance``."""
    m, n = J.shape
    norms = np.linalg.norm(J, axis=0)
    A = J / np.where(norms > 0, norms, 1.0)
    ranks = np.zeros(n) if rank is None else np.asarray(rank, dtype=float)
    left = list(range(n))
    taken: list[int] = []
    pivots: list[float] = []
    forced = [c for c in first]
    k = 0
    while left and k < m:
        residual = np.linalg.norm(A[k:, left], axis=0)
        pool = [i for i, c in enumerate(left) if c in forced] if forced else list(range(len(left)))
        best = max(residual[i] for i in pool)
        if not forced and best < tolerance:
            pool = [i for i, c in enumerate(left) if c in keep]
            if not pool:
                break
            best = max(residual[i] for i in pool)
        ties = [i for i in pool if residual[i] >= best * (1 - TIE)]
        pick = min(ties, key=lambda i: (ranks[left[i]], left[i]))
        c = left.pop(pick)
        if c in forced:
            forced.remove(c)
        taken.append(c)
        pivots.append(float(residual[pick]))
        # Householder reflection zeroing column c below row k, applied to all columns left.
        x = A[k:, c].copy()
        alpha = -np.copysign(np.linalg.norm(x), x[0] if x[0] != 0 else 1.0)
        v = x
        v[0] -= alpha
        vn = float(v @ v)
        if vn > 0:
            A[k:, :] -= np.outer(v, (2.0 / vn) * (v @ A[k:, :]))
        k += 1
    return taken, np.array(pivots)


def reduce(
    J: np.ndarray,
    labels: Sequence[str],
    first: Sequence[str],
    prior_rows: Mapping[str, float] | None = None,
    rank: Mapping[str, int] | None = None,
    tolerance: float = STRUCTURAL_TOLERANCE,
) -> Reduction:
    """The base set of the whitened Jacobian ``J`` (rows: data, columns: ``labels``):
    ``first`` labels kept first, ``prior_rows`` label -> 1/sigma (a whitened prior row, and
    the label is never held), ``rank`` label -> tie priority (lower first)."""
    labels = list(labels)
    prior_rows = dict(prior_rows or {})
    taken, _ = pivoted_qr(
        with_prior_rows(J, labels, prior_rows),
        first=[labels.index(c) for c in first],
        rank=[(rank or {}).get(c, 0) for c in labels],
        tolerance=tolerance,
        keep=[labels.index(c) for c in prior_rows],
    )
    retained = sorted(taken)
    held = [c for c in range(len(labels)) if c not in taken]
    combinations: dict[str, dict[str, float]] = {labels[i]: {} for i in retained}
    if held and retained:
        coef, *_ = np.linalg.lstsq(J[:, retained], J[:, held], rcond=None)
        for a, i in enumerate(retained):
            for b, h in enumerate(held):
                if abs(coef[a, b]) > COEFFICIENT:
                    combinations[labels[i]][labels[h]] = float(coef[a, b])
    return Reduction(
        tuple(labels[i] for i in retained),
        tuple(labels[h] for h in held),
        (),
        {k: v for k, v in combinations.items() if v},
    )


def with_prior_rows(J: np.ndarray, labels: Sequence[str], prior_rows: Mapping[str, float]
                    ) -> np.ndarray:
    """``J`` with one whitened prior row ``1/sigma`` (on its own column) per ``prior_rows``
    label below it."""
    rows = np.zeros((len(prior_rows), len(labels)))
    for k, (label, w) in enumerate(prior_rows.items()):
        rows[k, list(labels).index(label)] = w
    return np.vstack([J, rows])


def square_root(information: np.ndarray) -> np.ndarray:
    """``B`` (n x n) with ``B^T B = information`` (symmetric, positive semi-definite): the
    pivoted QR of ``B`` is that of any ``J`` with ``J^T J = information`` (it depends on the
    columns' inner products only), so an information matrix summed over any number of samples
    stands for their Jacobian."""
    w, V = np.linalg.eigh(0.5 * (information + information.T))
    return np.sqrt(np.clip(w, 0.0, None))[:, None] * V.T


def undetermined(
    J: np.ndarray,
    labels: Sequence[str],
    first: Sequence[str],
    prior_rows: Mapping[str, float] | None = None,
    tolerance: float = POOR_TOLERANCE,
) -> tuple[str, ...]:
    """The labels (columns of ``J``, the retained set at the recorded configurations) whose
    relative pivot in the same QR falls below ``tolerance``: the data do not determine them."""
    labels = list(labels)
    A = with_prior_rows(J, labels, dict(prior_rows or {}))
    taken, pivots = pivoted_qr(A, first=[labels.index(c) for c in first], tolerance=0.0)
    poor = {taken[k] for k in range(len(taken)) if pivots[k] < tolerance}
    poor |= set(range(len(labels))) - set(taken)
    return tuple(labels[c] for c in sorted(poor))


def above_limits(
    covariance: np.ndarray,
    labels: Sequence[str],
    limits: Mapping[str, float],
) -> dict[str, float]:
    """The labels to hold so that every other label of ``limits`` has a 1-sigma within its
    limit, greedily: label -> its 1-sigma when picked (m or rad), in the order picked.

    ``covariance`` (n x n, of ``labels``: the solve's, inf on undetermined components) is that
    of a linearised least squares, ``P = H^-1``. Holding component k at its nominal value
    leaves the others the covariance ``(H_rr)^-1 = P_rr - P_rk P_kk^-1 P_kr`` (the Schur
    complement: conditioning the Gaussian on ``theta_k``), so one pass picks, each time, the
    component furthest above its limit (the largest ``sigma / limit``), conditions on it and
    looks again: of two components that only a combination of the data fixes, one is held and
    the other is then determined. Components with an infinite (or nan) variance are picked
    first, all of them (there is no covariance to condition on). Labels not in ``limits`` are
    never picked (the frames, components with a prior)."""
    labels = list(labels)
    P = np.array(covariance, dtype=float)
    picked: dict[str, float] = {}
    diag = np.diag(P)
    bad = [i for i, c in enumerate(labels)
           if c in limits and not (np.isfinite(diag[i]) and diag[i] >= 0)]
    for i in bad:
        picked[labels[i]] = float("inf")
    finite = [i for i in range(len(labels)) if np.isfinite(diag[i]) and diag[i] >= 0]
    P = P[np.ix_(finite, finite)]
    names = [labels[i] for i in finite]
    while names:
        sigma = np.sqrt(np.clip(np.diag(P), 0.0, None))
        ratio = np.array([sigma[k] / limits[c] if c in limits else 0.0
                          for k, c in enumerate(names)])
        k = int(np.argmax(ratio))
        if not ratio[k] > 1.0:
            break
        picked[names[k]] = float(sigma[k])
        P = P - np.outer(P[:, k], P[k, :]) / P[k, k]
        keep = [i for i in range(len(names)) if i != k]
        P, names = P[np.ix_(keep, keep)], [names[i] for i in keep]
    return picked

"""Optimal experiment design on the engine's own Jacobians: which K of N candidate samples
determine a problem's parameters best.

For candidate sample i the engine's whitened one-sample Jacobian ``J_i = de_i/dx`` (m x n, at
the nominal values, from :meth:`~casadi_calib.engine.problem.Problem.sample_functions`, compiled
like the solver's functions) gives its information ``J_i^T J_i``. A set S of samples, with the
problem's priors ``H_p = J_p^T J_p`` and its equality constraints (Jacobian ``G``, null-space
basis ``Z``), has the covariance the solver reports (:mod:`casadi_calib.engine.uncertainty`)

    Sigma(S) = Z (Z^T (sum_{i in S} J_i^T J_i + H_p) Z)^-1 Z^T.

Inequality constraints and bounds are taken as inactive. The design minimises

    A-optimal:  sum_j Sigma_jj(S) / Sigma_jj(all candidates, scaled to |S| samples)
    D-optimal:  log det Z^T Sigma(S) Z

the first the sum of the components' variances, each relative to what the whole candidate set
gives (so metres and radians weigh alike), the second the volume of the confidence ellipsoid
(invariant to units). The search is greedy (each step adds the candidate that lowers the
criterion most, a rank-m update: ``M = I + J Sigma J^T``, A gain ``tr(M^-1 J Sigma Q Sigma J^T)``,
D gain ``log det M``), then exchange (Fedorov's: each chosen sample in turn is replaced by the
candidate that lowers the criterion most, until no swap helps), as in V. V. Fedorov, "Theory of
Optimal Experiments", Academic Press, 1972, ch. 3. Until the chosen samples determine every
direction, a ridge of 1e-8 (in units of a mean candidate's information) keeps the matrices
invertible.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib.engine.evaluation import Chunked
from casadi_calib.engine.native.codegen import compile_functions
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.uncertainty import analyse
from casadi_calib.errors import DataError

Criterion = Literal["A", "D"]
CHUNK = 256
"""Candidates per call of the mapped Jacobian (the compiled code does not depend on N)."""
RIDGE = 1e-8
MAX_PASSES = 20


def candidate_jacobians(
    problem: Problem, term: str, samples: np.ndarray, nominal: np.ndarray | None = None
) -> np.ndarray:
    """Whitened Jacobians ``de/dx`` (N, m, nx) of ``term``'s residual at each sample (N,
    data_size, raw as the solver takes them), with the blocks at ``nominal`` (default: their
    nominal values) and the term's default noise model."""
    residual = next(r for r in problem.residuals if r.name == term)
    functions = {f.name(): f for f, _ in problem.sample_functions()}
    jac = functions[f"{term}_jacobian"]
    mapped = jac.map(f"{term}_plan_jacobian_{CHUNK}", "serial", CHUNK, [0, 1, 3], [])
    if problem.backend == "compiled":
        (mapped,) = compile_functions([mapped])
    W = residual.noise.sqrt_information(residual.size, f"residual {term}")
    nominal_vec = problem.layout.nominal_vector() if nominal is None else nominal
    n, nx, m = len(samples), problem.layout.nx, residual.size
    pad = -n % CHUNK
    data = np.concatenate([samples, np.repeat(samples[:1], pad, axis=0)]) if pad else samples
    run = Chunked(mapped, CHUNK, [False, False, True, False], [False])
    (out,) = run(np.zeros(nx), nominal_vec, data, np.asarray(W, dtype=float).T.ravel())
    # each row: one sample's J (m x nx), column-major
    return out[:n].reshape(n, nx, m).transpose(0, 2, 1)


def prior_information(problem: Problem, nominal: np.ndarray | None = None) -> np.ndarray:
    """``J_p^T J_p`` (nx, nx) of the blocks' priors at ``nominal`` (x = 0)."""
    layout = problem.layout
    x, p = ca.SX.sym("x", layout.nx), ca.SX.sym("nominal", layout.np)
    values = layout.values(x, p)
    parts = [
        ca.mtimes(ca.DM(b.prior_sqrt_info), b.local(ca.DM(b.prior_mean), values[b.name]))
        for b in layout.blocks
        if b.prior_mean is not None and b.prior_sqrt_info is not None
    ]
    if not parts:
        return np.zeros((layout.nx, layout.nx))
    jac = ca.Function("prior_jacobian", [x, p], [ca.jacobian(ca.vertcat(*parts), x)])
    nominal_vec = layout.nominal_vector() if nominal is None else nominal
    J = np.asarray(ca.densify(jac(np.zeros(layout.nx), nominal_vec)), dtype=float)
    return J.T @ J


def equality_jacobian(problem: Problem, nominal: np.ndarray | None = None) -> np.ndarray:
    """Rows (k, nx) of the Jacobian of the problem's equality constraints at x = 0."""
    lower, upper = problem.constraint_bounds
    nx = problem.layout.nx
    if not lower.size:
        return np.zeros((0, nx))
    nominal_vec = problem.layout.nominal_vector() if nominal is None else nominal
    jac = problem.constraint_function()(np.zeros(nx), nominal_vec, np.zeros(lower.size))[1]
    return np.asarray(ca.densify(jac), dtype=float)[lower == upper]


def _null_space(G: np.ndarray, n: int) -> np.ndarray:
    if not G.shape[0]:
        return np.eye(n)
    _, s, Vt = np.linalg.svd(G, full_matrices=True)
    rank = int(np.sum(s > 1e-10 * max(1.0, float(s.max()))))
    return np.asarray(Vt[rank:].T)


@dataclass(frozen=True)
class Information:
    """What the design needs of a problem: labels of the free components, per-candidate
    whitened Jacobians ``J`` (N, m, nx), the priors' information and the equality
    constraints' Jacobian."""

    labels: tuple[str, ...]
    J: np.ndarray
    H_prior: np.ndarray
    G: np.ndarray

    def covariance(self, chosen: Any) -> np.ndarray:
        """The covariance (nx, nx) the solver would report for the chosen candidates
        (infinite variance along directions they do not determine)."""
        Js = self.J[np.asarray(chosen, dtype=int)]
        H = np.einsum("kmi,kmj->ij", Js, Js)
        cov, _ = analyse(list(self.labels), H, self.H_prior, self.G)
        return cov

    def std(self, chosen: Any) -> np.ndarray:
        """1-sigma of each free component (m, rad) for the chosen candidates."""
        return np.sqrt(np.clip(np.diag(self.covariance(chosen)), 0.0, None))


class Selector:
    """Greedy-then-exchange selection of candidates (module docstring) on the reduced, scaled
    coordinates u (``x = Z S u``); ``separation(i, chosen)`` says which candidates may join."""

    def __init__(self, info: Information, criterion: Criterion = "A") -> None:
        if criterion not in ("A", "D"):
            raise ValueError(f"criterion must be 'A' or 'D', got {criterion!r}")
        self.criterion = criterion
        n_cand, _, nx = info.J.shape
        Z = _null_space(info.G, nx)
        A = info.J @ Z
        H_all = np.einsum("kmi,kmj->ij", A, A)
        scale = np.sqrt(np.clip(np.diag(H_all) / n_cand, 1e-300, None))
        S = np.diag(1.0 / scale)
        self.A = A @ S
        self.m = self.A.shape[2]
        self.H0 = S @ Z.T @ info.H_prior @ Z @ S + RIDGE * np.eye(self.m)
        H_full, report = analyse(
            list(info.labels), np.einsum("kmi,kmj->ij", info.J, info.J), info.H_prior, info.G
        )
        if not report.determined:
            raise DataError(
                "the candidates cannot determine "
                + "; ".join(d.describe() for d in report.null_directions if not d.prior_only)
            )
        # A-optimal weights: 1 / the variance each component has with all candidates
        var_ref = np.diag(H_full) * n_cand
        Q_x = np.diag(np.where(var_ref > 1e-12 * var_ref.max(), 1.0 / np.where(
            var_ref > 0, var_ref, 1.0), 0.0))
        self.Q = S @ Z.T @ Q_x @ Z @ S
        w, V = np.linalg.eigh(0.5 * (self.Q + self.Q.T))
        self.R = V * np.sqrt(np.clip(w, 0.0, None))
        self.At = np.ascontiguousarray(self.A.transpose(0, 2, 1))

    def value(self, H: np.ndarray) -> float:
        """The criterion of information ``H`` (reduced, scaled, ridge included): lower is better."""
        if self.criterion == "A":
            return float(np.trace(self.Q @ np.linalg.inv(H)))
        return float(-np.linalg.slogdet(H)[1])

    def information(self, chosen: Any) -> np.ndarray:
        As = self.A[np.asarray(chosen, dtype=int)]
        return self.H0 + np.einsum("kmi,kmj->ij", As, As)

    def gains(self, H: np.ndarray) -> np.ndarray:
        """How much adding each candidate to information ``H`` lowers the criterion (N,)."""
        # stacked products, not one (N r, m) GEMM: numpy runs these small ones itself, where a
        # BLAS call would start its threads (slow on a busy machine)
        B = self.A @ np.linalg.inv(H)  # (N, r, m)
        M = B @ self.At + np.eye(self.A.shape[1])  # I + A Sigma A^T
        L = _cholesky(np.ascontiguousarray(M.transpose(1, 2, 0)))
        if self.criterion == "D":
            return 2.0 * np.sum(np.log(np.diagonal(L).T), axis=0)
        # tr(M^-1 B Q B^T) = |L^-1 B R|^2 with Q = R R^T
        F = B @ self.R
        return np.sum(np.square(_forward(L, np.ascontiguousarray(F.transpose(1, 2, 0)))),
                      axis=(0, 1))

    def greedy(self, k: int, allowed: Any, start: list[int] | None = None) -> list[int]:
        """``start`` extended greedily to ``k`` candidates; ``allowed(chosen)`` is the mask
        (N,) of candidates that may join ``chosen``."""
        chosen = list(start or [])
        H = self.information(chosen)
        while len(chosen) < k:
            g = np.where(allowed(chosen), self.gains(H), -np.inf)
            best = int(np.argmax(g))
            if not np.isfinite(g[best]):
                break
            chosen.append(best)
            H = H + self.A[best].T @ self.A[best]
        return chosen

    def exchange(self, chosen: list[int], allowed: Any) -> list[int]:
        """Swap chosen candidates for better ones until no swap lowers the criterion."""
        chosen = list(chosen)
        current = self.value(self.information(chosen))
        for _ in range(MAX_PASSES):
            improved = False
            for pos in range(len(chosen)):
                others = chosen[:pos] + chosen[pos + 1 :]
                H = self.information(others)
                g = np.where(allowed(others), self.gains(H), -np.inf)
                best = int(np.argmax(g))
                if best == chosen[pos] or not np.isfinite(g[best]):
                    continue
                trial = self.value(H + self.A[best].T @ self.A[best])
                if trial < current - 1e-9 * abs(current):
                    chosen[pos], current, improved = best, trial, True
            if not improved:
                break
        return chosen


def _cholesky(M: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a stack of small positive definite matrices (r, r, N), the
    stack last: each step is one vector operation over N (numpy's batched routines cost
    microseconds per matrix)."""
    r = M.shape[0]
    L = np.zeros_like(M)
    for j in range(r):
        s = M[j, j].copy()
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, r):
            t = M[i, j].copy()
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    return L


def _forward(L: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``L^-1 F`` for stacks (stack last) of lower-triangular L (r, r, N) and F (r, c, N)."""
    X = np.empty_like(F)
    for i in range(L.shape[0]):
        t = F[i].copy()
        for j in range(i):
            t -= L[i, j] * X[j]
        X[i] = t / L[i, i]
    return X


def separation(q: np.ndarray, min_distance: float) -> Any:
    """``allowed(chosen)``: candidates not chosen yet and at least ``min_distance`` (Euclidean
    norm of the coordinates' differences) from every chosen one."""

    def allowed(chosen: list[int]) -> np.ndarray:
        mask = np.ones(len(q), dtype=bool)
        if chosen:
            mask[chosen] = False
            if min_distance > 0:
                d = np.linalg.norm(q[:, None, :] - q[chosen][None, :, :], axis=2)
                mask &= np.all(d >= min_distance, axis=1)
        return mask

    return allowed


@dataclass(frozen=True)
class Selection:
    """The chosen candidates for each number of poses 1 .. k_max (``by_count[k]``)."""

    by_count: Mapping[int, list[int]]


def select(
    info: Information,
    k: int,
    q: np.ndarray,
    *,
    criterion: Criterion = "A",
    min_distance: float = 0.0,
    up_to: int | None = None,
) -> Selection:
    """The best ``k`` candidates (greedy, then exchange) and, for a curve of sigma against the
    number of poses: the best set of every size below k (each greedy from the previous size's
    set, then exchanged), and above k up to ``up_to`` the k poses plus the next best ones
    (greedy: what recording more after the plan would give). ``q`` (N, nv): the candidates'
    coordinates, for ``min_distance``."""
    selector = Selector(info, criterion)
    allowed = separation(q, min_distance)
    out: dict[int, list[int]] = {}
    chosen: list[int] = []
    for size in range(1, max(k, up_to or k) + 1):
        grown = selector.greedy(size, allowed, chosen)
        if len(grown) < size:
            break
        chosen = selector.exchange(grown, allowed) if size <= k else grown
        out[size] = chosen
    return Selection(out)


def path_order(q: np.ndarray, home: np.ndarray) -> list[int]:
    """An order of the poses ``q`` (K, nv) that shortens the joint-space path from ``home``:
    nearest neighbour, then 2-opt. A move's length is its largest coordinate change (joints move
    together, so the slowest one sets the time)."""
    points = np.vstack([home[None, :], q])
    D = np.max(np.abs(points[:, None, :] - points[None, :, :]), axis=2)
    order, left = [0], set(range(1, len(points)))
    while left:
        nxt = min(left, key=lambda j: D[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for i in range(1, len(order) - 1):
            for j in range(i + 1, len(order)):
                a, b = order[i - 1], order[i]
                c = order[j]
                d = order[j + 1] if j + 1 < len(order) else None
                before = D[a, b] + (D[c, d] if d is not None else 0.0)
                after = D[a, c] + (D[b, d] if d is not None else 0.0)
                if after < before - 1e-12:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return [k - 1 for k in order[1:]]


def path_length(q: np.ndarray, home: np.ndarray) -> float:
    """The path home -> q[0] -> q[1] ... (largest coordinate change of each move, summed)."""
    points = np.vstack([home[None, :], q])
    return float(np.sum(np.max(np.abs(np.diff(points, axis=0)), axis=1)))

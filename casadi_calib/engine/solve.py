"""Solve a :class:`~.problem.Problem` with IPOPT and report what the data determined.

IPOPT gets the objective's gradient ``sum_i rho'_i J_i^T e_i`` and the Gauss-Newton Hessian
``sum_i rho'_i J_i^T J_i`` (plus the exact Hessian of the constraints) through ``grad_f`` and
``hess_lag``, all from one pass over the samples per point
(:class:`~casadi_calib.engine.evaluation.Evaluator`), with its variables in standard deviations
(:meth:`~.problem.Problem.gauss_newton_solver`); ``exact_hessian=True`` lets IPOPT
differentiate the objective twice instead.
After the solve the estimate becomes the nominal value (``T_nominal <- T_nominal @ exp(xi*)``)
and the covariance is evaluated there, with perturbations ``xi = 0``: the inverse of the
Gauss-Newton matrix, or a sandwich ``A^-1 B A^-1`` for robust losses and for terms whose samples
carry stamps (noise correlated in time: the residuals' autocorrelation at the solution, each
sample counted ``g_i`` times in B, :mod:`.correlation`). Then the fit-quality gate
(:mod:`.quality`) compares chi-square with its range, components weaker than asked (``weak=``)
are named, and directions that only a prior determines are named unless every prior involved is
``Prior(intended=True)``; each is a warning and in ``Result.messages``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from casadi_calib.engine import blas, correlation
from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.engine.evaluation import Evaluator
from casadi_calib.engine.quality import Gate, TermSamples, assess, constraints_against_data
from casadi_calib.engine.result import BlockEstimate, Result, TermResiduals
from casadi_calib.engine.uncertainty import Identifiability, analyse
from casadi_calib.errors import (
    FitQualityWarning,
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
    ProblemError,
    SolveFailed,
    WeakParameterWarning,
    warn,
)

if TYPE_CHECKING:  # the problem calls this module (Problem.solve); no import back at run time
    from casadi_calib.engine.chunks import Sampled
    from casadi_calib.engine.problem import Problem

_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_ACTIVE_TOLERANCE = 1e-7


@blas.one_thread()  # the small dense algebra after the passes (engine/blas.py)
def solve(
    problem: Problem,
    data: Mapping[str, Any] | Sampled,
    *,
    nominal: Mapping[str, Any] | None = None,
    initial: Mapping[str, Any] | None = None,
    exact_hessian: bool = False,
    strict: bool = False,
    rank_tolerance: float = 1e-6,
    gate: Gate = "two-sided",
    weak: Mapping[str, Mapping[str, float]] | None = None,
) -> Result:
    """Solve ``problem`` on ``data`` (per residual term: (N, data_size) array or Observations).

    ``nominal`` replaces blocks' nominal values (bounds and fixed components are relative to it);
    ``initial`` gives start values (projected onto the free components). Raises
    :class:`~casadi_calib.errors.SolveFailed` when IPOPT does not converge and, with
    ``strict=True``, :class:`~casadi_calib.errors.IdentifiabilityError` when the data cannot
    determine some direction; otherwise that is a warning and infinite standard deviations.

    ``gate``: the fit-quality gate, "two-sided" (chi2 above its 99.9 % range makes the
    result "suspect", below it is a warning, each a :class:`~casadi_calib.errors.
    FitQualityWarning`; active constraints against the data are suspect too), "upper" (only too
    high a chi2: for noise known to be overstated) or "off". ``weak``: per block, per component
    the largest useful 1-sigma (m, rad, or the component's unit): a finite std above it is a
    :class:`~casadi_calib.errors.WeakParameterWarning` (see :func:`se3_thresholds`)."""
    layout = problem.layout
    _check_weak(problem, weak)
    if layout.nx == 0:
        raise ProblemError(
            "nothing to estimate: every component of every block is fixed "
            "(use cost_at to evaluate the residuals at given values)"
        )
    sampled = problem.sample(data)
    nominal_vec = layout.nominal_vector(nominal)
    nominals = layout.split_values(nominal_vec)
    x0 = _start(problem, nominals, initial)
    lbx = (
        np.concatenate([b.lower[list(b.free)] for b in layout.blocks]) if layout.nx else np.zeros(0)
    )
    ubx = (
        np.concatenate([b.upper[list(b.free)] for b in layout.blocks]) if layout.nx else np.zeros(0)
    )
    x0 = np.clip(x0, lbx, ubx)
    lbg, ubg = problem.constraint_bounds
    evaluator = problem.evaluator(sampled)
    residuals_before = evaluator.report(x0, nominal_vec)
    cost_initial = evaluator.cost(x0, nominal_vec)

    if exact_hessian:
        solver = problem.exact_solver(sampled.shape)
        p: Any = problem.exact_parameters(evaluator, nominal_vec)
        scale, g_scale = np.ones(layout.nx), np.ones(lbg.size)
    else:
        gauss_newton = problem.gauss_newton_solver()
        scale, g_scale = _solver_scaling(problem, evaluator, x0, nominal_vec)
        solver, p = gauss_newton.solver, np.concatenate([nominal_vec, scale, g_scale])
        gauss_newton.bind(evaluator)
    started = time.perf_counter()
    try:
        sol = solver(
            x0=x0 / scale,
            p=p,
            lbx=lbx / scale,
            ubx=ubx / scale,
            lbg=lbg * g_scale,
            ubg=ubg * g_scale,
        )
    except RuntimeError as err:
        raise SolveFailed(f"IPOPT stopped with an error: {err}", solver.stats()) from err
    finally:
        if not exact_hessian:
            gauss_newton.bind(None)
    elapsed = time.perf_counter() - started
    stats = dict(solver.stats())
    status = str(stats.get("return_status", "unknown"))
    x_star = np.clip(scale * np.asarray(sol["x"], dtype=float).ravel(), lbx, ubx)

    # The values at x* as the last pass evaluated them (Block.retract's numbers, from the
    # tangent map): the pass's sums and residual report then serve the estimate.
    centred = evaluator.values(x_star, nominal_vec)
    values = {name: v.copy() for name, v in layout.split_values(centred).items()}
    zero = np.zeros(layout.nx)
    cost, grad, H_data, H_prior = evaluator.recentred(x_star, nominal_vec, centred)
    G_active, active_names = _active_constraints(problem, x_star, lbx, ubx, nominal_vec, centred)
    if status not in _CONVERGED and not _stalled_at_optimum(
        status, grad, H_data + H_prior, G_active, problem, x_star, nominal_vec
    ):
        raise SolveFailed(
            f"IPOPT did not converge: {status} after {stats.get('iter_count', '?')} iterations "
            f"(cost {cost_initial:.6g} -> {cost:.6g})",
            stats,
        )
    H_rank = evaluator.ideal_gauss_newton(zero, centred)
    residuals_after = evaluator.report(zero, centred)
    correlations = _correlations(sampled, residuals_after)
    inflation = {
        name: _per_sample(c, sampled.observations[name].stamps, sampled.masks[name])
        for name, c in correlations.items()
        if c.rho.size > 1
    }
    H_loss, B_data = _robust_sandwich(evaluator, zero, centred, H_data, H_prior, inflation)
    covariance, report = analyse(
        problem.labels, H_loss, H_prior, G_active, rank_tolerance, H_rank=H_rank, B_data=B_data
    )
    messages: list[str] = []
    if not report.determined:
        message = "; ".join(
            m
            for m, d in zip(report.messages(), report.null_directions, strict=True)
            if not d.prior_only
        )
        if strict:
            raise IdentifiabilityError(f"the data cannot determine: {message}", report)
        messages.append(f"the data cannot determine: {message}")
        warn(messages[-1], IdentifiabilityWarning, stacklevel=3)
    prior_only, marks = _unintended_prior_only(problem, report)
    if prior_only:
        messages.append(
            "only a prior determines (the data do not check it): "
            + "; ".join(prior_only)
            + "; record data that move it"
            + (f", or {' and '.join(marks)} when that is on purpose" if marks else "")
        )
        warn(messages[-1], IdentifiabilityWarning, stacklevel=3)

    blocks = {}
    for b in layout.blocks:
        sl = layout.x_slices[b.name]
        cov = np.zeros((b.dim, b.dim))
        free = list(b.free)
        cov[np.ix_(free, free)] = covariance[sl, sl]
        blocks[b.name] = BlockEstimate(
            b.name,
            b.kind,
            values[b.name],
            nominals[b.name],
            b.names,
            b.units,
            b.fixed,
            cov,
            b.describe(values[b.name]),
        )
    terms = {}
    for name in sampled.observations:
        raw_b, white_b, _ = residuals_before[name]
        raw_a, white_a, weights = residuals_after[name]
        terms[name] = TermResiduals(
            problem._terms[name].residual.component_names,
            raw_b,
            raw_a,
            white_b,
            white_a,
            weights,
            sampled.masks[name],
        )
    r_prior, J_prior = problem._prior(zero, centred)
    informative = np.any(np.asarray(ca.densify(J_prior), dtype=float) != 0, axis=1)
    undetermined = sum(not d.prior_only for d in report.null_directions)
    quality = assess(
        {
            name: _term_samples(
                problem._terms[name].residual, t, sampled.observations[name],
                correlations[name].kappa if name in correlations else None,
            )
            for name, t in terms.items()
        },
        np.asarray(r_prior, dtype=float).ravel()[informative],
        report.free_directions - undetermined,
        gate=gate,
        active=tuple(dict.fromkeys(active_names)),
    )
    against = None if gate == "off" else constraints_against_data(
        grad, H_data + H_prior, G_active, tuple(active_names))
    if against is not None:
        quality = replace(quality, status="suspect", message=(
            against if quality.message is None else f"{quality.message}; {against}"))
    if quality.message is not None:
        messages.append(quality.message)
        warn(quality.message, FitQualityWarning, stacklevel=3)
    weak_found = _weak_components(blocks, weak or {})
    if weak_found:
        messages.append(
            "weakly determined: "
            + ", ".join(text for _, text in weak_found)
            + "; record samples that move these components further, or constrain them"
        )
        warn(messages[-1], WeakParameterWarning, stacklevel=3)
    return Result(
        blocks,
        tuple(problem.labels),
        covariance,
        terms,
        cost_initial,
        float(cost),
        int(quality.dof),
        int(stats.get("iter_count", -1)),
        elapsed,
        status,
        report,
        stats,
        quality.chi2,
        quality.chi2_range,
        quality.status,
        quality.worst_samples,
        quality.outliers,
        tuple(label for label, _ in weak_found),
        tuple(messages),
        np.asarray(H_data, dtype=float),
        correlation=correlations,
        gate_noise_dof=quality.noise_dof,
        gate_correlation=quality.correlation,
        prior_only=tuple(prior_only),
    )


def _correlations(
    sampled: Sampled, residuals: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> dict[str, SampleCorrelation]:
    """Per term with stamps, the autocorrelation of its whitened residuals at the solution
    (the samples included, in time order; :mod:`.correlation`)."""
    out = {}
    for name, obs in sampled.observations.items():
        if obs.stamps is None:
            continue
        keep = sampled.masks[name]
        out[name] = correlation.estimate(residuals[name][1][keep], obs.stamps[keep])
    return out


def _per_sample(c: SampleCorrelation, stamps: np.ndarray | None, mask: np.ndarray) -> np.ndarray:
    """``g_i`` (N,) of the included samples (0 for the others)."""
    g = np.zeros(mask.size)
    if stamps is not None:
        g[mask] = c.per_sample(stamps[mask])
    return g


def _term_samples(residual: Any, t: TermResiduals, observations: Any,
                  kappa: float | None) -> TermSamples:
    """The gate's view of one term: its residuals, its noise's degrees of freedom and source,
    and ``kappa`` (``Var(chi2) = 2 dof kappa``): from the residuals' autocorrelation when the
    samples have stamps (:mod:`.correlation`), else the samples' own (1 for independent
    ones)."""
    return TermSamples(residual, t.raw_after, t.whitened_after, t.mask,
                       observations.noise_dof, observations.noise_source,
                       observations.correlation if kappa is None else kappa)


def _robust_sandwich(
    evaluator: Evaluator, x: np.ndarray, nominal: np.ndarray, H_data: np.ndarray,
    H_prior: np.ndarray, inflation: dict[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(A_data, B_data) of the sandwich covariance for robust losses or samples correlated in
    time (``inflation``: per term the samples' ``g_i``, :mod:`.correlation`), else
    (H_data, None).

    ``A_data = H_data + sum 2 rho'' (J^T e)(J^T e)^T`` is the robust cost's Gauss-Newton
    Hessian; where it is not positive definite with the priors (a redescending loss with many
    samples past its peak) the robust-weighted ``J^T J`` stands for it, as IRLS uses it."""
    pieces = evaluator.sandwich(x, nominal, inflation)
    if pieces is None:
        return H_data, None
    curvature, outer = pieces
    A = H_data + curvature
    total = A + H_prior
    try:
        np.linalg.cholesky(total + 1e-12 * np.abs(np.diag(total)).max() * np.eye(len(A)))
    except np.linalg.LinAlgError:
        A = H_data
    return A, H_data + outer


def se3_thresholds(translation: float, rotation: float) -> dict[str, float]:
    """``weak=`` thresholds of an SE(3) block: ``translation`` (m) on x, y, z and ``rotation``
    (rad) on rx, ry, rz."""
    return {c: translation for c in ("x", "y", "z")} | {
        c: rotation for c in ("rx", "ry", "rz")
    }


def _check_weak(problem: Problem, weak: Mapping[str, Mapping[str, float]] | None) -> None:
    for name, limits in (weak or {}).items():
        block = problem.layout.block(name)
        for component, limit in limits.items():
            if component not in block.names:
                raise InputError(
                    f"weak: block {name} has components {list(block.names)}, not {component!r}"
                )
            if not float(limit) > 0:
                raise InputError(f"weak: {name}.{component} threshold must be > 0, got {limit}")


def _weak_components(
    blocks: Mapping[str, BlockEstimate], weak: Mapping[str, Mapping[str, float]]
) -> list[tuple[str, str]]:
    """(label, text) of free components whose finite std exceeds their threshold."""
    found = []
    for name, limits in weak.items():
        b = blocks[name]
        for (component, value, unit), (_, limit, _) in zip(
            b.std_display(),
            _as_display(b, limits),
            strict=True,
        ):
            if component in b.fixed or limit is None or not np.isfinite(value):
                continue
            if value > limit:
                found.append(
                    (
                        f"{name}.{component}",
                        f"{name}.{component} 1-sigma {value:.3g} {unit} (> {limit:.3g} {unit})",
                    )
                )
    return found


def _as_display(
    b: BlockEstimate, limits: Mapping[str, float]
) -> list[tuple[str, float | None, str]]:
    """Thresholds in the display units of :meth:`BlockEstimate.std_display` (mm, deg)."""
    out: list[tuple[str, float | None, str]] = []
    for component, unit in zip(b.components, b.units, strict=True):
        limit = limits.get(component)
        if limit is not None and unit == "m":
            limit = 1e3 * float(limit)
        elif limit is not None and unit == "rad":
            limit = float(np.degrees(limit))
        out.append((component, limit, unit))
    return out


def _unintended_prior_only(problem: Problem, report: Identifiability
                           ) -> tuple[list[str], list[str]]:
    """Descriptions of the directions only a prior determines, unless every prior on the blocks
    involved is marked ``intended``; and how to mark the priors involved that are not
    (:attr:`Prior.mark`, each once, in the blocks' order), for the directions where each of
    them can be marked."""
    out: list[str] = []
    marks: dict[str, None] = {}
    for d in report.null_directions:
        if not d.prior_only:
            continue
        involved = {label.split(".")[0] for label, _ in d.components}
        priors = [b.prior for b in problem.layout.blocks if b.name in involved]
        unmarked = [p for p in priors if p is not None and not p.intended]
        if not unmarked:
            continue
        out.append(d.describe())
        if all(p.mark is not None for p in unmarked):  # else marking some would not silence it
            marks.update(dict.fromkeys(str(p.mark) for p in unmarked))
    return out, list(marks)


def _solver_scaling(
    problem: Problem, evaluator: Evaluator, x0: np.ndarray, nominal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Variables in standard deviations at the start, ``s_i = H_ii^-1/2`` of the Gauss-Newton
    matrix (rounded to powers of two), and constraints scaled to unit gradients in those
    variables (see :meth:`Problem.gauss_newton_solver`); 1 where a diagonal or gradient is
    zero."""
    _, _, H0 = evaluator.objective(x0, nominal)
    diagonal = np.diag(H0)
    positive = diagonal > 0
    sigma = np.where(positive, 1.0 / np.sqrt(np.where(positive, diagonal, 1.0)), 1.0)
    # Powers of two: x / s * s == x exactly, so IPOPT's first point is the start evaluated.
    scale = np.exp2(np.round(np.log2(sigma)))
    ng = problem.constraint_bounds[0].size
    if not ng:
        return scale, np.ones(0)
    jac = problem.constraint_function()(x0, nominal, np.zeros(ng))[1]
    norms = np.linalg.norm(np.asarray(ca.densify(jac), dtype=float) * scale, axis=1)
    return scale, np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)


def _start(
    problem: Problem, nominals: Mapping[str, np.ndarray], initial: Mapping[str, Any] | None
) -> np.ndarray:
    x0 = np.zeros(problem.layout.nx)
    for name, value in (initial or {}).items():
        b = problem.layout.block(name)
        checked = b.flatten(value).reshape(np.asarray(b.nominal).shape, order="F")
        xi = np.asarray(ca.DM(b.local(ca.DM(nominals[name]), ca.DM(checked))), dtype=float)
        if not np.all(np.isfinite(xi)):
            raise InputError(f"initial value of {name} cannot be reached from its nominal value")
        x0[problem.layout.x_slices[name]] = xi.ravel()[list(b.free)]
    return x0


def _active_constraints(
    problem: Problem,
    x_star: np.ndarray,
    lbx: np.ndarray,
    ubx: np.ndarray,
    nominal_vec: np.ndarray,
    centred: np.ndarray,
) -> tuple[np.ndarray, list[str]]:
    """Rows of the Jacobian (at the re-centred point) of the constraints active at x*, and
    what each is (a constraint's name, or "bound on <label>")."""
    nx = problem.layout.nx
    rows = []
    names: list[str] = []
    tol = _ACTIVE_TOLERANCE
    at_bound = _at_bound(x_star, lbx, tol) | _at_bound(x_star, ubx, tol)
    for i in np.flatnonzero(at_bound):
        row = np.zeros(nx)
        row[i] = 1.0
        rows.append(row)
        names.append(f"bound on {problem.labels[i]}")
    g_fn = problem.constraint_function()
    lower, upper = problem.constraint_bounds
    if lower.size:
        lam = np.zeros(lower.size)
        g_star = np.asarray(g_fn(x_star, nominal_vec, lam)[0], dtype=float).ravel()
        jac = np.asarray(ca.densify(g_fn(np.zeros(nx), centred, lam)[1]), dtype=float)
        active = _at_bound(g_star, lower, tol) | _at_bound(g_star, upper, tol)
        rows.extend(jac[active])
        names.extend(problem.constraint_rows[i] for i in np.flatnonzero(active))
    return np.array(rows).reshape(-1, nx), names


def _at_bound(value: np.ndarray, bound: np.ndarray, tol: float) -> np.ndarray:
    finite = np.isfinite(bound)
    safe = np.where(finite, bound, 0.0)
    return finite & (np.abs(value - safe) <= tol * (1 + np.abs(safe)))


def cost_at(problem: Problem, data: Mapping[str, Any], values: Mapping[str, Any]) -> float:
    """The objective ``1/2 sum rho(|e|^2) + prior`` with the blocks at ``values`` (e.g. the truth
    of a simulation: ``2 cost`` is then chi-square distributed with N * size degrees of freedom)."""
    evaluator = problem.evaluator(problem.sample(data))
    return evaluator.cost(np.zeros(problem.layout.nx), problem.layout.nominal_vector(values))


def _stalled_at_optimum(
    status: str,
    grad: np.ndarray,
    H: np.ndarray,
    G_active: np.ndarray,
    problem: Problem,
    x: np.ndarray,
    nominal: np.ndarray,
) -> bool:
    """IPOPT's "search direction too small" where the constraints hold and the Gauss-Newton
    step within the active constraints (null space Z of their Jacobian G) predicts a cost
    decrease ``1/2 g^T Z (Z^T H Z)^+ Z^T g`` below 1e-9 (the cost is in units of chi-square / 2,
    so the step is below 1e-4 of a standard deviation): converged in all but IPOPT's tolerance
    bookkeeping, which rounding (a gradient held by constraints) and robust losses' inexact
    Hessians can stall."""
    if status != "Search_Direction_Becomes_Too_Small":
        return False
    lower, upper = problem.constraint_bounds
    if lower.size:
        g = np.asarray(
            problem.constraint_function()(x, nominal, np.zeros(lower.size))[0], dtype=float
        ).ravel()
        size = np.maximum(*(np.abs(np.where(np.isfinite(b), b, 0.0)) for b in (lower, upper)))
        if np.any(np.maximum(lower - g, g - upper) > 1e-8 * (1 + size)):
            return False
    Z = np.eye(len(grad))
    if G_active.size:
        _, sv, Vt = np.linalg.svd(G_active)
        rank = int(np.sum(sv > 1e-12 * max(1.0, sv.max(initial=0.0))))
        Z = Vt[rank:].T
    gz = Z.T @ grad
    Hz = Z.T @ H @ Z
    step = np.linalg.lstsq(Hz, gz, rcond=None)[0]
    return bool(0.5 * step @ Hz @ step < 1e-9)

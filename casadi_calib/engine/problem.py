"""A calibration problem: parameter blocks, residual terms, priors and constraints as one NLP.

    minimise    1/2 sum_k sum_i m_ki rho_k(|W_ki r_k(values(x), d_ki)|^2)
                + 1/2 sum_b |L_b^-1 xi_b|^2
    subject to  lower_b <= x_b <= upper_b,   lower_j <= g_j(values(x)) <= upper_j

over the free perturbation components ``x`` (see :mod:`.parameters`), where ``r_k`` is
the one-sample residual of term k, ``d_ki`` its i-th sample, ``W_ki`` the sample's whitening
matrix, ``m_ki`` its inclusion mask, and ``xi_b = log(mean_b^-1 value_b)`` a block's prior residual.

Each term's one-sample residual is built once as SX, with its Gauss-Newton pieces (cost, gradient
``J^T W e`` and ``J^T J``, robust weights included, in one function), and mapped over a chunk of
samples with ``Function.map`` summing the outputs in the map itself; the samples stay in numpy
arrays that the mapped (compiled) functions read in place (:mod:`casadi_calib.engine.evaluation`).
IPOPT sees the problem through callbacks of the free perturbations x and the nominal values
only: one IPOPT instance serves every data set and every N, and a built problem is solved again
on new data (or re-centred) without rebuilding.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.chunks import Sampled, Shape, chunk_of, pad_rows, padded_count
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.evaluation import (
    Chunked,
    Dense,
    Evaluator,
    TermArrays,
    TermFunctions,
    available_cores,
)
from casadi_calib.engine.ipopt import GaussNewtonSolver, IpoptSolvers
from casadi_calib.engine.layout import Layout
from casadi_calib.engine.native.codegen import MapSpec, compile_functions, export
from casadi_calib.engine.native.switch import resolve_backend
from casadi_calib.engine.parameters import Block
from casadi_calib.engine.residuals import Residual, as_observations
from casadi_calib.engine.solve import solve
from casadi_calib.engine.terms import Term, TermBuilder
from casadi_calib.errors import InputError, ProblemError


@dataclass
class Mapped:
    """A term's functions mapped over one chunk of samples (sums reduced in the map)."""

    cost_map: MapSpec  # built on first use of ``cost``, which only IPOPT's exact Hessian needs
    # (V, D, W, mask) -> (cost, gradient, upper triangle of J^T J; r (m, k), e (m, k),
    # weight (1, k))
    gauss_newton: ca.Function
    ideal: ca.Function | None  # (V, D) -> noise-free D
    prepare: ca.Function | None  # (raw samples) -> D
    sandwich: ca.Function | None = None  # robust losses: (V, D, W, mask) -> sums, Term.sandwich

    @functools.cached_property
    def cost(self) -> ca.Function:
        """(V, D, W, mask) -> cost; never compiled (IPOPT's exact Hessian differentiates it)."""
        return self.cost_map.build()

    def functions(self) -> tuple[ca.Function | None, ...]:
        """cost, gauss_newton, ideal, prepare, sandwich."""
        return self.cost, self.gauss_newton, self.ideal, self.prepare, self.sandwich


def _prepared(prepare: Chunked, raw: np.ndarray, n_pad: int) -> tuple[np.ndarray, Any]:
    """``prepare`` of the samples ``raw`` (n, size) padded to ``n_pad`` rows with copies of the
    first sample (as :func:`pad_rows`), without copying ``raw``: its whole chunks are read in
    place, only the last, short chunk from a padded copy. With a summary (``prepare`` of
    (sample, weight)), also the summary's sums over the n samples (the padding weighs 0),
    else None."""
    k, n = prepare.chunk, len(raw)
    whole = n - n % k
    summed = prepare.function.n_in() == 2
    if whole == n_pad and not summed:
        return prepare(raw)[0], None
    size = prepare.function.nnz_out(0) // k
    data = np.empty((n_pad, size))
    parts = []
    if whole:
        parts.append((raw[:whole], data[:whole], np.ones((whole, 1))))
    if whole < n_pad:
        tail = np.concatenate([raw[whole:], np.repeat(raw[:1], n_pad - n, axis=0)])
        parts.append((tail, data[whole:], (np.arange(k) < n - whole).astype(float)[:, None]))
    sums = None
    for rows, out, weight in parts:
        if not summed:
            prepare(rows, out=[out])
            continue
        part = prepare(rows, weight, out=[out, None])[1]
        sums = part if sums is None else sums + part
    return data, sums


class Problem(TermBuilder, IpoptSolvers):
    """Parameter blocks + residual terms + constraints, ready to be solved on data.

    Example, fit a transform to noisy measurements ``T_meas`` (N, 4, 4)::

        block = SE3Block("T_wb", nominal=np.eye(4))
        fit = Residual("pose", ("T_wb",), data_size=16, size=6,
                       function=lambda v, d: pose_error(v["T_wb"], ca.reshape(d, 4, 4)),
                       noise=Noise(sigma=[1e-3] * 3 + [1e-2] * 3))
        result = Problem([block], [fit]).solve({"pose": T_meas.transpose(0, 2, 1).reshape(-1, 16)})

    ``backend``: the one switch of the native path (:mod:`.native.switch`): "compiled" (the
    engine's C loop, compiled and cached), "vm" (CasADi's own ``Function.map`` and virtual
    machine) or "auto" (the environment's ``CASADI_CALIB_NATIVE``, 0 for "vm"; else compiled
    when a C compiler is found); an explicit "compiled" or "vm" wins over the environment.
    "auto" is read once, when the problem is built: a problem keeps the path its functions
    were built for (``self.backend``), and setting the variable later changes the problems
    built after it. The calibrations that keep problems between calls key them by the path
    the environment chooses at each call, so they follow the variable.
    ``threads``: how many chunks of samples are evaluated side by
    side (default: every core this process may use); results do not depend on it.
    """

    def __init__(
        self,
        blocks: Sequence[Block],
        residuals: Sequence[Residual],
        constraints: Sequence[Constraint] = (),
        *,
        ipopt_options: Mapping[str, Any] | None = None,
        backend: str = "auto",
        threads: int | None = None,
    ) -> None:
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise InputError(f"threads must be a whole number >= 1 or None, got {threads!r}")
        # Chunks of samples are evaluated side by side on this many threads.
        self.threads = available_cores() if threads is None else threads
        self.layout = Layout(tuple(blocks))
        self.residuals = tuple(residuals)
        self.constraints = tuple(constraints)
        self.ipopt_options = dict(ipopt_options or {})
        self.backend = resolve_backend(backend)
        names = [r.name for r in self.residuals]
        if not names or len(set(names)) != len(names):
            raise InputError(f"a problem needs residual terms with distinct names, got {names}")
        for r in self.residuals:
            for b in r.blocks:
                self.layout.block(b)
        self._x = ca.SX.sym("x", self.layout.nx)
        self._nominal = ca.SX.sym("nominal", self.layout.np)
        self._values = self.layout.values(self._x, self._nominal)
        self._V = ca.SX.sym("V", self.layout.np)
        self._delta = ca.SX.sym("delta", self.layout.nt)
        # Each term's functions for its default noise model (a diagonal W unless it has
        # correlations); the other variant is built when data ask for it.
        self._variants: dict[tuple[str, bool], Term] = {}
        self._terms = {r.name: self._default_variant(r) for r in self.residuals}
        self._tangent_map = self._build_tangent_map()
        self._prior = self._build_prior()
        self._g, self._g_lower, self._g_upper, self._equality = self._build_constraints()
        self._gauss_newton: GaussNewtonSolver | None = None
        self._exact: dict[Shape, ca.Function] = {}
        self._mapped: dict[tuple[str, int, bool, bool, bool], Mapped] = {}
        self._chunked_functions: dict[tuple[Any, ...], Chunked] = {}
        self._dense: tuple[Dense, Dense] | None = None

    @property
    def labels(self) -> list[str]:
        """``block.component`` of every free component, in the order of covariances."""
        return self.layout.component_labels()

    def _build_tangent_map(self) -> ca.Function:
        """(x, nominal) -> (V(x), M(x)): the current values and d delta / d x.

        Moving x by dx moves block b from V_b = value(nominal, xi(x)) to V_b stepped by
        delta_b = M_b dx + O(dx^2) on its tangent space (for a right-perturbed SE(3) block, M_b
        is the right Jacobian of exp at xi); so the NLP's gradient is M^T g and its Gauss-Newton
        Hessian M^T H M, from the sample functions' g and H in delta."""
        x, nominal = self._x, self._nominal
        dx = ca.SX.sym("dx", self.layout.nx)
        values = self.layout.values(x, nominal)
        moved = self.layout.values(x + dx, nominal)
        rows = [b.step_log(values[b.name], moved[b.name]) for b in self.layout.blocks]
        log = ca.vertcat(*rows) if rows else ca.SX(0, 1)
        M = ca.Function("M", [dx, x, nominal], [ca.jacobian(log, dx)])(
            ca.DM.zeros(self.layout.nx), x, nominal
        )
        outputs = [ca.densify(self.layout.flat_values(values)), ca.densify(M)]
        return ca.Function("tangent_map", [x, nominal], outputs)

    def _build_prior(self) -> ca.Function:
        """(x, nominal) -> (whitened prior residual, its Jacobian)."""
        parts = []
        for b in self.layout.blocks:
            if b.prior_mean is None or b.prior_sqrt_info is None:
                continue
            mean = ca.DM(b.prior_mean)
            parts.append(ca.mtimes(ca.DM(b.prior_sqrt_info), b.local(mean, self._values[b.name])))
        r = ca.vertcat(*parts) if parts else ca.SX(0, 1)
        outputs = [ca.densify(r), ca.densify(ca.jacobian(r, self._x))]
        return ca.Function("prior", [self._x, self._nominal], outputs)

    def _build_constraints(self) -> tuple[ca.Function, np.ndarray, np.ndarray, np.ndarray]:
        names = {b.name: b.names for b in self.layout.blocks}
        exprs, lowers, uppers = [], [], []
        self.constraint_rows: tuple[str, ...] = ()  # the constraint's name of each row of g
        for c in self.constraints:
            expr = ca.SX(c.expression(self._values, names))
            if not ca.depends_on(expr, self._x):
                raise ProblemError(
                    f"constraint {c.name}: involves only fixed components (free components are "
                    f"{self.labels or 'none'})"
                )
            lo, hi = c.bounds(expr.shape[0])
            self.constraint_rows += (c.name,) * expr.shape[0]
            exprs.append(expr)
            lowers.append(lo)
            uppers.append(hi)
        g = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
        lower = np.concatenate(lowers) if lowers else np.zeros(0)
        upper = np.concatenate(uppers) if uppers else np.zeros(0)
        lam = ca.SX.sym("lam_g", g.shape[0])
        hess_g = (
            ca.hessian(ca.dot(lam, g), self._x)[0]
            if exprs
            else ca.SX(self.layout.nx, self.layout.nx)
        )
        fn = ca.Function(
            "constraints", [self._x, self._nominal, lam], [g, ca.jacobian(g, self._x), hess_g]
        )
        return fn, lower, upper, lower == upper

    def sample(self, data: Mapping[str, Any] | Sampled) -> Sampled:
        """Check and arrange the samples of every term (arrays (N, data_size) or Observations);
        samples already arranged are returned as they are."""
        if isinstance(data, Sampled):
            return data
        unknown = sorted(set(data) - set(self._terms))
        missing = [name for name in self._terms if name not in data]
        if unknown or missing:
            raise InputError(
                f"data for residual terms: missing {missing}, unknown {unknown}; "
                f"terms are {list(self._terms)}"
            )
        observations, whitening, masks, shared, diagonal = {}, {}, {}, {}, {}
        for name, term in self._terms.items():
            obs = as_observations(term.residual, data[name])
            if obs.data.shape[0] < 1:
                raise InputError(f"residual {name}: no samples")
            observations[name] = obs
            whitening[name] = obs.whitening(term.residual)
            masks[name] = obs.included()
            shared[name] = obs.sigma is None and obs.covariance is None
            W = whitening[name][:1] if shared[name] else whitening[name]
            diagonal[name] = not np.any(W - W * np.eye(W.shape[1]))
        sampled = Sampled(observations, whitening, masks, shared, diagonal)
        n_residuals = sum(int(masks[k].sum()) * t.residual.size for k, t in self._terms.items())
        n_prior = int(self._prior.size1_out(0))
        n_equal = int(self._equality.sum())
        if n_residuals + n_prior + n_equal < self.layout.nx:
            counts = ", ".join(
                f"{k}: {int(masks[k].sum())} samples x {t.residual.size}"
                for k, t in self._terms.items()
            )
            raise ProblemError(
                f"too few samples: {counts} give {n_residuals} residuals (+{n_prior} prior, "
                f"+{n_equal} equality constraints) for {self.layout.nx} free parameters"
            )
        return sampled

    def evaluator(self, sampled: Sampled) -> Evaluator:
        """The samples arranged for the mapped functions (padded to whole chunks, prepared once)
        and the :class:`~casadi_calib.engine.evaluation.Evaluator` of the problem's sums on them.
        Built once per ``sampled`` (kept with it): a caller may read the prepared samples (the
        arm's closed-form start) and then solve on them without preparing them again."""
        if id(self) in sampled.evaluators:
            return sampled.evaluators[id(self)]
        mapped = self.mapped_functions(sampled.shape)
        terms = {}
        for (name, term), (n_pad, shared, diagonal) in zip(
            self._terms.items(), sampled.shape, strict=True
        ):
            fns = mapped[name]
            k = chunk_of(n_pad)
            obs = sampled.observations[name]
            n = obs.data.shape[0]
            m = term.residual.size
            pad = n_pad - n
            raw = np.asarray(obs.data, dtype=float)
            summary = None
            if fns.prepare is None:
                data = pad_rows(raw, pad)
            else:
                ins = fns.prepare.n_in()  # 2 with a summary: (sample, weight) -> (d, sums)
                chunked = self._chunked(fns.prepare, k, [True] * ins, [False, True][:ins])
                data, summary = _prepared(chunked, raw, n_pad)
            W = sampled.whitening[name][:1] if shared else sampled.whitening[name]
            # Each row one W: its diagonal, or the whole matrix column-major.
            if diagonal:
                whitening = np.ascontiguousarray(np.diagonal(W, axis1=1, axis2=2))
            else:
                whitening = W.transpose(0, 2, 1).reshape(len(W), m * m)
            if not shared:
                whitening = pad_rows(whitening, pad)
            mask = np.concatenate([sampled.masks[name].astype(float), np.zeros(pad)])
            functions = TermFunctions(
                self._chunked(
                    fns.gauss_newton, k, [False, True, not shared, True], [True] * 3 + [False] * 3
                ),
                None if fns.ideal is None else self._chunked(fns.ideal, k, [False, True], [False]),
                None
                if fns.sandwich is None
                else self._chunked(fns.sandwich, k, [False, True, not shared, True], [True] * 3),
            )
            terms[name] = (functions, TermArrays(data, whitening, mask, n, summary))
        if self._dense is None:
            self._dense = (Dense(self._tangent_map), Dense(self._prior))
        evaluator = Evaluator(*self._dense, terms)
        sampled.evaluators[id(self)] = evaluator
        return evaluator

    def _chunked(
        self, function: ca.Function, k: int, per_sample: list[bool], reduced: list[bool]
    ) -> Chunked:
        """``Chunked(function, ...)`` on :attr:`threads` threads, made once per problem and
        kept: its buffers then serve every solve."""
        key = (id(function), k, tuple(per_sample), tuple(reduced), self.threads)
        found = self._chunked_functions.get(key)
        if found is None or found.function is not function:
            found = Chunked(function, k, per_sample, reduced, self.threads)
            self._chunked_functions[key] = found
        return found

    def mapped_functions(self, shape: Shape, compiled: bool = True) -> dict[str, Mapped]:
        """Per term, its functions mapped over one chunk of its samples (:func:`chunk_of`),
        compiled to C when the backend is "compiled" (all but ``cost``, which only IPOPT's
        exact Hessian uses and which must keep its derivatives); see :class:`Mapped`."""
        compiled = compiled and self.backend == "compiled"
        keys = [
            (name, chunk_of(n), shared, diagonal, compiled)
            for name, (n, shared, diagonal) in zip(self._terms, shape, strict=True)
        ]
        missing = [key for key in dict.fromkeys(keys) if key not in self._mapped]
        specs: dict[tuple[str, int, bool, bool, bool], dict[str, MapSpec | None]] = {}
        costs: dict[tuple[str, int, bool, bool, bool], MapSpec] = {}
        for key in missing:
            name, k, shared, diagonal, _ = key
            term = self._term(name, diagonal)
            same = (0, 2) if shared else (0,)  # inputs not widened over samples
            tag = f"{k}{'' if shared else '_w'}{'_diag' if diagonal else ''}"
            costs[key] = MapSpec(term.cost, f"{name}_cost_{tag}", k, same, (0,))
            specs[key] = {
                "gauss_newton": MapSpec(
                    term.gauss_newton, f"{name}_gauss_newton_{tag}", k, same, (0, 1, 2)
                ),
                "ideal": None
                if term.ideal is None
                else MapSpec(term.ideal, f"{name}_ideal_{k}", k, (0,)),
                "prepare": None
                if term.prepare is None
                else MapSpec(term.prepare, f"{name}_prepare_{k}", k, (),
                             (1,) if term.prepare.n_out() == 2 else ()),
                "sandwich": None
                if term.sandwich is None
                else MapSpec(term.sandwich, f"{name}_sandwich_{tag}", k, same, (0, 1, 2)),
            }
        todo = [
            (key, f, spec)
            for key, by_field in specs.items()
            for f, spec in by_field.items()
            if spec is not None
        ]
        # Compiled, a map is built only for an entry not in the cache (codegen.MapSpec).
        made = dict(
            zip(
                [(key, f) for key, f, _ in todo],
                compile_functions([spec for _, _, spec in todo])
                if compiled and todo
                else [spec.build() for _, _, spec in todo],
                strict=True,
            )
        )
        built = {
            key: Mapped(
                costs[key],
                made[(key, "gauss_newton")],
                made.get((key, "ideal")),
                made.get((key, "prepare")),
                made.get((key, "sandwich")),
            )
            for key in specs
        }
        self._mapped.update(built)
        return {key[0]: self._mapped[key] for key in keys}

    def sample_functions(self) -> list[tuple[ca.Function, str]]:
        """Per term, the one-sample residual ``(x, nominal, d, W) -> (r, e, weight)`` and its
        whitened Jacobian ``(x, nominal, d, W) -> de/dx``, each with a description."""
        labels = ", ".join(self.labels)
        blocks = ", ".join(
            f"{b.name} ({b.kind}, {b.nominal_size} numbers)" for b in self.layout.blocks
        )
        common = (
            f"x: free perturbation components [{labels}] (m, rad); nominal: the blocks' "
            f"nominal values, each flattened column-major, in order {blocks}; d: one "
            "sample's data vector; W: the sample's whitening matrix (W^T W = Sigma^-1)."
        )
        out = []
        V = self._tangent_map(self._x, self._nominal)[0]
        for name in self._terms:
            term = self._term(name, False)  # W given whole, whatever the default noise
            W = term.evaluate.sx_in()[2]
            d = ca.SX.sym("d", term.residual.data_size)
            # With a summary, prepare is (sample, weight) -> (d, sums).
            d_prep = d if term.prepare is None else term.prepare.call(
                [d, ca.SX(1.0)][: term.prepare.n_in()])[0]
            r, e, w = term.evaluate(V, d_prep, W)
            ev = ca.Function(
                f"{name}_residual",
                [self._x, self._nominal, d, W],
                [r, e, w],
                ["x", "nominal", "d", "W"],
                ["r", "e", "weight"],
            )
            jac = ca.Function(
                f"{name}_jacobian",
                [self._x, self._nominal, d, W],
                [ca.jacobian(e, self._x)],
                ["x", "nominal", "d", "W"],
                ["J"],
            )
            comps = ", ".join(term.residual.component_names)
            doc = " ".join((term.residual.function.__doc__ or "").split())
            common_term = f"{common} The residual: {doc}" if doc else common
            if term.residual.prepare is not None:
                # d here is the raw sample; the residual's own text speaks of the prepared one.
                prepared = " ".join((term.residual.prepare.__doc__ or "").split())
                common_term += f" The sample d is prepared first: {prepared}" if prepared else ""
            out.append(
                (
                    ev,
                    f"{common_term} r: raw residual [{comps}]; e = W r; weight: robust "
                    "loss weight rho'(|e|^2).",
                )
            )
            out.append((jac, f"{common_term} J = de/dx ({term.residual.size} x {self.layout.nx})."))
        return out

    def export(
        self, out_dir: Any, counts: tuple[int, ...] | None = None, name: str = "residuals"
    ) -> dict[str, Any]:
        """Write C code, header, compiled library and a description of the one-sample residual
        and Jacobian of every term (and, given sample counts, of the mapped Gauss-Newton
        functions the solver uses) into ``out_dir``; see :func:`.native.codegen.export`."""
        functions = self.sample_functions()
        if counts is not None:
            shape = tuple((padded_count(n), True, False) for n in counts)
            for fs in self.mapped_functions(shape, compiled=False).values():
                functions.extend(
                    (
                        f,
                        "the sample functions with V = values (see tool_residual's x and "
                        "nominal), mapped over a chunk of samples (d, W, mask side by side; pad "
                        "a short chunk with mask 0); cost, gradient and J^T J summed over "
                        "the chunk, r, e and weight (the residual function's) per sample; "
                        "gradient and J^T J are in the blocks' tangent perturbations at V; "
                        "J^T J is given as its upper triangle (the matrix is symmetric)"
                        + (
                            "; d is a prepared sample (the output of the *_prepare_* function)"
                            if fs.prepare is not None and f is not fs.prepare
                            else ""
                        ),
                    )
                    for f in fs.functions()
                    if f is not None
                )
        return export(
            [f for f, _ in functions],
            Path(out_dir),
            name=name,
            notes={f.name(): note for f, note in functions},
        )

    def constraint_function(self) -> ca.Function:
        """(x, nominal, lam_g) -> (g, dg/dx, Hessian of lam_g^T g)."""
        return self._g

    @property
    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._g_lower, self._g_upper

    def solve(self, data: Mapping[str, Any] | Sampled, **options: Any) -> Any:
        """Solve on ``data`` (per term: (N, data_size) array or Observations, or samples
        arranged by :meth:`sample`); see
        :func:`casadi_calib.engine.solve.solve` for the options and the result."""
        return solve(self, data, **options)

"""The symbolic functions of one residual term, built once per term as SX: its cost, its
Gauss-Newton pieces (cost, gradient ``J^T W e`` and ``J^T J``, robust weights included, and the
per-sample raw and whitened residuals and robust weights at the same point, in one function),
its raw and whitened residual alone, and the optional noise-free and prepared samples;
derivatives are with respect to the blocks' tangent perturbations at the current values V. A
mixin of :class:`~casadi_calib.engine.problem.Problem` (its layout and symbols)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.layout import Layout
from casadi_calib.engine.residuals import Residual
from casadi_calib.errors import ProblemError

UNROLLED_GRAM = 36
"""Up to this many tangent columns a sample's ``J^T J`` is written out entry by entry (each of
the upper triangle once); beyond, the compiled code holds ``J`` and multiplies it in a loop
(:func:`_looped_gauss_newton`): the written-out product grows as the square of the columns
(the arm with every joint's placement, 72 columns: 520 kB of C and 15 s of compiler time)."""


GAUSS_NEWTON_OUT = ("cost", "gradient", "JtJ", "r", "e", "weight")
"""The outputs of :attr:`Term.gauss_newton`: the first three summed over the samples by the
map, the last three (the residual report of :attr:`Term.evaluate`) one per sample."""


def _looped_gauss_newton(parts: ca.Function) -> ca.Function:
    """``(V, d, W, mask) -> (cost, gradient, J^T J, r, e, weight)`` from ``parts``, the same
    inputs to ``(cost, gradient, sqrt(mask w) J, r, e, weight)``: an MX function whose ``J^T J``
    is one dense product (a loop in the generated code), not an expression per entry."""
    inputs = [ca.MX.sym(parts.name_in(i), parts.size_in(i)) for i in range(parts.n_in())]
    c, g, J, r, e, w = parts(*inputs)
    return ca.Function("gauss_newton", inputs, [c, g, ca.mtimes(J.T, J), r, e, w],
                       parts.name_in(), list(GAUSS_NEWTON_OUT))


def _gram(J: Any) -> Any:
    """``J^T J`` with each entry of the upper triangle computed once and mirrored (CasADi's
    product computes both triangles)."""
    n = J.shape[1]
    columns = [J[:, i] for i in range(n)]
    H = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            H[i, j] = H[j, i] = ca.dot(columns[i], columns[j])
    return H


def _column(residual: Residual, what: str, build: Callable[[], Any]) -> Any:
    """``build()``, one of the residual's own functions, as a column SX; what it raises as a
    :class:`ProblemError` naming the residual and ``what``."""
    try:
        return ca.reshape(ca.SX(build()), -1, 1)
    except (RuntimeError, TypeError, IndexError) as err:
        raise ProblemError(f"residual {residual.name}: {what} failed: {err}") from err


@dataclass(frozen=True)
class Term:
    """The SX functions of one residual term."""

    residual: Residual
    data_size: int  # numbers per prepared sample (Residual.prepare), = residual.data_size without
    # All of the current block values V (flat) and one prepared sample; derivatives are with
    # respect to the blocks' tangent perturbations at V (delta = 0), see Problem._build_term.
    cost: ca.Function  # (V, d, W, mask) -> cost
    # (V, d, W, mask) -> (cost, gradient, J^T J: its upper triangle up to UNROLLED_GRAM
    # columns, else dense), robust-weighted, and evaluate's (r, e, weight) of the sample: the
    # solver's passes give the residual report of their point at no extra pass
    gauss_newton: ca.Function
    evaluate: ca.Function  # (V, d, W) -> (raw r, whitened e, robust weight)
    ideal: ca.Function | None  # (V, d) -> noise-free d
    # (sample) -> d; with Residual.summary (sample, weight) -> (d, weight * summary)
    prepare: ca.Function | None
    # robust losses only: (V, d, W, mask) -> (sum g g^T, sum 2 rho'' (J^T e)(J^T e)^T,
    # J^T J robust-weighted), g = rho' J^T e the sample's gradient (the sandwich covariance)
    sandwich: ca.Function | None = None


class TermBuilder:
    """Builds and keeps each term's functions (one variant per whitening: full or diagonal)."""

    layout: Layout
    _V: Any
    _delta: Any
    _variants: dict[tuple[str, bool], Term]
    _terms: dict[str, Term]

    def _default_variant(self, residual: Residual) -> Term:
        W = residual.noise.sqrt_information(residual.size, f"residual {residual.name}")
        diagonal = not np.any(W - np.diag(np.diag(W)))
        self._variants[(residual.name, diagonal)] = self._build_term(residual, diagonal)
        return self._variants[(residual.name, diagonal)]

    def _term(self, name: str, diagonal: bool) -> Term:
        """The term's functions for whitening matrices given whole, or as their diagonals (a
        diagonal W multiplies in m products, not m * m)."""
        if (name, diagonal) not in self._variants:
            residual = self._terms[name].residual
            self._variants[(name, diagonal)] = self._build_term(residual, diagonal)
        return self._variants[(name, diagonal)]

    def _build_term(self, residual: Residual, diagonal: bool = False) -> Term:
        """The term's sample functions at the current values V, differentiated with respect
        to the blocks' tangent perturbations delta at delta = 0; ``diagonal``: the whitening
        input is the diagonal of W (m numbers).

        Differentiating at zero perturbation lets CasADi fold the exponential maps' derivatives
        to constants, which shortens the code; the NLP maps these derivatives to its variables
        x with the blocks' tangent maps (:meth:`_build_tangent_map`)."""
        V, delta = self._V, self._delta
        cse = {"cse": True}  # e.g. the pose error inside a closed-form Jacobian, computed once
        prepare = None
        d = ca.SX.sym("d", residual.data_size)
        if residual.prepare is not None:
            prepared = _column(residual, "prepare()", lambda: residual.prepare(d))  # type: ignore[misc]
            if residual.summary is None:
                prepare = ca.Function("prepare", [d], [ca.densify(prepared)], ["sample"], ["d"],
                                      cse)
            else:
                summary = _column(residual, "summary()",
                                  lambda: residual.summary(d, prepared))  # type: ignore[misc]
                weight = ca.SX.sym("weight")
                prepare = ca.Function("prepare", [d, weight],
                                      [ca.densify(prepared), ca.densify(weight * summary)],
                                      ["sample", "weight"], ["d", "sums"], cse)
            d = ca.SX.sym("d", prepared.shape[0])
        W_in = ca.SX.sym("W", residual.size, 1 if diagonal else residual.size)
        W = ca.diag(W_in) if diagonal else W_in
        mask = ca.SX.sym("mask")
        stepped = self.layout.stepped(V, delta)
        values = {b: stepped[b] for b in residual.blocks}
        r = _column(residual, "building the expression", lambda: residual.function(values, d))
        if r.shape != (residual.size, 1):
            raise ProblemError(
                f"residual {residual.name}: the function returns {r.shape[0]} components, "
                f"declared size {residual.size}"
            )
        e = ca.mtimes(W, r)
        s = ca.dot(e, e)
        outputs = [0.5 * mask * residual.loss.rho(s), r, e, residual.loss.weight(s)]
        if residual.jacobian is None:
            outputs.append(ca.jacobian(e, delta))
        at_zero = ca.Function("at", [delta, V, d, W_in, mask], outputs)(
            ca.DM.zeros(self.layout.nt), V, d, W_in, mask
        )
        c0, r0, e0, w0 = at_zero[:4]
        # The block values at V (delta = 0), for the closed-form Jacobian and ideal().
        at_V = self.layout.stepped(V, ca.DM.zeros(self.layout.nt))
        values_at_V = {b: at_V[b] for b in residual.blocks}
        if residual.jacobian is None:
            J0 = at_zero[4]
        else:
            J0 = ca.mtimes(W, self._closed_form_jacobian(residual, values_at_V, d))
        # d/d delta of 1/2 rho(|e|^2) is rho' J^T e; rho' J^T J is the IRLS Gauss-Newton matrix.
        g0 = mask * w0 * ca.mtimes(J0.T, e0)
        args = [V, d, W_in, mask]
        names = ["V", "d", "W", "mask"]
        report = [ca.densify(v) for v in (r0, e0, w0)]
        if J0.shape[1] > UNROLLED_GRAM:
            scaled = ca.densify(ca.sqrt(mask * w0) * J0)  # w0 > 0, mask 0 or 1
            parts = ca.Function("gauss_newton_parts", args,
                                [ca.densify(c0), ca.densify(g0), scaled, *report], names,
                                ["cost", "gradient", "J", *GAUSS_NEWTON_OUT[3:]], cse)
            gauss_newton = _looped_gauss_newton(parts)
        else:
            # J^T J as its upper triangle: the map sums 78 numbers a sample instead of 144 (12
            # columns), and the evaluator mirrors the sums (the same numbers: each entry is
            # summed once either way).
            dense = [ca.densify(c0), ca.densify(g0), ca.triu(ca.densify(mask * w0 * _gram(J0)))]
            gauss_newton = ca.Function("gauss_newton", args, dense + report, names,
                                       list(GAUSS_NEWTON_OUT), cse)
        sandwich = None
        if residual.loss.kind != "squared":
            Jte = ca.mtimes(J0.T, e0)
            curvature = 2 * mask * residual.loss.curvature(ca.dot(e0, e0))
            JtJ = _gram(J0) if J0.shape[1] <= UNROLLED_GRAM else ca.mtimes(J0.T, J0)
            sandwich = ca.Function(
                "sandwich",
                args,
                # g0 carries the mask (0 or 1) already
                [ca.densify(v) for v in (_gram(g0.T), curvature * _gram(Jte.T),
                                         mask * w0 * JtJ)],
                names,
                ["gradients", "curvature", "JtJ"],
                cse,
            )
        ideal = None
        if residual.ideal is not None:
            d_ideal = ca.reshape(ca.SX(residual.ideal(values_at_V, d)), -1, 1)
            if d_ideal.shape != d.shape:
                raise ProblemError(
                    f"residual {residual.name}: ideal() returns {d_ideal.shape[0]} numbers for "
                    f"a sample of {d.shape[0]}"
                )
            ideal = ca.Function(
                "ideal", [V, d], [ca.densify(d_ideal)], ["V", "d"], ["d_ideal"], cse
            )
        return Term(
            residual,
            int(d.shape[0]),
            ca.Function("cost", args, [c0], names, ["cost"], cse),
            gauss_newton,
            ca.Function(
                "evaluate",
                [V, d, W_in],
                report,
                names[:3],
                ["r", "e", "weight"],
                cse,
            ),
            ideal,
            prepare,
            sandwich,
        )

    def _closed_form_jacobian(self, residual: Residual, values: Mapping[str, Any], d: Any) -> Any:
        """``dr/d delta`` (size x nt) at delta = 0 from ``residual.jacobian``."""
        J_own = ca.SX(residual.jacobian(values, d))  # type: ignore[misc]
        widths = [self.layout.block(b).tangent_dim for b in residual.blocks]
        if J_own.shape != (residual.size, sum(widths)):
            raise ProblemError(
                f"residual {residual.name}: jacobian() returns {J_own.shape[0]}x"
                f"{J_own.shape[1]}, expected {residual.size}x{sum(widths)} (tangents of "
                f"{', '.join(residual.blocks)})"
            )
        J = ca.SX(residual.size, self.layout.nt)
        offset = 0
        for b, width in zip(residual.blocks, widths, strict=True):
            J[:, self.layout.t_slices[b]] = J_own[:, offset : offset + width]
            offset += width
        return J

"""IPOPT for a :class:`~casadi_calib.engine.problem.Problem`: the Gauss-Newton solver on
callbacks of (x, nominal), its options and scaling, and the plain formulation with IPOPT's own
Hessian (for comparisons). A mixin of the problem: it uses the problem's layout, terms,
constraint and prior functions."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from casadi_calib.engine.chunks import Shape
from casadi_calib.engine.evaluation import Evaluator, SolverCallback
from casadi_calib.engine.layout import Layout


class GaussNewtonSolver(NamedTuple):
    """IPOPT on callbacks of (x, nominal), answered by the :class:`Evaluator` last bound."""

    solver: ca.Function
    callbacks: tuple[SolverCallback, ...]  # kept alive with the solver

    def bind(self, evaluator: Evaluator | None) -> None:
        for cb in self.callbacks:
            cb.evaluator = evaluator


class IpoptSolvers:
    """The IPOPT instances of a problem (built on first use, kept with it)."""

    layout: Layout
    ipopt_options: dict[str, Any]
    _g: ca.Function
    _terms: dict[str, Any]
    _tangent_map: ca.Function
    _prior: ca.Function
    _gauss_newton: GaussNewtonSolver | None
    _exact: dict[Shape, ca.Function]

    def mapped_functions(self, shape: Shape, compiled: bool = True) -> Mapping[str, Any]:
        raise NotImplementedError

    def gauss_newton_solver(self) -> GaussNewtonSolver:
        """IPOPT with the Gauss-Newton Hessian, on callbacks of (x, nominal): one instance for
        any data; ``bind`` it to an :class:`Evaluator` before solving (so one solve at a time
        per Problem: solving from several threads at once needs one Problem each).

        Its variables are ``y = x / s``, its constraints ``c * g(x)`` and its parameters
        ``[nominal, s, c]``: with ``s`` the standard deviations the Gauss-Newton matrix at the
        start gives (``s_i = H_ii^-1/2``), ``c_j`` making each constraint's gradient in y a unit
        vector (multipliers are then in standard deviations too), the cost in units of
        chi-square / 2 and IPOPT's own scaling off, its tolerance on the gradient is a distance
        to the optimum in standard deviations, at any N and in any units: 1e-6 of one.

        Tighter is not attainable by a line search: a step of d standard deviations lowers the
        cost by d^2 / 2, and rounding alone moves a cost of ~3N (summed over N samples, each a
        difference of poses ~1 m apart at ~1e-3 m noise) by ~1e-12 sqrt(N), so steps below
        ~1e-5 sigma at N = 10^5 cannot be told from noise."""
        if self._gauss_newton is None:
            nx, npar, ng = self.layout.nx, self.layout.np, self._g.size1_out(0)
            Y, P = ca.MX.sym("y", nx), ca.MX.sym("p", npar + nx + ng)
            nominal, scale, g_scale = P[:npar], P[npar : npar + nx], P[npar + nx :]
            X = scale * Y
            lam_f = ca.MX.sym("lam_f")
            lam_g = ca.MX.sym("lam_g", ng)
            objective = SolverCallback("objective", "cost", nx, npar)
            gradient = SolverCallback("gradient", "gradient", nx, npar)
            hessian = SolverCallback("hessian", "hessian", nx, npar)
            g = g_scale * self._g(X, nominal, ca.MX(ng, 1))[0]
            H_g = self._g(X, nominal, g_scale * lam_g)[2]
            S = ca.diag(scale)
            cost, grad = gradient(X, nominal)
            options = self._ipopt_options()
            options.update({"ipopt.tol": 1e-6, "ipopt.nlp_scaling_method": "none"})
            options["grad_f"] = ca.Function("grad_f", [Y, P], [cost, scale * grad])
            options["hess_lag"] = ca.Function(
                "hess_lag",
                [Y, P, lam_f, lam_g],
                [ca.triu(ca.mtimes([S, lam_f * hessian(X, nominal) + H_g, S]))],
            )
            options.update(self._user_options())
            # IPOPT's first solve starts CasADi's bundled OpenBLAS's worker thread (its linear
            # solver MUMPS calls BLAS); it stays, idle, as that library's pool does. Left alone:
            # stopping it means setting that library's thread count, the whole process's
            # (OPENBLAS_NUM_THREADS=1 before import starts none).
            solver = ca.nlpsol(
                "calibration",
                "ipopt",
                {"x": Y, "p": P, "f": objective(X, nominal), "g": g},
                options,
            )
            self._gauss_newton = GaussNewtonSolver(solver, (objective, gradient, hessian))
        return self._gauss_newton

    def _ipopt_options(self) -> dict[str, Any]:
        options: dict[str, Any] = {
            "print_time": False,
            # lam_p would need derivatives of the (possibly compiled) sample functions.
            "calc_lam_p": False,
            "no_nlp_grad": True,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-10,
            "ipopt.bound_relax_factor": 0.0,
            "ipopt.max_iter": 200,
        }
        options.update(self._user_options())
        return options

    def _user_options(self) -> dict[str, Any]:
        return {
            k if "." in k or k in ("print_time",) else f"ipopt.{k}": v
            for k, v in self.ipopt_options.items()
        }

    def exact_solver(self, shape: Shape) -> ca.Function:
        """IPOPT differentiating the mapped cost twice itself (the plain formulation, for
        comparisons); its parameters are :meth:`exact_parameters`. Cached per shape."""
        if shape not in self._exact:
            X = ca.MX.sym("x", self.layout.nx)
            P = ca.MX.sym("p", self.parameter_count(shape))
            nominal, per_term = self.split_parameters(P, shape)
            V, _ = self._tangent_map(X, nominal)
            cost = ca.MX(0)
            # IPOPT's own Hessian needs derivatives, which compiled externals do not have.
            mapped = self.mapped_functions(shape, compiled=False)
            for name, (D, W, mask) in zip(self._terms, per_term, strict=True):
                cost += ca.sum2(mapped[name].cost(V, D, W, mask))
            r_p, _ = self._prior(X, nominal)
            g = self._g(X, nominal, ca.MX(self._g.size1_out(0), 1))[0]
            n_residuals = sum(
                n * t.residual.size
                for t, (n, _, _) in zip(self._terms.values(), shape, strict=True)
            )
            options = self._ipopt_options()
            options.pop("no_nlp_grad")
            options["ipopt.obj_scaling_factor"] = 1.0 / max(1, n_residuals)
            self._exact[shape] = ca.nlpsol(
                "calibration_exact",
                "ipopt",
                {"x": X, "p": P, "f": cost + 0.5 * ca.dot(r_p, r_p), "g": g},
                options,
            )
        return self._exact[shape]

    def exact_parameters(self, evaluator: Evaluator, nominal: np.ndarray) -> ca.DM:
        """The parameter vector of :meth:`exact_solver`: nominal values, then per term the
        prepared samples, whitening matrices and masks."""
        parts = [np.asarray(nominal, dtype=float).ravel()]
        for _, arr in evaluator.terms.values():
            parts.extend([arr.data.ravel(), arr.whitening.ravel(), arr.mask])
        return ca.DM(np.concatenate(parts))

    def split_parameters(self, p: Any, shape: Shape) -> tuple[Any, list[tuple[Any, ...]]]:
        """Slices of the exact solver's parameter vector: nominal, and per term (D, W, mask)."""
        nominal = p[0 : self.layout.np]
        offset = self.layout.np
        per_term = []
        for term, (n, shared, diagonal) in zip(self._terms.values(), shape, strict=True):
            d, m = term.data_size, term.residual.size
            D = ca.reshape(p[offset : offset + d * n], d, n)
            offset += d * n
            nw = (m if diagonal else m * m) * (1 if shared else n)
            W = ca.reshape(p[offset : offset + nw], m, nw // m)
            offset += nw
            mask = ca.reshape(p[offset : offset + n], 1, n)
            offset += n
            per_term.append((D, W, mask))
        return nominal, per_term

    def parameter_count(self, shape: Shape) -> int:
        return self.layout.np + sum(
            n * (t.data_size + 1)
            + (t.residual.size if diagonal else t.residual.size**2) * (1 if shared else n)
            for t, (n, shared, diagonal) in zip(self._terms.values(), shape, strict=True)
        )

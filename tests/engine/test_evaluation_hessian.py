"""The evaluator's sums that whole solves see only through estimates that converge either way:
the sandwich covariance's pieces (robust losses, samples counted ``g_i`` times) and the
Gauss-Newton matrix on the noise-free samples. Checked directly against hand sums on linear
residuals, whose Jacobian is known exactly, with a fixed component so that the tangent
perturbations (3) and the free parameters (2) differ in number."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Loss, Noise, Residual

SIGMA = 0.2
C = 1.5  # the Cauchy loss's scale
FREE = [0, 2]  # the block's free components: "b" is fixed


def _linear(name: str, loss: Loss, ideal: bool = False) -> Residual:
    """r = A x - b (2 rows) of a sample [A row-major (6), b (2)]: dr/dx = A exactly.
    ``ideal``: the noise-free sample [A, A x], whose whitened residual is 0."""

    def residual(v: dict, d: Any) -> Any:
        return ca.mtimes(ca.reshape(d[:6], 3, 2).T, v["x"]) - d[6:8]

    def noise_free(v: dict, d: Any) -> Any:
        return ca.vertcat(d[:6], ca.mtimes(ca.reshape(d[:6], 3, 2).T, v["x"]))

    return Residual(name, ("x",), 8, 2, residual, Noise(sigma=[SIGMA, SIGMA]), loss=loss,
                    ideal=noise_free if ideal else None)


def _samples(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A (n, 2, 3), b (n, 2), the rows [A, b]); b scattered widely so that the Cauchy
    weights vary from about 1 down to well below it."""
    A = rng.normal(size=(n, 2, 3))
    b = A @ np.array([1.0, -2.0, 0.5]) + rng.normal(scale=SIGMA, size=(n, 2))
    return A, b, np.hstack([A.reshape(n, 6), b])


def _block() -> VectorBlock:
    return VectorBlock("x", np.zeros(3), names=("a", "b", "c"), fixed=("b",))


def _whitened(A: np.ndarray, b: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: e = (A p - b) / sigma (n, 2) and de/dx = A[:, :, free] / sigma (n, 2, 2)."""
    return (A @ p - b) / SIGMA, A[:, :, FREE] / SIGMA


def test_the_sandwich_pieces_are_the_hand_sums_of_the_samples() -> None:
    """``Evaluator.sandwich``: curvature ``sum 2 rho'' (J^T e)(J^T e)^T`` and ``B - J^T J``
    (``B = sum g g^T``, g = rho' J^T e, robust; ``sum g_i J^T J`` for an inflated squared
    term), with and without the samples' inflation ``g_i``. The expectations are numpy sums
    of the hand derivation: Cauchy rho(s) = c^2 log(1 + s/c^2), rho' = 1 / (1 + s/c^2),
    rho'' = -1 / (c^2 (1 + s/c^2)^2), s = |e|^2. The robust cost's Hessian J^T J + curvature
    is checked against central differences of the evaluator's gradient too (the residual is
    linear, so that Hessian is exact). Relative 1e-12: straight arithmetic."""
    rng = np.random.default_rng(50)
    n_r, n_s = 30, 20
    A_r, b_r, rows_r = _samples(rng, n_r)
    A_s, b_s, rows_s = _samples(rng, n_s)
    problem = Problem([_block()], [_linear("rob", Loss("cauchy", C)), _linear("sq", Loss())],
                      backend="vm", threads=1)
    evaluator = problem.evaluator(problem.sample({"rob": rows_r, "sq": rows_s}))
    x, nominal = np.array([0.9, 0.4]), np.array([0.1, -2.0, 0.1])
    p = nominal + np.array([x[0], 0.0, x[1]])  # the block's value
    e_r, J_r = _whitened(A_r, b_r, p)
    s = np.sum(e_r**2, axis=1)
    w = 1.0 / (1.0 + s / C**2)  # rho'
    w2 = -1.0 / (C**2 * (1.0 + s / C**2) ** 2)  # rho''
    assert w.min() < 0.3 and w.max() > 0.8  # the loss matters
    Jte = np.einsum("nij,ni->nj", J_r, e_r)
    JtJ_r = np.einsum("nij,nik->njk", J_r, J_r)
    curvature = np.einsum("n,nj,nk->jk", 2 * w2, Jte, Jte)
    H_r = np.einsum("n,njk->jk", w, JtJ_r)
    gg = np.einsum("n,nj,nk->njk", w**2, Jte, Jte)  # g g^T per sample

    def close(got: np.ndarray, want: np.ndarray) -> None:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())

    pieces = evaluator.sandwich(x, nominal)
    assert pieces is not None
    close(pieces[0], curvature)
    close(pieces[1], gg.sum(axis=0) - H_r)

    g_r, g_s = rng.uniform(0.5, 3.0, size=n_r), rng.uniform(0.5, 3.0, size=n_s)
    _, J_s = _whitened(A_s, b_s, p)
    JtJ_s = np.einsum("nij,nik->njk", J_s, J_s)
    inflated = evaluator.sandwich(x, nominal, {"rob": g_r, "sq": g_s})
    assert inflated is not None
    close(inflated[0], curvature)
    close(inflated[1], np.einsum("n,njk->jk", g_r, gg) - H_r
          + np.einsum("n,njk->jk", g_s - 1.0, JtJ_s))

    # J^T J + curvature is the robust cost's Hessian: central differences of the gradient.
    # Their truncation is ~ (h |de/dx|)^2 / 6 of |H| (the weights vary over |e| ~ c ~ 1, and
    # |de/dx| = |A| / sigma ~ 5 to 10): 4e-10 to 2e-9 at h = 1e-5; rounding eps |grad| / h is
    # ~ 1e-11 of |H|. Hence 1e-8 of |H| (measured: 4.6e-10).
    H_exact = H_r + curvature + np.einsum("njk->jk", JtJ_s)
    h = 1e-5
    columns = []
    for k in range(2):
        step = h * np.eye(2)[k]
        columns.append((evaluator.gauss_newton(x + step, nominal)[1]
                        - evaluator.gauss_newton(x - step, nominal)[1]) / (2 * h))
    np.testing.assert_allclose(np.column_stack(columns), H_exact, rtol=0,
                               atol=1e-8 * np.abs(H_exact).max())


def test_the_gauss_newton_matrix_on_the_noise_free_samples() -> None:
    """``Evaluator.ideal_gauss_newton``: J^T J of the data with each sample replaced by
    ``Residual.ideal``'s (here [A, A x], at the current values), mapped to the free
    parameters. On those samples e = 0, so every Cauchy weight is 1: the hand sum
    ``sum A^T A / sigma^2`` over the free columns, where the measured samples' J^T J carries
    the weights (< 1). Relative 1e-12: straight arithmetic. A problem with no ideal
    samples has none (None)."""
    rng = np.random.default_rng(51)
    A, _, rows = _samples(rng, 25)
    problem = Problem([_block()], [_linear("rob", Loss("cauchy", C), ideal=True)],
                      backend="vm", threads=1)
    evaluator = problem.evaluator(problem.sample({"rob": rows}))
    x, nominal = np.array([0.9, 0.4]), np.array([0.1, -2.0, 0.1])
    ideal = evaluator.ideal_gauss_newton(x, nominal)
    assert ideal is not None
    J = A[:, :, FREE] / SIGMA
    want = np.einsum("nij,nik->jk", J, J)
    np.testing.assert_allclose(ideal, want, rtol=0, atol=1e-12 * np.abs(want).max())
    measured = evaluator.gauss_newton(x, nominal)[2]
    assert np.all(np.diag(measured) < 0.9 * np.diag(want))  # the weights are not all 1
    plain = Problem([_block()], [_linear("rob", Loss("cauchy", C))], backend="vm", threads=1)
    assert plain.evaluator(plain.sample({"rob": rows})).ideal_gauss_newton(x, nominal) is None

"""A term's sample functions (engine/terms.py) on small hand-built residuals: cost, Gauss-Newton
sums, residual report, sandwich, ideal and prepared samples against the formulas written out by
hand (the Jacobians derived on paper, products by numpy), their input and output names (what an
exported function's header and description print), the whitening variant built in advance and
every message of a residual that does not build. No solve, no compile."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Loss, Noise, Residual, huber
from casadi_calib.engine.terms import GAUSS_NEWTON_OUT, UNROLLED_GRAM
from casadi_calib.errors import ProblemError

# Blocks a (2) and b (1), laid out in this order: V = [a0, a1, b0], tangents additive.
V = np.array([1.5, -0.7, 0.3])
D = np.array([0.4, 2.0, -3.0])
SIGMA = np.array([0.5, 2.0, 0.25])


def blocks() -> list[VectorBlock]:
    return [VectorBlock("a", [0.0, 0.0]), VectorBlock("b", [0.0])]


def model(v: dict, d: Any) -> Any:
    """r = [a0 a1 - d0, a0 + 2 b0 - d1, b0^2 d2]."""
    a, b = v["a"], v["b"]
    return ca.vertcat(a[0] * a[1] - d[0], a[0] + 2 * b[0] - d[1], b[0] ** 2 * d[2])


def r_by_hand(v: np.ndarray, d: np.ndarray) -> np.ndarray:
    a0, a1, b0 = v
    return np.array([a0 * a1 - d[0], a0 + 2 * b0 - d[1], b0**2 * d[2]])


def J_by_hand(v: np.ndarray, d: np.ndarray) -> np.ndarray:
    """dr / d[a0, a1, b0]."""
    a0, a1, b0 = v
    return np.array([[a1, a0, 0.0], [1.0, 0.0, 2.0], [0.0, 0.0, 2 * b0 * d[2]]])


def problem(*residuals: Residual) -> Problem:
    return Problem(blocks(), list(residuals), backend="vm", threads=1)


def term_of(residual: Residual, diagonal: bool = True) -> Any:
    return problem(residual)._term(residual.name, diagonal)


def squared() -> Residual:
    return Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA))


def values(f: ca.Function, *args: Any) -> list[np.ndarray]:
    out = f(*args)
    return [np.asarray(o, dtype=float) for o in (out if isinstance(out, tuple | list) else [out])]


def test_the_functions_inputs_and_outputs_are_named() -> None:
    t = term_of(squared())
    assert (t.cost.name(), t.cost.name_in(), t.cost.name_out()) == (
        "cost", ["V", "d", "W", "mask"], ["cost"])
    assert t.gauss_newton.name_in() == ["V", "d", "W", "mask"]
    assert tuple(t.gauss_newton.name_out()) == GAUSS_NEWTON_OUT == (
        "cost", "gradient", "JtJ", "r", "e", "weight")
    assert (t.evaluate.name(), t.evaluate.name_in(), t.evaluate.name_out()) == (
        "evaluate", ["V", "d", "W"], ["r", "e", "weight"])
    assert (t.ideal, t.prepare, t.sandwich) == (None, None, None)
    assert t.data_size == 3 and t.residual.name == "fit"


@pytest.mark.parametrize("mask", [1.0, 0.0])
def test_gauss_newton_sums_and_report_by_hand(mask: float) -> None:
    t = term_of(squared())
    W = np.diag(1 / SIGMA)
    r = r_by_hand(V, D)
    e = W @ r
    WJ = W @ J_by_hand(V, D)
    cost, g, H, r_got, e_got, w = values(t.gauss_newton, V, D, 1 / SIGMA, mask)
    np.testing.assert_allclose(cost, 0.5 * mask * e @ e, rtol=1e-14)
    np.testing.assert_allclose(g.ravel(), mask * WJ.T @ e, rtol=1e-14, atol=1e-14)
    # J^T J as its upper triangle (the evaluator mirrors it)
    np.testing.assert_allclose(H, np.triu(mask * WJ.T @ WJ), rtol=1e-14, atol=1e-14)
    # the report does not carry the mask
    np.testing.assert_allclose(r_got.ravel(), r, rtol=1e-14)
    np.testing.assert_allclose(e_got.ravel(), e, rtol=1e-14)
    np.testing.assert_allclose(w, 1.0)
    np.testing.assert_allclose(values(t.cost, V, D, 1 / SIGMA, mask)[0], 0.5 * mask * e @ e,
                               rtol=1e-14)
    for got, want in zip(values(t.evaluate, V, D, 1 / SIGMA), (r, e, 1.0), strict=True):
        np.testing.assert_allclose(got.ravel(), want, rtol=1e-14)


def test_the_default_variant_is_the_one_the_noise_needs() -> None:
    """A diagonal noise model's term is built for diagonals of W (m numbers a sample), a
    correlated one's for whole W; the solve asks for that variant and finds it built."""
    p = problem(squared())
    assert p._term("fit", True) is p._terms["fit"]
    assert p._terms["fit"].evaluate.size_in(2) == (3, 1)
    cov = np.diag(SIGMA**2)
    cov[0, 1] = cov[1, 0] = 0.3 * SIGMA[0] * SIGMA[1]
    q = problem(Residual("fit", ("a", "b"), 3, 3, model, Noise(covariance=cov)))
    assert q._term("fit", False) is q._terms["fit"]
    assert q._terms["fit"].evaluate.size_in(2) == (3, 3)
    # whole W: e = W r with the off-diagonal entries
    W = np.linalg.inv(np.linalg.cholesky(cov))
    r, e, _ = values(q._terms["fit"].evaluate, V, D, W)
    np.testing.assert_allclose(r.ravel(), r_by_hand(V, D), rtol=1e-14)
    np.testing.assert_allclose(e.ravel(), W @ r_by_hand(V, D), rtol=1e-14)


def test_the_other_variant_is_built_when_asked_for() -> None:
    """Per-sample noise of the other kind asks for the other whitening: a diagonal term's
    whole-W functions (the exported residual's), a correlated term's diagonal ones, each
    built once."""
    p = problem(squared())
    whole = p._term("fit", False)
    assert whole is not p._terms["fit"] and whole is p._term("fit", False)
    assert whole.evaluate.size_in(2) == (3, 3)
    W = np.diag(1 / SIGMA)
    W[2, 0] = 1.0
    np.testing.assert_allclose(values(whole.evaluate, V, D, W)[1].ravel(),
                               W @ r_by_hand(V, D), rtol=1e-14)
    cov = np.diag(SIGMA**2)
    cov[0, 2] = cov[2, 0] = -0.2 * SIGMA[0] * SIGMA[2]
    q = problem(Residual("fit", ("a", "b"), 3, 3, model, Noise(covariance=cov)))
    diagonal = q._term("fit", True)
    assert diagonal is not q._terms["fit"] and diagonal is q._term("fit", True)
    assert diagonal.evaluate.size_in(2) == (3, 1)
    np.testing.assert_allclose(values(diagonal.evaluate, V, D, 1 / SIGMA)[1].ravel(),
                               r_by_hand(V, D) / SIGMA, rtol=1e-14)


def test_a_robust_terms_gauss_newton_and_sandwich_by_hand() -> None:
    """Huber with c = 1 and |e|^2 > 1: rho = 2 c |e| - c^2, rho' = c / |e|, rho'' =
    -c / (2 |e|^3); sandwich = (g g^T, 2 rho'' (J^T e)(J^T e)^T, rho' J^T J), g = rho' J^T e."""
    c = 1.0
    t = term_of(Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA), huber(c)))
    W = np.diag(1 / SIGMA)
    e = W @ r_by_hand(V, D)
    WJ = W @ J_by_hand(V, D)
    s = e @ e
    assert s > 4 * c**2
    rho, w, curv = 2 * c * np.sqrt(s) - c**2, c / np.sqrt(s), -c / (2 * s**1.5)
    cost, g, H, _, _, weight = values(t.gauss_newton, V, D, 1 / SIGMA, 1.0)
    np.testing.assert_allclose(cost, 0.5 * rho, rtol=1e-14)
    np.testing.assert_allclose(weight, w, rtol=1e-14)
    gradient = w * WJ.T @ e
    np.testing.assert_allclose(g.ravel(), gradient, rtol=1e-13)
    np.testing.assert_allclose(H, np.triu(w * WJ.T @ WJ), rtol=1e-13, atol=1e-14)
    assert t.sandwich is not None
    assert t.sandwich.name() == "sandwich"
    assert t.sandwich.name_in() == ["V", "d", "W", "mask"]
    assert t.sandwich.name_out() == ["gradients", "curvature", "JtJ"]
    Jte = WJ.T @ e
    for mask in (1.0, 0.0):
        outer, curvature, JtJ = values(t.sandwich, V, D, 1 / SIGMA, mask)
        np.testing.assert_allclose(outer, mask * np.outer(gradient, gradient), rtol=1e-13,
                                   atol=1e-14)
        np.testing.assert_allclose(curvature, 2 * mask * curv * np.outer(Jte, Jte),
                                   rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(JtJ, mask * w * WJ.T @ WJ, rtol=1e-13, atol=1e-14)


def test_a_squared_term_has_no_sandwich() -> None:
    assert term_of(Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA),
                            Loss("squared"))).sandwich is None


def test_a_closed_form_jacobian_lands_in_its_blocks_columns() -> None:
    """The residual reads (b, a), the layout holds (a, b): jacobian() gives columns [b0, a0,
    a1] and the engine places them at [a0, a1, b0]; the sums equal the differentiated
    term's."""

    def jacobian(v: dict, d: Any) -> Any:
        a, b = v["a"], v["b"]
        return ca.blockcat([[0, a[1], a[0]], [2, 1, 0], [2 * b[0] * d[2], 0, 0]])

    closed = term_of(Residual("fit", ("b", "a"), 3, 3, model, Noise(sigma=SIGMA),
                              jacobian=jacobian))
    W = np.diag(1 / SIGMA)
    e = W @ r_by_hand(V, D)
    WJ = W @ J_by_hand(V, D)
    _, g, H, *_ = values(closed.gauss_newton, V, D, 1 / SIGMA, 1.0)
    np.testing.assert_allclose(g.ravel(), WJ.T @ e, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(H, np.triu(WJ.T @ WJ), rtol=1e-14, atol=1e-14)


def test_a_wrong_closed_form_jacobian_is_one_line() -> None:
    bad = Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA),
                   jacobian=lambda v, d: ca.SX.zeros(3, 2))
    with pytest.raises(ProblemError) as err:
        problem(bad)
    assert str(err.value) == ("residual fit: jacobian() returns 3x2, expected 3x3 (tangents "
                              "of a, b)")


def test_beyond_the_unrolled_columns_the_gram_is_one_dense_product() -> None:
    """37 columns: J^T J whole (not a triangle), the loop's inputs and outputs named as the
    unrolled function's; r = [d . p, p0 p1], J = [[d^T], [p1, p0, 0, ...]]."""
    n = UNROLLED_GRAM + 1
    rng = np.random.default_rng(3)
    p, d = rng.normal(size=n), rng.normal(size=n)
    big = Residual("big", ("p",), n, 2, lambda v, s: ca.vertcat(ca.dot(s, v["p"]),
                                                                 v["p"][0] * v["p"][1]),
                   Noise(sigma=[0.5, 0.1]), huber(0.5))
    t = Problem([VectorBlock("p", np.zeros(n))], [big], backend="vm", threads=1)._terms["big"]
    assert t.gauss_newton.is_a("MXFunction")
    assert t.gauss_newton.name() == "gauss_newton"
    assert t.gauss_newton.name_in() == ["V", "d", "W", "mask"]
    assert tuple(t.gauss_newton.name_out()) == GAUSS_NEWTON_OUT
    J = np.zeros((2, n))
    J[0] = d
    J[1, :2] = p[1], p[0]
    W = np.diag([2.0, 10.0])
    r_want = np.array([d @ p, p[0] * p[1]])
    e = W @ r_want
    WJ = W @ J
    s = e @ e
    assert s > 0.25
    w = 0.5 / np.sqrt(s)
    for mask in (1.0, 0.0):
        cost, g, H, r, e_got, weight = values(t.gauss_newton, p, d, np.diag(W), mask)
        np.testing.assert_allclose(cost, 0.5 * mask * (2 * 0.5 * np.sqrt(s) - 0.25), rtol=1e-13)
        np.testing.assert_allclose(g.ravel(), mask * w * WJ.T @ e, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(H, mask * w * WJ.T @ WJ, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(r.ravel(), r_want, rtol=1e-13)
        np.testing.assert_allclose(e_got.ravel(), e, rtol=1e-13)
        np.testing.assert_allclose(weight, w, rtol=1e-13)
    assert t.sandwich is not None
    JtJ = values(t.sandwich, p, d, np.diag(W), 1.0)[2]
    np.testing.assert_allclose(JtJ, w * WJ.T @ WJ, rtol=1e-12, atol=1e-14)


def test_ideal_samples_by_hand() -> None:
    """ideal(): the sample with d0, d1 replaced by what the model predicts (r0 = r1 = 0)."""

    def ideal(v: dict, d: Any) -> Any:
        a, b = v["a"], v["b"]
        return ca.vertcat(a[0] * a[1], a[0] + 2 * b[0], d[2])

    t = term_of(Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA), ideal=ideal))
    assert t.ideal is not None
    assert (t.ideal.name(), t.ideal.name_in(), t.ideal.name_out()) == (
        "ideal", ["V", "d"], ["d_ideal"])
    np.testing.assert_allclose(np.asarray(t.ideal(V, D)).ravel(),
                               [V[0] * V[1], V[0] + 2 * V[2], D[2]], rtol=1e-14)


def test_an_ideal_of_the_wrong_size_is_one_line() -> None:
    bad = Residual("fit", ("a", "b"), 3, 3, model, Noise(sigma=SIGMA),
                   ideal=lambda v, d: d[:2])
    with pytest.raises(ProblemError) as err:
        problem(bad)
    assert str(err.value) == "residual fit: ideal() returns 2 numbers for a sample of 3"


def test_prepared_samples_and_their_sums_by_hand() -> None:
    """prepare(s) = [s0 + s1, s1 s2, s3] from a raw sample of 4; summary [s0, prepared_2^2]
    times the sample's weight."""

    def prepare(s: Any) -> Any:
        return ca.vertcat(s[0] + s[1], s[1] * s[2], s[3])

    raw = np.array([0.1, 0.3, 6.0 + 2 / 3, -3.0])
    plain = term_of(Residual("fit", ("a", "b"), 4, 3, model, Noise(sigma=SIGMA),
                             prepare=prepare))
    assert plain.prepare is not None and plain.data_size == 3
    assert (plain.prepare.name(), plain.prepare.name_in(), plain.prepare.name_out()) == (
        "prepare", ["sample"], ["d"])
    prepared = np.array([0.4, 2.0, -3.0])
    np.testing.assert_allclose(np.asarray(plain.prepare(raw)).ravel(), prepared, rtol=1e-14)
    # the model then reads the prepared sample
    np.testing.assert_allclose(values(plain.evaluate, V, prepared, 1 / SIGMA)[0].ravel(),
                               r_by_hand(V, prepared), rtol=1e-14)
    summed = term_of(Residual("fit", ("a", "b"), 4, 3, model, Noise(sigma=SIGMA),
                              prepare=prepare,
                              summary=lambda s, p: ca.vertcat(s[0], p[2] ** 2)))
    assert summed.prepare is not None
    assert (summed.prepare.name(), summed.prepare.name_in(), summed.prepare.name_out()) == (
        "prepare", ["sample", "weight"], ["d", "sums"])
    d, sums = (np.asarray(o).ravel() for o in summed.prepare(raw, 0.5))
    np.testing.assert_allclose(d, prepared, rtol=1e-14)
    np.testing.assert_allclose(sums, [0.5 * 0.1, 0.5 * 9.0], rtol=1e-14)


def _raises(*_: Any) -> Any:
    raise RuntimeError("no such thing")


@pytest.mark.parametrize(("fields", "what"), [
    ({"function": _raises}, "building the expression"),
    ({"prepare": _raises}, "prepare()"),
    ({"prepare": lambda s: s, "summary": _raises}, "summary()"),
])
def test_a_residual_that_fails_to_build_is_one_line(fields: dict, what: str) -> None:
    kwargs: dict[str, Any] = {"function": model, **fields}
    bad = Residual("fit", ("a", "b"), 3, 3, noise=Noise(sigma=SIGMA), **kwargs)
    with pytest.raises(ProblemError) as err:
        problem(bad)
    assert str(err.value) == f"residual fit: {what} failed: no such thing"


@pytest.mark.parametrize("error", [TypeError, IndexError])
def test_the_other_build_errors_are_one_line_too(error: type) -> None:
    def fails(v: dict, d: Any) -> Any:
        raise error("bad index")

    with pytest.raises(ProblemError) as err:
        problem(Residual("fit", ("a", "b"), 3, 3, fails, Noise(sigma=SIGMA)))
    assert str(err.value) == "residual fit: building the expression failed: bad index"


def test_a_function_of_the_wrong_size_is_one_line() -> None:
    bad = Residual("fit", ("a", "b"), 3, 2, lambda v, d: model(v, d), Noise(sigma=[1.0, 1.0]))
    with pytest.raises(ProblemError) as err:
        problem(bad)
    assert str(err.value) == "residual fit: the function returns 3 components, declared size 2"

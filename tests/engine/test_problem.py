"""The problem's one-sample functions (engine/problem.py ``sample_functions``) against a hand
derivation of a tiny linear residual, and the evaluator kept with its samples."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.parameters import VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual

SIGMA = np.array([0.5, 0.25])


def _prepare(d: Any) -> Any:
    """Doubles the raw sample."""
    return 2.0 * d


def _residual(v: dict, d: Any) -> Any:
    """r = [a - d0, 2 b - d1] of the prepared sample d."""
    return ca.vertcat(v["p"][0] - d[0], 2.0 * v["p"][1] - d[1])


def _problem() -> Problem:
    """p = (a, b) in R^2 (nominal 0), one linear residual of a prepared 2-vector, sigma 0.5 and
    0.25; on CasADi's VM (these functions are evaluated once: compiling them is not the
    point)."""
    term = Residual("lin", ("p",), 2, 2, _residual, Noise(sigma=SIGMA), components=("u", "v"),
                    prepare=_prepare)
    return Problem([VectorBlock("p", np.zeros(2), names=("a", "b"))], [term], backend="vm")


def test_the_sample_functions_are_the_residual_its_whitening_and_jacobian() -> None:
    """By hand: with the prepared sample 2 d, r = [x_a - 2 d0, 2 x_b - 2 d1], e = W r with
    W = diag(1 / sigma), weight 1 (no robust loss), J = de/dx = W diag(1, 2); the functions
    are called by their documented argument names, and their descriptions name the free
    components, the residual's components and both docstrings. Straight arithmetic: 1e-12."""
    (residual, text_r), (jacobian, text_j) = _problem().sample_functions()
    assert residual.name() == "lin_residual" and jacobian.name() == "lin_jacobian"
    x, d = np.array([0.3, -0.7]), np.array([0.1, 0.4])
    W = np.diag(1.0 / SIGMA)
    args = {"x": x, "nominal": np.zeros(2), "d": d, "W": W}
    out = residual(**args)
    r = np.array([x[0] - 2 * d[0], 2 * x[1] - 2 * d[1]])
    np.testing.assert_allclose(np.asarray(out["r"]).ravel(), r, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(out["e"]).ravel(), W @ r, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(out["weight"]).ravel(), [1.0], rtol=1e-12)
    J = np.asarray(jacobian(**args)["J"])
    np.testing.assert_allclose(J, W @ np.diag([1.0, 2.0]), rtol=1e-12)
    for text in (text_r, text_j):
        assert "x: free perturbation components [p.a, p.b]" in text
        assert "The residual: r = [a - d0, 2 b - d1] of the prepared sample d." in text
        assert "The sample d is prepared first: Doubles the raw sample." in text
    assert "r: raw residual [u, v]" in text_r
    assert "J = de/dx (2 x 2)." in text_j


def test_the_evaluator_is_built_once_per_samples() -> None:
    """``Problem.evaluator`` keeps its evaluator with the samples (its doc: a caller reads the
    prepared samples and then solves on them without preparing them again): asked again for
    the same arranged samples it gives the same one; a second problem gets its own."""
    problem = _problem()
    sampled = problem.sample({"lin": np.array([[0.1, 0.4], [0.3, -0.2], [-0.2, 0.5]])})
    evaluator = problem.evaluator(sampled)
    assert problem.evaluator(sampled) is evaluator
    assert _problem().evaluator(sampled) is not evaluator


def test_the_problem_keeps_the_backend_asked_for(monkeypatch: pytest.MonkeyPatch) -> None:
    """``backend``: an explicit "compiled" or "vm" is the problem's, whatever the environment;
    "auto" follows ``CASADI_CALIB_NATIVE`` (0: "vm"). Nothing is compiled here: the
    functions are built on first use."""
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    term = Residual("lin", ("p",), 2, 2, _residual, Noise(sigma=SIGMA))
    block = VectorBlock("p", np.zeros(2))
    assert Problem([block], [term], backend="compiled").backend == "compiled"
    assert Problem([block], [term], backend="vm").backend == "vm"
    assert Problem([block], [term]).backend == "vm"


def test_a_constraint_on_fixed_components_alone_names_no_free_ones() -> None:
    """A constraint on a block whose every component is fixed is refused when the problem is
    built, and the message says there is no free component at all."""
    from casadi_calib.engine.constraints import Constraint
    from casadi_calib.errors import ProblemError

    term = Residual("lin", ("p",), 2, 2, _residual, Noise(sigma=SIGMA))
    block = VectorBlock("p", np.zeros(2), names=("a", "b"), fixed=("a", "b"))
    with pytest.raises(ProblemError) as info:
        Problem([block], [term], [Constraint.named("p.a", equals=1.0)], backend="vm")
    assert str(info.value).endswith("involves only fixed components (free components are "
                                    "none)")

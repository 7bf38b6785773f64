"""The problem's IPOPT instances (engine/ipopt.py): the options a user passes, and the exact
Hessian's solver on whitening matrices that are not diagonal."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.parameters import SE3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual
from casadi_calib.errors import SolveFailed
from tests.engine.pose_fit import flat, noisy, pose_fit_problem
from tests.engine.test_solve import random_pose


def test_dotted_options_and_print_time_are_passed_as_written(
    capfd: pytest.CaptureFixture[str],
) -> None:
    """A key without a dot is IPOPT's option and gets the ``ipopt.`` prefix (``max_iter``,
    test_solve.py); ``ipopt.max_iter`` (already prefixed) stops IPOPT after one iteration as
    ``max_iter`` does: it is not prefixed a second time. ``print_time`` goes to CasADi's
    nlpsol (there is no ``ipopt.print_time``; IPOPT would refuse it when the solver is
    built), which prints its timing table: its column headings are compared as text."""
    rng = np.random.default_rng(60)
    problem = Problem([SE3Block("T")], [pose_fit_problem().residuals[0]], backend="vm",
                      threads=1, ipopt_options={"ipopt.max_iter": 1, "print_time": True})
    capfd.readouterr()
    with pytest.raises(SolveFailed, match="Maximum_Iterations_Exceeded") as info:
        problem.solve({"pose": flat(noisy(rng, random_pose(rng), 10))})
    assert info.value.stats["iter_count"] == 1
    out = capfd.readouterr().out
    assert "t_proc" in out and "t_wall" in out


def test_the_exact_hessian_solve_with_a_correlated_covariance() -> None:
    """IPOPT's own Hessian (``exact_hessian=True``) takes the samples, whitening and masks as
    one parameter vector (``parameter_count``, ``split_parameters``); with a full 2 x 2
    covariance shared by the samples, W is m * m numbers. r_i = A_i x - b_i is linear, so the
    estimate is numpy's generalised least squares, x* = (sum A^T S^-1 A)^-1 sum A^T S^-1 b;
    absolute 1e-8 for IPOPT's tolerance (1e-10 on the scaled problem, x of order 1)."""
    rng = np.random.default_rng(62)
    n = 20
    cov = np.array([[0.04, 0.03], [0.03, 0.09]])
    A = rng.normal(size=(n, 2, 3))
    b = A @ np.array([1.0, -2.0, 0.5]) + rng.multivariate_normal(np.zeros(2), cov, size=n)
    term = Residual("lin", ("x",), 8, 2,
                    lambda v, d: ca.mtimes(ca.reshape(d[:6], 3, 2).T, v["x"]) - d[6:8],
                    Noise(covariance=cov))
    problem = Problem([VectorBlock("x", np.zeros(3))], [term], backend="vm", threads=1)
    rows = np.hstack([A.reshape(n, 6), b])
    ((_, shared, diagonal),) = problem.sample({"lin": rows}).shape
    assert shared and not diagonal  # the full matrix, once
    result = problem.solve({"lin": rows}, exact_hessian=True)
    info = np.linalg.inv(cov)
    x_star = np.linalg.solve(sum(Ai.T @ info @ Ai for Ai in A),
                             sum(Ai.T @ info @ bi for Ai, bi in zip(A, b, strict=True)))
    np.testing.assert_allclose(result["x"].value, x_star, rtol=0, atol=1e-8)

"""A robust loss's covariance is the M-estimator's sandwich, checked by Monte Carlo.

Guards the bug where the covariance of a Huber fit was the inverse of the robust-weighted
``J^T J``: on 6-D pose residuals (whose whitened norm is mostly above Huber's 1.345, so nearly
every clean sample is down-weighted) that overstated the spread by about 25 %.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine import Noise, Problem, Residual, SE3Block, cauchy, huber
from casadi_calib.engine.residuals import Loss

SIGMA = np.array([5e-4] * 3 + [1e-3] * 3)
DRAWS, N = 150, 60


def _spread_and_reported(loss: Loss, outliers: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    fit = Residual("pose", ("T",), 16, 6,
                   lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
                   Noise(sigma=SIGMA), loss)
    problem = Problem([SE3Block("T")], [fit])
    rng = np.random.default_rng(seed)
    errors, stds = [], []
    for _ in range(DRAWS):
        xi = rng.normal(size=(N, 6)) * SIGMA
        xi[rng.random(N) < outliers] *= 20.0          # gross outliers, 20 sigma
        T = np.stack([np.asarray(lie.se3_exp(x)) for x in xi])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = problem.solve({"pose": T.transpose(0, 2, 1).reshape(-1, 16)}, gate="off")
        errors.append(np.ravel(lie.se3_log(result["T"].value)))
        stds.append(result["T"].std)
    return np.asarray(errors).std(axis=0), np.mean(stds, axis=0)


@pytest.mark.parametrize("loss, outliers, seed", [(huber(), 0.0, 1), (cauchy(), 0.05, 2)])
def test_robust_sigma_matches_the_monte_carlo_spread(loss: Loss, outliers: float,
                                                     seed: int) -> None:
    spread, reported = _spread_and_reported(loss, outliers, seed)
    ratio = reported / spread
    # a standard deviation from D draws has a relative standard error 1 / sqrt(2 (D - 1));
    # the six components are independent, so their mean ratio has 1 / sqrt(12 (D - 1)):
    # 2.4 % at D = 150; 3.5 of it either side (the old formula's 1.2 is 8 of it above)
    se = 1.0 / np.sqrt(12 * (DRAWS - 1))
    assert abs(ratio.mean() - 1.0) < 3.5 * se, ratio
    # each component on its own within 3.5 of its own standard error (5.8 %)
    assert np.all(np.abs(ratio - 1.0) < 3.5 / np.sqrt(2 * (DRAWS - 1))), ratio


def test_squared_loss_keeps_the_inverse_information() -> None:
    """Without a robust loss nothing changes: sigma / sqrt(N) exactly (Cramer-Rao)."""
    fit = Residual("pose", ("T",), 16, 6,
                   lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)), Noise(sigma=SIGMA))
    problem = Problem([SE3Block("T")], [fit])
    rng = np.random.default_rng(5)
    T = np.stack([np.asarray(lie.se3_exp(x)) for x in rng.normal(size=(N, 6)) * SIGMA])
    result = problem.solve({"pose": T.transpose(0, 2, 1).reshape(-1, 16)})
    assert result["T"].std == pytest.approx(SIGMA / np.sqrt(N), rel=2e-3)

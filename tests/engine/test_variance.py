"""Variance components by REML (engine/variance.py) against an independent maximisation of the
restricted likelihood (scipy), and the unmodelled error's record."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from casadi_calib.engine import variance

PATTERNS = np.stack([np.diag([1.0, 1.0, 0.0]), np.diag([0.0, 0.0, 1.0])])


def _linear(rng: np.random.Generator, n: int, theta: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n samples of a 3-vector y_i = A_i x + e_i, Cov(e_i) = S_i + sum theta_j E_j, with
    known per-sample sensor covariances S_i; returns A (n, 3, 4), S (n, 3, 3), y (n, 3)."""
    A = rng.normal(size=(n, 3, 4))
    L = rng.normal(scale=0.3, size=(n, 3, 3))
    S = L @ L.transpose(0, 2, 1) + 0.05 * np.eye(3)
    cov = S + variance.added(theta, PATTERNS)
    e = np.einsum("nab,nb->na", np.linalg.cholesky(cov), rng.normal(size=(n, 3)))
    return A, S, A @ np.array([1.0, -2.0, 0.5, 3.0]) + e


def _fit(A: np.ndarray, cov: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares: residuals r = y - A x* and Cov(x*)."""
    P = np.linalg.inv(cov)
    N = np.einsum("nai,nab,nbj->ij", A, P, A)
    C = np.linalg.inv(N)
    x = C @ np.einsum("nai,nab,nb->i", A, P, y)
    return y - A @ x, C


def _reml(A: np.ndarray, S: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The thetas maximising the restricted log-likelihood (Patterson & Thompson 1971)
    -1/2 (log|Sigma| + log|A^T Sigma^-1 A| + r^T Sigma^-1 r), by scipy on theta >= 0."""
    def nll(t: np.ndarray) -> float:
        cov = S + variance.added(t, PATTERNS)
        r, C = _fit(A, cov, y)
        P = np.linalg.inv(cov)
        return 0.5 * float(np.sum(np.linalg.slogdet(cov)[1]) - np.linalg.slogdet(C)[1]
                           + np.einsum("na,nab,nb->", r, P, r))

    best = minimize(nll, np.array([0.5, 0.5]), bounds=[(0.0, None)] * 2, method="L-BFGS-B",
                    options={"ftol": 1e-15, "gtol": 1e-12})
    return np.asarray(best.x)


def _iterate(A: np.ndarray, S: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, variance.Step]:
    theta = np.zeros(2)
    for _ in range(variance.MAX_ITERATIONS):
        cov = S + variance.added(theta, PATTERNS)
        r, C = _fit(A, cov, y)
        step = variance.reml_step(r, cov, A, C, PATTERNS, theta)
        old, theta = theta, step.theta
        if not step.moved(old):
            break
    return theta, step


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fisher_scoring_reaches_the_restricted_likelihood_maximum(seed: int) -> None:
    """The fixed point is REML's (both components positive here): scipy's maximiser of the
    restricted likelihood agrees to 1e-4 of the estimate's own 1-sigma."""
    A, S, y = _linear(np.random.default_rng(seed), 200, np.array([0.8, 0.3]))
    theta, step = _iterate(A, S, y)
    sd = np.sqrt(np.diag(np.linalg.inv(step.information)))
    np.testing.assert_array_less(np.abs(theta - _reml(A, S, y)), 1e-4 * sd)
    # at it, each block's weighted sum of squares equals its redundancy
    np.testing.assert_allclose(step.quadratic, step.redundancy, rtol=1e-3)


def test_a_component_the_residuals_do_not_show_stays_at_zero() -> None:
    """The second component absent (theta = 0) and its score negative at 0: REML's bounded
    maximum (scipy) is on the boundary too, and the iteration holds it there."""
    for seed in range(20):
        A, S, y = _linear(np.random.default_rng(10 + seed), 100, np.array([0.8, 0.0]))
        theta, _ = _iterate(A, S, y)
        expected = _reml(A, S, y)
        if expected[1] < 1e-9:
            assert theta[1] == 0.0
            assert abs(theta[0] - expected[0]) < 1e-4 * max(expected[0], 1e-3)
            return
    pytest.fail("no seed put the absent component on the boundary")


def test_the_information_gives_the_monte_carlo_spread() -> None:
    """F^-1, the estimate's covariance, against the spread of 300 seeded estimates: each
    variance's ratio inside the chi-square(299) two-sided 99.9 % band."""
    from tests.stats import variance_ratio_band

    thetas, sds = [], []
    for seed in range(300):
        A, S, y = _linear(np.random.default_rng(1000 + seed), 150, np.array([0.8, 0.5]))
        theta, step = _iterate(A, S, y)
        thetas.append(theta)
        sds.append(np.sqrt(np.diag(np.linalg.inv(step.information))))
    ratio = np.var(np.array(thetas), axis=0, ddof=1) / np.mean(np.array(sds) ** 2, axis=0)
    lo, hi = variance_ratio_band(299)
    assert np.all((lo < ratio) & (ratio < hi)), (ratio, lo, hi)


def test_the_record_says_what_was_estimated() -> None:
    found = variance.ModelError(("position", "rotation"), ("m", "rad"),
                                np.array([2.9e-3, 0.0]), "estimated",
                                np.array([(2 * 2.9e-3 * 0.2e-3), 1e-8]), np.zeros(2), 4, True,
                                (0.01, np.radians(1.0)))
    text = found.describe()
    assert text.startswith("unmodelled error 2.9 mm / 0 deg per sample (estimated, 1-sigma "
                           "+- 0.2 mm / 0, below ")
    doc = found.as_dict()
    assert doc["position"]["sigma"] == pytest.approx(2.9)
    assert doc["position"]["sigma_std"] == pytest.approx(0.2)
    assert doc["rotation"]["consistent_with_zero"] and not doc["position"]["consistent_with_zero"]
    assert doc["plausible"] and doc["test"].endswith(": plausible")
    over = variance.ModelError(("position",), ("m",), np.array([0.02]), "estimated",
                               np.array([1e-6]), np.zeros(1), 3, True, (0.01,))
    assert over.implausible() == ("position",)
    assert "position 20 mm above 10 mm" in (over.test() or "")

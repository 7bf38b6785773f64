"""A systematic error common to every sample (a zero pose's error in every base pose): its
covariance carried through the constrained least squares (Result.with_systematic), and the
arm's T_ba covariance against a Monte Carlo over the base zero pose's error."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.engine import Constraint, Noise, Problem, Residual, SE3Block


def _fit(constraints: tuple[Constraint, ...] = ()) -> Problem:
    residual = Residual("pose", ("T",), 16, 6,
                        lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
                        Noise(sigma=[1e-3] * 3 + [2e-3] * 3))
    return Problem([SE3Block("T", np.eye(4))], [residual], constraints)


def _samples(rng: np.random.Generator, T: np.ndarray, n: int) -> np.ndarray:
    xi = rng.normal(size=(n, 6)) * np.r_[[1e-3] * 3, [2e-3] * 3]
    poses = T @ np.asarray(lie.se3_exp(xi)).reshape(n, 4, 4)
    return poses.transpose(0, 2, 1).reshape(n, 16)


def test_an_error_the_parameters_absorb_adds_its_covariance_whole() -> None:
    """Unconstrained, the fit moves by the whole error: P H E = E, covariance P + E S E^T."""
    rng = np.random.default_rng(5)
    T = np.asarray(lie.se3_exp(np.r_[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    result = _fit().solve({"pose": _samples(rng, T, 30)})
    A = rng.normal(size=(6, 6))
    S = A @ A.T * 1e-7
    out = result.with_systematic(np.eye(6), S)
    np.testing.assert_allclose(out.covariance, result.covariance + S, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(out["T"].covariance, out.covariance, rtol=1e-12)


def test_a_constrained_component_takes_none_of_it_and_monte_carlo_agrees() -> None:
    """With T.z held by an equality, an error common to the samples moves the other components
    as the constrained fit answers it: against a Monte Carlo of the fit with a random common
    shift of the samples (300 draws: a variance to 8 % at 1 sigma; 30 % is ~3.7 sigma)."""
    rng = np.random.default_rng(6)
    T = np.asarray(lie.se3_exp(np.r_[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    problem = _fit((Constraint.named("T.z", equals=float(T[2, 3])),))
    S = np.diag([4e-6, 1e-6, 9e-6, 1e-6, 4e-6, 1e-6])
    L = np.linalg.cholesky(S)
    estimates = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(300):
            d = L @ rng.normal(size=6)
            shifted = T @ np.asarray(lie.se3_exp(d))  # every sample carries the same error
            result = problem.solve({"pose": _samples(rng, shifted, 20)}, gate="off")
            estimates.append(np.asarray(lie.se3_log(lie.se3_inverse(T) @ result["T"].value)))
    out = result.with_systematic(np.eye(6), S)
    # T.z (the translation's z in the parent frame) moves along G = [R[2, :], 0] of the right
    # perturbation: the constraint holds, so no variance there
    G = np.r_[out["T"].value[2, :3], np.zeros(3)]
    assert G @ out.covariance @ G < 1e-9 * np.trace(out.covariance)
    spread = np.cov(np.array(estimates).T)
    np.testing.assert_allclose(np.diag(spread), np.diag(out["T"].covariance), rtol=0.3)
    # without the common error's share the prediction is far too small
    assert np.all(np.diag(result.covariance) < 0.5 * np.diag(spread))


def test_a_widened_covariance_keeps_the_least_squares_gain() -> None:
    """After the variances are widened for reporting (with_variance_factors, the t factor of
    an estimated noise), a systematic error still moves the fit by the least squares' own gain
    ``P H E`` with the fit's ``P`` (fit_covariance), and its covariance adds to the widened
    one: ``D P D + S`` unconstrained (``P H = I``, by hand), correlations of ``D P D`` kept."""
    rng = np.random.default_rng(5)
    T = np.asarray(lie.se3_exp(np.r_[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    result = _fit().solve({"pose": _samples(rng, T, 30)})
    P = np.asarray(result.covariance)
    f = np.linspace(1.02, 1.2, 6)
    wide = result.with_variance_factors(f)
    np.testing.assert_allclose(wide.covariance, np.sqrt(np.outer(f, f)) * P, rtol=1e-12)
    np.testing.assert_allclose(wide.fit_covariance, P, rtol=1e-12)
    np.testing.assert_allclose(wide["T"].std, np.sqrt(f) * result["T"].std, rtol=1e-12)
    S = np.diag([4e-6, 1e-6, 9e-6, 1e-6, 4e-6, 1e-6])
    out = wide.with_systematic(np.eye(6), S)
    np.testing.assert_allclose(out.covariance, wide.covariance + S, rtol=1e-9, atol=1e-18)

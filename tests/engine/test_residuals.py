"""Residual terms (engine/residuals.py) on numbers: the robust losses and their derivatives
against the formulas written out by hand, the noise's whitening against numpy, and the checks of
a term's samples and its declaration (one line naming what is wrong)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.residuals import (
    Loss,
    Noise,
    Observations,
    Residual,
    as_observations,
    cauchy,
    huber,
)
from casadi_calib.errors import InputError

# squared whitened norms on both sides of Huber's corner c^2 = 4 (c = 2), and at it
S = np.array([0.0, 0.5, 3.9, 4.0, 4.1, 9.0, 100.0])


def _of(loss: Loss, what: str, s: np.ndarray) -> np.ndarray:
    """``loss.rho``, ``.weight`` or ``.curvature`` evaluated on the numbers ``s`` (as CasADi
    evaluates it in the compiled residuals: a function of an SX symbol)."""
    x = ca.SX.sym("s")
    f = ca.Function("f", [x], [getattr(loss, what)(x)])
    return np.array([float(f(v)) for v in s])


def test_huber_is_quadratic_inside_its_corner_and_linear_in_the_norm_outside() -> None:
    """``rho = s`` for ``s <= c^2``, else ``2 c sqrt(s) - c^2``; ``rho' = 1`` or
    ``c / sqrt(s)``; ``rho'' = 0`` or ``-c / (2 s^1.5)`` (c = 2)."""
    loss, c = Loss("huber", 2.0), 2.0
    inside = np.less_equal(S, c**2)
    root = np.sqrt(np.where(inside, 1.0, S))
    np.testing.assert_allclose(_of(loss, "rho", S), np.where(inside, S, 2 * c * root - c**2),
                               rtol=1e-15)
    np.testing.assert_allclose(_of(loss, "weight", S), np.where(inside, 1.0, c / root),
                               rtol=1e-15)
    np.testing.assert_allclose(_of(loss, "curvature", S),
                               np.where(inside, 0.0, -c / (2 * root**3)), rtol=1e-15)
    # the derivatives are those of rho: central differences away from the corner
    for s in (0.5, 9.0, 100.0):
        h = 1e-5 * s
        ahead, behind = _of(loss, "rho", np.array([s + h, s - h]))
        assert math.isclose((ahead - behind) / (2 * h), _of(loss, "weight", np.array([s]))[0],
                            rel_tol=1e-8)


def test_cauchy_is_the_log_of_one_plus_the_scaled_norm() -> None:
    """``rho = c^2 log(1 + s / c^2)``, ``rho' = 1 / (1 + s / c^2)``,
    ``rho'' = -1 / (c^2 (1 + s / c^2)^2)`` (c = 3)."""
    loss, c2 = Loss("cauchy", 3.0), 9.0
    np.testing.assert_allclose(_of(loss, "rho", S), c2 * np.log1p(S / c2), rtol=1e-15)
    np.testing.assert_allclose(_of(loss, "weight", S), 1 / (1 + S / c2), rtol=1e-15)
    np.testing.assert_allclose(_of(loss, "curvature", S), -1 / (c2 * (1 + S / c2) ** 2),
                               rtol=1e-15)


def test_the_squared_loss_weights_every_sample_one() -> None:
    loss = Loss()
    assert loss.kind == "squared" and loss.scale == 1.0
    np.testing.assert_array_equal(_of(loss, "rho", S), S)
    np.testing.assert_array_equal(_of(loss, "weight", S), np.ones_like(S))
    np.testing.assert_array_equal(_of(loss, "curvature", S), np.zeros_like(S))
    assert float(loss.weight(ca.DM(7.0))) == 1.0


def test_the_named_losses_have_their_95_percent_efficiency_scales() -> None:
    """Huber's 1.345 and Cauchy's 2.385 (the scales of 95 % efficiency on Gaussian data)."""
    assert huber() == Loss("huber", 1.345) and huber(2.0) == Loss("huber", 2.0)
    assert cauchy() == Loss("cauchy", 2.385) and cauchy(1.5) == Loss("cauchy", 1.5)


@pytest.mark.parametrize(("kind", "scale", "message"), [
    ("tukey", 1.0, "unknown loss 'tukey'; use 'squared', 'huber' or 'cauchy'"),
    ("huber", 0.0, "loss scale must be finite and > 0, got 0.0"),
    ("huber", math.inf, "loss scale must be finite and > 0, got inf"),
    ("cauchy", math.nan, "loss scale must be finite and > 0, got nan"),
])
def test_a_bad_loss_is_refused_in_one_line(kind: str, scale: float, message: str) -> None:
    with pytest.raises(InputError) as info:
        Loss(kind, scale)
    assert str(info.value) == message


def test_the_noise_whitens_with_the_inverse_sigma_or_the_inverse_cholesky_factor() -> None:
    """``W = diag(1 / sigma)`` (one sigma for all components, or one each); for a covariance
    ``W^T W = Sigma^-1`` with ``W`` lower triangular (numpy's inverse of its Cholesky factor)."""
    np.testing.assert_array_equal(Noise(sigma=0.5).sqrt_information(3, "t"), 2.0 * np.eye(3))
    np.testing.assert_array_equal(Noise(sigma=[1.0, 0.25]).sqrt_information(2, "t"),
                                  np.diag([1.0, 4.0]))
    cov = np.array([[4.0, 1.0], [1.0, 2.0]])
    W = Noise(covariance=cov).sqrt_information(2, "t")
    np.testing.assert_allclose(W, np.linalg.inv(np.linalg.cholesky(cov)), rtol=1e-15)
    np.testing.assert_allclose(W.T @ W, np.linalg.inv(cov), rtol=1e-14)


@pytest.mark.parametrize(("noise", "message"), [
    (Noise(), "t: the noise needs exactly one of sigma, covariance"),
    (Noise(sigma=[1.0], covariance=np.eye(2)), "t: the noise needs exactly one of sigma, "
                                                "covariance"),
    (Noise(sigma=[1.0, 2.0, 3.0]), "t: noise sigma has 3 entries, the residual has 2"),
    (Noise(sigma=[1.0, 0.0]), "t: noise sigma must be finite and > 0, got [1. 0.]"),
    (Noise(sigma=[1.0, math.inf]), "t: noise sigma must be finite and > 0, got [ 1. inf]"),
    (Noise(covariance=np.eye(3)), "t: noise covariance has shape (3, 3), expected (2, 2)"),
    (Noise(covariance=np.diag([1.0, -1.0])), "t: noise covariance is not positive definite"),
])
def test_a_bad_noise_is_refused_in_one_line(noise: Noise, message: str) -> None:
    with pytest.raises(InputError) as info:
        noise.sqrt_information(2, "t")
    assert str(info.value) == message


def _term(**kwargs: object) -> Residual:
    declared: dict[str, object] = {"name": "t", "blocks": ("p",), "data_size": 2, "size": 2,
                                   "function": lambda v, d: d, "noise": Noise(sigma=[1.0, 2.0])}
    declared.update(kwargs)
    return Residual(**declared)  # type: ignore[arg-type]


def test_per_sample_noise_whitens_each_sample() -> None:
    """(N, size, size): ``diag(1 / sigma_i)`` for per-sample sigmas; the inverse Cholesky
    factor of each covariance; the term's noise for every sample without either."""
    term = _term()
    data = np.zeros((3, 2))
    sigma = np.array([[1.0, 2.0], [0.5, 4.0], [8.0, 0.25]])
    W = Observations(data, sigma=sigma).whitening(term)
    np.testing.assert_array_equal(W, np.stack([np.diag(1 / s) for s in sigma]))
    cov = np.stack([np.array([[2.0, 0.5], [0.5, 1.0]]) * (k + 1) for k in range(3)])
    W = Observations(data, covariance=cov).whitening(term)
    np.testing.assert_allclose(W, np.linalg.inv(np.linalg.cholesky(cov)), rtol=1e-14)
    W = Observations(data).whitening(term)
    assert W.shape == (3, 2, 2)
    np.testing.assert_array_equal(W, np.broadcast_to(np.diag([1.0, 0.5]), (3, 2, 2)))


@pytest.mark.parametrize(("observations", "message"), [
    (Observations(np.zeros((3, 2)), sigma=np.ones((3, 2)), covariance=np.ones((3, 2, 2))),
     "residual t: give per-sample sigma or covariance, not both"),
    (Observations(np.zeros((3, 2)), sigma=np.ones((2, 3))),
     "residual t: per-sample sigma has shape (2, 3), expected (3, 2)"),
    (Observations(np.zeros((3, 2)), sigma=np.array([[1.0, 1.0], [1.0, -2.0], [1.0, 1.0]])),
     "residual t: sample 1: sigma[1] = -2.0 must be > 0"),
    (Observations(np.zeros((3, 2)), sigma=np.array([[1.0, 1.0], [1.0, 1.0], [np.nan, 1.0]])),
     "residual t: sample 2: sigma[0] = nan must be > 0"),
    (Observations(np.zeros((3, 2)), covariance=np.ones((3, 3, 3))),
     "residual t: per-sample covariance has shape (3, 3, 3), expected (3, 2, 2)"),
    (Observations(np.zeros((2, 2)), covariance=np.stack([np.eye(2), -np.eye(2)])),
     "residual t: sample 1 covariance is not positive definite"),
    (Observations(np.zeros((2, 2)), covariance=np.stack([[[1.0, 0.5], [0.0, 1.0]], np.eye(2)])),
     "residual t: sample 0 covariance must be finite and symmetric"),
])
def test_bad_per_sample_noise_is_named_in_one_line(observations: Observations,
                                                   message: str) -> None:
    with pytest.raises(InputError) as info:
        observations.whitening(_term())
    assert str(info.value) == message


def test_the_mask_selects_the_samples_included() -> None:
    data = np.zeros((4, 2))
    np.testing.assert_array_equal(Observations(data).included(), [True] * 4)
    np.testing.assert_array_equal(Observations(data, mask=[1, 0, 1, 0]).included(),
                                  [True, False, True, False])
    with pytest.raises(InputError, match=r"^mask has 3 entries for 4 samples$"):
        Observations(data, mask=[True] * 3).included()


def test_a_terms_samples_are_checked_and_kept() -> None:
    """A 1-D vector is N samples of one number; what an Observations carries is kept."""
    one = _term(data_size=1, size=1, noise=Noise(sigma=1.0))
    obs = as_observations(one, [1.0, 2.0, 3.0])
    assert obs.data.shape == (3, 1) and obs.data.dtype == float
    given = Observations(np.ones((3, 2)), sigma=np.ones((3, 2)), mask=[1, 1, 0], noise_dof=7.0,
                         noise_source="windows", correlation=1.5, stamps=[0, 1, 2.5])
    obs = as_observations(_term(), given)
    assert (obs.sigma is given.sigma and obs.mask is given.mask and obs.noise_dof == 7.0
            and obs.noise_source == "windows" and obs.correlation == 1.5)
    np.testing.assert_array_equal(obs.stamps, [0.0, 1.0, 2.5])  # type: ignore[arg-type]
    assert as_observations(_term(), np.ones((3, 2))).stamps is None


@pytest.mark.parametrize(("data", "message"), [
    (np.ones((3, 3)), "residual t: data has shape (3, 3), expected (N, 2)"),
    (np.ones(3), "residual t: data has shape (3,), expected (N, 2)"),
    (np.array([[1.0, 2.0], [3.0, np.inf]]),
     "residual t: sample 1 has a non-finite value (inf) in column 1"),
    (Observations(np.ones((3, 2)), stamps=np.array([0.0, 1.0])),
     "residual t: stamps must be 3 finite times (s), got 2"),
    (Observations(np.ones((2, 2)), stamps=np.array([0.0, np.nan])),
     "residual t: stamps must be 2 finite times (s), got 2"),
    (Observations(np.ones((3, 2)), stamps=np.array([0.0, 1.0, 1.0])),
     "residual t: stamps must increase"),
])
def test_bad_samples_are_named_in_one_line(data: object, message: str) -> None:
    with pytest.raises(InputError) as info:
        as_observations(_term(), data)
    assert str(info.value) == message


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"noise_dof": 0.0}, "noise_dof must be > 0 (inf: the noise is known), got 0.0"),
    ({"noise_dof": math.nan}, "noise_dof must be > 0 (inf: the noise is known), got nan"),
    ({"correlation": 0.99}, "correlation (kappa = 1 + 2 sum rho_k^2) must be finite and >= 1, "
                            "got 0.99"),
    ({"correlation": math.inf}, "correlation (kappa = 1 + 2 sum rho_k^2) must be finite and "
                                ">= 1, got inf"),
])
def test_bad_noise_statistics_are_refused_in_one_line(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError) as info:
        Observations(np.ones((2, 2)), **kwargs)
    assert str(info.value) == message
    Observations(np.ones((2, 2)), noise_dof=math.inf, correlation=1.0)  # the limits allowed


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"size": 0}, "residual t: size must be >= 1 and data_size >= 0"),
    ({"data_size": -1}, "residual t: size must be >= 1 and data_size >= 0"),
    ({"components": ("a",)}, "residual t: 1 component names for a residual of size 2"),
    ({"units": ("m", "m", "m")}, "residual t: 3 units for a residual of size 2"),
    ({"summary": lambda d, p: d}, "residual t: a summary needs prepare"),
    ({"noise": Noise(sigma=[1.0, 2.0, 3.0])}, "residual t: noise sigma has 3 entries, the "
                                              "residual has 2"),
])
def test_a_bad_declaration_is_refused_in_one_line(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError) as info:
        _term(**kwargs)
    assert str(info.value) == message


def test_component_names_default_to_their_indices() -> None:
    assert _term().component_names == ("0", "1")
    assert _term(components=("x", "y")).component_names == ("x", "y")
    _term(data_size=0, size=1, noise=Noise(sigma=1.0))  # a term of no data (a prior-like one)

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


def test_the_student_factor_has_the_closed_forms_of_its_limits() -> None:
    """(T)'s limits by hand: 1 without an estimated share or with a known one; the variance of
    Student's t, nu / (nu - 2), for one share of 1; two equal shares of equal dof are one
    chi-square of their summed dof; divergent at nu <= 2 without a known part."""
    assert variance.student_factor(1.0, np.zeros(2), np.array([5.0, 5.0])) == 1.0
    assert variance.student_factor(0.4, np.array([0.6]), np.array([np.inf])) == 1.0
    for nu in (2.5, 3.0, 6.0, 18.0, 200.0):
        assert variance.student_factor(0.0, np.array([1.0]), np.array([nu])) == pytest.approx(
            nu / (nu - 2), rel=1e-9)
    assert variance.student_factor(0.0, np.array([0.5, 0.5]), np.array([18.0, 18.0])
                                   ) == pytest.approx(36 / 34, rel=1e-9)
    assert variance.student_factor(0.0, np.array([1.0]), np.array([2.0])) == np.inf
    assert variance.student_factor(0.0, np.array([1.0]), np.array([1e7])) == pytest.approx(
        1.0, abs=1e-6)


@pytest.mark.parametrize(("s", "d", "nu"), [(0.5, [0.5], [18.0]), (0.2, [0.3, 0.5], [4.0, 30.0]),
                                            (0.9, [0.1], [0.3]), (0.1, [0.6, 0.3], [3.0, 6.0])])
def test_the_student_factor_is_the_expected_variance_ratio(s: float, d: list[float],
                                                           nu: list[float]) -> None:
    """(T) against its definition ``E[1 / (s + sum d_j X_j)]``, ``X_j ~ chi2(nu_j) / nu_j``,
    by scipy's quadrature over the gamma densities (one or two nested integrals)."""
    from scipy import integrate, stats

    X = [stats.gamma(a=n / 2, scale=2 / n) for n in nu]
    if len(d) == 1:
        want = X[0].expect(lambda x: 1.0 / (s + d[0] * x), epsabs=1e-12, epsrel=1e-10)
    else:
        def inner(x0: float) -> float:
            return float(X[1].expect(lambda x1: 1.0 / (s + d[0] * x0 + d[1] * x1),
                                     epsabs=1e-12, epsrel=1e-10))

        want = integrate.quad(lambda x0: inner(x0) * X[0].pdf(x0), 0, np.inf,
                              epsabs=1e-9, epsrel=1e-8, limit=200)[0]
    got = variance.student_factor(s, np.array(d), np.array(nu))
    assert got == pytest.approx(want, rel=1e-6)


def test_the_variance_split_is_each_thetas_derivative() -> None:
    """:func:`variance.inflation`'s split of a parameter's variance, ``D_kj = theta_j
    dV_k / dtheta_j``, against central differences of the weighted least squares' covariance
    (numpy): with the dof of theta_2 infinite (known) and theta_1's share alone estimated, the
    factor is (T) of those shares; the shares and the sensors' part sum to V (Euler)."""
    A, S, y = _linear(np.random.default_rng(5), 12, np.array([0.8, 0.3]))
    theta, nu = np.array([0.8, 0.3]), np.array([9.0, np.inf])
    cov = S + variance.added(theta, PATTERNS)
    _, C = _fit(A, cov, y)
    h = 1e-6
    dV = np.column_stack([
        (np.diag(_fit(A, S + variance.added(theta + h * e, PATTERNS), y)[1])
         - np.diag(_fit(A, S + variance.added(theta - h * e, PATTERNS), y)[1])) / (2 * h)
        for e in np.eye(2)])
    D = dV * theta
    V = np.diag(C)
    # the sensors' part: the derivative along a common scale of S (Euler's remainder)
    dS = (np.diag(_fit(A, (1 + h) * S + variance.added(theta, PATTERNS), y)[1])
          - np.diag(_fit(A, (1 - h) * S + variance.added(theta, PATTERNS), y)[1])) / (2 * h)
    np.testing.assert_allclose(dS + D.sum(1), V, rtol=1e-6)
    want = [variance.student_factor(1 - D[k].sum() / V[k], D[k] / V[k], nu) for k in range(4)]
    got = variance.inflation(A, cov, C, PATTERNS, theta, nu)
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert np.all(got > 1.0)
    np.testing.assert_array_equal(variance.inflation(A, S, C, PATTERNS, np.zeros(2), nu),
                                  np.ones(4))


@pytest.mark.parametrize("sensor_share", [0.0, 0.5])
def test_a_mean_with_its_variance_estimated_gets_an_honest_sigma(sensor_share: float) -> None:
    """The t factor's purpose (seeded Monte Carlo): the mean of n = 12 samples whose variance
    (a known sensor part ``s`` plus an unmodelled ``theta``) is estimated by REML. Without the
    factor ``E[z^2]`` of ``z = (mean - mu) / sd`` is that of Student's t, 11 / 9 = 1.22 for
    ``s = 0``; with it 1 within 4 Monte Carlo standard errors (from the draws' own variance
    of ``z^2``); and for ``s = 0`` the factor is exactly (n - 1) / (n - 3)."""
    n, draws = 12, 3000
    s, theta_true = sensor_share, 1.0 - sensor_share
    ones = np.ones((n, 1, 1))
    patterns = np.ones((1, 1, 1))
    rng = np.random.default_rng(28)
    z2, z2_plain = np.empty(draws), np.empty(draws)
    for k in range(draws):
        y = rng.normal(size=n) * np.sqrt(s + theta_true)
        theta = np.array([max(float(np.var(y, ddof=1)) - s, 1e-3)])  # a start away from 0
        for _ in range(variance.MAX_ITERATIONS):
            cov = np.full((n, 1, 1), s) + variance.added(theta, patterns)
            r, C = _fit(ones, cov, y[:, None])
            step = variance.reml_step(r, cov, ones, C, patterns, theta)
            old, theta = theta, step.theta
            if not step.moved(old):
                break
        cov = np.full((n, 1, 1), s) + variance.added(theta, patterns)
        r, C = _fit(ones, cov, y[:, None])
        found = variance.ModelError(("e",), ("m",), np.sqrt(theta), "estimated",
                                    np.sqrt(np.diag(np.linalg.pinv(step.information))))
        f = variance.inflation(ones, cov, C, patterns, theta, found.dof)
        if s == 0.0:
            assert found.dof[0] == pytest.approx(n - 1, rel=1e-3)
            assert f[0] == pytest.approx((n - 1) / (n - 3), rel=1e-3)
        mean = y.mean()
        z2_plain[k] = mean**2 / C[0, 0]
        z2[k] = mean**2 / (f[0] * C[0, 0])
    se = z2.std(ddof=1) / np.sqrt(draws)
    assert abs(z2.mean() - 1.0) < 4 * se, (z2.mean(), se)
    if s == 0.0:
        assert abs(z2_plain.mean() - 11 / 9) < 4 * z2_plain.std(ddof=1) / np.sqrt(draws)
        assert z2_plain.mean() - 1.0 > 4 * se


def test_the_records_text_and_json_name_every_field() -> None:
    """The record's plausibility text, description and result.json entries, written out by
    hand: a component without a limit shows "-" as its limit; a factor range of one value is
    shown once; the json names its units, limits (mm, deg: 0.01 m and 1 deg), method and the
    factors' range."""
    found = variance.ModelError(("position", "rotation"), ("m", "rad"),
                                np.array([2.9e-3, 0.0]), "estimated",
                                np.array([(2 * 2.9e-3 * 0.2e-3), 1e-8]), np.zeros(2), 4, True,
                                (0.01, None), sigma_factor=(1.1, 1.1))
    assert found.test() == ("unmodelled error per sample against max_model_error: position "
                            "2.9 mm within 10 mm, rotation 0 deg within - deg: plausible")
    assert found.describe().endswith("; its own uncertainty widens the parameters' 1-sigma "
                                     "x1.100")
    doc = found.as_dict()
    assert doc["units"] == {"position": "mm", "rotation": "deg"}
    assert doc["max"]["rotation"] is None
    assert doc["max"]["position"] == pytest.approx(10.0, rel=1e-12)  # 1e3 * 0.01: arithmetic
    assert doc["method"] == ("REML (Patterson & Thompson 1971) by Fisher scoring, alternating "
                             "with the fit")
    assert doc["sigma_factor"] == {"min": 1.1, "max": 1.1}
    ranged = variance.ModelError(("position",), ("m",), np.array([2.9e-3]), "estimated",
                                 np.array([1e-6]), sigma_factor=(1.05, 1.2))
    assert ranged.describe().endswith("x1.050-1.200")


def test_a_component_without_information_is_judged_by_its_own_size() -> None:
    """A pattern the residuals cannot show (all zeros) gives a singular information: its
    row and column are 0, the other entry is 1/2 tr(R E R E) of the whole R = P - P A C A^T P
    (numpy on the stacked, block-diagonal matrices: an independent computation of the sums);
    the step leaves that theta where it is, and whether the iteration moved is still
    answered, by the theta's own size where it has no 1-sigma."""
    from scipy.linalg import block_diag

    A, S, y = _linear(np.random.default_rng(3), 10, np.array([0.8, 0.3]))
    patterns = np.stack([np.diag([1.0, 1.0, 0.0]), np.zeros((3, 3))])
    theta = np.array([0.5, 0.0])
    cov = S + variance.added(theta, patterns)
    r, C = _fit(A, cov, y)
    step = variance.reml_step(r, cov, A, C, patterns, theta)
    P = block_diag(*np.linalg.inv(cov))
    PA = P @ A.reshape(-1, 4)
    R = P - PA @ C @ PA.T
    E = block_diag(*[patterns[0]] * len(A))
    want = 0.5 * np.trace(R @ E @ R @ E)
    assert step.information[0, 0] == pytest.approx(want, rel=1e-12)  # same sums, reordered
    np.testing.assert_array_equal(step.information[1], [0.0, 0.0])
    assert step.theta[1] == 0.0
    assert not step.moved(step.theta.copy())
    # theta_2 moved by 1e-3 of its own size 1e-3 ... 1 with no 1-sigma to compare with
    assert step.moved(step.theta + np.array([0.0, 1e-3]))


def test_the_student_factor_keeps_the_part_below_its_grid() -> None:
    """(T) for one share of 1 is nu / (nu - 2) (Student's t); at nu = 6 and 18 the
    quadrature, with the integral below t = e^-30 (about e^-30 = 9e-14, the integrand is 1
    there) added, is exact to the rounding of its pairwise sum of about 1400 terms
    (log2(1400) eps ~ 1.2e-15): 1e-14 relative."""
    for nu in (6.0, 18.0):
        got = variance.student_factor(0.0, np.array([1.0]), np.array([nu]))
        assert got == pytest.approx(nu / (nu - 2), rel=1e-14, abs=0.0)

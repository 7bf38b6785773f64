"""Per-sample noise in the whitening, and the covariance / identifiability analysis
(engine/uncertainty.py), each against a hand-derived value."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine.parameters import sqrt_information
from casadi_calib.engine.residuals import Observations
from casadi_calib.engine.uncertainty import analyse
from casadi_calib.errors import InputError
from tests.engine.pose_fit import SIGMA, flat, pose_fit_problem


def samples(rng: np.random.Generator, T: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    return np.stack([T @ lie.se3_exp(s * rng.normal(size=6)) for s in sigma])


def test_per_sample_sigma_weights_each_sample() -> None:
    """Guards: per-sample sigma ignored by the whitening (the default noise used), or the first
    sample's whitening used for all. A pose fit near its solution is a weighted mean: its
    covariance is (sum_i Sigma_i^-1)^-1, to the Jacobians' deviation from -I (~1e-3)."""
    rng = np.random.default_rng(170)
    T_true = lie.se3_exp(np.array([0.3, -0.2, 0.5, 0.4, -1.0, 2.0]))
    n = 20
    sigma = np.tile(SIGMA, (n, 1))
    sigma[:10] *= 3.0  # the first ten samples are three times noisier
    sigma[:, 2] *= np.linspace(0.5, 2.0, n)  # and z differs per sample
    data = flat(samples(rng, T_true, sigma))
    result = pose_fit_problem().solve({"pose": Observations(data, sigma=sigma)})
    expected = 1.0 / np.sqrt(np.sum(1.0 / sigma**2, axis=0))
    np.testing.assert_allclose(result["T"].std, expected, rtol=0.01)
    # the same noise given as per-sample covariances
    cov = np.stack([np.diag(s**2) for s in sigma])
    by_cov = pose_fit_problem().solve({"pose": Observations(data, covariance=cov)})
    np.testing.assert_allclose(by_cov["T"].value, result["T"].value, atol=1e-10)
    np.testing.assert_allclose(by_cov["T"].covariance, result["T"].covariance, rtol=1e-8)


def test_per_sample_covariance_with_correlations() -> None:
    """Full per-sample covariances (correlated x-rx): the estimate's covariance is
    (sum_i Sigma_i^-1)^-1."""
    rng = np.random.default_rng(171)
    T_true = lie.se3_exp(np.array([0.1, 0.2, -0.3, -0.5, 0.2, 0.9]))
    n = 15
    covs = []
    for i in range(n):
        A = np.diag(SIGMA * (1 + i / n)) @ (np.eye(6) + 0.3 * rng.normal(size=(6, 6)) / 6)
        covs.append(A @ A.T)
    cov = np.stack(covs)
    data = np.stack([
        T_true @ lie.se3_exp(np.linalg.cholesky(c) @ rng.normal(size=6)) for c in cov
    ])
    result = pose_fit_problem().solve({"pose": Observations(flat(data), covariance=cov)})
    expected = np.linalg.inv(np.sum(np.linalg.inv(cov), axis=0))
    # as correlations (entries of very different sizes), to the Jacobians' deviation from -I
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    np.testing.assert_allclose(result["T"].covariance / scale, expected / scale, atol=0.02)


def test_a_sample_with_huge_sigma_counts_for_nothing() -> None:
    """The value too: a sample 1e6 times noisier moves the weighted estimate by ~1e-12 of its
    offset, so the result equals the fit without it."""
    rng = np.random.default_rng(172)
    T_true = lie.se3_exp(np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]))
    sigma = np.tile(SIGMA, (12, 1))
    data = samples(rng, T_true, sigma)
    data[5] = data[5] @ lie.se3_exp(np.full(6, 0.3))
    sigma[5] *= 1e6
    weighted = pose_fit_problem().solve({"pose": Observations(flat(data), sigma=sigma)})
    dropped = pose_fit_problem().solve({"pose": flat(np.delete(data, 5, axis=0))})
    np.testing.assert_allclose(weighted["T"].value, dropped["T"].value, atol=1e-8)


LABELS = ["a", "b", "c", "d"]


def spd(rng: np.random.Generator, n: int = 4, scales: np.ndarray | None = None) -> np.ndarray:
    A = rng.normal(size=(3 * n, n)) @ np.diag(np.ones(n) if scales is None else scales)
    return A.T @ A


def test_full_rank_covariance_is_the_inverse() -> None:
    rng = np.random.default_rng(173)
    # columns in very different units (1e-2 .. 1e2): equilibration decides the rank
    H = spd(rng, scales=np.array([1e-2, 1.0, 1e2, 10.0]))
    cov, report = analyse(LABELS, H, np.zeros((4, 4)), np.zeros((0, 4)))
    np.testing.assert_allclose(cov, np.linalg.inv(H), rtol=1e-9)
    assert report.rank == 4 and report.free_directions == 4 and report.determined
    assert report.null_directions == ()
    np.testing.assert_allclose(report.singular_values, np.sqrt(np.linalg.eigvalsh(H))[::-1])
    d = np.sqrt(np.diag(H))
    H_eq = H / np.outer(d, d)
    lam = np.linalg.eigvalsh(H_eq)[::-1]
    np.testing.assert_allclose(report.relative_singular_values, np.sqrt(lam / lam[0]), rtol=1e-9)
    data = report.as_dict()
    assert data["rank"] == 4 and data["determined"] is True and data["null_directions"] == []
    assert data["rank_tolerance"] == 1e-6 and data["free_directions"] == 4


def test_constrained_covariance_is_the_kkt_inverse_block() -> None:
    """With active constraints G the covariance is the top-left block of [[H, G^T], [G, 0]]^-1."""
    rng = np.random.default_rng(174)
    H = spd(rng)
    G = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, -2.0, 0.5]])
    cov, report = analyse(LABELS, H, np.zeros((4, 4)), G)
    K = np.block([[H, G.T], [G, np.zeros((2, 2))]])
    np.testing.assert_allclose(cov, np.linalg.inv(K)[:4, :4], atol=1e-12 * np.abs(cov).max())
    np.testing.assert_allclose(G @ cov, 0.0, atol=1e-10 * np.abs(cov).max())
    assert report.free_directions == 2 and report.rank == 2 and report.determined
    # a prior adds its information
    Hp = np.diag([0.0, 0.0, 5.0, 0.0])
    cov_p, _ = analyse(LABELS, H, Hp, G)
    K_p = np.block([[H + Hp, G.T], [G, np.zeros((2, 2))]])
    np.testing.assert_allclose(cov_p, np.linalg.inv(K_p)[:4, :4], atol=1e-12 * np.abs(cov).max())


def deficient(rng: np.random.Generator, s_rel: float) -> np.ndarray:
    """H whose (a - b) direction has relative singular value ~s_rel (a, b same units)."""
    J = rng.normal(size=(12, 4))
    J[:, 1] = J[:, 0] + s_rel * rng.normal(size=12) / np.sqrt(12)
    return J.T @ J


def test_a_direction_the_data_miss_is_named_and_has_infinite_variance() -> None:
    rng = np.random.default_rng(175)
    H = deficient(rng, 0.0)
    cov, report = analyse(LABELS, H, np.zeros((4, 4)), np.zeros((0, 4)))
    assert report.rank == 3 and not report.determined
    (null,) = report.null_directions
    assert not null.prior_only and null.relative_singular_value < 1e-6
    weights = dict(null.components)
    assert set(weights) == {"a", "b"}
    np.testing.assert_allclose(sorted(weights.values()), [-1.0, 1.0], atol=1e-9)
    text = null.describe()
    assert "move together and are not determined by the data" in text and "a (" in text
    assert np.isinf(cov[0, 0]) and np.isinf(cov[1, 1]) and np.isnan(cov[0, 1])
    assert np.isnan(cov[0, 2]) and np.isnan(cov[2, 1])
    # the others: the inverse of H on the determined subspace (a + b, c, d)
    P = np.array([[1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float).T / [np.sqrt(2), 1, 1]
    inner = P @ np.linalg.inv(P.T @ H @ P) @ P.T
    np.testing.assert_allclose(cov[2:, 2:], inner[2:, 2:], rtol=1e-8)
    assert report.messages() == [text]
    dumped = report.as_dict()["null_directions"]
    assert dumped[0]["text"] == text and dumped[0]["prior_only"] is False  # type: ignore[index]


def test_a_prior_determines_a_missed_direction() -> None:
    rng = np.random.default_rng(176)
    H = deficient(rng, 0.0)
    Hp = np.diag([4.0, 0.0, 0.0, 0.0])
    cov, report = analyse(LABELS, H, Hp, np.zeros((0, 4)))
    (null,) = report.null_directions
    assert null.prior_only and report.determined
    assert "determined by the prior only" in null.describe()
    expected = np.linalg.inv(H + Hp)
    np.testing.assert_allclose(cov, expected, rtol=1e-8, atol=1e-12 * np.abs(expected).max())


def relative_smallest(H: np.ndarray) -> float:
    """Smallest singular value of the column-equilibrated J over the largest (by hand)."""
    d = np.sqrt(np.diag(H))
    lam = np.linalg.eigvalsh(H / np.outer(d, d))
    return float(np.sqrt(lam[0] / lam[-1]))


@pytest.mark.parametrize(("s_rel", "missed"), [(2e-6, True), (2e-5, False)])
def test_rank_tolerance_on_both_sides(s_rel: float, missed: bool) -> None:
    """A direction whose relative singular value is ~3e-7 (below the 1e-6 tolerance) vs ~3e-6
    (above); the same with the a, b columns in other units (x 1e4), which equilibration must not
    let decide."""
    rng = np.random.default_rng(177)
    H = deficient(rng, s_rel)
    for units in (1.0, 1e4):
        S = np.diag([units, units, 1.0, 1.0])
        cov, report = analyse(LABELS, S @ H @ S, np.zeros((4, 4)), np.zeros((0, 4)))
        assert (report.rank == 3) is missed and report.determined is not missed
        assert bool(np.isinf(cov[0, 0])) is missed
        s_min = relative_smallest(H)
        assert (s_min < 1e-6) is missed
        # an eigenvalue is known to ~ n eps lambda_max, so s = sqrt(lambda_min / lambda_max)
        # to a relative n eps / (2 s^2) on each side, n eps / s^2 for both (n = 4): 1.6e-2 at
        # s = 2.4e-7 (Haswell's and Sandybridge's kernels differ by 1.4e-3 there), 1e-4 at 3e-6
        rtol = 4 * np.finfo(float).eps / s_min**2
        np.testing.assert_allclose(report.relative_singular_values[-1], s_min, rtol=rtol)
    # H_rank (noise-free samples) decides instead of H_data
    full = spd(rng)
    no_prior, no_constraint = np.zeros((4, 4)), np.zeros((0, 4))
    cov, report = analyse(LABELS, full, no_prior, no_constraint, H_rank=deficient(rng, 0.0))
    assert not report.determined and np.isinf(cov[1, 1])
    np.testing.assert_allclose(report.singular_values, np.sqrt(np.linalg.eigvalsh(full))[::-1])


def test_small_weights_are_not_named() -> None:
    """A component carrying under 10 % of a null direction's largest weight is left out."""
    J = np.random.default_rng(178).normal(size=(12, 4))
    null = np.array([1.0, -0.5, 0.02, 0.0])
    J -= np.outer(J @ null, null) / (null @ null)  # J null = 0
    _, report = analyse(LABELS, J.T @ J, np.zeros((4, 4)), np.zeros((0, 4)))
    (d,) = report.null_directions
    weights = dict(d.components)
    # named in equilibrated units: each component times its column's norm
    y = null * np.linalg.norm(J, axis=0)
    y /= np.abs(y).max()
    assert set(weights) == {LABELS[i] for i in np.flatnonzero(np.abs(y) >= 0.1)}
    assert 0 < abs(y[2]) < 0.1 and "c" not in weights  # small but not zero: left out
    for name, w in weights.items():
        assert abs(w) == pytest.approx(abs(y[LABELS.index(name)]), abs=1e-8)
    one = np.eye(4)[[1, 2, 3]]
    _, single = analyse(LABELS, one.T @ one, np.zeros((4, 4)), np.zeros((0, 4)))
    assert single.null_directions[0].describe().startswith("a (+1.00) is not determined")


def test_low_rank_information_reports_finite_relative_singular_values() -> None:
    """Rank 2 of 4 (eigenvalues of the null space come out as +-1e-17): the relative singular
    values are 1, s, 0, 0 (never NaN), two null directions; rank 1: only the first is non-zero."""
    for seed in range(10):
        rng = np.random.default_rng(seed)
        J = rng.normal(size=(2, 4))
        _, report = analyse(LABELS, J.T @ J, np.zeros((4, 4)), np.zeros((0, 4)))
        rel = report.relative_singular_values
        assert np.all(np.isfinite(rel)) and np.all(rel >= 0), rel
        assert report.rank == 2 and len(report.null_directions) == 2
        np.testing.assert_allclose(rel[2:], 0.0, atol=1e-7)
    one = np.outer([1.0, 2.0, 0.5, 0.0], [1.0, 2.0, 0.5, 0.0]) + np.diag([0, 0, 0, 3.0])
    _, report = analyse(LABELS, one, np.zeros((4, 4)), np.zeros((0, 4)))
    assert report.rank == 2 and report.relative_singular_values[0] == 1.0
    rank_one = np.outer([1.0, 2.0, 0.5, 0.3], [1.0, 2.0, 0.5, 0.3])
    _, report = analyse(LABELS, rank_one, np.zeros((4, 4)), np.zeros((0, 4)))
    assert report.rank == 1 and len(report.null_directions) == 3
    # exactly one informed component: the others are exact zeros, named one by one
    _, report = analyse(LABELS, np.diag([2.0, 0.0, 0.0, 0.0]), np.zeros((4, 4)), np.zeros((0, 4)))
    assert report.rank == 1
    np.testing.assert_array_equal(report.relative_singular_values, [1.0, 0.0, 0.0, 0.0])
    assert sorted(d.components[0][0] for d in report.null_directions) == ["b", "c", "d"]


def test_tiny_information_is_still_equilibrated() -> None:
    """Information of 1e-16 .. 1e-13 (sigmas of metres on micro-signals): the floor that keeps
    near-zero columns from being magnified is relative, so every column is still scaled to
    unit norm and the relative singular values are those of the equilibrated matrix."""
    rng = np.random.default_rng(179)
    H = spd(rng, scales=np.array([1e-8, 3e-8, 1e-7, 3e-7]))
    _, report = analyse(LABELS, H, np.zeros((4, 4)), np.zeros((0, 4)))
    d = np.sqrt(np.diag(H))
    lam = np.linalg.eigvalsh(H / np.outer(d, d))[::-1]
    np.testing.assert_allclose(report.relative_singular_values, np.sqrt(lam / lam[0]), rtol=1e-9)


def test_descriptions_and_the_report_dictionary() -> None:
    from casadi_calib.engine.uncertainty import NullDirection

    three = NullDirection((("a", 1.0), ("b", -0.5), ("c", 0.25)), 3e-9, False)
    assert three.describe() == (
        "a (+1.00), b (-0.50) and c (+0.25) move together and are not determined by the data "
        "(relative singular value 3.0e-09)"
    )
    two = NullDirection((("a", 1.0), ("b", -1.0)), 0.0, True)
    assert two.describe() == (
        "a (+1.00) and b (-1.00) move together and are determined by the prior only "
        "(relative singular value 0.0e+00)"
    )
    _, report = analyse(LABELS, deficient(np.random.default_rng(175), 0.0), np.zeros((4, 4)),
                        np.zeros((0, 4)))
    (entry,) = report.as_dict()["null_directions"]  # type: ignore[misc]
    assert set(entry) == {"components", "prior_only", "relative_singular_value", "text"}
    assert set(entry["components"]) == {"a", "b"}
    assert entry["relative_singular_value"] == report.null_directions[0].relative_singular_value


def test_no_information_at_all() -> None:
    cov, report = analyse(LABELS, np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((0, 4)))
    assert report.rank == 0 and len(report.null_directions) == 4
    np.testing.assert_array_equal(report.relative_singular_values, np.zeros(4))
    assert np.all(np.isinf(np.diag(cov)))


def test_data_too_weak_for_the_covariance_though_noise_free_samples_determine_it() -> None:
    """H_rank (noise-free samples) says every direction is determined, the measured H_data has
    an (a - b) direction 1e-16 times weaker than its strongest: that direction's variance is
    not computed from it (infinite), the others are."""
    rng = np.random.default_rng(185)
    weak = deficient(rng, 3e-7)
    cov, report = analyse(LABELS, weak, np.zeros((4, 4)), np.zeros((0, 4)), H_rank=spd(rng))
    assert report.determined and report.rank == 4
    assert np.isinf(cov[0, 0]) and np.isinf(cov[1, 1])
    assert np.isfinite(cov[2, 2]) and np.isfinite(cov[3, 3])


def test_every_component_of_an_undetermined_direction_gets_infinite_variance() -> None:
    """Components carrying at least 10 % of the (equilibrated) direction's largest weight are
    undetermined; the share is computed by hand here: c at ~12 % is, d is not."""
    rng = np.random.default_rng(186)
    y = np.array([1.0, -1.0, 0.075, 0.0])
    J = rng.normal(size=(12, 4))
    J /= np.linalg.norm(J, axis=0)
    J -= np.outer(J @ y, y) / (y @ y)
    H = J.T @ J
    d = np.sqrt(np.diag(H))
    _, vectors = np.linalg.eigh(H / np.outer(d, d))
    v = vectors[:, 0]
    involved = np.abs(v) >= 0.1 * np.abs(v).max()
    assert list(involved) == [True, True, True, False]  # the construction did what it says
    cov, report = analyse(LABELS, H, np.zeros((4, 4)), np.zeros((0, 4)))
    np.testing.assert_array_equal(np.isinf(np.diag(cov)), involved)
    assert set(dict(report.null_directions[0].components)) == {"a", "b", "c"}


def test_a_stack_of_covariances_whitens_each_sample_and_names_a_bad_one() -> None:
    """``sqrt_information`` of a stack (N, m, m): each ``W_i`` satisfies ``W_i^T W_i =
    cov_i^-1`` (numpy's inverse) and is lower triangular's inverse; a non-symmetric or
    indefinite member is named by its index."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 4, 4))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(4)
    W = sqrt_information(cov, "residual r")
    assert W.shape == (5, 4, 4)
    for W_i, c in zip(W, cov, strict=True):
        np.testing.assert_allclose(W_i.T @ W_i, np.linalg.inv(c), rtol=1e-9, atol=1e-12)
        assert np.allclose(np.triu(W_i, 1), 0.0)
    np.testing.assert_allclose(sqrt_information(cov[2], "r"), W[2], rtol=1e-14, atol=0)
    indefinite = cov.copy()
    indefinite[3] = -np.eye(4)
    with pytest.raises(InputError, match=r"^residual r: sample 3 covariance is not positive"):
        sqrt_information(indefinite, "residual r")
    skew = cov.copy()
    skew[1, 0, 2] += 1.0
    with pytest.raises(InputError, match=r"^residual r: sample 1 covariance must be finite and "):
        sqrt_information(skew, "residual r")
    with pytest.raises(InputError, match=r"^prior must be finite"):
        sqrt_information(np.full((3, 3), np.nan), "prior")

"""The still base's test (calibrations/still_base.py): the weighted SE(3) mean of the windows'
base poses, its covariance and the chi2 about it, on seeded Monte Carlo draws (Pinocchio's
exp6/log6 for the noise, scipy's chi-square for the expected quantiles)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy import stats

from casadi_calib.calibrations.still_base import still_base
from casadi_calib.errors import InputError

T_WV = pin.exp6(np.array([1.5, -0.8, 0.32, 0.01, -0.02, 0.43])).homogeneous
SIGMA = np.array([4e-5, 6e-5, 5e-5, 1.5e-4, 1e-4, 2e-4])  # a window mean's, per axis


def windows(rng: np.random.Generator, n: int, scale: np.ndarray) -> np.ndarray:
    """``n`` window means ``T_wv exp(d_k)``, ``d_k ~ N(0, diag(SIGMA scale_k)^2)``."""
    return np.stack([T_WV @ pin.exp6(rng.normal(size=6) * SIGMA * s).homogeneous
                     for s in scale])


def test_the_mean_its_covariance_and_chi2_match_the_monte_carlo() -> None:
    """200 draws of 8 windows of unequal noise (scales 0.5-2): the chi2 about the mean has the
    chi-square(42) mean within 4 sigma of 200 draws' (sqrt(2 * 42 / 200) * 4 = 2.6) and its
    99.95 % quantile (the 99.9 % range's top) exceeded by at most 3 draws (0.1 expected); the
    mean's error ``log(T_bar^-1 T_wv)`` has the reported covariance: its NEES has mean 6
    within 4 sigma (sqrt(12 / 200) * 4 = 1.0)."""
    rng = np.random.default_rng(11)
    scale = np.linspace(0.5, 2.0, 8)
    S = np.stack([np.diag((SIGMA * s) ** 2) for s in scale])
    chi2, nees, above = [], [], 0
    for _ in range(200):
        found = still_base(windows(rng, 8, scale), S)
        e = pin.log6(np.linalg.inv(found.T_wv) @ T_WV).vector
        chi2.append(found.chi2)
        nees.append(float(e @ np.linalg.solve(found.covariance, e)))
        above += not found.still
    assert found.dof == 42
    assert abs(np.mean(chi2) - 42) < 2.6, np.mean(chi2)
    assert found.chi2_range[1] == pytest.approx(stats.chi2.ppf(0.9995, 42), rel=1e-9)
    assert above <= 3
    assert abs(np.mean(nees) - 6) < 1.0, np.mean(nees)
    np.testing.assert_allclose(found.covariance, np.linalg.inv(np.linalg.inv(S).sum(0)),
                               rtol=1e-12)


def test_a_base_that_rocks_by_three_sigma_is_not_still() -> None:
    """Each window's base turned by 3 sigma of its mean's noise about each axis (drawn per
    window): the chi2 of 8 windows gains 3 x 9 x 7 = 189 on average (mean 231, sigma ~30),
    above the 99.9 % range's top (78.8) in every one of 50 draws; its one line names the
    chi2, the range and the dof."""
    rng = np.random.default_rng(12)
    S = np.broadcast_to(np.diag(SIGMA**2), (8, 6, 6))
    for _ in range(50):
        T = windows(rng, 8, np.ones(8))
        T = np.stack([t @ pin.exp6(np.r_[0, 0, 0, 3 * SIGMA[3:] * rng.normal(size=3)])
                      .homogeneous for t in T])
        found = still_base(T, S)
        assert not found.still, found.describe()
    assert found.describe().startswith("chi2 ") and "dof 42" in found.describe()


def test_bad_input_is_one_clear_error() -> None:
    with pytest.raises(InputError, match="at least 2 windows"):
        still_base(T_WV[None], np.diag(SIGMA**2)[None])
    with pytest.raises(InputError, match=r"cov_T_wv must be finite \(3, 6, 6\)"):
        still_base(np.stack([T_WV] * 3), np.diag(SIGMA**2))
    with pytest.raises(InputError, match=r"^T_wv must have shape \(N, 4, 4\), got \(3, 3, 3\)$"):
        still_base(np.zeros((3, 3, 3)), np.stack([np.diag(SIGMA**2)] * 3))

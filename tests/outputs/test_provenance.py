"""provenance.py's fit-quality record: the test text says what was tested, the range, and
which side failed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.outputs.provenance import fit_quality
from tests.engine.test_quality import SIGMA, flat, noisy, problem


@pytest.mark.parametrize(("scale", "side", "status"),
                         [(1.0, "inside", "ok"), (10.0, "above", "suspect"),
                          (0.1, "below", "ok"), (0.0, "below", "ok")])
def test_the_test_text_says_which_side(scale: float, side: str, status: str) -> None:
    """Issue 28: the text read "inside" for suspect results and for a noise-free recording
    (chi2 2e-15); now it gives chi2, the range and the side."""
    rng = np.random.default_rng(3)
    T = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    samples = np.stack([T @ lie.se3_exp(scale * SIGMA * rng.normal(size=6)) for _ in range(30)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = problem().solve({"pose": flat(samples)})
    q = fit_quality(result)
    lo, hi = result.chi2_range
    assert q.status == status == result.status
    assert q.test == (f"chi2 {result.chi2:.4g} for {result.dof} dof tested against the "
                         f"two-sided 99.9 % range [{lo:.4g}, {hi:.4g}] of chi-square(dof): {side}")


def test_no_range_is_not_tested() -> None:
    result = problem().solve({"pose": flat(noisy(np.random.default_rng(1), np.eye(4), 20))},
                             gate="off")
    assert fit_quality(result).test.endswith("not tested (the gate is off, or no dof left)")

"""kinds/whole_robot.py solved in this process (what a lab's script calls, and what mutation
testing sees: tests/kinds/test_whole_robot.py reads the command's result folder, written in a
subprocess): the same truth and covariance checks on its result.json, and each recording's
fit at the joint solution."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy import stats

from casadi_calib.batch import result_document
from casadi_calib.pipeline import load_problem, solve_problem
from tests.kinds.test_whole_robot import (
    PROBLEMS,
    _truth_within_4_sigma,
    _zero_pose_by_differences,
)


def test_the_kind_in_process_finds_the_truth_with_its_joint_covariance(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # CasADi's virtual machine: alone, compiling the joint problem's functions to C is most of
    # this test's time; the compiled path is held to the VM's numbers in tests/engine/native/
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    spec = load_problem(PROBLEMS / "whole_robot.toml")
    solved = solve_problem(spec)
    doc: dict[str, Any] = result_document(solved, spec.outputs)
    _truth_within_4_sigma(doc)
    _zero_pose_by_differences(doc)
    fits = {f["recording"]: f for f in doc["estimates"]["recordings"]}
    assert set(fits) == {"drive", "rotation", "arm", "arm base"}
    for name, fit in fits.items():
        # each recording's chi2 inside its own range, the range chi2's 99.9 % or wider
        lo, hi = fit["chi2_range"]
        assert fit["status"] == "ok" and lo < fit["chi2"] < hi, name
        assert lo <= stats.chi2.ppf(5e-4, fit["dof"]) * 1.02, name
        assert isinstance(fit["terms"], list) and fit["terms"], name
    labels = doc["estimates"]["covariance"]["labels"]
    P = np.array([[np.nan if v is None else v for v in row]
                  for row in doc["estimates"]["covariance"]["matrix"]], dtype=float)
    assert P.shape == (len(labels), len(labels))
    free = ~np.isnan(np.diag(P))
    np.testing.assert_allclose(P[np.ix_(free, free)], P[np.ix_(free, free)].T, rtol=0,
                               atol=1e-15)
    assert np.all(np.linalg.eigvalsh(P[np.ix_(free, free)]) > -1e-15)

"""kinds/whole_robot.py solved in this process (what a lab's script calls, and what mutation
testing sees: tests/kinds/test_whole_robot.py reads the command's result folder, written in a
subprocess): the same truth and covariance checks on its result.json, each recording's fit at
the joint solution, the arm's held-out validation; and how the arm's unmodelled error enters
the still base's joint solve. The base and arm problems are solved once for the module, as
``solve_problem`` solves the problems a file uses (no held-out validation); each test's joint
solve is its own (what mutation testing must see through)."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from scipy import stats

from casadi_calib.batch import result_document
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.records.solved import Solved
from tests.kinds.test_whole_robot import (
    PROBLEMS,
    _truth_within_4_sigma,
    _zero_pose_by_differences,
)


@pytest.fixture(scope="module")
def used() -> Iterator[dict[str, Solved]]:
    """The bundled base and arm problems solved (the arm on that base), as ``solve_problem``
    solves a file's used problems: without their held-out validation."""
    with pytest.MonkeyPatch.context() as mp:
        # CasADi's virtual machine: alone, compiling the problems' functions to C is most of
        # these tests' time; the compiled path is held to the VM's numbers in tests/engine/native/
        mp.setenv("CASADI_CALIB_NATIVE", "0")
        base = solve_problem(load_problem(PROBLEMS / "base.toml"), validate=False)
        arm = solve_problem(load_problem(PROBLEMS / "arm.toml"), {"base": base}, validate=False)
    yield {"base": base, "arm": arm}


def test_the_kind_in_process_finds_the_truth_with_its_joint_covariance(
        monkeypatch: pytest.MonkeyPatch, used: dict[str, Solved]) -> None:
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    spec = load_problem(PROBLEMS / "whole_robot.toml")
    solved = solve_problem(spec, dict(used))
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
    _held_out_as_weighted(solved.validation["arm"].to_json())


def _held_out_as_weighted(held: dict[str, Any]) -> None:
    """The arm's held-out validation (one window out at a time, its folds weighted as the
    joint solve, the base's noise carried through the joint zero pose into each window's tool
    residual, the tool's lever arm making it most of the position noise): the held-out
    position errors as large as the noise model predicts. Their squared RMS over the
    predicted is a chi-square over its dof (between N and 3N for N windows of 3 position
    components, as the components' variances are equal or one dominates): inside the 99.9 %
    range of chi-square(N) / N, the wider; and no warning. Left out of the folds' weights,
    the base's noise makes the prediction about 4 times too small."""
    n = held["samples"]
    assert held["method"] == "leave-one-window-out" and n > 3 and held["skipped_folds"] == 0
    assert held["warnings"] == []
    lo, hi = np.sqrt(stats.chi2.ppf([5e-4, 1 - 5e-4], n) / n)
    assert lo < held["position_ratio"] < hi, held["position_ratio"]


def _arm_with_model_error(arm: Solved, found: Any) -> Solved:
    """The arm's Solved (a copy) as its own solve would have returned it with another
    unmodelled error of the tool (``result.model_error["tool"]``; None: not modelled, as
    ``[noise] model_error = "none"`` leaves it)."""
    result = arm.results["arm"]
    errors = {k: v for k, v in result.model_error.items() if k != "tool"}
    if found is not None:
        errors["tool"] = found
    changed = copy.copy(arm)
    changed.results = {**arm.results, "arm": dataclasses.replace(result, model_error=errors)}
    return changed


def _arm_fit(solved: Solved) -> Any:
    (fit,) = [f for f in solved.estimates.recordings.fits  # type: ignore[attr-defined]
              if f.recording == "arm"]
    return fit


@pytest.mark.parametrize("model_error", ["estimated 2 mm", "none"])
def test_the_arm_recording_fits_the_still_base_whatever_the_arm_own_unmodelled_error(
        monkeypatch: pytest.MonkeyPatch, used: dict[str, Solved], model_error: str) -> None:
    """The still base's joint solve weights the arm's recording by the tool's noise alone:
    an unmodelled error the arm's own solve estimated (here 2 mm and 2 mrad, as a noisy base
    seen through the tool's lever arm would make it) is estimated again on the still base,
    where this simulated recording (no unmodelled error) has none: carried as it was, 2 mm
    against the tool's ~0.1 mm noise, it would shrink the arm's chi2 far below its range
    (its noise overstated, warned). None modelled: the tool's noise alone. Either way the
    arm's chi2 inside its range, no warning, and the estimates the simulator's truth within
    4 sigma."""
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    own = used["arm"].results["arm"].model_error["tool"]
    found = (None if model_error == "none" else
             dataclasses.replace(own, source="estimated", sigma=np.array([2e-3, 2e-3])))
    spec = load_problem(PROBLEMS / "whole_robot.toml")
    solved = solve_problem(spec, {"base": used["base"],
                                  "arm": _arm_with_model_error(used["arm"], found)},
                           validate=False)
    assert solved.warnings == []
    fit = _arm_fit(solved)
    assert fit.status == "ok" and fit.chi2_range[0] < fit.chi2 < fit.chi2_range[1], fit
    _truth_within_4_sigma(result_document(solved, spec.outputs))


def test_an_arm_weighted_by_the_file_sigmas_finds_the_truth_on_the_still_base(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Any, used: dict[str, Solved]) -> None:
    """An arm file giving its noise by hand (``sigma_position`` 25 um, ``sigma_rotation``
    80 urad: the simulated tool's per-message noise, ~0.3 mm and ~1 mrad, over the ~150
    messages of a window): the joint solve weights the tool's and the still base's windows by
    those sigmas. The estimates are the simulator's truth within 4 sigma, and the still
    base's windows about their one pose are gated on 6 (W - 1) degrees of freedom, inside
    their range."""
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    arm = (PROBLEMS / "arm.toml").read_text()
    arm = arm.replace('"recordings/arm.bag"', f'"{PROBLEMS / "recordings" / "arm.bag"}"')
    arm = arm.replace('base = "base.toml"', f'base = "{PROBLEMS / "base.toml"}"')
    arm = arm.replace("[noise]\n", "[noise]\nsigma_position = 2.5e-5\nsigma_rotation = 8e-5\n")
    (tmp_path / "arm.toml").write_text(arm)
    (tmp_path / "whole_robot.toml").write_text(
        f'kind = "whole_robot"\n[uses]\nbase = "{PROBLEMS / "base.toml"}"\n'
        f'arm = "{tmp_path / "arm.toml"}"\n')
    arm_solved = solve_problem(load_problem(tmp_path / "arm.toml"), {"base": used["base"]},
                               validate=False)
    assert arm_solved.noise["arm"].source == "problem file"
    spec = load_problem(tmp_path / "whole_robot.toml")
    solved = solve_problem(spec, {"base": used["base"], "arm": arm_solved}, validate=False)
    doc = result_document(solved, spec.outputs)
    _truth_within_4_sigma(doc)
    fits = {f["recording"]: f for f in doc["estimates"]["recordings"]}
    windows = arm_solved.samples["arm"].count
    still = fits["arm base"]
    assert still["status"] == "ok" and still["dof"] == 6 * (windows - 1)
    assert still["chi2_range"][0] < still["chi2"] < still["chi2_range"][1]

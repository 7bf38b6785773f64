"""kinds/arm_flange.py solved in this process on a small recording, each solve in its test (what
mutation testing sees: test_arm_kind_flange.py solves in a module fixture, whose work mutmut
credits to its first test alone): the flange layout of ``simulate/flange.py`` with 5 stops of
1.4 s and flange poses five times noisier than the tracker, read with ``[data.static]
dwell_s = 0.5``; the expectations are the simulator's truth (within 4 sigma of the estimates),
its message counts, scipy's chi-square quantiles and the linear scaling of a least-squares
covariance with the given sigmas."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.simulate.flange import VICON_SIGMA, write_flange

STOPS, DWELL_S, TRAVEL_S = 5, 1.4, 0.2
EE_SIGMA = (5 * VICON_SIGMA[0], 5 * VICON_SIGMA[1])
"""m, rad per message: the controller's flange poses, five times the tracker's noise."""
STATIC = "\n[data.static]\nsettle_s = 0.1\ndwell_s = 0.5\n"


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small flange recording (about 0.7 s to write), shared: the solves are the tests'."""
    out = tmp_path_factory.mktemp("flange_small")
    write_flange(out, seed=3, dwell_s=DWELL_S, travel_s=TRAVEL_S, stops=STOPS,
                 ee_sigma=EE_SIGMA)
    return out


def _solve(small: Path, tmp_path: Path, extra: str, old: str = "", new: str = "") -> Any:
    """``flange.toml`` with ``extra`` appended (and ``old`` replaced by ``new``), solved on
    CasADi's virtual machine (compiling the few functions to C would be most of the time)."""
    text = (small / "flange.toml").read_text()
    if old:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "flange.toml"
    path.write_text(text + STATIC + extra)
    (tmp_path / "flange.bag").symlink_to(small / "flange.bag")
    return solve_problem(load_problem(path))


def _truth_within_4_sigma(small: Path, result: Any) -> None:
    truth = json.loads((small / "flange.truth.json").read_text())
    for name in ("T_ba", "T_et"):
        z = np.asarray(lie.pose_error(result[name].value, np.asarray(truth[name]))).ravel()
        assert np.all(np.abs(z) < 4 * result[name].std), (name, z / result[name].std)


@pytest.fixture(autouse=True)
def _vm(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")


def test_noisy_flange_poses_are_weighed_and_their_noise_widens_the_gate(
        small: Path, tmp_path: Path) -> None:
    """The sensors' noise alone (``model_error = "none"``): the flange poses' scatter in the
    weights keeps the fit within the gate's range (weighted by the tracker alone, a residual
    26 times its variance would be far above it) and the truth within 4 sigma; the gate's
    range is wider than chi-square's own 99.9 % (scipy) since both noises are estimated from a
    finite number of messages; result.json's sampling is the simulator's: 5 windows, 100 Hz
    over 5 x 1.6 s = 800 messages of each stream, the file's time offset 0."""
    solved = _solve(small, tmp_path, '[noise]\nmodel_error = "none"\n')
    assert solved.status == "ok"
    result = solved.results["arm"]
    _truth_within_4_sigma(small, result)
    lo, hi = result.chi2_range
    dof = result.degrees_of_freedom
    assert dof == 6 * STOPS - 12  # 6 residuals a sample, T_ba and T_et fitted
    assert lo < result.chi2 < hi
    assert math.isfinite(result.gate_noise_dof)
    # a finite noise dof widens the range beyond chi2(dof)'s on both sides
    assert lo < stats.chi2.ppf(5e-4, dof) and hi > stats.chi2.ppf(1 - 5e-4, dof)
    sampling = solved.sampling["arm"]
    assert sampling.mode == "static"
    assert sampling.samples == STOPS
    count = round(STOPS * (DWELL_S + TRAVEL_S) / 0.01)
    assert sampling.messages_per_source == {"ee": count, "tool": count}
    assert sampling.time_offset_s == 0.0 and sampling.time_offset_std_s is None
    assert sampling.time_offset_source == "problem file"


def test_an_estimated_clock_offset_finds_the_shared_clock(small: Path, tmp_path: Path) -> None:
    """``time_offset = "estimate"``: the simulator stamps both streams on one clock, so the
    estimate is 0 within a tenth of the 10 ms message period (the turning speeds'
    cross-correlation resolves a fraction of a period), with a positive, finite sigma, and
    result.json says it was estimated. (Not within 4 of its own sigma: with flange poses this
    noisy it lands 0.12 ms off, 4.5 sigma; at the tracker's noise 1.2 sigma.)"""
    solved = _solve(small, tmp_path, "", "time_offset = 0\n", 'time_offset = "estimate"\n')
    sampling = solved.sampling["arm"]
    assert sampling.time_offset_source == "estimated"
    std = sampling.time_offset_std_s
    assert std is not None and 0.0 < std < 0.01
    assert abs(sampling.time_offset_s) < 1e-3
    _truth_within_4_sigma(small, solved.results["arm"])


def test_given_tracker_sigmas_weigh_with_the_flange_scatter(small: Path, tmp_path: Path) -> None:
    """``[noise] sigma_position``, ``sigma_rotation``: the tracker's per-message noise over the
    windows' mean count (800 / 5 less the travel, about 118 messages: 2e-4 / sqrt(118) m,
    5e-4 / sqrt(118) rad) with the flange's scatter added: the fit within its gate (a
    rotation variance mistaken by orders of magnitude would put its chi2 outside) and the
    truth within 4 sigma."""
    n = 118.0
    solved = _solve(small, tmp_path, f'[noise]\nmodel_error = "none"\n'
                    f"sigma_position = {VICON_SIGMA[0] / math.sqrt(n):.3g}\n"
                    f"sigma_rotation = {VICON_SIGMA[1] / math.sqrt(n):.3g}\n")
    assert solved.status == "ok"
    result = solved.results["arm"]
    lo, hi = result.chi2_range
    assert lo < result.chi2 < hi
    _truth_within_4_sigma(small, result)

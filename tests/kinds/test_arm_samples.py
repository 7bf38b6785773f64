"""The arm's samples as its kind weights them (kinds/arm_samples.py): the still base
(``[options] base = "still"``) on simulated window means with known truth, against a Monte
Carlo of the per-window model on the same draws."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.errors import CalibError, FitQualityWarning
from casadi_calib.kinds.arm_samples import still_poses, with_still_base_error
from casadi_calib.pipeline import load_problem
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q

T_BA = lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 1.6])),
                     np.array([0.31, -0.04, 0.72]))
T_ET = lie.transform(lie.rpy_to_rotation(np.array([0.1, 0.05, -0.3])),
                     np.array([0.01, 0.03, 0.17]))
PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
PER_MESSAGE = np.diag([3e-4, 3e-4, 4e-4, 1e-3, 1e-3, 1.5e-3]) ** 2


@pytest.fixture(scope="module")
def calibrator() -> ArmCalibrator:
    return ArmCalibrator(load_urdf(bundled_urdf("mobile_ur10")))


def _perturbed(rng: np.random.Generator, T: np.ndarray, cov: np.ndarray) -> np.ndarray:
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(len(T), 6)))
    return np.asarray(T @ np.asarray(lie.se3_exp(xi)).reshape(-1, 4, 4))


def _setup(rng: np.random.Generator, calibrator: ArmCalibrator, windows: int = 10) -> Any:
    q = np.stack([random_q(calibrator.model, rng) for _ in range(windows)])
    T_wb = np.broadcast_to(planar_base(np.array([[1.5, -0.6, 0.4]])), (windows, 4, 4))
    T_wt = T_wb @ T_BA @ calibrator.fk_poses(q) @ T_ET
    cov_t = np.stack([PER_MESSAGE / n for n in rng.uniform(60, 140, windows)])
    cov_b = np.stack([PER_MESSAGE / n for n in rng.uniform(60, 140, windows)])
    return q, T_wb, T_wt, cov_t, cov_b


@pytest.mark.slow
def test_a_still_base_has_its_sigma_and_beats_the_per_window_model(
        calibrator: ArmCalibrator) -> None:
    """The base stands still 1.6 m from the world origin, the arm reaching ~1 m: 40 draws of
    10 windows' means (tool and base, ~100 messages each). The still base's T_ba and T_et
    (one base pose, the windows' weighted mean, its error added to T_ba's covariance): mean
    NEES of the 12 components within 4 sigma of 12 (sqrt(2 * 12 / 40) * 4 = 3.1); T_ba's
    position RMSE below the per-window model's on the same draws (its base orientation noise
    times the ~1 m lever in every window, not averaged).

    80 arm solves (~0.06 s each): a Monte Carlo is the only check of a sigma against its
    spread (marked slow)."""
    rng = np.random.default_rng(61)
    q, T_wb, T_wt, cov_t, cov_b = _setup(rng, calibrator)
    nees, still_err, window_err = [], [], []
    for _ in range(40):
        meas_t, meas_b = _perturbed(rng, T_wt, cov_t), _perturbed(rng, T_wb, cov_b)
        T_still, cov_still, still = still_poses(meas_b, cov_b)
        assert still is not None and not np.any(cov_still)
        cal = calibrator.solve(q, meas_t, T_wb=T_still, cov_T_wt=cov_t, cov_T_wb=cov_still)
        result = with_still_base_error(cal.result, still, cal.T_ba)
        e = np.r_[lie.pose_error(T_BA, cal.T_ba), lie.pose_error(T_ET, cal.T_et)]
        nees.append(float(e @ np.linalg.solve(result.covariance, e)))
        still_err.append(e[:3])
        per_window = calibrator.solve(q, meas_t, T_wb=meas_b, cov_T_wt=cov_t, cov_T_wb=cov_b)
        window_err.append(lie.pose_error(T_BA, per_window.T_ba)[:3])
    assert abs(np.mean(nees) - 12) < 3.1, np.mean(nees)
    assert np.sqrt(np.mean(np.square(still_err))) < np.sqrt(np.mean(np.square(window_err)))


def test_a_base_that_moved_keeps_its_own_poses(calibrator: ArmCalibrator) -> None:
    """A base rocked by 5 sigma of a window mean's rotation noise per window: warned (one
    line, the chi2 named), each window's own pose and covariance kept."""
    rng = np.random.default_rng(62)
    _, T_wb, _, _, cov_b = _setup(rng, calibrator)
    rock = np.sqrt(np.diag(PER_MESSAGE)[3:] / 60)
    moved = np.stack([T @ np.asarray(lie.se3_exp(np.r_[0, 0, 0, 5 * rock * rng.normal(size=3)]))
                      for T in _perturbed(rng, T_wb, cov_b)])
    with pytest.warns(FitQualityWarning, match=r"arm.toml: the base moved .* chi2 \d+"):
        T, cov, still = still_poses(moved, cov_b, where="arm.toml: ")
    assert still is None and T is moved and cov is cov_b
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        assert still_poses(_perturbed(rng, T_wb, cov_b), cov_b)[2] is not None


def test_a_still_base_with_a_known_part_of_T_ba_is_one_line(tmp_path: Path) -> None:
    """``base = "still"`` on the bundled arm, whose T_ba.z is a constraint: refused at load
    (kinds/arm.py ``_validate_still_base``), one line naming the file, line and key."""
    text = (PROBLEMS / "arm.toml").read_text().replace('"recordings/',
                                                       f'"{PROBLEMS}/recordings/')
    text = text.replace('"base.toml"', f'"{PROBLEMS / "base.toml"}"')
    assert "[options]" not in text
    path = tmp_path / "arm.toml"
    path.write_text(text + '\n[options]\nbase = "still"\n')
    with pytest.raises(CalibError) as err:
        load_problem(path)
    message = str(err.value)
    assert message.startswith(f"{path}:") and "options.base" in message, message
    assert "a constraint on T_ba" in message and "\n" not in message

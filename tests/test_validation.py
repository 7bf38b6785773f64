"""Held-out validation (casadi_calib.validation): folds, and the arm's held-out errors against
the noise model's prediction on simulated samples whose noise the model describes."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations import ArmCalibrator
from casadi_calib.robot import bundled_urdf, load_urdf
from casadi_calib.validation import K_FOLDS, LOO_MAX_SAMPLES, folds, validate_arm


def test_folds_leave_one_out_then_k_fold() -> None:
    method, groups = folds(LOO_MAX_SAMPLES)
    assert method == "leave-one-window-out" and len(groups) == LOO_MAX_SAMPLES
    method, groups = folds(LOO_MAX_SAMPLES + 7)
    assert method == f"{K_FOLDS}-fold" and len(groups) == K_FOLDS
    assert sorted(np.concatenate(groups).tolist()) == list(range(LOO_MAX_SAMPLES + 7))


def test_arm_held_out_error_matches_the_noise_model() -> None:
    """Samples with exactly the modelled noise: the held-out RMS is the predicted one within
    the spread of an RMS over 60 samples (seeded; a 3-sigma band of the chi distribution)."""
    rng = np.random.default_rng(3)
    model = load_urdf(bundled_urdf("ur10"))
    sp, sr = 5e-4, 1e-3
    T_ba = np.asarray(lie.se3_exp(np.array([0.3, -0.05, 0.55, 0.01, -0.02, 1.5])))
    T_et = np.asarray(lie.se3_exp(np.array([0.0, 0.02, 0.18, 0.01, 0.0, 0.02])))
    calibrator = ArmCalibrator(model, arm_base="base_link", ee="ee", sigma_position=sp,
                               sigma_rotation=sr)
    n = 60
    q = rng.uniform(-2.0, 2.0, (n, model.nv))
    T_ae = calibrator.fk_poses(q)
    noise = rng.normal(size=(n, 6)) * np.array([sp] * 3 + [sr] * 3)
    T_wt = np.array([T_ba @ A @ T_et @ np.asarray(lie.se3_exp(e))
                     for A, e in zip(T_ae, noise, strict=True)])
    cal = calibrator.solve(q, T_wt)
    v = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr))
    assert v["method"] == f"{K_FOLDS}-fold" and v["skipped_folds"] == 0
    band = 3.0 / np.sqrt(2 * 3 * n)
    for name in ("position", "rotation"):
        assert abs(v[f"{name}_ratio"] - 1.0) < band + 0.05, (name, v[f"{name}_ratio"])
    assert not v["warnings"]


def test_folds_start_where_the_full_solve_starts() -> None:
    """Issue 27: the folds ignored ``[options] start = "nominal"`` and re-ran the closed-form
    start, which refuses samples turning less than 10 mrad about a direction: every fold
    failed and the validation said "method": "none", without a warning. Here the wrist turns
    about one axis and a few mrad about another; the noise (10 um, 10 urad) is small enough
    that the fit is determined from a nominal start 1 cm / 10 mrad off. Started from the
    nominal, every fold solves and the held-out RMS is the predicted one (a 3-sigma band of
    the chi distribution over 40 samples)."""
    from casadi_calib.calibrations.hand_eye import START_ROTATION_RMS, weakest_rotation_axis
    from casadi_calib.engine import SE3Block
    from casadi_calib.errors import DataError

    rng = np.random.default_rng(4)
    model = load_urdf(bundled_urdf("ur10"))
    sp = sr = 1e-5
    T_ba = np.asarray(lie.se3_exp(np.array([0.3, -0.05, 0.55, 0.01, -0.02, 1.5])))
    T_et = np.asarray(lie.se3_exp(np.array([0.0, 0.02, 0.18, 0.01, 0.0, 0.02])))
    off = np.asarray(lie.se3_exp(np.array([0.01, -0.01, 0.01, 0.01, -0.01, 0.01])))
    calibrator = ArmCalibrator(model, arm_base="base_link", ee="ee", sigma_position=sp,
                               sigma_rotation=sr, T_ba=SE3Block("T_ba", T_ba @ off),
                               T_et=SE3Block("T_et", T_et @ off), weak=None)
    n = 40
    q = np.zeros((n, model.nv))
    q[:, 0] = 0.3
    q[:, 1] = rng.uniform(-1.5, -0.5, n)
    q[:, 2] = rng.uniform(0.5, 1.5, n)
    q[:, 3] = -1.0 - q[:, 1] - q[:, 2] + rng.uniform(-1.0, 1.0, n)
    q[:, 4] = 0.7
    q[:, 5] = rng.uniform(-0.01, 0.01, n)
    T_ae = calibrator.fk_poses(q)
    _, rms = weakest_rotation_axis(T_ae[:, :3, :3])
    assert rms < START_ROTATION_RMS
    noise = rng.normal(size=(n, 6)) * np.array([sp] * 3 + [sr] * 3)
    T_wt = np.array([T_ba @ A @ T_et @ np.asarray(lie.se3_exp(e))
                     for A, e in zip(T_ae, noise, strict=True)])
    with pytest.raises(DataError, match="closed-form start"):
        calibrator.solve(q, T_wt)
    cal = calibrator.solve(q, T_wt, initial="nominal")
    assert np.all(np.abs(lie.pose_error(cal.T_ba, T_ba)) < 5 * np.asarray(cal.result["T_ba"].std))
    v = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr), initial="nominal")
    assert v["method"] == f"{K_FOLDS}-fold" and v["skipped_folds"] == 0, v.get("reason")
    band = 3.0 / np.sqrt(2 * 3 * n)
    for name in ("position", "rotation"):
        assert abs(v[f"{name}_ratio"] - 1.0) < band + 0.05, (name, v[f"{name}_ratio"])
    # started from the closed form the folds fail: said in a warning, not silently
    failed = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr))
    assert failed["method"] == "none" and failed["skipped_folds"] == K_FOLDS
    (warning,) = failed["warnings"]
    assert warning.startswith(f"no held-out validation: none of the {K_FOLDS} folds")
    assert "closed-form start" in warning

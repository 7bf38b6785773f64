"""Held-out validation (casadi_calib.validation): folds, and the arm's held-out errors against
the noise model's prediction on simulated samples whose noise the model describes."""

from __future__ import annotations

import numpy as np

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

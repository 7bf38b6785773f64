"""Held-out validation (calibrations/validation.py): folds, and the arm's held-out errors against
the noise model's prediction on simulated samples whose noise the model describes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.calibrations import ArmCalibrator
from casadi_calib.calibrations.validation import (
    ARM_COMPONENTS,
    K_FOLDS,
    LOO_MAX_SAMPLES,
    WARN_RATIO,
    arm_errors,
    arm_groups,
    cross_validate,
    folds,
    leverage_covariance,
    noise_variances,
    summary,
    validate_arm,
    validate_samples,
    warn_ratio,
)
from casadi_calib.errors import CalibError
from casadi_calib.robot.model import bundled_urdf, load_urdf

DEG = 180.0 / np.pi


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
    v = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr)).to_json()
    assert v["method"] == f"{K_FOLDS}-fold" and v["skipped_folds"] == 0
    band = 3.0 / np.sqrt(2 * 3 * n)
    for name in ("position", "rotation"):
        assert abs(v[f"{name}_ratio"] - 1.0) < band + 0.05, (name, v[f"{name}_ratio"])
    assert not v["warnings"]


def _mean_fit(x: np.ndarray, sigma: float, n_params: int = 1) -> dict:
    """The mean of scalar samples, cross-validated: the held-out error of sample i is
    ``x_i - mean(x_held_in)``."""
    return validate_samples(
        len(x), lambda held_in: float(np.mean(x[held_in])),
        lambda fitted, out: (x[out] - fitted)[:, None],
        lambda out: np.full((len(out), 1), sigma**2), n_params, ("v",), "value", 1.0, "m").to_json()


def test_held_out_errors_are_predicted_by_the_fit_of_the_other_samples() -> None:
    """Each held-out error is the sample minus the mean of the OTHER samples (numpy, by hand:
    leave-one-out at n = 12, and the folds ``i mod 10`` at n = 43); a held-out sample left in
    its training fold would give ``x_i - mean(all)``, 1 / (n - 1) of it smaller."""
    rng = np.random.default_rng(11)
    for n in (12, 43):
        x = rng.normal(2.0, 0.3, n)
        v = _mean_fit(x, 0.3)
        got = np.array([s["error"]["v"] for s in v["per_sample"]])
        if n <= LOO_MAX_SAMPLES:
            expected = np.array([x[i] - np.mean(np.delete(x, i)) for i in range(n)])
        else:
            fold = np.arange(n) % K_FOLDS
            expected = np.array([x[i] - np.mean(x[fold != fold[i]]) for i in range(n)])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
        assert v["value_rms_m"] == pytest.approx(np.sqrt(np.mean(expected**2)), rel=1e-12)


def test_held_out_prediction_includes_the_estimate_leverage() -> None:
    """The held-out error of a mean of ``n_in`` samples has variance
    ``sigma^2 (1 + 1 / n_in)`` (the sample's own noise plus the mean's, independent): the
    predicted RMS is that, exactly, for leave-one-out (n_in = 11) and 10-fold (n_in = 36 or
    37 at n = 41); the leverage of a 3-parameter fit is ``1 + 3 / n_in``."""
    sigma = 0.3
    x = np.random.default_rng(5).normal(0.0, sigma, 41)
    v = _mean_fit(x[:12], sigma)
    assert v["value_predicted_rms_m"] == pytest.approx(sigma * np.sqrt(1 + 1 / 11), rel=1e-12)
    v = _mean_fit(x, sigma)
    n_in = np.array([41 - len(np.arange(i % K_FOLDS, 41, K_FOLDS)) for i in range(41)])
    expected = sigma * np.sqrt(np.mean(1 + 1 / n_in))
    assert v["value_predicted_rms_m"] == pytest.approx(expected, rel=1e-12)
    cov = leverage_covariance(np.full((2, 2), sigma**2), 3, 20)
    np.testing.assert_allclose(cov, np.broadcast_to(np.eye(2) * sigma**2 * (1 + 3 / 20),
                                                    (2, 2, 2)), rtol=1e-14)


def test_the_arm_prediction_carries_the_estimate_uncertainty() -> None:
    """``arm_errors``' covariance of a held-out pose is ``S + J P J^T`` with, by hand, for
    ``T_wt = T_wb T_ba exp(d_ba) T_ae(q) T_et exp(d_et)`` and the right perturbation ``u`` of the
    prediction: ``du/dd_et = I``, ``du/dd_ba = Ad((T_ae T_et)^-1)`` (Pinocchio's ``action``,
    ``[v; w]``), and the error ``log6(T_pred^-1 T_wt)`` with Pinocchio's FK. Few samples (8)
    make ``J P J^T`` comparable to ``S``: here it adds 34-52 % to the position variance and
    17-19 % to the rotation's (without it the predicted RMS is 14-19 % low)."""
    import pinocchio as pin

    rng = np.random.default_rng(8)
    model = load_urdf(bundled_urdf("ur10"))
    data = model.createData()
    sp, sr = 5e-4, 1e-3
    T_ba = np.asarray(lie.se3_exp(np.array([0.3, -0.05, 0.55, 0.01, -0.02, 1.5])))
    T_et = np.asarray(lie.se3_exp(np.array([0.0, 0.02, 0.18, 0.01, 0.0, 0.02])))
    calibrator = ArmCalibrator(model, arm_base="base_link", ee="ee", sigma_position=sp,
                               sigma_rotation=sr)

    def fk(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        a, e = model.getFrameId("base_link"), model.getFrameId("ee")
        return np.asarray((data.oMf[a].inverse() * data.oMf[e]).homogeneous)

    q = rng.uniform(-2.0, 2.0, (8, model.nv))
    noise = rng.normal(size=(8, 6)) * np.array([sp] * 3 + [sr] * 3)
    T_wt = np.array([T_ba @ fk(qi) @ T_et @ np.asarray(pin.exp6(e).homogeneous)
                     for qi, e in zip(q, noise, strict=True)])
    cal = calibrator.solve(q, T_wt)
    P = np.array(cal.result.covariance, dtype=float)
    labels = list(cal.result.labels)
    cols = {b: [labels.index(f"{b}.{c}") for c in ("x", "y", "z", "rx", "ry", "rz")]
            for b in ("T_ba", "T_et")}
    T_ba_hat = np.asarray(cal.result["T_ba"].value)
    T_et_hat = np.asarray(cal.result["T_et"].value)
    q_out = rng.uniform(-2.0, 2.0, (3, model.nv))
    T_out = np.array([T_ba @ fk(qi) @ T_et for qi in q_out])
    T_wb = np.broadcast_to(np.eye(4), (3, 4, 4))
    S = np.broadcast_to(np.array([sp**2] * 3 + [sr**2] * 3), (3, 6))
    e, cov = arm_errors(cal, calibrator, q_out, T_out, T_wb, np.array(S))
    expected_cov, expected_e = [], []
    for k, qi in enumerate(q_out):
        T_pred = T_ba_hat @ fk(qi) @ T_et_hat
        J = np.zeros((6, len(labels)))
        J[:, cols["T_ba"]] = pin.SE3(np.linalg.inv(fk(qi) @ T_et_hat)).action
        J[:, cols["T_et"]] = np.eye(6)
        expected = np.diag(S[k]) + J @ P @ J.T
        np.testing.assert_allclose(cov[k], expected, rtol=1e-8, atol=1e-20)
        log = pin.log6(pin.SE3(np.linalg.inv(T_pred) @ T_out[k])).vector
        np.testing.assert_allclose(e[k], log, rtol=1e-8, atol=1e-13)
        expected_cov.append(expected)
        expected_e.append(log)
    # the estimate's share is not negligible here: "S alone" is far outside the tolerance
    assert np.trace(cov[:, :3, :3], axis1=1, axis2=2).min() > 1.3 * 3 * sp**2
    assert np.trace(cov[:, 3:, 3:], axis1=1, axis2=2).min() > 1.15 * 3 * sr**2
    # the same poses as a separate recording, predicted by the full fit with the sigmas given;
    # the held-out rows' noise rescaled by the fit's chi2/dof (the engine's)
    doc = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr),
                       extra=(q_out, T_out, None)).to_json()
    sep = doc["separate_recording"]
    C, E = np.array(expected_cov), np.array(expected_e)
    for g, idx, scale in (("position_", slice(0, 3), 1e3), ("rotation_", slice(3, 6), DEG)):
        unit = "mm" if g == "position_" else "deg"
        assert sep[f"{g}rms_{unit}"] == pytest.approx(
            scale * np.sqrt(np.mean(np.sum(E[:, idx] ** 2, axis=1))), rel=1e-8)
        assert sep[f"{g}predicted_rms_{unit}"] == pytest.approx(
            scale * np.sqrt(np.mean(np.trace(C[:, idx, idx], axis1=1, axis2=2))), rel=1e-8)
        assert doc[f"{g}predicted_rms_{unit}_fitted_noise"] == pytest.approx(
            doc[f"{g}predicted_rms_{unit}"] * np.sqrt(cal.result.chi2 / cal.result.dof),
            rel=1e-12)
    assert [s["sample"] for s in sep["per_sample"]] == [0, 1, 2]


def test_summary_numbers_per_sample_and_warning() -> None:
    """``summary`` of hand-made errors (mm-sized positions, a skipped fold as NaN) against
    numpy: the RMS of each sample's norm x 1e3, the predicted RMS ``sqrt(mean tr S)`` x 1e3,
    their ratio, the noise rescaled by ``sqrt(chi2/dof)``, each sample's norm and components
    (None where skipped), and the warning when the ratio exceeds 2."""
    rng = np.random.default_rng(2)
    n = 7
    errors = rng.normal(size=(n, 6)) * np.array([1e-3] * 3 + [2e-3] * 3)
    errors[4] = np.nan  # its fold was skipped
    covs = np.array([np.diag(rng.uniform(0.5, 2.0, 6)) * 1e-7 for _ in range(n)])
    doc = summary("leave-one-window-out", errors, covs, 1, arm_groups(), ARM_COMPONENTS,
                  4.0).to_json()
    ok = np.arange(n) != 4
    pos = 1e3 * np.linalg.norm(errors[:, :3], axis=1)
    rms = np.sqrt(np.mean(pos[ok] ** 2))
    predicted = 1e3 * np.sqrt(np.mean(np.trace(covs[:, :3, :3], axis1=1, axis2=2)))
    assert doc["method"] == "leave-one-window-out" and doc["samples"] == n
    assert doc["skipped_folds"] == 1
    assert doc["position_rms_mm"] == pytest.approx(rms, rel=1e-12)
    assert doc["position_predicted_rms_mm"] == pytest.approx(predicted, rel=1e-12)
    assert doc["position_ratio"] == pytest.approx(rms / predicted, rel=1e-12)
    assert doc["position_predicted_rms_mm_fitted_noise"] == pytest.approx(2 * predicted, rel=1e-12)
    deg = np.degrees(np.linalg.norm(errors[:, 3:], axis=1))
    assert doc["rotation_rms_deg"] == pytest.approx(np.sqrt(np.mean(deg[ok] ** 2)), rel=1e-12)
    assert doc["units"] == {"x": "mm", "y": "mm", "z": "mm", "rx": "deg", "ry": "deg",
                            "rz": "deg"}
    for i, s in enumerate(doc["per_sample"]):
        assert s["sample"] == i
        if i == 4:
            assert s["position_mm"] is None and s["rotation_deg"] is None
            assert all(v is None for v in s["error"].values())
            continue
        assert s["position_mm"] == pytest.approx(pos[i], rel=1e-12)
        assert s["error"]["y"] == pytest.approx(1e3 * errors[i, 1], rel=1e-12)
        assert s["error"]["rz"] == pytest.approx(np.degrees(errors[i, 5]), rel=1e-12)
    # position 1.13 mm against 0.60 mm predicted (ratio 1.87), rotation 0.193 deg against
    # 0.036 deg (5.4): one ratio warning, the rotation's, with both numbers (and the skipped
    # fold's own warning)
    assert doc["position_ratio"] < WARN_RATIO < doc["rotation_ratio"]
    skipped, warning = doc["warnings"]
    assert skipped.startswith("held-out validation: 1 folds")
    assert warning.startswith(f"held-out rotation error {doc['rotation_rms_deg']:.3g} deg RMS "
                              f"is {doc['rotation_ratio']:.1f} times")
    quiet = summary("x", errors, covs * 1e6, 0, arm_groups(), ARM_COMPONENTS).to_json()
    assert not quiet["warnings"] and "position_predicted_rms_mm_fitted_noise" not in quiet


def test_summary_without_a_solved_fold_or_without_noise() -> None:
    """No fold solved: the method is "none" with the reason; zero predicted variance: no
    ratio (rather than a division by zero) and no warning."""
    method, errors, covs, skipped = cross_validate(
        5, lambda held_in: (_ for _ in ()).throw(CalibError("too few")), lambda f, o: (o, o))
    assert skipped == 5 and errors.shape == (5, 0)
    doc = summary(method, errors, covs, skipped, arm_groups(), ARM_COMPONENTS).to_json()
    assert doc["method"] == "none" and doc["reason"] == "no fold of held-in samples could be solved"
    e = np.full((3, 6), 1e-3)
    doc = summary("x", e, np.zeros((3, 6, 6)), 0, arm_groups(), ARM_COMPONENTS).to_json()
    assert doc["position_ratio"] is None and doc["position_predicted_rms_mm"] == 0.0
    assert not doc["warnings"]


def test_validate_samples_rescales_by_the_fit_variance_factor() -> None:
    """The mean's held-out prediction with the noise rescaled by chi2/dof = 2.25: 1.5 times."""
    sigma = 0.3
    x = np.random.default_rng(5).normal(0.0, sigma, 12)
    v = validate_samples(
        12, lambda held_in: float(np.mean(x[held_in])),
        lambda fitted, out: (x[out] - fitted)[:, None],
        lambda out: np.full((len(out), 1), sigma**2), 1, ("v",), "value", 1.0, "m", 2.25).to_json()
    assert v["value_predicted_rms_m_fitted_noise"] == pytest.approx(
        1.5 * sigma * np.sqrt(1 + 1 / 11), rel=1e-12)


def test_noise_variances_are_raw_over_whitened_squared() -> None:
    """Each sample's variance as the solve whitened it, ``(raw / whitened)^2``: 1e-3 m
    whitened to 2 is a sigma of 0.5 mm; a residual of exactly 0 (0 / 0) takes the fallback."""
    from types import SimpleNamespace

    r = SimpleNamespace(raw_after=np.array([[1e-3, 0.0], [-3e-3, 2e-3]]),
                        whitened_after=np.array([[2.0, 0.0], [-1.0, 4.0]]))
    result = SimpleNamespace(residuals={"tool": r})
    var = noise_variances(result, "tool", np.array([7e-6, 8e-6]))
    np.testing.assert_allclose(var, [[0.25e-6, 8e-6], [9e-6, 0.25e-6]], rtol=1e-12)


def test_the_held_out_prediction_carries_the_base_noise() -> None:
    """Base poses measured with 2 mrad of rotation noise (2 mm and more at the tool, over a
    lever of 1 m and more) and a tool with 0.1 mm: each held-out pose's predicted variance is at
    least the chain's, ``S_t + Ad(A^-1) S_b Ad(A^-1)^T`` (``A = T_wb^-1 T_wt``, Pinocchio's
    adjoint), so the predicted RMS is at least that mean's root; the estimate's own share
    (``J P J^T``, about 12 / 36 of it in 10 folds of 40) comes on top. Without the base's noise
    the prediction is 0.61 mm against a bound of 3.47 mm."""
    import pinocchio as pin

    rng = np.random.default_rng(14)
    model = load_urdf(bundled_urdf("ur10"))
    calibrator = ArmCalibrator(model, arm_base="base_link", ee="ee")
    n = 40
    T_ba = np.asarray(lie.se3_exp(np.array([0.3, -0.05, 0.55, 0.01, -0.02, 1.5])))
    T_et = np.asarray(lie.se3_exp(np.array([0.0, 0.02, 0.18, 0.01, 0.0, 0.02])))
    q = rng.uniform(-2.0, 2.0, (n, model.nv))
    yaw = rng.uniform(-np.pi, np.pi, n)
    T_wb = np.array([np.asarray(pin.exp6(np.array([x, y, 0.0, 0.0, 0.0, a])).homogeneous)
                     for x, y, a in zip(rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), yaw,
                                        strict=True)])
    S_t = np.diag([1e-4**2] * 3 + [1e-4**2] * 3)
    S_b = np.diag([1e-4**2] * 3 + [2e-3**2] * 3)
    T_wt = T_wb @ T_ba @ calibrator.fk_poses(q) @ T_et
    d_t = rng.multivariate_normal(np.zeros(6), S_t, n)
    d_b = rng.multivariate_normal(np.zeros(6), S_b, n)
    T_wt = np.array([T @ np.asarray(pin.exp6(d).homogeneous) for T, d in zip(T_wt, d_t,
                                                                              strict=True)])
    T_wb = np.array([T @ np.asarray(pin.exp6(d).homogeneous) for T, d in zip(T_wb, d_b,
                                                                              strict=True)])
    cov_t, cov_b = np.broadcast_to(S_t, (n, 6, 6)), np.broadcast_to(S_b, (n, 6, 6))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = calibrator.solve(q, T_wt, T_wb=T_wb, cov_T_wt=cov_t, cov_T_wb=cov_b)
    doc = validate_arm(calibrator, q, T_wt, T_wb, cal, (1e-4, 1e-4), cov_T_wt=cov_t,
                       cov_T_wb=cov_b).to_json()
    chain = []
    for B, T in zip(T_wb, T_wt, strict=True):
        Ad = pin.SE3(np.linalg.inv(np.linalg.inv(B) @ T)).action
        chain.append(S_t + Ad @ S_b @ Ad.T)
    bound = 1e3 * np.sqrt(np.mean(np.trace(np.array(chain)[:, :3, :3], axis1=1, axis2=2)))
    assert doc["method"] == f"{K_FOLDS}-fold" and doc["skipped_folds"] == 0
    assert bound < doc["position_predicted_rms_mm"] < 1.5 * bound, (doc, bound)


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
    v = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr), initial="nominal").to_json()
    assert v["method"] == f"{K_FOLDS}-fold" and v["skipped_folds"] == 0, v.get("reason")
    band = 3.0 / np.sqrt(2 * 3 * n)
    for name in ("position", "rotation"):
        assert abs(v[f"{name}_ratio"] - 1.0) < band + 0.05, (name, v[f"{name}_ratio"])
    # started from the closed form the folds fail: said in a warning, not silently
    failed = validate_arm(calibrator, q, T_wt, None, cal, (sp, sr)).to_json()
    assert failed["method"] == "none" and failed["skipped_folds"] == K_FOLDS
    (warning,) = failed["warnings"]
    assert warning.startswith(f"no held-out validation: none of the {K_FOLDS} folds")
    assert "closed-form start" in warning


def test_few_held_out_samples_warn_only_beyond_their_chance_range() -> None:
    """The base_yaw bundled case: two drives, each held out once, each off by the same 2.04
    predicted sigmas. For k held-out numbers ``ratio^2 ~ chi2(k) / k``; the warning needs
    the ratio above ``max(2, sqrt(chi2_0.999(k) / k))`` (scipy.stats): 2.63 for k = 2, so 2.04
    is chance (P = 1.5 %) and 2.7 warns; with 30 samples of 3 components the 2.0 floor holds."""
    assert warn_ratio(2) == pytest.approx(np.sqrt(stats.chi2.ppf(0.999, 2) / 2), rel=1e-9)
    assert warn_ratio(1) == pytest.approx(3.2905, abs=1e-4)
    assert warn_ratio(90) == WARN_RATIO == 2.0
    groups = {"direction": ([0], 1.0, "deg")}
    covs = np.full((2, 1, 1), 1.0)
    for ratio, warns in ((2.04, False), (2.7, True)):
        errors = np.array([[ratio], [-ratio]])
        doc = summary("leave-one-drive-out", errors, covs, 0, groups, ("theta",)).to_json()
        assert doc["direction_ratio"] == pytest.approx(ratio, rel=1e-12)
        assert bool(doc["warnings"]) is warns, doc["warnings"]
    # many samples: 2.1 predicted sigmas warns (the floor), 1.9 does not
    rng = np.random.default_rng(0)
    z = rng.normal(size=(30, 1))
    z /= np.sqrt(np.mean(z**2))
    for ratio, warns in ((2.1, True), (1.9, False)):
        doc = summary("x", ratio * z, np.ones((30, 1, 1)), 0, groups, ("theta",)).to_json()
        assert bool(doc["warnings"]) is warns

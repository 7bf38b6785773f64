"""Force-sensor calibration: synthetic truth, Monte Carlo, degenerate data, the real recordings."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.force import (
    ForceMagnitudeWarning,
    calibrate_force_orientation,
    calibrate_force_tilt,
)
from casadi_calib.errors import (
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
    PlausibilityWarning,
)

SIGMA_F = 0.1  # N, per component
MASS = 2.225
G = np.array([0.0, 0.0, -9.81])
SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
FORCE_DATA = SHARED / "data" / "force_push"


def tilt_samples(rng: np.random.Generator, dC: np.ndarray, C_nom: np.ndarray, n: int) -> np.ndarray:
    """f_f,i with dC C_nom f = m g, plus noise."""
    f_true = (dC @ C_nom).T @ (MASS * G)
    return f_true + SIGMA_F * rng.normal(size=(n, 3))


def test_tilt_recovers_truth_within_four_sigma_and_matches_monte_carlo() -> None:
    rng = np.random.default_rng(40)
    C_nom = lie.so3_exp(np.array([1.2, -0.4, 2.0]))
    w_true = np.array([0.08, -0.12, 0.0])
    dC = lie.so3_exp(w_true)
    errors, stds = [], []
    for _ in range(100):
        cal = calibrate_force_tilt(tilt_samples(rng, dC, C_nom, 30), C_nom, MASS, sigma=SIGMA_F)
        assert abs(lie.so3_log(cal.delta_C)[2]) < 1e-12  # a rotation about a horizontal axis
        errors.append(lie.so3_log(cal.delta_C @ dC.T)[:2])
        stds.append(cal.result["dC"].std)
    errors_a, stds_a = np.array(errors), np.array(stds)
    assert np.all(np.abs(errors_a[0]) < 4 * stds_a[0])
    # Near the truth the restricted error is rx, ry up to second order in the tilt.
    spread = np.std(errors_a, axis=0, ddof=1)
    # 100 draws estimate a standard deviation to 1/sqrt(200) = 7 % (1 sigma): allow ~3 sigma.
    np.testing.assert_allclose(spread, stds_a.mean(axis=0), rtol=0.2)
    # Expected per-axis sigma of a mean of 30 samples of 0.1 N seen at lever m|g|.
    np.testing.assert_allclose(
        stds_a.mean(axis=0), SIGMA_F / (MASS * 9.81) / np.sqrt(30), rtol=0.05
    )
    tilt_true = np.linalg.norm(w_true)
    assert abs(cal.tilt - tilt_true) < 4 * cal.tilt_std
    assert abs(cal.magnitude_mismatch) < 0.01
    np.testing.assert_allclose(cal.C_bf, cal.delta_C @ C_nom)
    np.testing.assert_allclose(lie.quat_xyzw_to_rotation(cal.C_bf_quat_xyzw), cal.C_bf, atol=1e-12)


def orientations(rng: np.random.Generator, k: int) -> np.ndarray:
    return np.stack([lie.so3_exp(rng.uniform(-2, 2, size=3)) for _ in range(k)])


def test_multi_orientation_recovers_yaw_bias_and_scale() -> None:
    rng = np.random.default_rng(41)
    dC = lie.so3_exp(np.array([0.05, -0.03, 0.4]))
    bias = np.array([0.3, -0.2, 0.5])
    scale = 0.94
    z = []
    runs = 150
    for _ in range(runs):
        C_nom = np.repeat(orientations(rng, 8), 5, axis=0)
        f_true = np.einsum("nij,j->ni", (C_nom @ dC).transpose(0, 2, 1), scale * MASS * G)
        f = f_true + bias + SIGMA_F * rng.normal(size=f_true.shape)
        cal = calibrate_force_orientation(f, C_nom, MASS, sigma=SIGMA_F, bias=True, scale=True)
        res = cal.result
        err = np.r_[
            lie.so3_log(dC.T @ cal.delta_C),
            res["bias"].value - bias,
            res["scale"].value - scale,
        ]
        z.append(err / np.r_[res["dC"].std, res["bias"].std, res["scale"].std])
    assert np.all(np.abs(z[0]) < 4)
    assert res.identifiability.determined and cal.yaw_determined
    np.testing.assert_allclose(cal.C_bf, C_nom[0] @ cal.delta_C)
    # Errors in units of their own reported sigma have unit spread; 150 draws estimate it to
    # 1/sqrt(300) = 5.8 % (1 sigma); 7 components: allow 3.5 sigma.
    np.testing.assert_allclose(np.std(z, axis=0, ddof=1), 1.0, rtol=0.2)
    assert np.all(np.abs(np.mean(z, axis=0)) < 4 / np.sqrt(runs))


def test_single_orientation_cannot_give_yaw() -> None:
    rng = np.random.default_rng(42)
    C_nom = lie.so3_exp(np.array([0.3, 0.2, -1.0]))
    f = tilt_samples(rng, lie.so3_exp(np.array([0.05, 0.02, 0.0])), C_nom, 50)
    with pytest.warns(IdentifiabilityWarning, match="about gravity"):
        cal = calibrate_force_orientation(f, C_nom, MASS, sigma=SIGMA_F)
    assert not cal.yaw_determined
    # Different orientations determine it: no warning.
    C_two = np.concatenate([np.repeat(C_nom[None], 25, 0), np.repeat(orientations(rng, 1), 25, 0)])
    f_two = np.einsum("nij,j->ni", C_two.transpose(0, 2, 1), MASS * G)
    f_two += SIGMA_F * rng.normal(size=f_two.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        assert calibrate_force_orientation(f_two, C_two, MASS, sigma=SIGMA_F).yaw_determined
    with pytest.raises(IdentifiabilityError, match="one orientation"):
        calibrate_force_orientation(f, C_nom, MASS, sigma=SIGMA_F, strict=True)


def test_magnitude_warning_and_bad_input() -> None:
    rng = np.random.default_rng(43)
    C_nom = np.eye(3)
    f = 1.08 * tilt_samples(rng, np.eye(3), C_nom, 20)
    with pytest.warns(ForceMagnitudeWarning, match=r"\+8\.\d %"):
        cal = calibrate_force_tilt(f, C_nom, MASS, sigma=SIGMA_F)
    assert abs(cal.magnitude_mismatch - 0.08) < 0.01
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        calibrate_force_tilt(f[:, :2], C_nom, MASS)
    with pytest.raises(InputError, match="mass"):
        calibrate_force_tilt(f, C_nom, -1.0)
    with pytest.raises(InputError, match="C_bf_nominal"):
        calibrate_force_tilt(f, np.eye(3)[None].repeat(3, axis=0), MASS)
    with pytest.raises(InputError, match="rotation"):
        calibrate_force_tilt(f, 2 * np.eye(3), MASS)
    with pytest.raises(InputError, match="sigma"):
        calibrate_force_tilt(f, C_nom, MASS, sigma=0.0)


def _recording(name: str) -> tuple[np.ndarray, np.ndarray]:
    path = FORCE_DATA / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"real force recordings not found at {path} (../shared/data/force_push)")
    data = np.load(path)
    return data["f_fs"], data["C_bfs"]


FIVE_POUND = 2.225  # kg (5 lb); the README's masses
DUCT_TAPE = 0.481


# Each recording's tilt pinned to its closed form: tests/calibrations/test_force_sigma.py.


def test_real_data_matches_authors_reference_tilt() -> None:
    f, C = _recording("force_data_5lb_2023-10-30_14-58-21")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ForceMagnitudeWarning)
        cal = calibrate_force_tilt(f, C, FIVE_POUND)
    for q in ((-0.09448, 0.05582, 0.01503, 0.99385), (-0.09357, 0.05581, 0.01490, 0.99394)):
        q_unit = np.asarray(q) / np.linalg.norm(q)
        tilt_ref = np.arccos(1 - 2 * (q_unit[0] ** 2 + q_unit[1] ** 2))
        assert abs(np.degrees(cal.tilt - tilt_ref)) < 0.5


def test_real_duct_tape_raises_magnitude_warning() -> None:
    f, C = _recording("force_data_2023-10-30_12-58-09")
    with pytest.warns(ForceMagnitudeWarning, match="differs from m|g|"):
        cal = calibrate_force_tilt(f, C, DUCT_TAPE)
    assert cal.magnitude_mismatch > 0.05


def test_sensor_rpy_forgotten_is_implausible() -> None:
    """The sensor mounted upside down (roll 172 deg) and sensor_rpy left out of the nominal:
    the fit finds the flip, which is no mounting tolerance."""
    rng = np.random.default_rng(48)
    mounted = lie.rpy_to_rotation(np.array([np.radians(172.0), 0.02, 0.0]))
    f = tilt_samples(rng, mounted, np.eye(3), 30)
    with pytest.warns(PlausibilityWarning, match="is sensor_rpy right"):
        cal = calibrate_force_tilt(f, np.eye(3), MASS, sigma=SIGMA_F)
    assert cal.tilt > np.radians(150)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fine = calibrate_force_tilt(f, mounted, MASS, sigma=SIGMA_F)
    assert fine.tilt < 4 * fine.tilt_std and fine.result.status == "ok"
    C = orientations(rng, 6)
    forces = np.stack([(Ci @ mounted).T @ (MASS * G) for Ci in C])
    forces += SIGMA_F * rng.normal(size=(6, 3))
    with pytest.warns(PlausibilityWarning, match="correction .* is sensor_rpy right"):
        calibrate_force_orientation(forces, C, MASS, sigma=SIGMA_F)


def test_per_sample_force_covariances_weight_the_fit_and_match_monte_carlo() -> None:
    """Each window's mean force carries its own covariance (the package estimates it from the
    window's messages): an isotropic sigma^2 I gives the sigma path's numbers exactly, and with
    unequal, anisotropic covariances the reported sigma matches the Monte Carlo spread (200
    draws estimate a std to 1/sqrt(400) = 5 %: 3.5 sigma is 18 %)."""
    rng = np.random.default_rng(41)
    C_nom = lie.so3_exp(np.array([0.3, -0.2, 1.0]))
    dC = lie.so3_exp(np.array([0.05, 0.03, 0.0]))
    f = tilt_samples(rng, dC, C_nom, 12)
    a = calibrate_force_tilt(f, C_nom, MASS, sigma=SIGMA_F)
    b = calibrate_force_tilt(f, C_nom, MASS, covariance=SIGMA_F**2 * np.eye(3))
    np.testing.assert_allclose(b.delta_C, a.delta_C, atol=1e-12)
    np.testing.assert_allclose(b.result["dC"].covariance, a.result["dC"].covariance, rtol=1e-9)
    n = 12
    scales = np.linspace(0.3, 3.0, n)  # windows of very different lengths
    A = rng.normal(size=(3, 3))
    shape = A @ A.T / 3 + 0.2 * np.eye(3)
    cov = SIGMA_F**2 * scales[:, None, None] * shape
    L = np.linalg.cholesky(cov)
    f_true = (dC @ C_nom).T @ (MASS * G)
    errors, stds = [], []
    for _ in range(200):
        noisy = f_true + np.einsum("nij,nj->ni", L, rng.normal(size=(n, 3)))
        cal = calibrate_force_tilt(noisy, C_nom, MASS, covariance=cov, gate="off")
        errors.append(lie.so3_log(cal.delta_C @ dC.T)[:2])
        stds.append(cal.result["dC"].std)
    spread = np.std(np.array(errors), axis=0, ddof=1)
    np.testing.assert_allclose(spread, np.mean(stds, axis=0), rtol=0.18)
    with pytest.raises(InputError, match="covariance must be"):
        calibrate_force_tilt(f, C_nom, MASS, covariance=np.eye(2))

"""Zero pose, base centre of rotation and base yaw on simulated Vicon poses with known truth."""

from __future__ import annotations

import warnings
from typing import Literal

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.base import base_zero_pose
from casadi_calib.calibrations.base_centre import calibrate_base_centre
from casadi_calib.calibrations.base_yaw import calibrate_base_yaw
from casadi_calib.calibrations.planar import wrap, yaw_span
from casadi_calib.calibrations.zero_pose import (
    adjoint,
    apply_zero_pose,
    recorded_to_raw,
    rezeroed_covariance,
    zero_pose,
)
from casadi_calib.errors import DataError, IdentifiabilityError, IdentifiabilityWarning, InputError
from tests.stats import variance_ratio_band

SP, SR = 5e-4, 1e-3  # mocap noise per sample: m, rad
THETA_VB = 0.07
R_V_BV = np.array([0.12, -0.07, 0.3])


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    return lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, yaw])), np.array([x, y, 0.0]))


def T_vb(theta: float = THETA_VB, r: np.ndarray = R_V_BV) -> np.ndarray:
    return lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, theta])), r)


def measure(rng: np.random.Generator, T: np.ndarray) -> np.ndarray:
    """Vicon measurement: position noise SP, orientation noise SR per axis."""
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ lie.so3_exp(SR * rng.normal(size=3))
    out[:3, 3] = T[:3, 3] + SP * rng.normal(size=3)
    return out


def rotations(rng: np.random.Generator, yaws: np.ndarray, T_bv: np.ndarray) -> np.ndarray:
    return np.stack([measure(rng, planar(1.0, 2.0, y) @ T_bv) for y in yaws])


def drives(
    rng: np.random.Generator, T_bv: np.ndarray, headings: list[float], world: bool = False
) -> list[np.ndarray]:
    """Straight 1 m drives, 20 poses each; body frame: along the base's x axis; world frame:
    the controller commands world x through the Vicon yaw, so the base moves along theta_vb."""
    theta = lie.rotation_to_rpy(lie.se3_inverse(T_bv)[:3, :3])[2]
    out = []
    for psi in headings:
        x0 = rng.uniform(-2, 2, 2)
        direction = theta if world else psi
        u = np.array([np.cos(direction), np.sin(direction)])
        out.append(
            np.stack(
                [
                    measure(rng, planar(x0[0] + s * u[0], x0[1] + s * u[1], psi) @ T_bv)
                    for s in np.linspace(0, 1, 20)
                ]
            )
        )
    return out


def test_zero_pose_composes_with_the_active_one() -> None:
    rng = np.random.default_rng(50)
    T_vr = lie.se3_exp(rng.normal(size=6) * 0.3)
    T_wr = lie.se3_exp(rng.normal(size=6))
    T_raw = T_wr @ lie.se3_inverse(T_vr)
    Z = zero_pose(T_vr)
    np.testing.assert_allclose(T_raw @ lie.se3_inverse(Z.T), T_wr, atol=1e-12)
    # Recorded under Z0: the recorded model frame is v' with T_wv' = T_raw Z0^-1.
    Z0 = lie.se3_exp(rng.normal(size=6) * 0.2)
    T_rec = T_raw @ lie.se3_inverse(Z0)
    T_vpr = lie.se3_inverse(T_rec) @ T_wr
    Z_new = zero_pose(T_vpr, active_zero_pose=Z0)
    np.testing.assert_allclose(T_raw @ lie.se3_inverse(Z_new.T), T_wr, atol=1e-12)
    np.testing.assert_allclose(recorded_to_raw(T_rec, Z0), T_raw, atol=1e-12)
    np.testing.assert_allclose(
        lie.quat_xyzw_to_rotation(Z_new.orientation_xyzw), Z_new.T[:3, :3], atol=1e-12
    )
    # Covariance: Monte Carlo of T_vr exp(xi) through the same formula.
    Sigma = np.diag([1e-6, 4e-6, 9e-6, 1e-6, 2e-6, 3e-6])
    Z_cov = zero_pose(T_vpr, Sigma, active_zero_pose=Z0)
    xs = rng.multivariate_normal(np.zeros(6), Sigma, size=4000)
    errs = np.stack(
        [
            lie.pose_error(Z_cov.T, zero_pose(T_vpr @ lie.se3_exp(x), active_zero_pose=Z0).T)
            for x in xs
        ]
    )
    # 4000 draws: a variance to 2.2 % (1 sigma); covariances compared on the scale of the diagonal.
    np.testing.assert_allclose(np.cov(errs.T), Z_cov.covariance, atol=0.1 * Sigma.max())
    np.testing.assert_allclose(adjoint(Z0) @ adjoint(lie.se3_inverse(Z0)), np.eye(6), atol=1e-12)
    with pytest.raises(InputError, match="T_vr"):
        zero_pose(np.eye(3))
    with pytest.raises(InputError, match="covariance"):
        zero_pose(T_vr, np.eye(5))


def test_centre_within_four_sigma_and_matches_monte_carlo() -> None:
    rng = np.random.default_rng(51)
    T_bv = lie.se3_inverse(T_vb())
    yaws = np.linspace(-1.5, 1.5, 8)
    errors, stds = [], []
    for _ in range(150):
        c = calibrate_base_centre(rotations(rng, yaws, T_bv), height=R_V_BV[2])
        errors.append(c.r_v_bv[:2] - R_V_BV[:2])
        stds.append(np.sqrt(np.diag(c.covariance))[:2])
    e, s = np.array(errors), np.array(stds)
    assert np.all(np.abs(e[0]) < 4 * s[0])
    assert c.covariance[2, 2] == 0 and c.r_v_bv[2] == R_V_BV[2]
    # 150 draws estimate a standard deviation to 6 % (1 sigma).
    np.testing.assert_allclose(np.std(e, axis=0, ddof=1), s.mean(axis=0), rtol=0.18)
    assert c.determined and c.yaw_span == pytest.approx(3.0, abs=0.01)
    np.testing.assert_allclose(c.r_w_bw, [1.0, 2.0], atol=4 * SP)
    # The note's eq. (2) on the same data is close too (it privileges sample 0).
    assert np.all(np.abs(c.r_v_bv_note[:2] - R_V_BV[:2]) < 8 * s[0])


def test_centre_full_3d_names_the_height_and_small_span_warns() -> None:
    rng = np.random.default_rng(52)
    T_bv = lie.se3_inverse(T_vb())
    with pytest.warns(IdentifiabilityWarning, match=r"r_v_bv\.z"):
        full = calibrate_base_centre(rotations(rng, np.linspace(0, 3, 6), T_bv), planar=False)
    assert not full.determined
    assert np.all(np.abs(full.r_v_bv[:2] - R_V_BV[:2]) < 4 * np.sqrt(np.diag(full.covariance))[:2])
    # Tilting the model as well (rotations about two axes) determines all three.
    tilted = np.stack(
        [
            measure(rng, planar(1.0, 2.0, y) @ lie.transform(lie.so3_exp([t, 0, 0]), np.zeros(3)))
            @ T_bv
            for y, t in zip(np.linspace(0, 3, 8), np.linspace(-0.5, 0.5, 8), strict=True)
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        full = calibrate_base_centre(tilted, planar=False)
    assert np.all(np.abs(full.r_v_bv - R_V_BV) < 4 * np.sqrt(np.diag(full.covariance)))
    narrow = rotations(rng, np.radians(np.linspace(-2.4, 2.4, 6)), T_bv)
    with pytest.warns(IdentifiabilityWarning, match=r"span only 4\.\d deg"):
        calibrate_base_centre(narrow)
    with pytest.raises(IdentifiabilityError, match="span only"):
        calibrate_base_centre(narrow, strict=True)
    with pytest.raises(DataError, match="at least 3"):
        calibrate_base_centre(narrow[:2])
    assert yaw_span(np.array([3.1, -3.1])) == pytest.approx(2 * np.pi - 6.2)


@pytest.mark.parametrize(("theta", "world"), [(THETA_VB, False), (3.1, False), (-0.2, True)])
def test_yaw_within_four_sigma_and_matches_monte_carlo(theta: float, world: bool) -> None:
    """theta = 3.1 with headings near pi: angles straddle +-pi."""
    rng = np.random.default_rng(53)
    T_bv = lie.se3_inverse(T_vb(theta))
    headings = [3.1, -3.0, 0.5] if not world else [0.3, 2.0, -1.0]
    frame: Literal["body", "world"] = "world" if world else "body"
    errors, stds = [], []
    for _ in range(100):
        y = calibrate_base_yaw(drives(rng, T_bv, headings, world), frame=frame)
        errors.append(wrap(y.theta_vb - theta))
        stds.append(y.std)
    e, s = np.array(errors), np.array(stds)
    assert abs(e[0]) < 4 * s[0]
    assert -np.pi < y.theta_vb <= np.pi
    assert abs(wrap(y.theta_note - theta)) < 0.01
    np.testing.assert_allclose(np.std(e, ddof=1), s.mean(), rtol=0.2)
    # C_bv = C_z(-theta_vb), written out by hand (C_vb = C_bv^T cannot test C_bv)
    cos, sin = np.cos(y.theta_vb), np.sin(y.theta_vb)
    np.testing.assert_allclose(y.C_bv, [[cos, sin, 0], [-sin, cos, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(y.C_vb, [[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]], atol=1e-15)


def test_combined_base_zero_pose_gives_the_base_frame() -> None:
    rng = np.random.default_rng(54)
    T_vb_true = T_vb()
    # Recorded under an active zero pose Z0 (yaw and offset): the model frame is v'.
    Z0 = lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, 0.4])), np.array([0.05, 0.02, 0.1]))
    T_bvp = lie.se3_inverse(T_vb_true) @ lie.se3_inverse(Z0)
    T_vpb = lie.se3_inverse(T_bvp)
    centre = calibrate_base_centre(rotations(rng, np.linspace(-2, 2, 9), T_bvp), height=T_vpb[2, 3])
    yaw = calibrate_base_yaw(drives(rng, T_bvp, [0.1, 1.5, -2.0]))
    Z = base_zero_pose(centre, yaw, active_zero_pose=Z0)
    err = lie.pose_error(Z.T, lie.se3_inverse(T_vb_true))
    free = [0, 1, 5]
    assert np.all(np.abs(err[free]) < 4 * Z.std[free]), err[free] / Z.std[free]
    np.testing.assert_allclose(err[[2, 3, 4]], 0, atol=1e-12)
    # vicon_bridge publishes T_raw Z^-1: the base frame, at every recorded pose.
    T_wb = planar(0.5, -1.0, 0.8)
    T_raw = T_wb @ lie.se3_inverse(T_vb_true)
    published = apply_zero_pose(T_raw, Z)
    np.testing.assert_allclose(published, T_raw @ lie.se3_inverse(Z.T), atol=1e-15)
    assert np.linalg.norm(published[:3, 3] - T_wb[:3, 3]) < 4 * 1e-3
    # The note's formula for the translation, r_b^vb = -C_bv r_v^bv, without an active zero pose.
    Z_raw = base_zero_pose(centre, yaw)
    np.testing.assert_allclose(Z_raw.position, centre.r_b_vb(yaw.C_bv), atol=1e-12)


def test_yaw_bad_input() -> None:
    rng = np.random.default_rng(55)
    T_bv = lie.se3_inverse(T_vb())
    d = drives(rng, T_bv, [0.0])
    with pytest.raises(DataError, match="at least 2"):
        calibrate_base_yaw([d[0][:1]])
    still = np.repeat(d[0][:1], 5, axis=0)
    with pytest.raises(DataError, match="drive 0 moves only"):
        calibrate_base_yaw([still])
    with pytest.raises(InputError, match="frame"):
        calibrate_base_yaw(d, frame="map")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="command_direction"):
        calibrate_base_yaw(d, command_direction=[0.0, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        y = calibrate_base_yaw(d[0])  # one drive as an array
    assert abs(y.theta_vb - THETA_VB) < 4 * y.std


def test_a_base_that_does_not_rotate_or_drive_is_an_error() -> None:
    rng = np.random.default_rng(56)
    T_bv = lie.se3_inverse(T_vb())
    still = rotations(rng, np.radians(np.linspace(0.0, 0.3, 6)), T_bv)  # 0.3 deg: noise
    with pytest.raises(DataError, match=r"the base does not rotate: its yaws span 0\.\d+ deg"):
        calibrate_base_centre(still)
    d = drives(rng, T_bv, [0.0, 1.0])
    d[1] = np.stack([measure(rng, d[1][0]) for _ in range(20)])  # the second drive stays put
    with pytest.raises(DataError, match=r"drive 1 moves only .* the base does not drive"):
        calibrate_base_yaw(d)


def test_clean_base_fits_are_ok_without_warnings() -> None:
    rng = np.random.default_rng(57)
    T_bv = lie.se3_inverse(T_vb())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        centre = calibrate_base_centre(rotations(rng, np.linspace(0, 5, 8), T_bv))
        yaw = calibrate_base_yaw(drives(rng, T_bv, [0.0, 1.0, 2.5]))
    assert centre.result.status == "ok" and yaw.result.status == "ok"


def perturbed(rng: np.random.Generator, T: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``T_i exp(xi_i)``, ``xi_i ~ N(0, cov_i)``: poses (N, 4, 4), covariances (N, 6, 6)."""
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(len(T), 6)))
    return np.asarray(T @ np.asarray(lie.se3_exp(xi)).reshape(-1, 4, 4))


def window_covariance(n_eff: float) -> np.ndarray:
    """Covariance of a window's mean: 0.3 mm, 1 mrad per message (rx, rz correlated), / n_eff."""
    S = np.diag([3e-4, 3e-4, 4e-4, 1e-3, 1e-3, 1.5e-3]) ** 2
    S[3, 5] = S[5, 3] = 0.5 * 1e-3 * 1.5e-3
    return S / n_eff


def test_centre_with_window_covariances_matches_monte_carlo() -> None:
    """Window means of ~100 messages: the centre's reported covariance against the Monte Carlo
    spread, through the mean of e^T Sigma^-1 e / 2 over the draws (chi-square, 2 x draws dof)."""
    rng = np.random.default_rng(55)
    T_bv = lie.se3_inverse(T_vb())
    T = np.stack([planar(1.0, 2.0, y) @ T_bv for y in np.linspace(-2.5, 2.5, 7)])
    cov = np.stack([window_covariance(n) for n in rng.uniform(60, 140, len(T))])
    draws, z2 = 200, []
    for _ in range(draws):
        c = calibrate_base_centre(perturbed(rng, T, cov), height=R_V_BV[2], covariance=cov)
        e = c.r_v_bv[:2] - R_V_BV[:2]
        z2.append(e @ np.linalg.solve(c.covariance[:2, :2], e))
    lo, hi = variance_ratio_band(2 * draws)
    assert lo < np.mean(z2) / 2 < hi, np.mean(z2) / 2


def test_yaw_with_pose_covariances_matches_monte_carlo() -> None:
    """Three legs driven forward like the simulator's, each from a static window's mean through
    single messages to the next mean: the reported std against the Monte Carlo spread
    (chi-square, draws dof)."""
    rng = np.random.default_rng(56)
    T_bv = lie.se3_inverse(T_vb())
    psi = 0.4
    u = np.array([np.cos(psi), np.sin(psi)])
    legs, covs = [], []
    for k in range(3):
        s = 0.5 * k + np.linspace(0.0, 0.5, 22)
        legs.append(np.stack([planar(1 + d * u[0], -1 + d * u[1], psi) @ T_bv for d in s]))
        cov = np.stack([window_covariance(1.0)] * len(s))
        cov[0], cov[-1] = window_covariance(90.0), window_covariance(110.0)
        covs.append(cov)
    draws, z2 = 200, []
    for _ in range(draws):
        drives = [perturbed(rng, T, c) for T, c in zip(legs, covs, strict=True)]
        y = calibrate_base_yaw(drives, covariances=covs)
        z2.append((wrap(y.theta_vb - THETA_VB) / y.std) ** 2)
    lo, hi = variance_ratio_band(draws)
    assert lo < np.mean(z2) < hi, np.mean(z2)


def test_rezeroed_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(57)
    T = lie.se3_exp(rng.normal(size=6))
    Z0, Z = lie.se3_exp(0.3 * rng.normal(size=6)), lie.se3_exp(0.3 * rng.normal(size=6))
    S = window_covariance(1.0)
    out = apply_zero_pose(recorded_to_raw(T, Z0), Z)
    draws = perturbed(rng, np.broadcast_to(T, (4000, 4, 4)), np.broadcast_to(S, (4000, 6, 6)))
    moved = apply_zero_pose(recorded_to_raw(draws, Z0), Z)
    errs = np.asarray(lie.se3_log(lie.se3_inverse(out) @ moved)).reshape(-1, 6)
    # whitened by the prediction, 4000 draws give the identity to 0.022 (1 sigma) per entry
    L_inv = np.linalg.inv(np.linalg.cholesky(rezeroed_covariance(S, Z, Z0)))
    np.testing.assert_allclose(np.cov((errs @ L_inv.T).T), np.eye(6), atol=0.1)

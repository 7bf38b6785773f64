"""The force tilt and its sigma pinned to independent values: Monte Carlo spreads on synthetic
data, and each real recording's closed-form tilt (../shared/data/force_push).

Closed form. With one nominal orientation the tilt problem is min over dC = exp([wx, wy, 0]) of
sum_i |dC u_i - m g|^2, u_i = Cbar_bf,i f_f,i; |dC u_i| does not depend on dC, so the minimum
turns the mean u_bar onto g, about the horizontal axis u_bar x g: the tilt is the angle between
u_bar and g. Its sigma (delta method, sigma_f per force component, N samples) is
sigma_f / (sqrt(N) |u_bar|), the mean's spread across its direction over its length."""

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

G = np.array([0.0, 0.0, -9.81])
SIGMA_F = 0.1  # N, the calibration's default sigma
FORCE_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "force_push"


@pytest.mark.parametrize("tilt_deg", [3.0, 12.0])
def test_tilt_sigma_matches_the_monte_carlo_spread(tilt_deg: float) -> None:
    """Guards: the tilt's sigma without its 1 / sin(tilt) factor (sin 3 deg = 1/19 too small),
    or scaled (x3): the spread of 150 tilts must equal their mean reported sigma, and both the
    hand-derived sigma_f / (m |g| sqrt(N))."""
    rng = np.random.default_rng(180)
    mass, n = 2.225, 30
    C_nom = lie.so3_exp(np.array([0.7, -0.3, 1.9]))
    axis = np.array([np.cos(0.6), np.sin(0.6), 0.0])
    dC = lie.so3_exp(np.radians(tilt_deg) * axis)
    f_true = (dC @ C_nom).T @ (mass * G)
    tilts, stds = [], []
    for _ in range(150):
        cal = calibrate_force_tilt(f_true + SIGMA_F * rng.normal(size=(n, 3)), C_nom, mass,
                                   sigma=SIGMA_F)
        tilts.append(cal.tilt)
        stds.append(cal.tilt_std)
    hand = SIGMA_F / (mass * 9.81 * np.sqrt(n))
    # 150 draws estimate a standard deviation to 1/sqrt(300) = 5.8 % (1 sigma)
    np.testing.assert_allclose(np.std(tilts, ddof=1), hand, rtol=0.2)
    np.testing.assert_allclose(np.mean(stds), hand, rtol=0.02)
    assert abs(np.mean(tilts) - np.radians(tilt_deg)) < 4 * hand / np.sqrt(150)


def test_orientation_mode_tilt_sigma_matches_the_monte_carlo_spread() -> None:
    """The multi-orientation mode's tilt (of the correction moved to the left of the first
    nominal orientation) and its sigma, from the rotated covariance: against 100 draws."""
    rng = np.random.default_rng(181)
    mass = 2.225
    dC = lie.so3_exp(np.array([0.06, -0.08, 0.3]))
    C_nom = np.repeat(np.stack([lie.so3_exp(rng.uniform(-2, 2, 3)) for _ in range(6)]), 5, 0)
    f_true = np.einsum("nij,j->ni", (C_nom @ dC).transpose(0, 2, 1), mass * G)
    left = C_nom[0] @ dC @ C_nom[0].T
    tilt_true = float(np.arccos(left[2, 2]))
    tilts, stds = [], []
    for _ in range(100):
        f = f_true + SIGMA_F * rng.normal(size=f_true.shape)
        cal = calibrate_force_orientation(f, C_nom, mass, sigma=SIGMA_F)
        tilts.append(cal.tilt)
        stds.append(cal.tilt_std)
    np.testing.assert_allclose(np.std(tilts, ddof=1), np.mean(stds), rtol=0.2)
    assert abs(np.mean(tilts) - tilt_true) < 4 * np.mean(stds) / np.sqrt(100)


# Tilt (deg) of each recording by the closed form above, for the record; the test recomputes it.
RECORDINGS = {
    "force_data_2023-10-30_12-58-09": (0.481, 44.575479),
    "force_data_5lb_2023-10-30_14-58-21": (2.225, 12.513250),
    "force_data_5lb_2024-04-10_10-43-55": (2.225, 15.567244),
    "force_data_5lb_2024-04-10_10-48-46": (2.225, 15.704510),
    "force_data_5lb_2024-04-10_10-51-48": (2.225, 10.924090),
}


@pytest.mark.parametrize("name", list(RECORDINGS))
def test_real_recording_tilt_is_its_closed_form(name: str) -> None:
    """Each real recording's tilt equals the closed form to 1e-6 deg (the solver's tolerance is
    far below it) and the tabled value within its sigma (~0.005 deg for the 5 lb files); the
    sigma equals the delta method's within 3 %; the magnitude mismatch is mean |f| / (m |g|) - 1."""
    path = FORCE_DATA / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"real force recordings not found at {path} (../shared/data/force_push)")
    data = np.load(path)
    f, C = data["f_fs"], data["C_bfs"]
    mass, tabled_deg = RECORDINGS[name]
    u_bar = np.einsum("nij,nj->ni", C, f).mean(axis=0)
    closed = float(np.arccos(u_bar @ G / (np.linalg.norm(u_bar) * np.linalg.norm(G))))
    sigma_closed = SIGMA_F / (np.sqrt(len(f)) * np.linalg.norm(u_bar))
    with warnings.catch_warnings():
        # every recording's |f| differs from m|g| by 5-10 % (README): the warning is expected
        warnings.simplefilter("ignore", ForceMagnitudeWarning)
        cal = calibrate_force_tilt(f, C, mass, sigma=SIGMA_F)
    assert abs(np.degrees(cal.tilt - closed)) < 1e-6
    assert abs(np.degrees(cal.tilt) - tabled_deg) < min(np.degrees(cal.tilt_std), 0.005)
    np.testing.assert_allclose(cal.tilt_std, sigma_closed, rtol=0.03)
    ratio = np.mean(np.linalg.norm(f, axis=1)) / (mass * 9.81)
    assert cal.magnitude_mismatch == pytest.approx(ratio - 1.0, abs=1e-12)
    # the correction is a rotation about a horizontal axis that turns u_bar onto g
    assert abs(lie.so3_log(cal.delta_C)[2]) < 1e-12
    turned = cal.delta_C @ u_bar
    np.testing.assert_allclose(turned / np.linalg.norm(turned), [0, 0, -1], atol=1e-9)

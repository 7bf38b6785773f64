"""The base yaw with a stop shared by two drives: the static window's mean pose between two legs
is ONE measurement (``base_drive_samples`` puts the same array at the end of one drive and the
start of the next). Monte Carlo against the noise model: the stops perturbed once, each moving
pose on its own, every covariance known; the reported std against the spread (mean of
``e^2 / std^2``, chi-square with ``draws`` dof) and the fit's chi2 against chi-square(dof) (its
sum over the draws, and the spread of ``(chi2 - dof) / sqrt(2 dof)``)."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.base_yaw import BaseYaw, calibrate_base_yaw
from casadi_calib.calibrations.planar import wrap
from tests.stats import variance_ratio_band

THETA_VB = 0.07
T_BV = lie.se3_inverse(
    lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, THETA_VB])), np.array([0.1, 0.0, 0.3]))
)
# per message (m, rad): a rotation noise low enough that the stops' positions set theta_vb (the
# directions between them); counted twice, the middle stop's error seems to average out
MESSAGE = np.diag([3e-4, 3e-4, 3e-4, 3e-4, 3e-4, 3e-4]) ** 2
STOP = MESSAGE / 150.0  # a static window's mean of 150 independent messages


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    return lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, yaw])), np.array([x, y, 0.0]))


def perturbed(rng: np.random.Generator, T: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``T_i exp(xi_i)``, ``xi_i ~ N(0, cov)``: poses (N, 4, 4)."""
    xi = rng.normal(size=(len(T), 6)) @ np.linalg.cholesky(cov).T
    return np.asarray(T @ np.asarray(lie.se3_exp(xi)).reshape(-1, 4, 4))


def path(corners: list[np.ndarray], psi: float, moving: int) -> list[np.ndarray]:
    """True poses of the legs between consecutive ``corners`` (x, y), heading ``psi``: each leg
    its start stop, ``moving`` poses while driving, its end stop."""
    legs = []
    for a, b in pairwise(corners):
        s = np.linspace(0.0, 1.0, moving + 2)
        legs.append(np.stack([planar(*(a + f * (b - a)), psi) @ T_BV for f in s]))
    return legs


def measured(rng: np.random.Generator, legs: list[np.ndarray]) -> list[np.ndarray]:
    """Every stop measured once (its mean in both legs it ends or starts), moving poses each."""
    stops = perturbed(rng, np.stack([legs[0][0]] + [leg[-1] for leg in legs]), STOP)
    return [
        np.concatenate([stops[k : k + 1], perturbed(rng, leg[1:-1], MESSAGE), stops[k + 1 : k + 2]])
        for k, leg in enumerate(legs)
    ]


def covariances(legs: list[np.ndarray]) -> list[np.ndarray]:
    out = []
    for leg in legs:
        cov = np.broadcast_to(MESSAGE, (len(leg), 6, 6)).copy()
        cov[0] = cov[-1] = STOP
        out.append(cov)
    return out


def monte_carlo(
    legs: list[np.ndarray], draws: int, seed: int, **options: object
) -> tuple[np.ndarray, np.ndarray, BaseYaw]:
    """``e / std`` of theta_vb and the standardised chi2 ``(chi2 - dof) / sqrt(2 dof)`` per draw,
    and the last fit; asserts the chi2 summed over the draws is chi-square(sum of dof)."""
    rng = np.random.default_rng(seed)
    covs = covariances(legs)
    z, q, chi2, dof = [], [], 0.0, 0
    for _ in range(draws):
        y = calibrate_base_yaw(measured(rng, legs), covariances=covs, gate="off", **options)
        z.append(wrap(y.theta_vb - THETA_VB) / y.std)
        q.append((y.result.chi2 - y.result.dof) / np.sqrt(2.0 * y.result.dof))
        chi2, dof = chi2 + y.result.chi2, dof + y.result.dof
    lo, hi = variance_ratio_band(dof)
    assert lo < chi2 / dof < hi, chi2 / dof
    return np.array(z), np.array(q), y


def test_a_stop_between_two_forward_legs_counts_once() -> None:
    """The simulator's procedure: three stops, two forward legs on one line."""
    psi = 0.4  # the base's heading: it drives along its x axis
    u = np.array([np.cos(psi), np.sin(psi)])
    legs = path([np.array([1.0, -1.0]) + d * u for d in (0.0, 0.5, 1.0)], psi, 25)
    draws = 200
    z, q, y = monte_carlo(legs, draws, 61)
    # one heading (the base does not turn while it stands) and one line through the stops
    assert y.result["heading"].value.shape == (1,) and y.result["offset"].value.shape == (1,)
    lo, hi = variance_ratio_band(draws)
    assert lo < np.mean(z**2) < hi, np.mean(z**2)
    # the standardised chi2 is ~N(0, 1) (dof ~ 100: its skew is small at this many draws)
    assert lo < np.mean(q**2) < hi, np.mean(q**2)


@pytest.mark.parametrize("frame", ["body", "world"])
def test_a_stop_where_two_lines_meet_gives_both_rows_with_their_correlation(frame: str) -> None:
    """Commands 0 then 1.2 rad (holonomic in the body frame, world-frame commands through the
    measured yaw): the lines cross at the shared stop, which enters once with both
    perpendiculars."""
    psi = 0.4
    directions = [0.0, 1.2]
    # body: along the base's heading psi plus the command; world: the controller turns the
    # command by the Vicon yaw psi - theta_vb, so the base moves along theta_vb plus it
    base = psi if frame == "body" else THETA_VB
    corners = [np.array([1.0, -1.0])]
    for a in directions:
        corners.append(corners[-1] + 0.6 * np.array([np.cos(base + a), np.sin(base + a)]))
    legs = path(corners, psi, 25)
    draws = 200
    z, q, y = monte_carlo(legs, draws, 62, frame=frame, command_direction=directions)
    assert y.result["offset"].value.shape == (2,)
    assert y.result.summary() is not None
    lo, hi = variance_ratio_band(draws)
    assert lo < np.mean(z**2) < hi, np.mean(z**2)
    assert lo < np.mean(q**2) < hi, np.mean(q**2)

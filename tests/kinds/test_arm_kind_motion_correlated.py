"""Motion sampling with Vicon noise correlated in time (AR(1), 10 ms at 250 Hz: phi = 0.67,
g = 5, the fourth differences' shortfall 4.5): a seeded Monte Carlo of the arm kind's path
(kinds.arm_samples.calibrate), whose NEES of T_ba and T_et must be that of honest sigmas and
whose chi2 must lie in the range of a gate that knows kappa, where the samples weighted as
independent messages are off by g * 4.5 (NEES ~ 270, chi2/dof ~ 4.5)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.io.sampling import motion_samples
from casadi_calib.io.streams import JointStream, PoseStream
from casadi_calib.kinds.arm_samples import calibrate
from casadi_calib.robot.model import load_urdf_string
from casadi_calib.simulate.layouts import PANDA_ARM, PANDA_FINGERS, panda_motion, panda_urdf
from casadi_calib.simulate.sensors import correlated

T_BA = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 0.5])),
                                np.array([1.2, -0.4, 0.75])))
T_ET = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.1, -0.2, 0.3])),
                                np.array([0.03, -0.02, 0.11])))
T0 = 1_700_000_000 * 10**9
RECORDINGS = 16


@pytest.fixture(scope="module")
def arm() -> ArmCalibrator:
    return ArmCalibrator(load_urdf_string(panda_urdf()), arm_base="panda_link0",
                         ee="panda_link8", T_ba=T_BA, T_et=T_ET)


def _samples(arm: ArmCalibrator, seed: int, tau: float, error: float = 0.0) -> Any:
    """3 s of the Panda's motion, joints at 250 Hz, the hand at 250 Hz with AR(1) noise of
    0.2 mm and 0.5 mrad; ``error``: rad added to the first joint's reading (a model error)."""
    rng = np.random.default_rng(seed)
    t_j = np.arange(2.0, 5.0, 0.004)
    q = np.c_[panda_motion(t_j), np.full((t_j.size, 2), 0.04)]
    q[:, 0] += error * np.sin(2 * np.pi * 0.3 * t_j)
    joints = JointStream(T0 + np.round(t_j * 1e9).astype(np.int64),
                         (*PANDA_ARM, *PANDA_FINGERS), q)
    t_v = np.arange(2.05, 4.95, 0.004) + rng.uniform(0, 0.004)
    q_v = np.c_[panda_motion(t_v), np.full((t_v.size, 2), 0.04)]
    noise = np.c_[correlated(rng.normal(0, 2e-4, (t_v.size, 3)), t_v, tau),
                  correlated(rng.normal(0, 5e-4, (t_v.size, 3)), t_v, tau)]
    T = T_BA @ arm.fk_poses(q_v) @ T_ET @ np.asarray(lie.se3_exp(noise)).reshape(-1, 4, 4)
    quat = np.asarray(lie.rotation_to_quat_xyzw(T[:, :3, :3])).reshape(-1, 4)
    return motion_samples(joints, PoseStream(T0 + np.round(t_v * 1e9).astype(np.int64),
                                             T[:, :3, 3], quat), None, 0)


def _nees(cal: Any) -> float:
    e = np.r_[np.asarray(lie.se3_log(np.linalg.inv(T_BA) @ cal.T_ba)).ravel(),
              np.asarray(lie.se3_log(np.linalg.inv(T_ET) @ cal.T_et)).ravel()]
    return float(e @ np.linalg.solve(cal.result.covariance, e))


def _within(values: list[float], expected: float, sigmas: float = 4.0) -> bool:
    """The mean within ``sigmas`` Monte Carlo standard errors (the sample's own) of
    ``expected``."""
    v = np.asarray(values)
    return bool(abs(v.mean() - expected) < sigmas * v.std(ddof=1) / np.sqrt(v.size))


def test_correlated_noise_gives_honest_sigmas_and_chi2(arm: ArmCalibrator) -> None:
    after, before, chi2, chi2_before, kappas = [], [], [], [], []
    for seed in range(RECORDINGS):
        s = _samples(arm, seed, 0.01)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            old = arm.solve(s.q_a, s.T_wt, cov_T_wt=s.cov_T_wt)
            new, _, _, record = calibrate(arm, s, None, None, motion=True)
        assert record is not None and not record.found.saturated
        before.append(_nees(old))
        after.append(_nees(new))
        chi2_before.append(old.result.chi2 / old.result.degrees_of_freedom)
        chi2.append(new.result.chi2 / new.result.degrees_of_freedom)
        kappas.append(record.kappa)
    # NEES of 12 components: mean 12 for honest sigmas
    assert _within(after, 12.0), np.mean(after)
    assert not _within(before, 12.0) and np.mean(before) > 50, np.mean(before)
    # chi2/dof inside the 99.9 % range of a gate with Var(chi2) = 2 dof kappa, every
    # recording (a normal approximation, 3.29 sigma: dof > 4000); independent weighting is
    # outside it in every one (chi2/dof ~ 4.5)
    dof = len(s.q_a) * 6
    half = 3.29 * np.sqrt(2 * np.asarray(kappas) / dof)
    assert np.all(np.abs(np.asarray(chi2) - 1.0) < half), (chi2, half)
    assert np.all(np.abs(np.asarray(chi2_before) - 1.0) > half), chi2_before


def test_white_noise_keeps_the_independent_weighting(arm: ArmCalibrator) -> None:
    """Without correlation the residuals are white (at 3 standard errors): the same covariance
    as the samples weighted as independent messages, bit for bit."""
    s = _samples(arm, 0, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        old = arm.solve(s.q_a, s.T_wt, cov_T_wt=s.cov_T_wt)
        new, _, _, record = calibrate(arm, s, None, None, motion=True)
    assert record is not None and record.lags == 0 and record.noise_scale == 1.0
    assert np.array_equal(new.result.covariance, old.result.covariance)
    assert new.result.correlation["tool"].kappa == 1.0


@pytest.mark.filterwarnings("ignore::casadi_calib.errors.FitQualityWarning")
def test_a_model_error_is_not_taken_for_noise(arm: ArmCalibrator) -> None:
    """A first joint whose reading is off by 2 mrad * sin(0.3 Hz): residuals correlated past
    the lag window, so the noise scale is not raised to hide it (the gate still fires) and
    the kind warns."""
    s = _samples(arm, 1, 0.0, error=2e-3)
    with pytest.warns(UserWarning, match="correlated to the end of the"):
        cal, _, _, record = calibrate(arm, s, None, None, motion=True)
    assert record is not None and record.found.saturated and record.noise_scale == 1.0
    assert cal.result.status == "suspect"


def test_the_per_sample_inflation_is_the_double_sum(arm: ArmCalibrator) -> None:
    """The engine's ``B = sum_i g_i J_i^T J_i`` against the model-based double sum
    ``sum_{i,k} rho_ik J_i^T J_k`` over the same estimated rho (per-sample Jacobians from
    ``Problem.sample_functions``): they differ by ``-1/2 sum rho_ik (J_i - J_k)^T (J_i - J_k)``,
    second order in how much J turns within the 30 ms window, 0.2 % of the 1-sigma here (the
    bench's 100 Hz: 0.8 %); counting each pair once would make them sqrt((1 + g) / 2g), 27 %
    smaller at g = 14."""
    from benchmarks.bench_motion import exact_sandwich

    s = _samples(arm, 2, 0.03)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal, cov_T_wt, _, record = calibrate(arm, s, None, None, motion=True)
    assert record is not None and record.inefficiency_g > 8
    assert cov_T_wt is not None
    reported, exact = exact_sandwich(arm, cal, s, cov_T_wt)
    assert np.max(np.abs(reported / exact - 1.0)) < 0.01

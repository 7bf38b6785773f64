"""ArmCalibrator's handling of the frames' blocks and calibrate_arm's arguments (30 simulated
samples, one solve each: seconds)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator, calibrate_arm
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.errors import FitQualityWarning
from casadi_calib.robot.model import bundled_urdf, load_urdf
from tests.calibrations.test_arm import SP, SR, T_BA, T_ET, simulate


@pytest.fixture(scope="module")
def model() -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"))


def test_a_fixed_component_keeps_the_given_nominal(model: Any) -> None:
    """A block with fixed components carries information in its nominal value: the closed-form
    start must not replace it (``T = T_nominal exp(xi)`` with ``xi_z = 0`` exactly), while the
    free components are estimated (within 5 sigma of the truth)."""
    cal = ArmCalibrator(model, T_ba=SE3Block("T_ba", T_BA, fixed=["z"]), backend="vm")
    q, q_b, T_wt = simulate(np.random.default_rng(5), cal, n=30)
    res = cal.solve(q, T_wt, q_b=q_b)
    xi = lie.pose_error(T_BA, res.T_ba)  # log(T_nominal^-1 T)
    assert abs(xi[2]) < 1e-12
    z = np.delete(xi, 2) / np.delete(res.result["T_ba"].std, 2)
    assert np.all(np.abs(z) < 5), z


def test_calibrate_arm_passes_the_base_covariance(model: Any) -> None:
    """calibrate_arm is the calibrator's solve with the same arguments, cov_T_wb included (a
    base pose noise of 10x the tool's makes the estimates' sigmas larger)."""
    cal = ArmCalibrator(model, backend="vm")
    rng = np.random.default_rng(6)
    q, q_b, T_wt = simulate(rng, cal, n=30)
    T_wb = planar_base(q_b)
    cov_wb = np.diag([10 * SP] * 3 + [10 * SR] * 3) ** 2
    # the base's noise is overstated here (the simulated base is exact): chi2 too small
    with pytest.warns(FitQualityWarning, match="below"):
        one_shot = calibrate_arm(model, q, T_wt, T_wb=T_wb, cov_T_wb=cov_wb, backend="vm")
    with pytest.warns(FitQualityWarning, match="below"):
        direct = cal.solve(q, T_wt, T_wb=T_wb, cov_T_wb=cov_wb)
    plain = cal.solve(q, T_wt, T_wb=T_wb)
    np.testing.assert_allclose(one_shot.result["T_et"].std, direct.result["T_et"].std,
                               rtol=1e-6)
    assert np.all(direct.result["T_et"].std > 2 * plain.result["T_et"].std)
    np.testing.assert_allclose(lie.pose_error(one_shot.T_et, T_ET) / direct.result["T_et"].std,
                               lie.pose_error(direct.T_et, T_ET) / direct.result["T_et"].std,
                               atol=1e-3)

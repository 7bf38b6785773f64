"""Simulated joint errors, calibrated with kinematics="placements", written into the URDF: the
calibrated URDF predicts the true robot (the three halves of issue 17 end to end)."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.outputs.urdf import calibrated_urdf
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf, load_urdf_string
from casadi_calib.simulate import random_joint_errors
from casadi_calib.simulate.joint_errors import offsets_by_index, perturbed_model

SIGMA = 1e-6  # m and rad per axis: small, so that what the fit leaves is far below the errors


def _T_ae(model: pin.Model, q: np.ndarray) -> np.ndarray:
    data = model.createData()
    ee = model.getFrameId("ee")
    out = np.empty((len(q), 4, 4))
    for i, row in enumerate(q):
        pin.framesForwardKinematics(model, data, row)
        out[i] = data.oMf[ee].homogeneous  # {a} = base_link, the root
    return out


def test_the_calibrated_urdf_predicts_the_true_robot() -> None:
    urdf = bundled_urdf("ur10")
    model = load_urdf(urdf)
    joints = list(coordinate_names(model))
    rng = np.random.default_rng(11)
    xi, offsets = random_joint_errors(model, joints, rng)
    true_model = perturbed_model(model, xi, joints)
    dq = offsets_by_index(offsets, joints)
    T_ba = np.asarray(lie.se3_exp(np.array([0.008, -0.006, 0.004, 0.004, -0.003, 0.012])))
    T_et = np.asarray(lie.se3_exp(np.array([0.003, 0.002, 0.1, 0.01, -0.008, 0.02])))

    q = rng.uniform(-np.pi, np.pi, (60, 6))
    T_bt = T_ba @ _T_ae(true_model, q + dq) @ T_et
    T_bt[:, :3, 3] += rng.normal(0.0, SIGMA, (len(q), 3))
    T_bt[:, :3, :3] = T_bt[:, :3, :3] @ lie.so3_exp(rng.normal(0.0, SIGMA, (len(q), 3)))
    cal = ArmCalibrator(model, arm_base="base_link", ee="ee", kinematics="placements",
                        sigma_position=SIGMA, sigma_rotation=SIGMA, backend="vm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = cal.solve(q, T_bt)
    assert len(fit.reduction.retained) == 30
    text, written = calibrated_urdf(
        urdf.read_text(), {},
        {n: float(v) for n, v in zip(joints, fit.joint_offsets, strict=True)},
        placements=fit.placements)
    assert {p.joint for p in written} == set(fit.placements)
    # held out: the calibrated URDF at the read angles against the true robot at q + dq
    q_h = rng.uniform(-np.pi, np.pi, (50, 6))
    truth = T_ba @ _T_ae(true_model, q_h + dq) @ T_et
    pred = fit.T_ba @ _T_ae(load_urdf_string(text), q_h) @ fit.T_et
    nominal = T_ba @ _T_ae(model, q_h) @ T_et
    err = np.linalg.norm(pred[:, :3, 3] - truth[:, :3, 3], axis=1)
    miss = np.linalg.norm(nominal[:, :3, 3] - truth[:, :3, 3], axis=1)
    # 30 parameters from 360 residuals of sigma: the prediction's error per axis is of order
    # sigma sqrt(30 / 360) ~ 0.3 sigma (1.0 sigma at most over these 50 poses, as a 3-D norm):
    # 5 sigma is far in its tail; the URDF as it was misses by ~1000 sigma
    assert err.max() < 5 * SIGMA, err.max()
    assert np.median(miss) > 300 * SIGMA

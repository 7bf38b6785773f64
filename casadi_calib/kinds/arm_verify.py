"""``casadi-calib verify`` of an arm problem: the new recording under the old ``T_ba``, ``T_et``.

Each new sample's error under the old calibration is ``e_i = log(T_pred,i^-1 T_wt,i)`` with
``T_pred,i = T_wb,i T_ba T_ae(q_i) T_et`` (m, rad), ``T_ba`` and ``T_et`` the old result's and
``T_wb,i`` the base's Vicon poses through the zero pose of the base problem the new file uses
(solved from the new recording): the samples, clock offset and weights of the new solve. Its
covariance is the sample's noise as the solve weights it,
``S_i`` (the chain's: tool and base, :func:`~casadi_calib.calibrations.chain.residual_covariance`;
plus the old result's unmodelled error per sample, ``sigma_p^2 I3`` and ``sigma_r^2 I3``, when
it has one) and the old calibration's own uncertainty, which every sample shares: with
``X_i = T_ae(q_i) T_et``, ``e_i ~ e_i0 - Ad(X_i^-1) xi_a - xi_e`` to first order in the right
perturbations ``xi_a``, ``xi_e`` of ``T_ba``, ``T_et``, so the stacked errors have covariance
``C = blockdiag(S_i) + J P J^T``, ``J_i = -[Ad(X_i^-1), I]``, ``P`` the old 12 x 12 covariance
(result.json's blocks and their cross-covariance; fixed or undetermined entries as 0). Then
``chi2 = e^T C^-1 e`` is tested against the two-sided 99.9 % range of ``dof F(dof, nu)`` with
``dof = 6 N`` and ``nu`` the new noise estimate's degrees of freedom (the solve's gate,
:func:`~casadi_calib.engine.quality.gate_range`). The time offset is the recording's own (as
the new solve found it); joint offsets and placements are not held: an old result that
estimated them is compared by its frames only. Forward kinematics: Pinocchio's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.chain import residual_covariance
from casadi_calib.calibrations.zero_pose import adjoint
from casadi_calib.engine import blas
from casadi_calib.engine.quality import gate_range
from casadi_calib.kinds import common
from casadi_calib.kinds.arm_records import ArmArrays
from casadi_calib.kinds.kind import Solved
from casadi_calib.robot.kinematics import pinocchio_pose

BLOCKS = ("T_ba", "T_et")


def _old_transform(estimates: Mapping[str, Any], name: str) -> np.ndarray:
    e = estimates[name]
    C = lie.quat_xyzw_to_rotation(np.asarray(e["quat_xyzw"], dtype=float))
    return np.asarray(lie.transform(C, np.asarray(e["xyz"], dtype=float)), dtype=float)


def old_covariance(old: Mapping[str, Any]) -> np.ndarray:
    """The old result's 12 x 12 covariance of ``T_ba``, ``T_et`` (right perturbations; 0 where
    result.json has none, a fixed or undetermined component)."""
    P = np.zeros((12, 12))
    blocks = old.get("solves", {}).get("arm", {}).get("blocks", {})
    for k, name in enumerate(BLOCKS):
        cov = blocks.get(name, {}).get("covariance")
        if cov is not None:
            P[6 * k:6 * k + 6, 6 * k:6 * k + 6] = np.asarray(cov, dtype=float)
    cross = old.get("cross_covariance", {}).get("arm", {}).get("T_ba|T_et", {})
    if cross.get("matrix") is not None:
        X = np.asarray(cross["matrix"], dtype=float)
        P[:6, 6:] = X
        P[6:, :6] = X.T
    P[~np.isfinite(P)] = 0.0
    return P


def model_error(old: Mapping[str, Any]) -> tuple[float, float] | None:
    """The old result's unmodelled error per sample (m, rad) when it has one
    (``solves.arm.model_error.tool``: ``names``, ``units``, ``sigma``)."""
    m = old.get("solves", {}).get("arm", {}).get("model_error", {})
    m = m.get("tool") if isinstance(m, Mapping) else None
    if not isinstance(m, Mapping) or "sigma" not in m:
        return None
    sigma = [float(s) for s in m["sigma"]]
    units = list(m.get("units", ["m", "rad"]))
    p = next((s for s, u in zip(sigma, units, strict=False) if u == "m"), 0.0)
    r = next((s for s, u in zip(sigma, units, strict=False) if u == "rad"), 0.0)
    return p, r


def evaluate(solved: Solved, old: Mapping[str, Any]) -> dict[str, Any]:
    """verify.json's ``evaluation`` (module doc) of the new solve ``solved``, on the samples it
    was solved on (``solved.arrays["arm"]``, :class:`~casadi_calib.kinds.arm_records.ArmArrays`:
    the same windows, clock offset and weights)."""
    spec = solved.spec
    estimates = old.get("estimates", {})
    arrays = solved.arrays.get("arm")
    if not isinstance(arrays, ArmArrays):
        return {"available": False, "reason": "(a tracked point: compared by T_ba and the "
                "markers' offsets only)"}
    if any(k in estimates for k in ("dq", "placements")) or not all(
            k in estimates for k in BLOCKS):
        return {"available": False, "reason": "(the old result estimated the arm's geometry "
                "or lacks T_ba, T_et: compared by its frames)"}
    samples, T_wb = arrays.samples, arrays.T_wb
    n = len(samples.q_a)
    base = np.broadcast_to(np.eye(4), (n, 4, 4)) if T_wb is None else np.asarray(T_wb)
    T_ba, T_et = _old_transform(estimates, "T_ba"), _old_transform(estimates, "T_et")
    robot = spec.robot
    X = np.array([pinocchio_pose(arrays.model, robot.ee, q, base=robot.arm_base)
                  for q in samples.q_a]) @ T_et
    T_pred = base @ T_ba @ X
    e = np.array([np.asarray(lie.se3_log(lie.se3_inverse(P) @ M), dtype=float).ravel()
                  for P, M in zip(T_pred, samples.T_wt, strict=True)])
    if arrays.cov_T_wt is None:  # the file's sigmas by hand
        p, r = common.pose_sigmas(spec)
        S = np.broadcast_to(np.diag([p**2] * 3 + [r**2] * 3), (n, 6, 6)).copy()
        nu = math.inf
    else:
        S = residual_covariance(base, samples.T_wt, arrays.cov_T_wt,
                                None if T_wb is None else arrays.cov_T_wb)
        nu = float(arrays.noise_dof)
    unmodelled = model_error(old)
    if unmodelled is not None:
        S = S + np.diag([unmodelled[0] ** 2] * 3 + [unmodelled[1] ** 2] * 3)
    J = np.zeros((n, 6, 12))
    for i, Xi in enumerate(X):
        J[i, :, :6] = -adjoint(lie.se3_inverse(Xi))
        J[i, :, 6:] = -np.eye(6)
    Jf = J.reshape(6 * n, 12)
    C = Jf @ old_covariance(old) @ Jf.T
    for i in range(n):
        C[6 * i:6 * i + 6, 6 * i:6 * i + 6] += S[i]
    ef = e.ravel()
    with blas.one_thread():  # 6n x 6n: OpenBLAS's threads spin-wait (engine/blas.py), ~50 ms
        chi2 = float(ef @ np.linalg.solve(C, ef))
    dof = 6 * n
    lo, hi = gate_range(dof, noise_dof=nu)
    status = "above" if chi2 > hi else "below" if chi2 < lo else "inside"
    pos = np.linalg.norm(e[:, :3], axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1)
    blocks = [C[6 * i:6 * i + 6, 6 * i:6 * i + 6] for i in range(n)]
    return {
        "available": True,
        "method": "the new samples predicted by the old T_ba, T_et (kinds/arm_verify.py)",
        "samples": n,
        "chi2": chi2, "dof": dof, "range": [lo, hi], "noise_dof": nu if math.isfinite(nu)
        else None, "status": status,
        "model_error": None if unmodelled is None else {"position_m": unmodelled[0],
                                                        "rotation_rad": unmodelled[1]},
        "rms_mm": 1e3 * float(np.sqrt(np.mean(pos**2))),
        "rms_deg": math.degrees(float(np.sqrt(np.mean(rot**2)))),
        "expected_mm": 1e3 * float(np.sqrt(np.mean([np.trace(b[:3, :3]) for b in blocks]))),
        "expected_deg": math.degrees(float(np.sqrt(np.mean([np.trace(b[3:, 3:])
                                                            for b in blocks])))),
        "per_sample": {
            "position_mm": (1e3 * pos).tolist(),
            "rotation_deg": np.degrees(rot).tolist(),
            "error": e.tolist(),
        },
        "units": "error: m, rad per sample ([v; w] of log(T_pred^-1 T_wt)); position_mm, "
                 "rotation_deg: its norms",
    }

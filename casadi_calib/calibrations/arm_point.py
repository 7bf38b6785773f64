"""Arm mount ``T_ba`` and a marker's position ``r_e_me`` from tracked positions (a point on the
tool instead of a tracked pose: one unlabelled Vicon marker, a laser tracker's reflector).

Per sample i: joint coordinates ``q_i``, the measured marker position ``r_w_mw,i`` (m) and the
base pose ``T_wb,i``. The chain (1) of the note with the tool frame shrunk to a point gives

    r_i = T_ba T_ae(q_i) r_e_me - T_wb,i^-1 r_w_mw,i      (m, 3 components),

``T_ba`` perturbed on the right (an :class:`~casadi_calib.engine.parameters.SE3Block`),
``r_e_me`` the marker in {e} (a 3-vector). A point carries no orientation, so ``T_et``'s rotation
is not defined and its translation is ``r_e_me``. Whitened per sample by the covariance of the
marker's position (``S_m``, in {w}) and the base's pose (``S_b``, right tangent): with
``p = T_wb^-1 r_w_mw``, ``Cov(r_i) = C_wb^T S_m C_wb + J S_b J^T``, ``J = [-I, [p]x]``.

What the motion cannot determine is reported by the engine's identifiability check: with the
end effector only translating (``C_ae`` constant), ``C_ba C_ae r_e_me + r_ba`` is one constant,
so ``r_e_me`` and the translation of ``T_ba`` trade along three directions.

The start (no prior needed) alternates two linear least-squares problems from ``r_e_me = 0``:
``p_i = M r_ae,i + c`` for a 3x3 ``M`` projected onto SO(3) (``C_ba``), then, ``C_ba`` known,
``p_i - C_ba r_ae,i = C_ba C_ae,i r_e_me + r_ba`` for ``r_e_me`` and ``r_ba`` (minimum norm when
undetermined), repeated ``START_ROUNDS`` times. ``r_e_me`` has a prior of ``MARKER_PRIOR`` (1 m)
about {e}'s origin, so what the motion leaves undetermined stays finite and is named as
determined by the prior only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.arm import (
    MAX_MODEL_POSITION,
    _estimate_model_error,
    _free_nominal,
    _given_model_error,
    _model_error_start,
    _values_of,
    _with_model_error,
    _with_own_uncertainty,
)
from casadi_calib.calibrations.hand_eye import project_rotation
from casadi_calib.engine import variance
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import InputError
from casadi_calib.robot.kinematics import fk_expression, forward_kinematics
from casadi_calib.robot.model import coordinate_names

START_ROUNDS = 10
MARKER_PRIOR = 1.0
"""m: a marker within about a metre of {e}; keeps what the motion leaves undetermined finite
(and named: determined by the prior only) instead of drifting."""
_XYZ = ("x", "y", "z")
POINT_PATTERNS = np.eye(3)[None]
"""An isotropic position error (m^2) of a point residual."""
POINT_ERROR = (("position",), ("m",))


@dataclass(frozen=True)
class PointCalibration:
    """The engine's result, ``T_ba`` (4, 4), the marker ``r_e_me`` (3,) (m) and the
    unmodelled position error per sample in the samples' covariance (None: none)."""

    result: Result
    T_ba: np.ndarray
    r_e_me: np.ndarray
    model_error: variance.ModelError | None = None


def point_covariance(T_wb: np.ndarray, p_b: np.ndarray, cov_m: np.ndarray,
                     cov_b: np.ndarray | None) -> np.ndarray:
    """``Cov(r_i)`` (N, 3, 3) of the module docstring."""
    C = T_wb[:, :3, :3]
    cov = np.einsum("nji,njk,nkl->nil", C, cov_m, C)
    if cov_b is not None:
        J = np.concatenate([-np.broadcast_to(np.eye(3), C.shape),
                            np.asarray(lie.so3_hat(p_b)).reshape(-1, 3, 3)], axis=2)
        cov = cov + J @ cov_b @ J.transpose(0, 2, 1)
    return np.asarray(cov)


class PointCalibrator:
    """The point problem, built once: ``model`` (its coordinates are the samples' ``q``),
    frames ``arm_base`` {a} and ``ee`` {e}, ``T_ba`` a 4x4 nominal or an SE3Block, ``sigma``
    (m) the per-sample noise when no covariance is given."""

    def __init__(self, model: Any, *, arm_base: str, ee: str, T_ba: Any = None,
                 constraints: Sequence[Constraint] = (), sigma: float = 5e-4,
                 loss: Loss | None = None) -> None:
        self.model, self.nv = model, int(model.nv)
        self.sigma = float(sigma)
        self.fk = forward_kinematics(model, ee, base=arm_base)
        block = T_ba if isinstance(T_ba, SE3Block) else SE3Block(
            "T_ba", np.eye(4) if T_ba is None else np.asarray(T_ba, float))
        self.blocks: list[Any] = [block, VectorBlock(
            "r_e_me", np.zeros(3), names=_XYZ, units=("m",) * 3,
            prior=Prior(sigma=[MARKER_PRIOR] * 3))]
        nv = self.nv

        def prepare(d: Any) -> Any:
            """From [T_wb (16, column-major), q (nv), r_w_mw (3)]: [p = T_wb^-1 r_w_mw, T_ae(q)
            (top 3x4, column-major)]."""
            T_wb = ca.reshape(d[0:16], 4, 4)
            T_bw = lie.se3_inverse(T_wb)
            p = ca.mtimes(T_bw[:3, :3], d[16 + nv: 19 + nv]) + T_bw[:3, 3]
            T_ae = fk_expression(model, ee, d[16: 16 + nv], base=arm_base)
            return ca.vertcat(p, ca.reshape(T_ae[:3, :], 12, 1))

        def residual(v: Mapping[str, Any], d: Any) -> Any:
            """T_ba T_ae(q) r_e_me - T_wb^-1 r_w_mw (m)."""
            T_ae = ca.vertcat(ca.reshape(d[3:15], 3, 4), ca.DM([[0, 0, 0, 1]]))
            T = ca.mtimes(v["T_ba"], T_ae)
            return ca.mtimes(T[:3, :3], v["r_e_me"]) + T[:3, 3] - d[0:3]

        term = Residual("marker", ("T_ba", "r_e_me"), 19 + nv, 3, residual,
                        Noise(sigma=[sigma] * 3), loss or Loss(), _XYZ, prepare=prepare,
                        units=("m",) * 3)
        self.problem = Problem(self.blocks, [term], constraints)

    def fk_poses(self, q: np.ndarray) -> np.ndarray:
        Q = np.asarray(q, float).reshape(-1, self.nv)
        out = np.asarray(self.fk.map(len(Q))(Q.T))
        return out.reshape(4, len(Q), 4).transpose(1, 0, 2)

    def start(self, q: np.ndarray, p_b: np.ndarray) -> dict[str, np.ndarray]:
        """The alternating linear start of the module docstring."""
        B = self.fk_poses(q)
        r_ae, C_ae = B[:, :3, 3], B[:, :3, :3]
        n = len(p_b)
        r_e = np.zeros(3)
        C_ba = np.eye(3)
        for _ in range(START_ROUNDS):
            x = r_ae + np.einsum("nij,j->ni", C_ae, r_e)
            A = np.hstack([x, np.ones((n, 1))])
            sol = np.linalg.lstsq(A, p_b, rcond=None)[0]
            C_ba = project_rotation(sol[:3].T)
            rhs = (p_b - r_ae @ C_ba.T).reshape(-1)
            A2 = np.zeros((3 * n, 6))
            A2[:, :3] = np.einsum("ij,njk->nik", C_ba, C_ae).reshape(-1, 3)
            A2[:, 3:] = np.tile(np.eye(3), (n, 1))
            sol2 = np.linalg.lstsq(A2, rhs, rcond=None)[0]
            r_e = sol2[:3]
        r_ba = np.mean(p_b - r_ae @ C_ba.T - np.einsum("ij,njk,k->ni", C_ba, C_ae, r_e), axis=0)
        return {"T_ba": np.asarray(lie.transform(C_ba, r_ba)), "r_e_me": r_e}

    def jacobian(self, result: Result, q: np.ndarray) -> np.ndarray:
        """``dr_i / d delta`` (N, 3, free components in ``result.labels`` order) at ``result``:
        with ``x = T_ae(q) r_e_me`` (in {a}) and ``T_ba exp(delta)`` on the right, ``[C_ba,
        -C_ba [x]x]`` for ``T_ba`` and ``C_ba C_ae`` for ``r_e_me``."""
        T_ba = np.asarray(result["T_ba"].value, dtype=float)
        r_e = np.asarray(result["r_e_me"].value, dtype=float).ravel()
        B = self.fk_poses(q)
        x = B[:, :3, 3] + B[:, :3, :3] @ r_e
        C = T_ba[:3, :3]
        J = np.concatenate([np.broadcast_to(C, (len(B), 3, 3)),
                            -C @ np.asarray(lie.so3_hat(x)).reshape(-1, 3, 3),
                            C @ B[:, :3, :3]], axis=2)
        names = [f"T_ba.{c}" for c in self.blocks[0].names] + [f"r_e_me.{c}" for c in _XYZ]
        return J[:, :, [names.index(label) for label in result.labels]]

    def solve(self, q: Any, r_w_mw: Any, *, T_wb: Any = None, cov_m: Any = None,
              cov_T_wb: Any = None, gate: Gate = "two-sided",
              noise_dof: float = math.inf, stamps: Any = None, model_error: Any = None,
              max_model_error: Any = (MAX_MODEL_POSITION,)) -> PointCalibration:
        """Calibrate on ``q`` (N, nv), marker positions ``r_w_mw`` (N, 3) (m), base poses
        ``T_wb`` (N, 4, 4) (identity: none) and the covariances of the marker (N, 3, 3) and of
        the base (N, 6, 6), if known; ``noise_dof`` the degrees of freedom these were estimated
        with (the smaller of the two, as :meth:`ArmCalibrator.solve`'s), for the fit-quality
        gate's range; ``stamps`` (N,) (s): samples of a moving arm whose noise is correlated in
        time (:mod:`casadi_calib.engine.correlation`). ``model_error``: an isotropic
        unmodelled position error per sample, ``"estimate"`` (REML), a sigma (m; a tuple's
        first entry) or None, and ``max_model_error`` its plausible limit, as
        :meth:`ArmCalibrator.solve`'s."""
        Q = np.asarray(q, float)
        P = np.asarray(r_w_mw, float)
        if Q.ndim != 2 or Q.shape[1] != self.nv or P.shape != (len(Q), 3):
            raise InputError(f"q must be (N, {self.nv}) ({', '.join(coordinate_names(self.model))})"
                             f" and r_w_mw (N, 3); got {Q.shape} and {P.shape}")
        n = len(Q)
        base = (np.broadcast_to(np.eye(4), (n, 4, 4)).copy() if T_wb is None
                else np.asarray(T_wb, float))
        inv = np.asarray(lie.se3_inverse(base))
        p_b = np.einsum("nij,nj->ni", inv[:, :3, :3], P) + inv[:, :3, 3]
        start = self.start(Q, p_b)
        flat = base.transpose(0, 2, 1).reshape(n, 16)
        raw = np.hstack([flat, Q, P])
        data: Any = raw
        sensors = np.broadcast_to(np.eye(3) * self.sigma**2, (n, 3, 3))
        if cov_m is not None:
            sensors = point_covariance(base, p_b, np.broadcast_to(cov_m, (n, 3, 3)), cov_T_wb)
            data = Observations(raw, covariance=sensors, noise_dof=noise_dof,
                                noise_source="pose", stamps=stamps)
        elif stamps is not None:
            data = Observations(raw, stamps=stamps)
        option = (model_error[:1] if isinstance(model_error, tuple) and len(model_error) == 2
                  else model_error)
        estimate, theta = _model_error_start(option, size=1)

        def observations(theta: np.ndarray | None) -> Any:
            if theta is None or not np.any(theta > 0):
                return data
            return Observations(raw, covariance=sensors + variance.added(theta, POINT_PATTERNS),
                                noise_dof=noise_dof if cov_m is not None else math.inf,
                                noise_source="pose", stamps=stamps)

        block = self.blocks[0]
        nominal: dict[str, Any] = {}
        initial: dict[str, Any] = {}
        (nominal if _free_nominal(block) else initial)["T_ba"] = start["T_ba"]
        initial["r_e_me"] = start["r_e_me"]

        def fit(theta: np.ndarray | None, init: Mapping[str, Any], gate: Gate) -> Result:
            return self.problem.solve({"marker": observations(theta)}, nominal=nominal,
                                      initial=init, gate=gate)

        found = _given_model_error(option, theta, POINT_ERROR)
        if estimate:
            theta, found, last = _estimate_model_error(
                lambda th, init: fit(th, init, "off"), initial, sensors,
                lambda result: self.jacobian(result, Q), POINT_PATTERNS, POINT_ERROR)
            initial = {**initial, **_values_of(last, None)}
        result = fit(theta, initial, gate)
        if found is not None:
            limits = None if max_model_error is None else tuple(max_model_error)[:1]
            result = _with_model_error(result, "marker", found, limits, gate)
            if estimate and theta is not None:
                result = _with_own_uncertainty(
                    result, "marker", sensors + variance.added(theta, POINT_PATTERNS),
                    self.jacobian(result, Q), POINT_PATTERNS)
            found = result.model_error["marker"]
        return PointCalibration(result, np.asarray(result["T_ba"].value),
                                np.asarray(result["r_e_me"].value).ravel(), found)

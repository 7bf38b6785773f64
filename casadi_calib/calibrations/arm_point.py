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

Several markers on the tool (a rigid cluster, ``markers``): one ``T_ba`` and one offset
``r_e_mk`` per marker k (blocks ``r_e_<name>``), sample i measuring marker ``k_i``:

    r_i = T_ba T_ae(q_i) r_e_mk_i - T_wb,i^-1 r_w_mw,i      (m, 3 components),

the sample's marker chosen by a one-hot row of its data. Each marker's samples are one time
series: with ``stamps`` (correlated motion samples) the markers' series are put one after
the other, ``STAMP_GAP_S`` apart, so the engine pairs samples of one marker only (the
markers' noise is taken as independent, its autocorrelation the same for every marker, one
tracker). The start is the alternating one with every marker's offset in the second step.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import arm_point_kinematics as pk
from casadi_calib.calibrations.arm import (
    MAX_MODEL_POSITION,
    _estimate_model_error,
    _free_nominal,
    _given_model_error,
    _model_error_start,
    _values_of,
    _with_fixed,
    _with_model_error,
    _with_own_uncertainty,
)
from casadi_calib.calibrations.arm_kinematics import JointFreedom, Kinematics, placement_block
from casadi_calib.calibrations.hand_eye import project_rotation
from casadi_calib.calibrations.identifiable import Reduction
from casadi_calib.engine import variance
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.errors import GaugeWarning, InputError, warn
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
STAMP_GAP_S = 10.0
"""s: between one marker's stamps and the next's (far beyond the engine's lag window)."""


def offset_block(marker: str) -> str:
    """The block name of a marker's offset in {e}: ``r_e_<marker>`` (non-word characters as
    ``_``, leading and trailing ones dropped: ``/probe/a`` gives ``r_e_probe_a``)."""
    return "r_e_" + re.sub(r"\W", "_", marker).strip("_")


@dataclass(frozen=True)
class PointCalibration:
    """The engine's result, ``T_ba`` (4, 4), the marker ``r_e_me`` (3,) (m; several markers:
    the first's), the unmodelled position error per sample in the samples' covariance (None:
    none) and every marker's offset ``r_e_m`` (K, 3) (m), in the calibrator's order."""

    result: Result
    T_ba: np.ndarray
    r_e_me: np.ndarray
    model_error: variance.ModelError | None = None
    r_e_m: np.ndarray | None = None
    joint_offsets: np.ndarray | None = None
    """With ``kinematics``: per coordinate (rad or m, ``q_model = q_measured + offset``)."""
    held_offsets: tuple[str, ...] = ()
    placements: dict[str, np.ndarray] = field(default_factory=dict)
    """With ``kinematics = "placements"``: joint -> its calibrated URDF origin (4x4)."""
    reduction: Reduction = field(default_factory=Reduction)

    @property
    def offsets(self) -> np.ndarray:
        """(K, 3) (m): every marker's offset in {e}."""
        return self.r_e_me[None] if self.r_e_m is None else self.r_e_m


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
    (m) the per-sample noise when no covariance is given; ``markers`` the names of several
    markers on the tool (module docstring; none or one: the one marker ``r_e_me``).
    ``kinematics``: ``"offsets"`` or ``"placements"`` estimates the arm's geometry too
    (:mod:`~casadi_calib.calibrations.arm_point_kinematics`), ``joints`` their freedoms and
    priors, ``hold_gauge`` holding what the frames absorb (as
    :class:`~casadi_calib.calibrations.arm.ArmCalibrator`'s)."""

    def __init__(self, model: Any, *, arm_base: str, ee: str, T_ba: Any = None,
                 constraints: Sequence[Constraint] = (), sigma: float = 5e-4,
                 loss: Loss | None = None, markers: Sequence[str] = (),
                 kinematics: Kinematics = "none",
                 joints: Mapping[str, JointFreedom] | None = None,
                 hold_gauge: bool = True) -> None:
        self.model, self.nv = model, int(model.nv)
        self.sigma = float(sigma)
        self.fk = forward_kinematics(model, ee, base=arm_base)
        self.markers = tuple(markers)
        self.offsets = (tuple(offset_block(m) for m in markers) if len(markers) > 1
                        else ("r_e_me",))
        if len(set(self.offsets)) != len(self.offsets):
            raise InputError(f"markers {', '.join(self.markers)}: two give the same block "
                             f"name ({', '.join(self.offsets)}); rename one")
        count = len(self.offsets)
        block = T_ba if isinstance(T_ba, SE3Block) else SE3Block(
            "T_ba", np.eye(4) if T_ba is None else np.asarray(T_ba, float))
        self.blocks: list[Any] = [block, *(VectorBlock(
            name, np.zeros(3), names=_XYZ, units=("m",) * 3,
            prior=Prior(sigma=[MARKER_PRIOR] * 3, mark=None))  # its own: none to mark
            for name in self.offsets)]
        self.kinematics = kinematics
        extra, self.placed = (([], []) if kinematics == "none"
                              else pk.blocks_of(model, arm_base, ee, kinematics, joints))
        self.blocks.extend(extra)
        self.reduction = Reduction()
        self._point: ca.Function | None = None
        if kinematics != "none":
            self._point = pk.point_function(model, arm_base, ee, self.blocks, self.offsets,
                                            self.placed)
            if hold_gauge:
                self.reduction = pk.structural_reduction(model, self._point, self.blocks,
                                                         self.offsets, self.sigma)
                held = self.reduction.held
                self.blocks = [_with_fixed(b, [c for c in held if c.startswith(b.name + ".")])
                               for b in self.blocks]
        self.held_offsets = tuple(c for c in coordinate_names(model)
                                  if f"dq.{c}" in self.reduction.held)
        nv = self.nv
        chosen = count if count > 1 else 0  # one marker: no selector in the data
        placed = self.placed

        def prepare(d: Any) -> Any:
            """From [T_wb (16, column-major), q (nv), r_w_mw (3)]: [p = T_wb^-1 r_w_mw, T_ae(q)
            (top 3x4, column-major)]."""
            T_wb = ca.reshape(d[0:16], 4, 4)
            T_bw = lie.se3_inverse(T_wb)
            p = ca.mtimes(T_bw[:3, :3], d[16 + nv: 19 + nv]) + T_bw[:3, 3]
            if kinematics != "none":  # the chain depends on the offsets: q itself
                return ca.vertcat(p, d[16: 16 + nv], d[19 + nv: 19 + nv + chosen])
            T_ae = fk_expression(model, ee, d[16: 16 + nv], base=arm_base)
            return ca.vertcat(p, ca.reshape(T_ae[:3, :], 12, 1), d[19 + nv: 19 + nv + chosen])

        offsets = self.offsets

        def residual(v: Mapping[str, Any], d: Any) -> Any:
            """T_ba T_ae(q) r_e_mk - T_wb^-1 r_w_mw (m), k the sample's marker (with the
            kinematics: T_ba T_ae(q + dq; P) r_e_mk)."""
            if kinematics != "none":
                w = d[3 + nv: 3 + nv + chosen]
                r_e = (v[offsets[0]] if not chosen else
                       ca.mtimes(ca.horzcat(*(v[name] for name in offsets)), w))
                q = d[3: 3 + nv] + v["dq"]
                return pk.predicted_point(model, arm_base, ee, v, q, r_e, placed) - d[0:3]
            T_ae = ca.vertcat(ca.reshape(d[3:15], 3, 4), ca.DM([[0, 0, 0, 1]]))
            T = ca.mtimes(v["T_ba"], T_ae)
            r_e = (v[offsets[0]] if not chosen else
                   ca.mtimes(ca.horzcat(*(v[name] for name in offsets)), d[15: 15 + chosen]))
            return ca.mtimes(T[:3, :3], r_e) + T[:3, 3] - d[0:3]

        term = Residual("marker", tuple(b.name for b in self.blocks), 19 + nv + chosen, 3,
                        residual,
                        Noise(sigma=[sigma] * 3), loss or Loss(), _XYZ, prepare=prepare,
                        units=("m",) * 3)
        self.problem = Problem(self.blocks, [term], constraints)

    def fk_poses(self, q: np.ndarray) -> np.ndarray:
        Q = np.asarray(q, float).reshape(-1, self.nv)
        out = np.asarray(self.fk.map(len(Q))(Q.T))
        return out.reshape(4, len(Q), 4).transpose(1, 0, 2)

    def _marker_of(self, marker: Any, n: int) -> np.ndarray:
        """Each sample's marker index (N,), checked (none: all the first)."""
        if marker is None:
            if len(self.offsets) > 1:
                raise InputError(f"{len(self.offsets)} markers: give each sample's marker "
                                 "index")
            return np.zeros(n, np.int64)
        k = np.asarray(marker).reshape(-1)
        if k.shape != (n,) or not np.all((k >= 0) & (k < len(self.offsets))):
            raise InputError(f"marker must be (N,) = ({n},) indices in 0..{len(self.offsets) - 1}"
                             f", got shape {k.shape}")
        return k.astype(np.int64)

    def start(self, q: np.ndarray, p_b: np.ndarray, marker: Any = None) -> dict[str, np.ndarray]:
        """The alternating linear start of the module docstring."""
        B = self.fk_poses(q)
        r_ae, C_ae = B[:, :3, 3], B[:, :3, :3]
        n = len(p_b)
        k = self._marker_of(marker, n)
        count = len(self.offsets)
        r_e = np.zeros((count, 3))
        C_ba = np.eye(3)
        for _ in range(START_ROUNDS):
            x = r_ae + np.einsum("nij,nj->ni", C_ae, r_e[k])
            A = np.hstack([x, np.ones((n, 1))])
            sol = np.linalg.lstsq(A, p_b, rcond=None)[0]
            C_ba = project_rotation(sol[:3].T)
            rhs = (p_b - r_ae @ C_ba.T).reshape(-1)
            A2 = np.zeros((n, 3, 3 * count + 3))
            rows = np.einsum("ij,njk->nik", C_ba, C_ae)
            for j in range(count):
                A2[k == j, :, 3 * j: 3 * j + 3] = rows[k == j]
            A2[:, :, 3 * count:] = np.eye(3)
            # the normal equations (3 K + 3 square): the same minimum-norm solution as
            # lstsq of the tall (3 N, 3 K + 3) matrix, without its SVD (a start only)
            M = A2.reshape(3 * n, -1)
            sol2 = np.linalg.lstsq(M.T @ M, M.T @ rhs, rcond=None)[0]
            r_e = sol2[:3 * count].reshape(count, 3)
        r_ba = np.mean(p_b - r_ae @ C_ba.T - np.einsum("ij,njk,nk->ni", C_ba, C_ae, r_e[k]),
                       axis=0)
        return {"T_ba": np.asarray(lie.transform(C_ba, r_ba)),
                **{name: r_e[j] for j, name in enumerate(self.offsets)}}

    def point_jacobian(self, T_ba: np.ndarray, r_e_m: np.ndarray, q: np.ndarray,
                       marker: Any = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The predicted points ``T_ba T_ae(q) r_e_mk`` in {b} (N, 3; m), their derivatives
        (N, 3, 6 + 3 K) and the columns' labels: with ``x = T_ae(q) r_e_mk`` (in {a}) and
        ``T_ba exp(delta)`` on the right, ``[C_ba, -C_ba [x]x]`` for ``T_ba`` and ``C_ba C_ae``
        for the sample's marker's offset (0 for the others)."""
        T_ba = np.asarray(T_ba, dtype=float)
        r_e = np.asarray(r_e_m, dtype=float).reshape(-1, 3)
        B = self.fk_poses(q)
        k = self._marker_of(marker, len(B))
        x = B[:, :3, 3] + np.einsum("nij,nj->ni", B[:, :3, :3], r_e[k])
        C = T_ba[:3, :3]
        J = np.zeros((len(B), 3, 6 + 3 * len(self.offsets)))
        J[:, :, :3] = C
        J[:, :, 3:6] = -C @ np.asarray(lie.so3_hat(x)).reshape(-1, 3, 3)
        rows = C @ B[:, :3, :3]
        for j in range(len(self.offsets)):
            J[k == j, :, 6 + 3 * j: 9 + 3 * j] = rows[k == j]
        names = [f"T_ba.{c}" for c in self.blocks[0].names] + [
            f"{name}.{c}" for name in self.offsets for c in _XYZ]
        return x @ C.T + T_ba[:3, 3], J, names

    def prediction(self, result: Result, q: np.ndarray, marker: Any = None
                   ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """:meth:`point_jacobian` at ``result``'s values; with the kinematics, the points and
        their derivatives by every block's components, by AD
        (:func:`~casadi_calib.calibrations.arm_point_kinematics.point_function`)."""
        if self._point is None:
            r_e = np.stack([np.asarray(result[name].value, dtype=float).ravel()
                            for name in self.offsets])
            return self.point_jacobian(result["T_ba"].value, r_e, q, marker)
        Q = np.asarray(q, float).reshape(-1, self.nv)
        k = self._marker_of(marker, len(Q))
        values = {b.name: result[b.name].value for b in self.blocks}
        p, J = pk.evaluate(self._point, self.blocks, values, Q, k, len(self.offsets))
        return p, J, pk.full_labels(self.blocks)

    def jacobian(self, result: Result, q: np.ndarray, marker: Any = None) -> np.ndarray:
        """``dr_i / d delta`` (N, 3, free components in ``result.labels`` order) at ``result``
        (:meth:`prediction`)."""
        _, J, names = self.prediction(result, q, marker)
        return J[:, :, [names.index(label) for label in result.labels]]

    def solve(self, q: Any, r_w_mw: Any, *, T_wb: Any = None, cov_m: Any = None,
              cov_T_wb: Any = None, gate: Gate = "two-sided",
              noise_dof: float = math.inf, stamps: Any = None, model_error: Any = None,
              max_model_error: Any = (MAX_MODEL_POSITION,), marker: Any = None,
              ) -> PointCalibration:
        """Calibrate on ``q`` (N, nv), marker positions ``r_w_mw`` (N, 3) (m), base poses
        ``T_wb`` (N, 4, 4) (identity: none) and the covariances of the marker (N, 3, 3) and of
        the base (N, 6, 6), if known; ``noise_dof`` the degrees of freedom these were estimated
        with (the smaller of the two, as :meth:`ArmCalibrator.solve`'s), for the fit-quality
        gate's range; ``stamps`` (N,) (s): samples of a moving arm whose noise is correlated in
        time (:mod:`casadi_calib.engine.correlation`). ``model_error``: an isotropic
        unmodelled position error per sample, ``"estimate"`` (REML), a sigma (m; a tuple's
        first entry) or None, and ``max_model_error`` its plausible limit, as
        :meth:`ArmCalibrator.solve`'s. ``marker`` (N,): each sample's marker, an index into
        the calibrator's ``markers``, the samples grouped by marker when ``stamps`` are given
        (several markers only)."""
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
        k = self._marker_of(marker, n)
        start = self.start(Q, p_b, k)
        flat = base.transpose(0, 2, 1).reshape(n, 16)
        raw = np.hstack([flat, Q, P])
        if len(self.offsets) > 1:
            raw = np.hstack([raw, np.eye(len(self.offsets))[k]])
            stamps = None if stamps is None else _series(np.asarray(stamps, float), k)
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
        initial.update({name: start[name] for name in self.offsets})

        def fit(theta: np.ndarray | None, init: Mapping[str, Any], gate: Gate) -> Result:
            return self.problem.solve({"marker": observations(theta)}, nominal=nominal,
                                      initial=init, gate=gate)

        found = _given_model_error(option, theta, POINT_ERROR)
        if self.held_offsets:
            warn("joint offsets held at 0 because the frames absorb them exactly (a gauge, not "
                 f"information): {', '.join('dq.' + c for c in self.held_offsets)}; T_ba "
                 "carries the first joint's, the markers' offsets in {e} the last's",
                 GaugeWarning, stacklevel=2)
        if estimate:
            theta, found, last = _estimate_model_error(
                lambda th, init: fit(th, init, "off"), initial, sensors,
                lambda result: self.jacobian(result, Q, k), POINT_PATTERNS, POINT_ERROR)
            initial = {**initial, **_values_of(last, None)}
        result = fit(theta, initial, gate)
        if found is not None:
            limits = None if max_model_error is None else tuple(max_model_error)[:1]
            result = _with_model_error(result, "marker", found, limits, gate)
            if estimate and theta is not None:
                result = _with_own_uncertainty(
                    result, "marker", sensors + variance.added(theta, POINT_PATTERNS),
                    self.jacobian(result, Q, k), POINT_PATTERNS)
            found = result.model_error["marker"]
        offsets = np.stack([np.asarray(result[name].value, dtype=float).ravel()
                            for name in self.offsets])
        return PointCalibration(
            result, np.asarray(result["T_ba"].value), offsets[0], found,
            offsets if len(self.offsets) > 1 else None,
            None if self.kinematics == "none" else np.asarray(result["dq"].value).ravel(),
            self.held_offsets,
            {j: np.asarray(result[placement_block(j)].value) for j in self.placed},
            self.reduction)


def _series(stamps: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """Each marker's stamps (s) after the previous marker's, ``STAMP_GAP_S`` apart (module
    docstring): the samples grouped by marker, each group's stamps increasing."""
    if np.any(np.diff(marker) < 0):
        raise InputError("stamps with several markers: group the samples by marker")
    out = stamps.astype(float).copy()
    end = -math.inf
    for j in np.unique(marker):
        rows = marker == j
        out[rows] += end + STAMP_GAP_S - stamps[rows][0] if np.isfinite(end) else 0.0
        end = float(out[rows][-1])
    return out

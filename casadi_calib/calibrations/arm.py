"""Arm mount ``T_ba`` and tool ``T_et`` (note sec. 4, eqs. 1, 4, 5).

Per sample i: the arm's joint coordinates ``q_i``, the measured tool pose ``T_wt,i`` and the
base pose ``T_wb,i`` (measured by Vicon with the base zero pose applied, or from the planar base
coordinates (x, y, yaw)). With ``T_ae(q)`` the forward kinematics of a Pinocchio model from the
arm base {a} to the end effector {e}, the residual is the note's pose error (5) of the chain (1):

    r_i = Xi(T_wb,i T_ba T_ae(q_i + dq) T_et, T_wt,i) = log(T_pred^-1 T_wt,i)   (m, rad),

whitened by the covariance of the whole chain's measurements, per sample: with the measured
poses ``T_wt exp(n_t)``, ``T_wb exp(n_b)`` (right perturbations, covariances ``S_t``, ``S_b``
of each window's mean) and ``A_i = T_wb,i^-1 T_wt,i``, to first order

    r_i -> r_i + n_t - Ad(A_i^-1) n_b,     Cov(r_i) = S_t + Ad(A_i^-1) S_b Ad(A_i^-1)^T

(:func:`residual_covariance`; the base's rotation noise times the lever from the base to the
tool dominates it), or by fixed per-message sigmas when no covariance is given.

The arm's own geometry (beyond the note, off by default; ``kinematics``): ``"offsets"`` adds
joint-angle offsets ``dq``, ``"placements"`` also each moving joint's URDF origin ``P_j``
perturbed on the right, ``T_ae(q + dq; P)`` (:mod:`~casadi_calib.calibrations.arm_kinematics`,
which also gives the residual's closed-form Jacobian). Priors, bounds and fixed
components of ``T_ba`` and ``T_et`` are the engine's (pass an
:class:`~casadi_calib.engine.parameters.SE3Block`), and so are extra constraints such as a known
mount height, ``Constraint.named("T_ba.z", equals=0.72)``.

Of these, what the frames and the other parameters absorb exactly (the first joint's offset and
``T_ba``'s rotation about its axis, the first joint's whole placement and ``T_ba``, ...) is not
information: the base-parameter reduction (:mod:`~casadi_calib.calibrations.identifiable`) holds
it at nominal, at random configurations, before any data (``ArmCalibration.reduction``; held
offsets also in ``held_offsets`` and, with ``"offsets"``, a
:class:`~casadi_calib.errors.GaugeWarning`), and at the recorded configurations it names what
those data leave undetermined (an :class:`~casadi_calib.errors.IdentifiabilityWarning`). A
component of ``T_ba`` or ``T_et`` whose 1-sigma exceeds ``WEAK_TRANSLATION`` /
``WEAK_ROTATION`` is named in a :class:`~casadi_calib.errors.WeakParameterWarning`.

The start needs no prior: ``T_ba B_i T_et = A_i`` with ``A_i = T_wb,i^-1 T_wt,i`` and
``B_i = T_ae(q_i)`` is the robot-world/hand-eye equation ``A X = Y B`` (here ``B_i X = Y A_i``
with ``X = T_et``, ``Y = T_ba^-1``), solved linearly as in M. Shah, "Solving the robot-world/
hand-eye calibration problem using the Kronecker product", ASME J. Mechanisms Robotics 5(3),
2013: rotations from the null vector of the stacked ``(I kron R_B) vec R_X - (R_A^T kron I)
vec R_Y = 0``, projected onto SO(3), then translations by linear least squares.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import pickle
import threading
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import arm_kinematics as kin
from casadi_calib.calibrations.arm_kinematics import JointFreedom, KinematicLimits, Kinematics
from casadi_calib.calibrations.chain import planar_base, planar_base_columns, residual_covariance
from casadi_calib.calibrations.hand_eye import (
    START_ADVICE,
    START_ROTATION_RMS,
    PairSums,
    mean_transform,
    pair_sums,
    solve_ax_yb_sums,
    top_rows,
    weakest_axis,
)
from casadi_calib.calibrations.identifiable import (
    CONFIGURATIONS,
    POOR_TOLERANCE,
    Reduction,
    above_limits,
    reduce,
    square_root,
    undetermined,
)
from casadi_calib.engine import blas, variance
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.native.switch import resolve_backend
from casadi_calib.engine.parameters import SE3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate, implausible_model_error, omitted_parameters
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.engine.solve import se3_thresholds
from casadi_calib.errors import (
    ChainWarning,
    DataError,
    FitQualityWarning,
    GaugeWarning,
    IdentifiabilityWarning,
    InputError,
    WeakParameterWarning,
    collecting,
    silenced,
    warn,
)
from casadi_calib.robot.gravity import GravityTorques, Payload
from casadi_calib.robot.kinematics import fk_expression, forward_kinematics
from casadi_calib.robot.model import coordinate_names, describe_joints, random_q

Mode = Literal["both", "T_et", "T_ba"]
SIGMA_POSITION = 5e-4
SIGMA_ROTATION = 1e-3
_SE3 = ("x", "y", "z", "rx", "ry", "rz")
WEAK_TRANSLATION = 0.01
"""A translation of T_ba or T_et with a 1-sigma above this (m) is too weak to be used."""
WEAK_ROTATION = float(np.radians(1.0))
"""A rotation component of T_ba or T_et with a 1-sigma above this (rad) is too weak to use."""
MAX_MODEL_POSITION = 0.01
"""m: an unmodelled error per sample above this is not a robot's own. What arms achieve: pose
repeatability 0.02-0.1 mm (ISO 9283 figures of the makers' data sheets, e.g. UR10 +-0.1 mm),
absolute accuracy before calibration of about 1-5 mm, and the real recordings of issue 27 show
0.26 mm (IRB120 with a Vicon marker) to 2.9-3.6 mm (UR10 with a wrist camera, TIAGo with
Qualisys) per posture: this is about three times the largest."""
MAX_MODEL_ROTATION = float(np.radians(1.0))
"""rad: as :data:`MAX_MODEL_POSITION`, for rotation: a few tenths of a degree per posture on
real arms (issue 28's UR10 example: 0.31 deg), about three times that."""
DATA_CONFIGURATIONS = 5000
HOLD_ROUNDS = 3
"""At most this many re-solves hold kinematic parameters above their limits
(:meth:`ArmCalibrator.solve`); what is still above them after that makes the result weak."""
SCORE_SAMPLES = 64
"""At most this many samples (evenly spaced) enter the score test of left-out joint offsets
(:meth:`ArmCalibrator._joint_structure`): the test stays exact on a subset, and its cost (two
mapped evaluations per sample in CasADi's VM, about 57 us a sample) stays near 4 ms at any N."""
"""At most this many recorded configurations are checked for what they leave undetermined."""
FLANGE_COORDINATES = tuple(f"T_ae[{i},{j}]" for j in range(4) for i in range(3))
"""The samples' ``q`` without a robot model (``model=None``): the measured flange pose
``T_ae``'s top 3x4 rows, column-major (:func:`flange_coordinates`)."""


def evenly_spaced(count: int, at_most: int) -> np.ndarray:
    """Indices of ``count`` samples, or of ``at_most`` of them evenly spaced (first and last
    included) when there are more."""
    if count <= at_most:
        return np.arange(count)
    return np.linspace(0, count - 1, at_most).round().astype(int)


def flange_coordinates(T_ae: Any) -> np.ndarray:
    """Measured flange poses ``T_ae`` (N, 4, 4) as the ``q`` (N, 12) of a calibrator without a
    robot model: their top 3x4 rows, column-major (:data:`FLANGE_COORDINATES`)."""
    T = np.asarray(T_ae, dtype=float).reshape(-1, 4, 4)
    return np.ascontiguousarray(T[:, :3, :].transpose(0, 2, 1).reshape(-1, 12))
@dataclass(frozen=True)
class ArmCalibration:
    """``T_ba`` and ``T_et`` (4x4) from the engine's ``result`` (blocks ``T_ba``, ``T_et`` and,
    when asked for, ``dq`` and ``P_<joint>``); ``start`` holds the values the solver started
    from. ``joint_offsets``: per coordinate (rad or m, ``q_model = q_measured + offset``);
    ``placements``: joint -> its calibrated URDF origin T_parent,child (4x4), with
    ``kinematics="placements"`` only; ``reduction``: the base-parameter reduction (retained,
    held, poor at these data, and the combinations the retained stand for)."""

    result: Result
    T_ba: np.ndarray
    T_et: np.ndarray
    start: dict[str, np.ndarray]
    joint_offsets: np.ndarray | None
    held_offsets: tuple[str, ...] = ()
    placements: dict[str, np.ndarray] = field(default_factory=dict)
    reduction: Reduction = field(default_factory=Reduction)
    model_error: variance.ModelError | None = None
    compliance: np.ndarray | None = None
    """Per coordinate (rad/(N m), or m/N), with ``compliance``: ``q_model = q_measured +
    offset + compliance * tau(q)``, 0 where held."""


ModelErrorOption = Literal["estimate"] | tuple[float, float] | None
"""An unmodelled error per sample: estimated, given as (m, rad) 1-sigma, or none."""
POSE_PATTERNS = np.stack([np.diag([1.0, 1, 1, 0, 0, 0]), np.diag([0.0, 0, 0, 1, 1, 1])])
"""``E_p``, ``E_r``: an isotropic position (m^2) and rotation (rad^2) error of a pose
residual ``[x, y, z, rx, ry, rz]``."""
POSE_ERROR = (("position", "rotation"), ("m", "rad"))


def _model_error_start(option: Any, size: int = 2) -> tuple[bool, np.ndarray | None]:
    """(estimate?, the thetas to weight the first solve with: None for none)."""
    if option is None or option == "none":
        return False, None
    if isinstance(option, str):
        if option != "estimate":
            raise InputError(f"model_error must be 'estimate', a tuple of sigmas or None, "
                             f"got {option!r}")
        return True, None
    sigma = np.asarray(option, dtype=float).ravel()
    if sigma.size != size or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise InputError(f"model_error: {size} sigmas >= 0 expected, got {option!r}")
    return False, sigma**2


def _given_model_error(option: Any, theta: np.ndarray | None,
                       kind: tuple[tuple[str, ...], tuple[str, ...]] = POSE_ERROR
                       ) -> variance.ModelError | None:
    if theta is None or isinstance(option, str):
        return None
    return variance.ModelError(kind[0], kind[1], np.sqrt(theta), "given")


def _estimate_model_error(
    fit: Any, init: Mapping[str, Any], sensors: np.ndarray, jacobian: Any,
    patterns: np.ndarray = POSE_PATTERNS,
    kind: tuple[tuple[str, ...], tuple[str, ...]] = POSE_ERROR,
) -> tuple[np.ndarray, variance.ModelError, Result]:
    """The thetas of ``patterns`` by REML (:mod:`~casadi_calib.engine.variance`): ``fit(theta,
    init) -> Result`` (each solve from the last), ``sensors`` (N, m, m) the samples' own
    covariance, ``jacobian(result) -> (N, m, p)`` the residuals' derivatives by the free
    parameters. Returns the thetas, the :class:`~.variance.ModelError` and the last solve's
    result. The intermediate solves' warnings are not the result's (the final solve, at the
    thetas found, issues its own)."""
    theta = np.zeros(len(patterns))
    step: variance.Step | None = None
    converged = False
    iterations = 0
    with silenced():
        result = fit(theta, init)
        while iterations < variance.MAX_ITERATIONS:
            iterations += 1
            with blas.one_thread():
                raw = np.asarray(result.residuals[next(iter(result.residuals))].raw_after)
                step = variance.reml_step(raw, sensors + variance.added(theta, patterns),
                                          jacobian(result), result.covariance, patterns, theta)
            old, theta = theta, step.theta
            if not step.moved(old):
                converged = True
                break
            result = fit(theta, _values_of(result, None))
    assert step is not None
    std = np.sqrt(np.abs(np.diag(np.linalg.pinv(step.information))))
    found = variance.ModelError(kind[0], kind[1], np.sqrt(theta), "estimated", std,
                                step.redundancy, iterations, converged)
    return theta, found, result


def _with_model_error(result: Result, term: str, found: variance.ModelError,
                      limits: Sequence[float | None] | None, gate: Gate) -> Result:
    """``result`` carrying ``found``, suspect when it is implausible (above ``limits``, unless
    the gate is off)."""
    if limits is not None and gate != "off" and found.source == "estimated":
        found = dataclasses.replace(found, limits=tuple(limits))
    result = dataclasses.replace(result, model_error={term: found})
    message = implausible_model_error(found)
    if message is None:
        return result
    warn(message, FitQualityWarning, stacklevel=3)
    return dataclasses.replace(result, status="suspect", messages=(*result.messages, message))


def _with_own_uncertainty(result: Result, term: str, covariance: np.ndarray,
                          jacobian: np.ndarray, patterns: np.ndarray = POSE_PATTERNS) -> Result:
    """``result`` whose 1-sigma carry the uncertainty of its estimated unmodelled error
    (``result.model_error[term]``): each free component's variance times
    :func:`~casadi_calib.engine.variance.inflation`'s factor (1 when nothing was estimated
    above 0), the factors' range in the record. ``covariance`` (N, m, m): the samples' as the
    final fit weighted them; ``jacobian`` (N, m, p): the residuals' derivatives there."""
    found = result.model_error.get(term)
    if found is None or found.source != "estimated":
        return result
    with blas.one_thread():
        f = variance.inflation(jacobian, covariance, result.fit_covariance, patterns,
                               found.sigma**2, found.dof)
    root = np.sqrt(f)
    found = dataclasses.replace(found, sigma_factor=(float(root.min()), float(root.max())),
                                variance_factors=f)
    return dataclasses.replace(result.with_variance_factors(f),
                               model_error={**result.model_error, term: found})


def _values_of(result: Result, blocks: Sequence[Any] | None) -> dict[str, np.ndarray]:
    """Start values from a result: every block with a free component."""
    names = None if blocks is None else {b.name for b in blocks if len(b.free)}
    return {name: np.asarray(b.value) for name, b in result.blocks.items()
            if (names is None and len(b.components) > len(b.fixed))
            or (names is not None and name in names)}


def _bare(result: Result) -> ArmCalibration:
    """An :class:`ArmCalibration` of ``result`` alone, for :meth:`ArmCalibrator.prediction`."""
    return ArmCalibration(result, result["T_ba"].value, result["T_et"].value, {}, None)


def _top(T: Any) -> Any:
    """The top 3x4 rows of a transform, column-major (12)."""
    return ca.reshape(T[0:3, :], 12, 1)


def _pose(v: Any) -> Any:
    """The transform whose top 3x4 rows are ``v`` (12, column-major); the bottom row is the
    constant [0 0 0 1], so products with it cost no more than the rotation and translation."""
    return ca.vertcat(ca.reshape(v, 3, 4), ca.DM([[0, 0, 0, 1]]))


def _rigid(T: Any) -> Any:
    """``T`` (4x4) with its bottom row the constant [0 0 0 1]: a block's value holds it as
    symbols (its numbers are exactly 0 and 1, so the products are the same without them)."""
    return _pose(_top(T))


def _poses(top: np.ndarray) -> np.ndarray:
    """Transforms (N, 4, 4) from their top 3x4 rows, column-major (N, 12)."""
    T = np.zeros((len(top), 4, 4))
    T[:, :3, :] = top.reshape(-1, 4, 3).transpose(0, 2, 1)
    T[:, 3, 3] = 1.0
    return T


def _rigidity_defect(T: Any) -> Any:
    """``|C^T C - I|^2 + |T[3, :] - [0, 0, 0, 1]|^2`` (Frobenius), plus 1 when ``det C <= 0``,
    of a symbolic transform T (4 x 4): 0 for a rigid transform, and summed over samples at most
    ``UNIT_TOLERANCE^2`` only if every entry of every sample's ``C^T C - I`` and bottom row is
    within ``UNIT_TOLERANCE`` (what :func:`casadi_calib.lie.as_transforms` checks, which
    names the first that is not when the sum is larger)."""
    C = T[0:3, 0:3]
    E = ca.mtimes(C.T, C) - ca.DM.eye(3)
    bottom = T[3, :] - ca.DM([[0, 0, 0, 1]])
    return ca.sumsqr(E) + ca.sumsqr(bottom) + ca.if_else(ca.det(C) > 0, 0, 1)


RIGIDITY_TOLERANCE = lie.UNIT_TOLERANCE**2
"""The summed :func:`_rigidity_defect` of the samples' T_wb and T_wt above which their
matrices are checked one by one (:func:`casadi_calib.lie.as_transforms`)."""


def _base_poses(T_wb: np.ndarray | None, q_b: Any, n: int) -> np.ndarray:
    """The base poses (N, 4, 4): ``T_wb`` when measured, else from ``q_b``, else the
    identity."""
    if T_wb is not None:
        return T_wb
    if q_b is not None:
        return planar_base(q_b)
    return np.broadcast_to(np.eye(4), (n, 4, 4)).copy()


def _as_block(name: str, value: Any, known: bool) -> SE3Block:
    if isinstance(value, SE3Block):
        if value.name != name:
            raise InputError(f"the block for {name} must be named {name!r}, got {value.name!r}")
        if not known:
            return value
        return SE3Block(name, value.nominal, fixed=_SE3)
    if value is None:
        if known:
            raise InputError(f"{name} is known in this mode: give its value")
        return SE3Block(name, np.eye(4))
    return SE3Block(name, value, fixed=_SE3 if known else ())


def _free_nominal(block: SE3Block) -> bool:
    """True when the nominal value carries no information (no prior, bounds or fixed parts):
    the closed-form start may then replace it."""
    return (
        block.prior is None
        and not block.fixed
        and not np.any(np.isfinite(block.lower))
        and not np.any(np.isfinite(block.upper))
    )


def _kinematics(
    model: Any,
    arm_base: str,
    ee: str,
    kinematics: Kinematics | None,
    joint_offsets: bool | Sequence[str],
) -> tuple[Kinematics, list[str]]:
    """The kinematics asked for and the coordinates given an offset: all of those on the chain
    {a} -> {e} by default (``joint_offsets=True``, ``"offsets"``); a coordinate off it does not
    move {e} in {a} and has no offset to estimate (:func:`off_chain_joints`)."""
    names = coordinate_names(model)
    on_chain = chain_coordinates(model, arm_base, ee)
    if kinematics is not None and kinematics not in kin.KINEMATICS:
        raise InputError(
            f"kinematics must be one of {', '.join(kin.KINEMATICS)}, got {kinematics!r}"
        )
    if joint_offsets is False:
        chosen: list[str] = []
    elif joint_offsets is True:
        chosen = on_chain
    else:
        chosen = list(joint_offsets)
        unknown = [c for c in chosen if c not in names]
        if unknown:
            raise InputError(f"joint_offsets: unknown coordinates {unknown}; model has {names}")
    if kinematics is None:
        return ("offsets" if chosen else "none"), chosen
    if chosen and kinematics != "offsets":
        raise InputError(
            f"joint_offsets is the spelling of kinematics 'offsets', not {kinematics!r}: give one"
        )
    if kinematics == "offsets":
        return kinematics, chosen or on_chain
    if kinematics == "placements":
        return kinematics, kin.moving_joints(model, arm_base, ee)
    return kinematics, []


def _compliant(model: Any, arm_base: str, ee: str, compliance: bool | Sequence[str]
               ) -> list[str]:
    """The coordinates given a compliance: those on the chain {a} -> {e} (True), the ones
    listed, or none (False)."""
    if compliance is False:
        return []
    on_chain = chain_coordinates(model, arm_base, ee)
    if compliance is True:
        return on_chain
    chosen = list(compliance)
    unknown = [c for c in chosen if c not in on_chain]
    if unknown:
        raise InputError(f"compliance: {unknown} are not coordinates of the joints between "
                         f"{arm_base!r} and {ee!r} ({', '.join(on_chain)})")
    return chosen


def chain_coordinates(model: Any, arm_base: str, ee: str) -> list[str]:
    """The coordinates (:func:`~casadi_calib.robot.model.coordinate_names`) of the joints between
    {a} and {e}, in the model's order."""
    chain = kin.moving_joints(model, arm_base, ee)
    return [c for c in coordinate_names(model)
            if any(c == j or c.startswith(j + "/") for j in chain)]


def off_chain_joints(model: Any, arm_base: str, ee: str) -> tuple[str, ...]:
    """The moving joints of the model not between {a} and {e} (a mobile base, casters, wheels,
    a head, the fingers): their motion does not move {e} in {a}, so the arm's kinematics have
    nothing of theirs to estimate."""
    chain = set(kin.moving_joints(model, arm_base, ee))
    return tuple(s.name for s in describe_joints(model) if s.name not in chain)


def _free_labels(blocks: Sequence[Any]) -> list[str]:
    return [f"{b.name}.{b.names[i]}" for b in blocks for i in b.free]


def _with_fixed(block: Any, labels: Sequence[str]) -> Any:
    """``block`` with the components named by ``labels`` (``"<block>.<component>"``) fixed."""
    extra = [c.split(".", 1)[1] for c in labels]
    if not extra:
        return block
    fixed = [c for c in block.names if c in block.fixed or c in extra]
    if isinstance(block, SE3Block):
        side: Literal["right", "left"] = "left" if block.side == "left" else "right"
        return SE3Block(block.name, block.nominal, side=side, fixed=fixed,
                        lower=list(block.lower), upper=list(block.upper), prior=block.prior)
    return VectorBlock(block.name, block.nominal, names=block.names, units=block.units,
                       fixed=fixed, lower=list(block.lower), upper=list(block.upper),
                       prior=block.prior)


class ArmCalibrator:
    """The arm calibration problem, built once and solved on any number of data sets.

    ``model``: Pinocchio model whose coordinates are the samples' ``q`` (``model.nv``); ``arm_base``
    and ``ee`` name the frames {a} and {e}. ``model=None``: no robot model, the samples' ``q``
    are the measured flange poses ``T_ae`` themselves (a controller's own forward kinematics,
    :func:`flange_coordinates`), ``T_ae(q) = q``, and ``kinematics`` must be ``"none"``.
    ``mode``: estimate ``"both"`` transforms, only
    ``"T_et"`` (``T_ba`` known) or only ``"T_ba"`` (``T_et`` known). ``T_ba``/``T_et``: a 4x4 value
    (nominal, or the known value) or an :class:`SE3Block` carrying priors, bounds and fixed
    components. ``kinematics``: ``"none"``, ``"offsets"`` (an angle offset per coordinate of
    the joints between {a} and {e}) or ``"placements"`` (per joint between {a} and {e}: its
    origin, block ``P_<joint>``, and its offset); ``joint_offsets``: True is ``"offsets"``, a
    list of coordinate names a subset. Joints off that chain are named once
    (:attr:`off_chain`, a :class:`~casadi_calib.errors.ChainWarning`), never as a gauge.
    ``joints``: joint name -> :class:`JointFreedom` (components held fixed, priors). What the
    frames and the others absorb is held at nominal unless ``hold_gauge=False``
    (:mod:`~casadi_calib.calibrations.identifiable`). ``constraints``: engine constraints on the
    blocks (e.g. a known height). ``weak``: (m, rad) 1-sigma above which a component of T_ba or
    T_et is named weak, None for no check. ``limits``: the 1-sigma above which a retained
    kinematic parameter is held at nominal and the problem solved again without it (with
    ``hold_gauge``; a component with a prior, or any with ``hold_gauge=False``, is named weak
    instead), None for no check (:class:`~.arm_kinematics.KinematicLimits`).
    ``compliance``: True estimates a compliance ``c_j`` (rad/(N m)) per coordinate on the chain
    {a} -> {e} (a list: those coordinates), block ``c``: the joint deflects by ``c_j tau_j(q)``,
    ``tau`` the gravity torque of the model's links and ``payload`` (a point mass carried by
    {e}) at each sample's recorded ``q`` (:mod:`casadi_calib.robot.gravity`, numeric, data per
    sample), i.e. ``T_ae(q + dq + c * tau; P)``, with any ``kinematics``; the base-parameter
    reduction holds the compliances the configurations cannot determine (a joint whose torque
    is 0 or does not vary, e.g. the first joint's about a vertical axis).
    ``backend``, ``threads``: the engine's (:class:`~casadi_calib.engine.problem.Problem`)."""

    def __init__(
        self,
        model: Any,
        *,
        arm_base: str = "arm_base",
        ee: str = "ee",
        mode: Mode = "both",
        T_ba: Any = None,
        T_et: Any = None,
        joint_offsets: bool | Sequence[str] = False,
        kinematics: Kinematics | None = None,
        joints: Mapping[str, JointFreedom] | None = None,
        compliance: bool | Sequence[str] = False,
        payload: Payload | None = None,
        constraints: Sequence[Constraint] = (),
        sigma_position: float = SIGMA_POSITION,
        sigma_rotation: float = SIGMA_ROTATION,
        loss: Loss | None = None,
        hold_gauge: bool = True,
        weak: tuple[float, float] | None = (WEAK_TRANSLATION, WEAK_ROTATION),
        limits: KinematicLimits | None = KinematicLimits(),  # noqa: B008 (frozen, immutable)
        backend: str = "auto",
        threads: int | None = None,
    ) -> None:
        if mode not in ("both", "T_et", "T_ba"):
            raise InputError(f"mode must be 'both', 'T_et' or 'T_ba', got {mode!r}")
        if limits is not None:
            limits.check()
        self.limits = limits
        self.model = model
        self.mode = mode
        self.sigma_position = float(sigma_position)
        self.sigma_rotation = float(sigma_rotation)
        self.flange = model is None
        """No robot model: ``q`` is the measured flange pose (:func:`flange_coordinates`)."""
        if self.flange and (kinematics not in (None, "none") or joint_offsets or compliance):
            raise InputError(
                "kinematics need a robot model, and so does compliance: with measured flange "
                "poses (model None) only kinematics 'none'"
            )
        self.coordinates: tuple[str, ...] = (
            FLANGE_COORDINATES if self.flange else tuple(coordinate_names(model)))
        self.nv = len(FLANGE_COORDINATES) if self.flange else int(model.nv)

        def fk_of(q: Any) -> Any:
            """T_ae(q) (4x4): the model's forward kinematics, or the measured pose itself."""
            if self.flange:
                return _pose(q)
            return fk_expression(model, ee, q, base=arm_base)

        if self.flange:
            flange_q = ca.SX.sym("q", self.nv)
            self.fk = ca.Function("T_ae", [flange_q], [fk_of(flange_q)])
        else:
            self.fk = forward_kinematics(model, ee, base=arm_base)
        self._fk_maps: dict[int, ca.Function] = {}
        self.blocks: list[Any] = [
            _as_block("T_ba", T_ba, known=mode == "T_et"),
            _as_block("T_et", T_et, known=mode == "T_ba"),
        ]
        names = self.coordinates
        self.kinematics, chosen = (
            ("none", []) if self.flange
            else _kinematics(model, arm_base, ee, kinematics, joint_offsets))
        self.offsets = self.kinematics != "none"
        """The coordinates are parameters of the residual (offsets, placements or
        compliances estimated), not only the forward kinematics' input."""
        self.placed = (
            kin.moving_joints(model, arm_base, ee) if self.kinematics == "placements" else []
        )
        dq_block, placement_blocks = (
            (None, []) if self.flange
            else kin.parameter_blocks(model, arm_base, ee, self.kinematics, chosen, joints))
        compliant = _compliant(model, arm_base, ee, compliance) if not self.flange else []
        self.torques: GravityTorques | None = None
        """``tau(q)`` (N, nv) of the gravity the compliances deflect under, with
        ``compliance``."""
        if compliant:
            self.torques = GravityTorques(model, ee, payload)
            if not self.torques.mass_kg > 0:
                raise InputError("compliance needs a gravity torque: the robot model's links "
                                 "have no mass and no payload is given (its mass_kg > 0)")
            self.offsets = True
            if dq_block is None:
                dq_block = kin.held_offsets_block(model)
        if dq_block is not None:
            self.blocks.append(dq_block)
        self.blocks.extend(placement_blocks)
        if compliant:
            self.blocks.append(kin.compliance_block(model, compliant))
        sigma = [sigma_position] * 3 + [sigma_rotation] * 3
        self.sigma = np.array(sigma)
        use_chain = self.offsets and kin.closed_form_supported(model, arm_base, ee)
        closed = all(getattr(b, "side", "right") == "right" for b in self.blocks[:2]) and (
            use_chain or not self.offsets
        )
        block_names = tuple(b.name for b in self.blocks)
        placed = self.placed
        self.compliant = bool(compliant)
        """Compliances estimated: each sample carries its gravity torques ``tau`` (nv)."""

        def predict(v: Mapping[str, Any], q: Any) -> Any:
            """T_ba T_ae(q; P) T_et, ``q`` with the offsets and deflections added."""
            if use_chain:
                return kin.tool_pose(model, arm_base, ee, v, q, placed)
            return ca.mtimes([v["T_ba"], fk_of(q), v["T_et"]])

        def chain_columns(v: Mapping[str, Any], q: Any, tau: Any = None) -> tuple[Any, Any]:
            return kin.columns(model, arm_base, ee, v, q, block_names, placed, tau)

        self._predict_expression = predict
        self._prediction: ca.Function | None = None
        self._tool_function: ca.Function | None = None
        self._offsets_function: ca.Function | None = None
        self._nominal_jacobian: ca.Function | None = None
        self.reduction = Reduction(tuple(_free_labels(self.blocks[:2])))
        if self.offsets:
            self._nominal_jacobian = kin.nominal_jacobian(
                self.blocks, self.nv, predict, chain_columns if closed else None
            )
            if hold_gauge:
                self.reduction = self._reduce()
                self.blocks = [
                    _with_fixed(b, [c for c in self.reduction.held if c.startswith(b.name + ".")])
                    for b in self.blocks
                ]
        self.held_offsets: tuple[str, ...] = tuple(
            c for c in names if f"dq.{c}" in self.reduction.held
        )
        self.off_chain: tuple[str, ...] = (
            off_chain_joints(model, arm_base, ee) if self.offsets else ())
        """Joints not between {a} and {e}, when the kinematics are estimated: named once, in
        a :class:`~casadi_calib.errors.ChainWarning`, never as a gauge."""
        self.chain = (arm_base, ee)
        """The frames {a} and {e} the calibrated chain runs between."""
        self.weak = (
            None
            if weak is None
            else {
                b.name: se3_thresholds(*weak) for b in self.blocks[:2] if len(b.free)
            }
        )
        nv, offsets, torques = self.nv, self.offsets, self.compliant

        def prepare(d: Any) -> Any:
            """From the sample d = [T_wb (16, column-major), q (the model's coordinates), T_wt
            (16, column-major)[, tau (nv) with compliances]], once per solve: [A = T_wb^-1 T_wt,
            then T_ae(q)] (each the top 3x4 rows, column-major), or [A, q[, tau]] when the
            kinematics are estimated."""
            T_wb = ca.reshape(d[0:16], 4, 4)
            q = d[16 : 16 + nv]
            T_wt = ca.reshape(d[16 + nv : 32 + nv], 4, 4)
            A = ca.mtimes(lie.se3_inverse(T_wb), T_wt)
            B = q if offsets else _top(fk_of(q))
            if torques:
                return ca.vertcat(_top(A), B, d[32 + nv : 32 + 2 * nv])
            return ca.vertcat(_top(A), B)

        def effective(v: Mapping[str, Any], d: Any) -> Any:
            """q + dq (+ c * tau) of a prepared sample."""
            tau = d[12 + nv : 12 + 2 * nv] if torques else None
            return kin.deflected(v, d[12 : 12 + nv], tau), tau

        def summary(d: Any, prepared: Any) -> Any:
            """Summed over the samples as they are prepared: the closed-form start's
            :class:`.hand_eye.PairSums` of ``T_ae,i X = Y A_i`` (``P`` column-major, then the
            sums of the top rows of A and of T_ae), unless the kinematics are estimated, and
            the poses' rigidity defect (:func:`_rigidity_defect`) of T_wb and T_wt."""
            defect = _rigidity_defect(ca.reshape(d[0:16], 4, 4)) + _rigidity_defect(
                ca.reshape(d[16 + nv : 32 + nv], 4, 4)
            )
            if offsets:
                return defect
            top_A, top_B = prepared[12:24], prepared[0:12]  # hand-eye: A = T_ae, B = A here
            P = ca.mtimes(top_A[0:9], ca.vertcat(top_A[9:12], top_B).T)
            return ca.vertcat(ca.reshape(P, -1, 1), top_B, top_A, defect)

        def residual(v: Mapping[str, Any], d: Any) -> Any:
            """Xi(T_wb T_ba T_ae(q + dq; P) T_et, T_wt), eq. (5) of the chain (1), computed as
            Xi(T_ba T_ae T_et, A) with A = T_wb^-1 T_wt (the same number: T_wb cancels); the
            residual [x, y, z, rx, ry, rz] in m and rad."""
            A = _pose(d[0:12])
            if offsets:
                return lie.pose_error(predict(v, effective(v, d)[0]), A)
            X = ca.mtimes(_pose(d[12:24]), _rigid(v["T_et"]))  # as jacobian(): one log for both
            return lie.pose_error(ca.mtimes(_rigid(v["T_ba"]), X), A)

        def jacobian(v: Mapping[str, Any], d: Any) -> Any:
            """d e / d(delta_ba, delta_et[, delta_dq, delta_P...]) for right perturbations:
            T_pred exp(u) with u = Ad(X^-1) delta_ba + delta_et (X = T_ae T_et) and the joints'
            columns (:mod:`~casadi_calib.calibrations.arm_kinematics`), so de = -Jl^-1(e) u."""
            A = _pose(d[0:12])
            if offsets:
                T_pred, du = chain_columns(v, *effective(v, d))
                _, Jl_inv = lie.pose_error_and_left_jacobian_inverse(T_pred, A)
                return ca.mtimes(-Jl_inv, du)
            X = ca.mtimes(_pose(d[12:24]), _rigid(v["T_et"]))
            _, Jl_inv = lie.pose_error_and_left_jacobian_inverse(ca.mtimes(_rigid(v["T_ba"]), X), A)
            # -Jl^-1 = [[G, N], [0, G]] and Ad(X^-1) = [[C^T, u^ C^T], [0, C^T]], u = -C^T r:
            # their product [[G C^T, (G u^ + N) C^T], [0, G C^T]] in three 3x3 products.
            J_inv = -Jl_inv
            G, N = J_inv[0:3, 0:3], J_inv[0:3, 3:6]
            C_t = X[0:3, 0:3].T
            GC = ca.mtimes(G, C_t)
            GuN = ca.mtimes(G, lie.so3_hat(-ca.mtimes(C_t, X[0:3, 3]))) + N
            zero = ca.DM.zeros(3, 3)
            J_ba = ca.vertcat(ca.horzcat(GC, ca.mtimes(GuN, C_t)), ca.horzcat(zero, GC))
            return ca.horzcat(J_ba, J_inv)

        term = Residual(
            "tool",
            tuple(b.name for b in self.blocks),
            32 + nv + (nv if torques else 0),
            6,
            residual,
            Noise(sigma=sigma),
            loss or Loss(),
            _SE3,
            jacobian=jacobian if closed else None,
            prepare=prepare,
            summary=summary,
            units=("m",) * 3 + ("rad",) * 3,
        )
        self.problem = Problem(self.blocks, [term], constraints, backend=backend, threads=threads)
        self._term, self._constraints = term, tuple(constraints)
        self._backend, self._threads = backend, threads
        self.hold_gauge = hold_gauge
        self._holding: dict[tuple[str, ...], Problem] = {}

    def held_by_data(self, q: np.ndarray) -> tuple[str, ...]:
        """The kinematic parameters (offsets, placements) the recorded configurations ``q``
        cannot determine: the base-parameter reduction's test at the blocks' nominal values,
        without the priors (:func:`~casadi_calib.calibrations.identifiable.undetermined`); the
        solve holds them at nominal rather than estimate them from a prior alone. Empty unless
        the kinematics are estimated and the gauge is held."""
        if self._nominal_jacobian is None or not self.hold_gauge:
            return ()
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        Q = Q[evenly_spaced(len(Q), DATA_CONFIGURATIONS)]
        labels = self._labels()
        frames = [c for c in labels if c.startswith(("T_ba.", "T_et."))]
        with blas.one_thread():
            poor = undetermined(self._whitened(Q), labels, frames)
        return tuple(c for c in poor if c not in frames)

    def _limits(self, result: Result, holdable: bool,
                torques: Mapping[str, float] | None = None) -> dict[str, float]:
        """label -> limit (m or rad; a compliance's rad/(N m)) of the kinematic components
        free in ``result``; ``holdable``: only those the solve may hold (no prior, the gauge
        held). A compliance ``c_j`` is limited by its deflection: its 1-sigma times the
        recording's largest ``|tau_j|`` (``torques``, by label) against the offsets' limit,
        ``limit = offset / max |tau_j|``: a deflection known worse than an offset is useless."""
        if self.limits is None or not self.offsets:
            return {}
        priors = self._prior_rows(list(result.labels))
        out = {}
        for label in result.labels:
            if label.startswith(("T_ba.", "T_et.")):
                continue
            if holdable and (label in priors or not self.hold_gauge):
                continue
            if label.startswith(kin.COMPLIANCE + "."):
                largest = (torques or {}).get(label, 0.0)
                if largest > 0:
                    unit = "m" if self._unit(label) == "m/N" else "rad"
                    out[label] = self.limits.of("dq." + label[2:], unit) / largest
                continue
            out[label] = self.limits.of(label, self._unit(label))
        return out

    def _unit(self, label: str) -> str:
        """"m" or "rad": the unit of a free component's label."""
        name, component = label.split(".", 1)
        block = next(b for b in self.blocks if b.name == name)
        return str(block.units[list(block.names).index(component)])

    def _sigma_text(self, label: str, sigma: float,
                    torques: Mapping[str, float] | None = None) -> str:
        """``label (1-sigma 3.07e+03 mm > 1 mm)``; a compliance's as the deflection at its
        largest torque."""
        if label.startswith(kin.COMPLIANCE + "."):
            largest = (torques or {}).get(label, 0.0)
            prismatic = self._unit(label) == "m/N"
            scale, unit = (1e3, "mm") if prismatic else (math.degrees(1.0), "deg")
            limit = (self.limits.of("dq." + label[2:], "m" if prismatic else "rad")
                     if self.limits else math.nan)
            return (f"{label} (1-sigma {sigma:.3g} {self._unit(label)}, a deflection of "
                    f"{scale * sigma * largest:.3g} {unit} at its largest torque "
                    f"{largest:.3g} {'N' if prismatic else 'N m'} > {scale * limit:.3g} {unit})")
        scale, unit = (1e3, "mm") if self._unit(label) == "m" else (math.degrees(1.0), "deg")
        limit = self.limits.of(label, self._unit(label)) if self.limits else math.nan
        return f"{label} (1-sigma {scale * sigma:.3g} {unit} > {scale * limit:.3g} {unit})"

    def _torque_scale(self, q: np.ndarray) -> dict[str, float]:
        """``c.<coordinate>`` -> the largest ``|tau|`` (N m, or N) of the recording ``q``;
        empty without compliances."""
        if not self.compliant:
            return {}
        largest = np.abs(self.gravity_torques(q)).max(axis=0)
        return {f"{kin.COMPLIANCE}.{c}": float(t)
                for c, t in zip(self.coordinates, largest, strict=True)}

    def _to_hold(self, result: Result, torques: Mapping[str, float] | None = None
                 ) -> dict[str, float]:
        """The kinematic components to hold because their 1-sigma exceeds their limit
        (:func:`~casadi_calib.calibrations.identifiable.above_limits`, at ``result``'s
        covariance): label -> that 1-sigma."""
        limits = self._limits(result, holdable=True, torques=torques)
        if not limits:
            return {}
        return above_limits(result.covariance, result.labels, limits)

    def _with_weak_kinematics(self, result: Result,
                              torques: Mapping[str, float] | None = None) -> Result:
        """``result`` weak, naming each kinematic component still above its limit (one with a
        prior, or with ``hold_gauge=False``, or after :data:`HOLD_ROUNDS`)."""
        limits = self._limits(result, holdable=False, torques=torques)
        std = np.sqrt(np.abs(np.diag(np.asarray(result.covariance, dtype=float))))
        over = [(c, float(std[k])) for k, c in enumerate(result.labels)
                if c in limits and not std[k] <= limits[c]]
        if not over:
            return result
        message = ("kinematic parameters above their limits (weakly determined): "
                   + ", ".join(self._sigma_text(c, s, torques) for c, s in over)
                   + "; record postures that move these joints further (`casadi-calib plan`), "
                   "or hold them ([parameters.joints.<joint>] fixed)")
        warn(message, WeakParameterWarning, stacklevel=3)
        return dataclasses.replace(result, weak=(*result.weak, *(c for c, _ in over)),
                                   messages=(*result.messages, message))

    def _problem_holding(self, held: tuple[str, ...]) -> Problem:
        """The problem with ``held`` (labels) fixed at nominal too (built once per held
        set)."""
        if held not in self._holding:
            blocks = [_with_fixed(b, [c for c in held if c.startswith(b.name + ".")])
                      for b in self.blocks]
            self._holding[held] = Problem(blocks, [self._term], self._constraints,
                                          backend=self._backend, threads=self._threads)
        return self._holding[held]

    def _joint_structure(self, result: Result, q: np.ndarray, covariance: np.ndarray) -> Result:
        """``result``, suspect when its residuals follow the joint angles: Rao's score test of
        joint offsets left out of the model (:func:`~casadi_calib.engine.quality.
        omitted_parameters`; what the frames absorb, the first and last joints', has no
        score), at the weights of the fit (``covariance`` (N, 6, 6), the unmodelled error
        included: structure it cannot absorb).

        At most :data:`SCORE_SAMPLES` evenly spaced samples ``s`` are scored: with the fit's
        covariance ``P`` of all samples, ``r = (I - A P A^T W) e``, so the subset's score
        ``B_s^T W_s r_s`` has the variance ``B_s^T W_s B_s - X P X^T``, ``X = B_s^T W_s A_s``:
        the same formula on the subset's rows, a valid test whose power grows with the subset
        (a 0.01 rad offset scores far above its quantile with a few dozen samples)."""
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        raw = np.asarray(result.residuals["tool"].raw_after)
        pick = evenly_spaced(len(Q), SCORE_SAMPLES)
        Q, raw, covariance = Q[pick], raw[pick], np.asarray(covariance)[pick]
        with blas.one_thread():
            A = self.prediction(_bare(result), Q)[1]
            B = self._offset_columns(result, Q)
            names = tuple(f"dq.{c}" for c in coordinate_names(self.model))
            stat, rank, limit, own = omitted_parameters(raw, covariance, A,
                                                     result.fit_covariance, B, names)
        if stat <= limit:
            return result
        largest = ", ".join(f"{name} ({z:.3g} sigma)" for z, name in own[:3])
        message = (f"fit quality suspect: the residuals follow the joint angles (score test of "
                   f"joint offsets left out of the model: {stat:.4g} for {rank} dof, above its "
                   f"99.9 % quantile {limit:.4g}; largest {largest}): structure the unmodelled "
                   "error cannot absorb; check the joints' zero positions and their order, or "
                   'estimate them ([options] kinematics = "offsets")')
        warn(message, FitQualityWarning, stacklevel=3)
        return dataclasses.replace(result, status="suspect",
                                   messages=(*result.messages, message))

    def _offset_columns(self, result: Result, q: np.ndarray) -> np.ndarray:
        """``du / d dq`` (N, 6, nv): the predicted pose's right perturbation per joint offset,
        ``T_bt(q + dq) = T_bt(q) exp(u)``, at ``result``'s frames."""
        if self._offsets_function is None:
            qs, dq = ca.SX.sym("q", self.nv), ca.SX.sym("dq", self.nv)
            syms = {"T_ba": ca.SX.sym("T_ba", 4, 4), "T_et": ca.SX.sym("T_et", 4, 4)}
            T0 = self._predict_expression(syms, qs)
            T1 = self._predict_expression(syms, qs + dq)
            u = ca.jacobian(lie.se3_log(ca.mtimes(lie.se3_inverse(T0), T1)), dq)
            u = ca.substitute(u, dq, ca.DM.zeros(self.nv))
            self._offsets_function = ca.Function("offsets", [qs, *syms.values()], [u])
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        U = self._offsets_function.map(len(Q))(Q.T, ca.DM(result["T_ba"].value),
                                                ca.DM(result["T_et"].value))
        return np.asarray(U).reshape(6, len(Q), self.nv).transpose(1, 0, 2)

    def _whitened(self, q: np.ndarray) -> np.ndarray:
        """The whitened, noise-free Jacobian ``W de/d delta`` of all free components (columns,
        :meth:`_labels` order) at the blocks' nominal values, rows 6 per configuration."""
        assert self._nominal_jacobian is not None
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        mapped = self._nominal_jacobian.map(len(Q))
        J = np.asarray(mapped(Q.T, self.gravity_torques(Q).T) if self.compliant
                       else mapped(Q.T))  # 6 x (N * nt)
        nt = J.shape[1] // len(Q)
        J = J.reshape(6, len(Q), nt).transpose(1, 0, 2).reshape(-1, nt)
        J = J / np.tile(self.sigma, len(Q))[:, None]
        return J[:, self._free_columns()]

    def _free_columns(self) -> list[int]:
        out: list[int] = []
        offset = 0
        for b in self.blocks:
            out.extend(offset + i for i in b.free)
            offset += b.tangent_dim
        return out

    def _labels(self) -> list[str]:
        return _free_labels(self.blocks)

    def _prior_rows(self, labels: Sequence[str]) -> dict[str, float]:
        """label -> 1/sigma of the free components with a prior (the diagonal of its square-root
        information)."""
        rows: dict[str, float] = {}
        for b in self.blocks:
            if b.prior_sqrt_info is None:
                continue
            for i in b.free:
                w = float(np.asarray(b.prior_sqrt_info)[i, i])
                if w > 0 and f"{b.name}.{b.names[i]}" in labels:
                    rows[f"{b.name}.{b.names[i]}"] = w
        return rows

    def _reduce(self) -> Reduction:
        """The base set at :data:`~casadi_calib.calibrations.identifiable.CONFIGURATIONS`
        random configurations (seed 0): frames first, offsets before placements on ties."""
        rng = np.random.default_rng(0)
        Q = np.stack([random_q(self.model, rng) for _ in range(CONFIGURATIONS)])
        labels = self._labels()
        frames = [c for c in labels if c.startswith(("T_ba.", "T_et."))]
        rank = {c: 0 if c.startswith("dq.") else 2 if c.startswith(kin.COMPLIANCE + ".")
                else 1 for c in labels}
        return reduce(self._whitened(Q), labels, frames, self._prior_rows(labels), rank)

    def poorly_determined(self, q: np.ndarray) -> tuple[str, ...]:
        """The free components (labels) that the configurations ``q`` (N, nv) leave
        undetermined (:func:`~casadi_calib.calibrations.identifiable.undetermined`), at the
        blocks' nominal values. The relative pivots do not grow with N, so at most
        :data:`DATA_CONFIGURATIONS` evenly spaced configurations are used."""
        if self._nominal_jacobian is None:
            return ()
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        Q = Q[evenly_spaced(len(Q), DATA_CONFIGURATIONS)]
        labels = self._labels()
        frames = [c for c in labels if c.startswith(("T_ba.", "T_et."))]
        return undetermined(self._whitened(Q), labels, frames, self._prior_rows(labels))

    def _undetermined(self, result: Result) -> tuple[str, ...]:
        """:meth:`poorly_determined` from the data's information at the solution (the same
        pivoted QR: :func:`~casadi_calib.calibrations.identifiable.square_root`)."""
        if not self.offsets or result.information is None:
            return ()
        labels = list(result.labels)
        H = np.array(result.information, dtype=float)
        if H.shape != (len(labels), len(labels)) or not np.all(np.isfinite(H)):
            return ()
        priors = self._prior_rows(labels)
        for c, w in priors.items():
            H[labels.index(c), labels.index(c)] += w**2
        frames = [c for c in labels if c.startswith(("T_ba.", "T_et."))]
        return undetermined(square_root(H), labels, frames)

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """The gravity torques ``tau`` (N, nv) at coordinates ``q``; zeros without
        compliances."""
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        return self.torques(Q) if self.torques is not None else np.zeros_like(Q)

    def tool_poses(self, cal: ArmCalibration, q: np.ndarray) -> np.ndarray:
        """``T_bt = T_ba T_ae(q + dq; P) T_et`` (N, 4, 4) predicted by ``cal`` for
        coordinates ``q`` (N, nv): multiply by ``T_wb`` for the tool in the world."""
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        if not self.offsets:
            return cal.T_ba @ self.fk_poses(Q) @ cal.T_et
        names = [b.name for b in self.blocks if b.name not in ("dq", kin.COMPLIANCE)]
        if self._tool_function is None:
            syms = {name: ca.SX.sym(name, 4, 4) for name in names}
            qs = ca.SX.sym("q", self.nv)
            self._tool_function = ca.Function(
                "tool", [qs, *syms.values()], [self._predict_expression(syms, qs)]
            )
        values = {"T_ba": cal.T_ba, "T_et": cal.T_et}
        values.update({n: np.asarray(cal.result[n].value) for n in names[2:]})
        dq = cal.joint_offsets if cal.joint_offsets is not None else np.zeros(self.nv)
        if cal.compliance is not None:
            dq = dq + cal.compliance * self.gravity_torques(Q)
        out = self._tool_function.map(len(Q))((Q + dq).T, *[values[n] for n in names])
        return np.asarray(out).reshape(4, len(Q), 4).transpose(1, 0, 2)

    def prediction(self, cal: ArmCalibration, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``T_bt`` predicted by ``cal`` at coordinates ``q`` (N, 4, 4), and ``du/d delta``
        (N, 6, free components in ``cal.result.labels`` order): the right perturbation ``u``
        of the predicted pose, ``T_bt exp(u)``, per free component's perturbation, at
        ``cal``'s values; ``J P J^T`` is then the prediction's covariance (``P`` the result's;
        its labels may hold fewer than the calibrator's: :meth:`held_by_data`).
        """
        if self._prediction is None:
            qs = ca.SX.sym("q", self.nv)
            syms = {b.name: ca.SX.sym(b.name, *np.shape(b.nominal)) for b in self.blocks}
            widths = [b.tangent_dim for b in self.blocks]
            delta = ca.SX.sym("delta", int(np.sum(widths)))
            stepped, k = {}, 0
            for b, w in zip(self.blocks, widths, strict=True):
                stepped[b.name] = b.step(syms[b.name], delta[k:k + w])
                k += w
            taus = ca.SX.sym("tau", self.nv)
            T0 = self._predict_expression(syms, kin.deflected(syms, qs, taus))
            T1 = self._predict_expression(stepped, kin.deflected(stepped, qs, taus))
            u = ca.jacobian(lie.se3_log(ca.mtimes(lie.se3_inverse(T0), T1)), delta)
            u = ca.substitute(u, delta, ca.DM.zeros(delta.shape[0]))
            self._prediction = ca.Function("prediction", [qs, taus, *syms.values()], [T0, u])
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        values = [np.asarray(cal.result[b.name].value, dtype=float) for b in self.blocks]
        T0, U = self._prediction.map(len(Q))(Q.T, self.gravity_torques(Q).T,
                                             *[ca.DM(v) for v in values])
        T = np.asarray(T0).reshape(4, len(Q), 4).transpose(1, 0, 2)
        J = np.asarray(U).reshape(6, len(Q), -1).transpose(1, 0, 2)
        every = [f"{b.name}.{b.names[i]}" for b in self.blocks for i in range(b.tangent_dim)]
        return T, J[:, :, [every.index(label) for label in cal.result.labels]]

    def closed_form(self, q: np.ndarray, T_wt: np.ndarray, T_wb: np.ndarray) -> dict[str, Any]:
        """Start values of T_ba and T_et without any prior (module docstring)."""
        return self._closed_form(lie.se3_inverse(T_wb) @ T_wt, self.fk_poses(q))

    def _closed_form(self, A: np.ndarray, B: np.ndarray) -> dict[str, Any]:
        """:meth:`closed_form` from ``A_i = T_wb,i^-1 T_wt,i`` and ``B_i = T_ae(q_i)``."""
        T_ba_nom, T_et_nom = self.blocks[0].nominal, self.blocks[1].nominal
        if self.mode == "T_et":
            T_et = mean_transform(lie.se3_inverse(B) @ lie.se3_inverse(T_ba_nom) @ A)
            return {"T_ba": T_ba_nom, "T_et": T_et}
        if self.mode == "T_ba":
            T_ba = mean_transform(A @ lie.se3_inverse(T_et_nom) @ lie.se3_inverse(B))
            return {"T_ba": T_ba, "T_et": T_et_nom}
        return self._hand_eye(pair_sums(top_rows(B), top_rows(A)))

    def _hand_eye(self, sums: PairSums) -> dict[str, Any]:
        """:meth:`_closed_form` of both transforms from the :class:`.hand_eye.PairSums` of
        ``B_i X = Y A_i`` (``B_i = T_ae(q_i)``, ``A_i = T_wb,i^-1 T_wt,i``)."""
        axis, rms = weakest_axis(sums.sum_A[:9].reshape(3, 3, order="F") / sums.n)
        if rms < START_ROTATION_RMS:
            raise DataError(
                "the closed-form start needs arm orientations that differ about two axes: the "
                f"samples barely rotate about ({axis[0]:+.2f}, {axis[1]:+.2f}, {axis[2]:+.2f}) in "
                f"{{e}} (RMS {rms:.1e} rad): " + START_ADVICE
            )
        X, Y = solve_ax_yb_sums(sums)
        return {"T_ba": lie.se3_inverse(Y), "T_et": X}

    def fk_poses(self, q: np.ndarray) -> np.ndarray:
        """``T_ae(q)`` (N, 4, 4) of the model for coordinates ``q`` (N, nv)."""
        Q = np.asarray(q, dtype=float).reshape(-1, self.nv)
        if len(Q) not in self._fk_maps:
            self._fk_maps[len(Q)] = self.fk.map(len(Q))
        out = np.asarray(self._fk_maps[len(Q)](Q.T))
        return out.reshape(4, len(Q), 4).transpose(1, 0, 2)

    def solve(
        self,
        q: Any,
        T_wt: Any,
        *,
        T_wb: Any = None,
        q_b: Any = None,
        initial: Literal["closed_form", "nominal"] | Mapping[str, Any] = "closed_form",
        strict: bool = False,
        exact_hessian: bool = False,
        gate: Gate = "two-sided",
        cov_T_wt: Any = None,
        cov_T_wb: Any = None,
        noise_dof: float = math.inf,
        stamps: Any = None,
        model_error: ModelErrorOption = None,
        max_model_error: tuple[float | None, float | None] | None = (MAX_MODEL_POSITION,
                                                                     MAX_MODEL_ROTATION),
    ) -> ArmCalibration:
        """Calibrate on samples: ``q`` (N, nv) arm coordinates, ``T_wt`` (N, 4, 4) measured tool
        poses, and the base as measured poses ``T_wb`` (N, 4, 4) or planar coordinates ``q_b``
        (N, 3); neither means the arm stands at the world origin. ``initial``: the closed-form
        start, the blocks' nominal values, or a mapping of start values. ``exact_hessian``:
        IPOPT's own Hessian instead of Gauss-Newton (slower; for comparisons). ``gate``: the
        engine's fit-quality gate (:func:`~casadi_calib.engine.solve.solve`).

        ``cov_T_wt``, ``cov_T_wb``: covariances (N, 6, 6) or (6, 6) of the measured poses
        (right tangent; e.g. :attr:`~casadi_calib.io.samples.ArmSamples.cov_T_wt`, the
        covariance of each window's mean). Given, they weight each sample by the chain's
        covariance (:func:`residual_covariance`) instead of the calibrator's sigmas; the
        tool's falls back to those sigmas when only ``cov_T_wb`` is given. ``noise_dof``: the
        degrees of freedom they were estimated with, the smaller of the two estimates' (a sum of
        two independently estimated covariances is known at least that well: Satterthwaite's
        ``(a + b)^2 / (a^2 / nu_a + b^2 / nu_b) >= min(nu_a, nu_b)``), for the fit-quality
        gate's range; ``inf`` (known exactly) by default. ``stamps`` (N,) (s,
        increasing): the samples are messages of a moving arm whose noise is correlated in
        time; the covariance then allows for it (:mod:`casadi_calib.engine.correlation`,
        ``result.correlation["tool"]``).

        ``model_error``: an unmodelled error per sample (the robot's own: repeatability,
        compliance, geometry beyond the parameters), isotropic in position and in rotation
        (``E_p``, ``E_r`` of :data:`POSE_PATTERNS`), added to every sample's covariance:
        ``None`` for none, ``(sigma_position, sigma_rotation)`` (m, rad) given, or
        ``"estimate"`` to estimate both with the fit (REML, :mod:`~casadi_calib.engine.variance`;
        each iteration a solve from the last). Every 1-sigma then includes it, and an
        estimate's own uncertainty too (each variance times the t factor of
        :func:`~casadi_calib.engine.variance.inflation`, ``sigma_factor`` its range); it is in
        ``ArmCalibration.model_error`` and ``result.model_error["tool"]``. An estimate above
        ``max_model_error`` (m, rad; None: not checked) makes the result suspect
        (:func:`~casadi_calib.engine.quality.implausible_model_error`, a
        :class:`~casadi_calib.errors.FitQualityWarning`)."""
        Q = np.asarray(q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nv or not lie.all_finite(Q):
            raise InputError(
                f"q must be finite (N, {self.nv}) coordinates "
                f"({', '.join(self.coordinates)}); got shape {Q.shape}"
            )
        if self.flange:  # the measured flange poses must be rigid, as T_wt and T_wb
            lie.as_transforms(_poses(Q), "T_ae", len(Q))
        n = len(Q)
        covariances = cov_T_wt is not None or cov_T_wb is not None
        # The matrices' rigidity is checked as they are prepared (summary()), unless the
        # covariances need them first.
        T_meas = lie.as_transforms(T_wt, "T_wt", n, rigid=covariances)
        if cov_T_wb is not None and T_wb is None:
            raise InputError("cov_T_wb needs measured base poses T_wb")
        if T_wb is not None and q_b is not None:
            raise InputError("give the base as T_wb or as q_b, not both")
        width = 32 + self.nv + (self.nv if self.compliant else 0)
        data = np.empty((n, width))  # [T_wb, q, T_wt[, tau]], the poses column-major
        base: np.ndarray | None = None  # T_wb (N, 4, 4), made from q_b only when needed
        if T_wb is not None:
            base = lie.as_transforms(T_wb, "T_wb", n, rigid=covariances)
            data[:, :16].reshape(n, 4, 4)[:] = base.transpose(0, 2, 1)
        elif q_b is not None:
            planar_base_columns(q_b, out=data[:, :16])
        else:
            data[:, :16] = np.eye(4).ravel()
        data[:, 16 : 16 + self.nv] = Q
        data[:, 16 + self.nv : 32 + self.nv].reshape(n, 4, 4)[:] = T_meas.transpose(0, 2, 1)
        if self.compliant:
            data[:, 32 + self.nv :] = self.gravity_torques(Q)
        samples: Any = data
        chain: np.ndarray | None = None
        if covariances:
            tool = (
                np.diag([self.sigma_position] * 3 + [self.sigma_rotation] * 3) ** 2
                if cov_T_wt is None
                else cov_T_wt
            )
            chain = residual_covariance(_base_poses(base, q_b, n), T_meas, tool, cov_T_wb)
            samples = Observations(data, covariance=chain, noise_dof=noise_dof,
                                   noise_source="pose", stamps=stamps)
        elif stamps is not None:
            samples = Observations(data, stamps=stamps)
        sensors = (chain if chain is not None
                   else np.broadcast_to(np.diag(self.sigma**2), (n, 6, 6)))
        estimate, theta = _model_error_start(model_error)

        def observations(theta: np.ndarray | None) -> Any:
            """The samples weighted by the sensors' covariance plus ``sum theta_j E_j``."""
            if theta is None or not np.any(theta > 0):
                return samples
            return Observations(data, covariance=sensors + variance.added(theta, POSE_PATTERNS),
                                noise_dof=noise_dof if covariances else math.inf,
                                noise_source="pose", stamps=stamps)

        held = self.held_by_data(Q)
        problem = self._problem_holding(held) if held else self.problem
        if self.offsets:  # before any solve: enough samples for the parameters retained
            kin.check_sample_count(n, len(problem.labels),
                                   sum(len(b.free) for b in self.blocks[:2]), self.kinematics,
                                   self.compliant)
        sampled = problem.sample({"tool": observations(theta)})
        # The samples prepared for the solve, with their summary (kept with sampled).
        arrays = problem.evaluator(sampled).terms["tool"][1]
        assert arrays.summary is not None
        if not arrays.summary[-1] <= RIGIDITY_TOLERANCE:  # which matrix, if any: one by one
            lie.as_transforms(T_meas, "T_wt", n)
            if base is not None:
                lie.as_transforms(base, "T_wb", n)
        if isinstance(initial, Mapping):
            start = {b.name: b.nominal for b in self.blocks[:2]}
            start.update({k: np.asarray(v, dtype=float) for k, v in initial.items()})
        elif initial == "closed_form" and self.offsets:
            with blas.one_thread():
                start = self.closed_form(Q, T_meas, _base_poses(base, q_b, n))
        elif initial == "closed_form":
            # The engine prepares [A, T_ae(q)] per sample (compiled, in chunks) for the solve and
            # sums the closed form's products as it does (summary()); the start reads them
            # there rather than evaluating the kinematics a second time.
            prepared = arrays.data[:n]
            with blas.one_thread():
                if self.mode == "both":
                    sums = arrays.summary
                    start = self._hand_eye(PairSums(n, sums[:135].reshape(9, 15, order="F"),
                                                    sums[147:159], sums[135:147]))
                else:
                    start = self._closed_form(
                        _poses(prepared[:, :12]), _poses(prepared[:, 12:24])
                    )
        elif initial == "nominal":
            start = {b.name: b.nominal for b in self.blocks[:2]}
        else:
            raise InputError(
                f"initial must be 'closed_form', 'nominal' or a mapping, got {initial}"
            )
        nominal: dict[str, Any] = {}
        init: dict[str, Any] = {}
        for block in self.blocks[:2]:
            value = start[block.name]
            if block.name in ("T_ba", "T_et") and len(block.free) == 0:
                continue
            if _free_nominal(block):
                nominal[block.name] = value
            else:
                init[block.name] = value
        if self.off_chain:
            warn(
                f"joints not on the chain {' -> '.join(self.chain)}, nothing of theirs "
                "estimated (they do not move the end effector in the arm's base): "
                f"{', '.join(self.off_chain)}",
                ChainWarning,
                stacklevel=2,
            )
        if self.held_offsets and self.kinematics == "offsets":
            warn(
                "joint offsets held at 0 because a frame absorbs them exactly (a gauge, not "
                f"information): {', '.join('dq.' + c for c in self.held_offsets)}; the frames "
                "carry them (T_ba for the first joint, T_et for the last)",
                GaugeWarning,
                stacklevel=2,
            )
        theta_given = theta

        def attempt(problem: Problem, sampled: Any) -> tuple[Result, variance.ModelError | None]:
            """One solve of ``problem`` with its unmodelled error and its checks."""

            def fit(sampled: Any, init: Mapping[str, Any], gate: Gate) -> Result:
                return problem.solve(sampled, nominal=nominal, initial=init, strict=strict,
                                     exact_hessian=exact_hessian, weak=self.weak, gate=gate)

            theta = theta_given
            start_values = init
            found: variance.ModelError | None = _given_model_error(model_error, theta)
            if estimate:
                def leverage(result: Result) -> np.ndarray:
                    return self.prediction(_bare(result), Q)[1]

                theta, found, last = _estimate_model_error(
                    lambda th, init: fit(problem.sample({"tool": observations(th)}), init,
                                         "off"),
                    init, sensors, leverage)
                sampled = problem.sample({"tool": observations(theta)})
                start_values = {**init, **_values_of(last, self.blocks)}
            result = fit(sampled, start_values, gate)
            if found is not None:
                result = _with_model_error(result, "tool", found, max_model_error, gate)
                if estimate and theta is not None:
                    result = _with_own_uncertainty(
                        result, "tool", sensors + variance.added(theta, POSE_PATTERNS),
                        leverage(result))
                found = result.model_error["tool"]
            # joint offsets left out: none to test without joints (measured flange poses)
            if self.kinematics == "none" and gate != "off" and not self.flange:
                theta_now = np.zeros(2) if theta is None else theta
                result = self._joint_structure(
                    result, Q, sensors + variance.added(theta_now, POSE_PATTERNS))
            return result, found

        # Parameters above their limits are held and the problem solved again without them
        # (the last solve's warnings are the result's).
        uncertain: dict[str, float] = {}
        torques = self._torque_scale(Q)
        with collecting() as notices:
            result, found = attempt(problem, sampled)
        for _ in range(HOLD_ROUNDS):
            more = self._to_hold(result, torques)
            if not more:
                break
            uncertain.update(more)
            problem = self._problem_holding((*held, *uncertain))
            with collecting() as notices:
                result, found = attempt(problem, problem.sample({"tool": observations(theta)}))
        for notice in notices:
            warn(notice.message, notice.category, stacklevel=2)
        result = self._with_weak_kinematics(result, torques)
        with blas.one_thread():
            poor = self._undetermined(result)
        if uncertain:
            warn(
                "kinematic parameters whose 1-sigma exceeded their limit (the recording "
                "determines them too poorly to be used): "
                + ", ".join(self._sigma_text(c, s, torques) for c, s in uncertain.items())
                + "; held at the URDF's values (a compliance at 0) and solved again without "
                "them; record postures "
                "that move these joints further (`casadi-calib plan`) to estimate them",
                IdentifiabilityWarning,
                stacklevel=2,
            )
        if held:
            warn(
                "the recorded configurations do not determine "
                f"{', '.join(held)} (relative pivot below {POOR_TOLERANCE:g}, priors aside): "
                "held at the URDF's values, not estimated from a prior alone; record more "
                "varied poses (`casadi-calib plan`) to estimate them",
                IdentifiabilityWarning,
                stacklevel=2,
            )
        if poor:
            warn(
                "the recorded configurations do not determine "
                f"{', '.join(poor)} (relative pivot below "
                f"{POOR_TOLERANCE:g}): record more varied poses (`casadi-calib plan`), or fix "
                "them or give them priors",
                IdentifiabilityWarning,
                stacklevel=2,
            )
        reduction = dataclasses.replace(self.reduction, poor=poor)
        if held or uncertain:
            reduction = dataclasses.replace(
                reduction,
                retained=tuple(c for c in reduction.retained
                               if c not in held and c not in uncertain),
                held=(*reduction.held, *held, *uncertain), held_by_data=held,
                held_uncertain=uncertain)
        return ArmCalibration(
            result,
            result["T_ba"].value,
            result["T_et"].value,
            {k: np.asarray(v) for k, v in start.items()},
            np.asarray(result["dq"].value).ravel() if self.kinematics != "none" else None,
            self.held_offsets,
            {j: np.asarray(result[kin.placement_block(j)].value) for j in self.placed},
            reduction,
            found,
            np.asarray(result[kin.COMPLIANCE].value).ravel() if self.compliant else None,
        )


def calibrate_arm(
    model: Any,
    q: Any,
    T_wt: Any,
    *,
    T_wb: Any = None,
    q_b: Any = None,
    initial: Literal["closed_form", "nominal"] | Mapping[str, Any] = "closed_form",
    strict: bool = False,
    cov_T_wt: Any = None,
    cov_T_wb: Any = None,
    noise_dof: float = math.inf,
    **options: Any,
) -> ArmCalibration:
    """``ArmCalibrator(model, **options).solve(...)``. The calibrator of a model and options
    seen before in this process (equal content: the model's serialization, the options'
    pickle) is reused, for the last :data:`KEPT_CALIBRATORS` of them: building one (the
    symbolic problem, the identifiable set, the compiled functions from the cache) costs
    0.1-0.5 s, more than solving at N = 10,000. A call while another thread solves with the
    same calibrator builds its own."""
    with kept_calibrator(model, **options) as calibrator:
        return calibrator.solve(
            q,
            T_wt,
            T_wb=T_wb,
            q_b=q_b,
            initial=initial,
            strict=strict,
            cov_T_wt=cov_T_wt,
            cov_T_wb=cov_T_wb,
            noise_dof=noise_dof,
        )


@contextmanager
def kept_calibrator(model: Any, **options: Any) -> Iterator[ArmCalibrator]:
    """``ArmCalibrator(model, **options)`` for the block: the one kept of a model and options
    of equal content (:func:`calibrate_arm`'s, the last :data:`KEPT_CALIBRATORS`), held by
    this block alone; one of its own while another block holds it."""
    calibrator, lock = _calibrator(model, options)
    try:
        yield calibrator
    finally:
        if lock is not None:
            lock.release()


KEPT_CALIBRATORS = 4
"""How many calibrators :func:`calibrate_arm` keeps (least recently used dropped first)."""

_KEPT: OrderedDict[bytes, tuple[ArmCalibrator, threading.Lock]] = OrderedDict()
_KEPT_LOCK = threading.Lock()


def _calibrator(model: Any, options: dict[str, Any]) -> tuple[ArmCalibrator, threading.Lock | None]:
    """A calibrator for ``model`` and ``options`` and the lock the caller holds while solving
    with it (None: a calibrator of its own, not kept)."""
    try:
        # "auto" kept by the backend the environment chooses now (resolve_backend)
        backend = resolve_backend(options.get("backend", "auto"))
        key = hashlib.blake2b(
            pickle.dumps((model, sorted(options.items()), backend), protocol=5), digest_size=32
        ).digest()
    except Exception:  # an option that cannot be pickled: nothing to key on
        return ArmCalibrator(model, **options), None
    with _KEPT_LOCK:
        kept = _KEPT.get(key)
        if kept is not None:
            _KEPT.move_to_end(key)
    if kept is not None:
        if kept[1].acquire(blocking=False):
            return kept
        return ArmCalibrator(model, **options), None
    calibrator, lock = ArmCalibrator(model, **options), threading.Lock()
    lock.acquire()
    with _KEPT_LOCK:
        _KEPT[key] = (calibrator, lock)
        while len(_KEPT) > KEPT_CALIBRATORS:
            _KEPT.popitem(last=False)
    return calibrator, lock

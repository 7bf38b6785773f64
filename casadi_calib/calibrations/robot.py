"""The whole robot as one problem: the base's forward direction and centre of rotation (its
zero pose) and the arm's ``T_ba``, ``T_et`` estimated together from every recording.

Solved one after the other (note secs. 3, 4) the arm takes the base's zero pose as known and
its error, common to every arm sample, is added afterwards
(:meth:`~casadi_calib.engine.result.Result.with_systematic`); here the base's terms (the
drives' lines, :mod:`.base_yaw`; the centre, :mod:`.base_centre`) and the arm's pose residual
share one set of parameters:

    T_vb(theta_vb, r_v^bv) = [C_z(theta_vb), r_v^bv]                       (the base in {v})
    r_i = Xi(T_vb T_ba T_ae(q_i) T_et, T_wv,i^-1 T_wt,i)                    (m, rad)

with ``T_wv,i`` the base's recorded Vicon pose (under the zero pose ``Z_0`` active while the
base was recorded too, so that ``T_wb = T_wv T_vb``: :mod:`.zero_pose`). Each term keeps the
weights of its own solve (each window's mean covariance; the arm's carried through the chain,
:func:`.chain.residual_covariance`, which does not depend on T_vb's own error). The joint
covariance (every block, the cross-covariances between the base and the arm included) is the
inverse of the stacked Gauss-Newton information, so the zero pose's error reaches T_ba through
the fit itself, and the arm's samples inform the base's parameters in turn.

With ``base = "still"`` (the base stands still while the arm is recorded, :mod:`.still_base`)
the base's Vicon pose is one unknown ``T_wv`` for every arm window instead of each window's
measured mean, the windows' means its measurements, and the arm's residual goes through it:

    r_k = Xi(T_wv, T_wv,k)                                              (m, rad)
    r_i = Xi(T_wv T_vb T_ba T_ae(q_i) T_et, T_wt,i)                     (m, rad)

each weighted by its own window mean's covariance (the tool's alone: the base's noise is in
``r_k``, where the windows average it). The base's chi2 about its weighted mean is tested
first; above its 99.9 % range (the base moved between windows) the solve warns and keeps one
base pose per window.

The zero pose ``Z = T_vb^-1 Z_0`` and its covariance follow from ``(theta_vb, r_v^bv)`` as in
:func:`.base.base_zero_pose`: a yaw error is the rotation ``xi_w,z``, a centre error ``dr`` in
{v} the translation ``C_bv dr`` of ``T_vb exp(xi)``; ``Z = Z_hat exp(-Ad(Z_hat^-1) xi)``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.chain import residual_covariance
from casadi_calib.calibrations.planar import EngineFit
from casadi_calib.calibrations.still_base import StillBase, still_base
from casadi_calib.calibrations.zero_pose import ZeroPose, adjoint
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.native.switch import resolve_backend
from casadi_calib.engine.parameters import Block, SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.quality import Gate
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual
from casadi_calib.engine.result import Result
from casadi_calib.engine.variance import ModelError
from casadi_calib.errors import FitQualityWarning, InputError, warn

_SE3 = ("x", "y", "z", "rx", "ry", "rz")
BASE_TERMS = {"drive": "drive", "stop": "drive", "centre": "rotation"}
"""The base's residual terms and the recording each comes from (their noise estimates are
that recording's: one noise source per recording)."""


def _pose(v: Any) -> Any:
    T = ca.reshape(v, 3, 4)
    return ca.vertcat(T, ca.horzcat(ca.DM.zeros(1, 3), ca.DM.ones(1, 1)))


def T_vb_expression(theta: Any, r_v_bv: Any) -> Any:
    """``T_vb = [C_z(theta_vb), r_v^bv]`` (4x4, CasADi): the base {b} in its Vicon model {v}."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(
        ca.horzcat(c, -s, 0, r_v_bv[0]),
        ca.horzcat(s, c, 0, r_v_bv[1]),
        ca.horzcat(0, 0, 1, r_v_bv[2]),
        ca.horzcat(0, 0, 0, 1),
    )


def tool_term(sigma: Sequence[float], loss: Loss | None = None) -> Residual:
    """The arm's residual of the joint problem, one sample ``d = [A (top 3x4 rows of
    T_wv^-1 T_wt, column-major), B (those of T_ae(q))]``:
    ``Xi(T_vb T_ba B T_et, A)`` (m, rad; module docstring)."""

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        """Xi(T_vb T_ba T_ae(q) T_et, T_wv^-1 T_wt): the arm's pose error through the base's
        zero pose (m, rad)."""
        T_vb = T_vb_expression(v["theta"][0], v["r_v_bv"])
        predicted = ca.mtimes([T_vb, v["T_ba"], _pose(d[12:24]), v["T_et"]])
        return lie.pose_error(predicted, _pose(d[0:12]))

    return Residual("tool", ("theta", "r_v_bv", "T_ba", "T_et"), 24, 6, residual,
                    Noise(sigma=list(sigma)), loss or Loss(), components=_SE3,
                    units=("m",) * 3 + ("rad",) * 3)


def still_tool_term(sigma: Sequence[float], loss: Loss | None = None) -> Residual:
    """The arm's residual through the still base's one pose ``T_wv``, one sample ``d = [A (top
    3x4 rows of the measured T_wt, column-major), B (those of T_ae(q))]``:
    ``Xi(T_wv T_vb T_ba B T_et, A)`` (m, rad; module docstring)."""

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        """Xi(T_wv T_vb T_ba T_ae(q) T_et, T_wt): the arm's pose error through the still base's
        pose and its zero pose (m, rad)."""
        T_vb = T_vb_expression(v["theta"][0], v["r_v_bv"])
        predicted = ca.mtimes([v["T_wv"], T_vb, v["T_ba"], _pose(d[12:24]), v["T_et"]])
        return lie.pose_error(predicted, _pose(d[0:12]))

    return Residual("tool", ("theta", "r_v_bv", "T_wv", "T_ba", "T_et"), 24, 6, residual,
                    Noise(sigma=list(sigma)), loss or Loss(), components=_SE3,
                    units=("m",) * 3 + ("rad",) * 3)


def still_base_term(sigma: Sequence[float]) -> Residual:
    """The still base's measurements, one sample ``d`` = the top 3x4 rows (column-major) of a
    window's mean base pose ``T_wv,k``: ``Xi(T_wv, T_wv,k)`` (m, rad; module docstring)."""

    def residual(v: Mapping[str, Any], d: Any) -> Any:
        """Xi(T_wv, T_wv,k): a window's base pose about the still base's one pose (m, rad)."""
        return lie.pose_error(v["T_wv"], _pose(d[0:12]))

    return Residual("still_base", ("T_wv",), 12, 6, residual, Noise(sigma=list(sigma)),
                    Loss(), components=_SE3, units=("m",) * 3 + ("rad",) * 3)


BaseModel = Literal["still", "per_window"]
"""How the arm's recording sees the base: one still pose (:func:`still_tool_term`), or each
window's measured pose (:func:`tool_term`)."""


@dataclass(frozen=True)
class RobotCalibration:
    """The joint solve: the engine's ``result`` (every block: ``theta``, ``heading``,
    ``offset``, ``r_v_bv``, ``r_w_bw``, ``T_ba``, ``T_et``), the base ``T_vb`` (4x4) with its
    covariance (6x6, right perturbation [v; w]), the vicon_bridge ``zero_pose`` and its
    cross-covariances with ``T_ba`` and ``T_et`` (6x6 each: ``Cov(xi_Z, xi_ba)``,
    ``Cov(xi_Z, xi_et)``, m^2, m rad, rad^2)."""

    result: Result
    T_vb: np.ndarray
    cov_T_vb: np.ndarray
    zero_pose: ZeroPose
    cross_T_ba: np.ndarray
    cross_T_et: np.ndarray
    model_error: ModelError | None = None
    """The arm's unmodelled error per sample its samples were weighted with (its own solve's
    estimate, or given; None: none), as :class:`.arm.ArmCalibration` carries it."""
    base: BaseModel = "per_window"
    """The base model solved with (``"per_window"`` also when ``"still"`` was asked for and
    the base moved: ``still_base`` says by how much)."""
    still_base: StillBase | None = None
    """The still base's test of the arm's base poses (asked for ``"still"``; None: not)."""

    @property
    def theta_vb(self) -> float:
        return float(np.asarray(self.result["theta"].value).ravel()[0])

    @property
    def T_ba(self) -> np.ndarray:
        return np.asarray(self.result["T_ba"].value)

    @property
    def T_et(self) -> np.ndarray:
        return np.asarray(self.result["T_et"].value)


def _relabelled(data: Any, source: str) -> Any:
    """The samples with their noise labelled as ``source``'s (one estimate per recording)."""
    if isinstance(data, Observations):
        return dataclasses.replace(data, noise_source=source)
    return data


def _base_blocks(fits: Sequence[EngineFit]) -> list[Block]:
    blocks: dict[str, Block] = {}
    for fit in fits:
        for b in fit.problem.layout.blocks:
            if b.name in blocks:
                raise InputError(f"the base's calibrations both have a block {b.name}")
            blocks[b.name] = b
    if "theta" not in blocks or "r_v_bv" not in blocks:
        raise InputError("the joint problem needs the base's yaw (theta) and centre (r_v_bv)")
    return list(blocks.values())


def _block_key(b: SE3Block) -> tuple[Any, ...]:
    prior = b.prior
    return (b.name, b.side, np.asarray(b.nominal).tobytes(), b.fixed, b.lower.tobytes(),
            b.upper.tobytes(), None if prior is None else (
                None if b.prior_mean is None else np.asarray(b.prior_mean).tobytes(),
                None if b.prior_sqrt_info is None else np.asarray(b.prior_sqrt_info).tobytes(),
                prior.intended, prior.mark))


def _constraint_key(c: Constraint) -> tuple[Any, ...]:
    return (c.name, c.target, id(c.function) if c.function is not None else None,
            np.asarray(c.lower, dtype=float).tobytes(), np.asarray(c.upper, dtype=float).tobytes())


_PROBLEMS: OrderedDict[tuple[Any, ...], Problem] = OrderedDict()
_PROBLEMS_LOCK = threading.Lock()
KEPT_PROBLEMS = 4
"""The last joint problems built are kept (by content): a new draw, or the same files solved
again, costs a solve, not a rebuild (0.3 s of symbolic construction and cache loads)."""


def robot_problem(yaw: EngineFit, centre: EngineFit, T_ba: SE3Block, T_et: SE3Block,
                  constraints: Sequence[Constraint] = (), sigma: Sequence[float] = (
                      5e-4, 5e-4, 5e-4, 1e-3, 1e-3, 1e-3),
                  backend: str = "auto", loss: Loss | None = None,
                  base: BaseModel = "per_window") -> Problem:
    """The one NLP: the base's blocks and terms (as their own solves built them) and the arm's
    :func:`tool_term` (robust ``loss``: the arm's own), or with ``base = "still"`` the still
    base's block ``T_wv``, :func:`still_base_term` and :func:`still_tool_term`; blocks shared
    by name (the last :data:`KEPT_PROBLEMS` kept)."""
    backend = resolve_backend(backend)  # "auto" kept by what the environment chooses now
    key = (id(yaw.problem), id(centre.problem), _block_key(T_ba), _block_key(T_et),
           tuple(_constraint_key(c) for c in constraints), tuple(float(s) for s in sigma),
           backend, loss or Loss(), base)
    with _PROBLEMS_LOCK:
        if key in _PROBLEMS:
            _PROBLEMS.move_to_end(key)
            return _PROBLEMS[key]
    blocks = [*_base_blocks([yaw, centre]), T_ba, T_et]
    arm: list[Residual] = [tool_term(sigma, loss)]
    if base == "still":
        blocks.append(SE3Block("T_wv"))
        arm = [still_base_term(sigma), still_tool_term(sigma, loss)]
    residuals = [*yaw.problem.residuals, *centre.problem.residuals, *arm]
    problem = Problem(blocks, residuals, constraints, backend=backend)
    with _PROBLEMS_LOCK:
        # the base's problems are kept alive with the key's ids (they are cached themselves)
        _PROBLEMS[key] = problem
        _KEPT[key] = (yaw.problem, centre.problem, tuple(constraints))
        while len(_PROBLEMS) > KEPT_PROBLEMS:
            old, _ = _PROBLEMS.popitem(last=False)
            _KEPT.pop(old, None)
    return problem


_KEPT: dict[tuple[Any, ...], tuple[Any, ...]] = {}


def arm_samples(T_wv: np.ndarray, T_wt: np.ndarray, T_ae: np.ndarray) -> np.ndarray:
    """The arm term's samples (N, 24): ``T_wv^-1 T_wt`` and ``T_ae(q)``, top rows column-major."""
    A = lie.se3_inverse(T_wv) @ T_wt
    return np.concatenate([A[:, :3, :].transpose(0, 2, 1).reshape(len(A), 12),
                           T_ae[:, :3, :].transpose(0, 2, 1).reshape(len(A), 12)], axis=1)


def _top_rows(T: np.ndarray) -> np.ndarray:
    """(N, 12): the top 3x4 rows of ``T`` (N, 4, 4), column-major."""
    return np.ascontiguousarray(T[:, :3, :].transpose(0, 2, 1).reshape(len(T), 12))


def still_samples(T_wt: np.ndarray, T_ae: np.ndarray) -> np.ndarray:
    """:func:`still_tool_term`'s samples (N, 24): ``T_wt`` and ``T_ae(q)``, top rows
    column-major."""
    return np.concatenate([_top_rows(T_wt), _top_rows(T_ae)], axis=1)


def _free_nominal(block: SE3Block) -> bool:
    """A block whose nominal can move to the start (no prior, bound or fixed component refers
    to it)."""
    return bool(block.prior is None and not block.fixed and np.all(np.isinf(block.lower))
                and np.all(np.isinf(block.upper)))


def _xi_of_base(theta: float) -> np.ndarray:
    """d xi(T_vb) / d(theta_vb, r_v^bv) (6x4): ``xi_v = C_bv dr``, ``xi_w,z = dtheta``
    (:func:`.base.base_zero_pose`)."""
    C_bv = np.asarray(lie.rpy_to_rotation(np.array([0.0, 0.0, -theta])))
    J = np.zeros((6, 4))
    J[:3, 1:] = C_bv
    J[5, 0] = 1.0
    return J


def calibrate_robot(
    yaw: EngineFit,
    centre: EngineFit,
    T_wv: Any,
    T_wt: Any,
    T_ae: Any,
    *,
    T_ba: SE3Block,
    T_et: SE3Block,
    start: Mapping[str, Any],
    cov_tool: Any = None,
    sigma: Sequence[float] = (5e-4, 5e-4, 5e-4, 1e-3, 1e-3, 1e-3),
    noise_dof: float = math.inf,
    constraints: Sequence[Constraint] = (),
    active_zero_pose: Any = None,
    gate: Gate = "two-sided",
    loss: Loss | None = None,
    backend: str = "auto",
    cov_T_wv: Any = None,
    base: BaseModel = "per_window",
    base_noise_dof: float = math.inf,
) -> RobotCalibration:
    """Base and arm in one solve (module docstring).

    ``yaw``, ``centre``: the base's calibrations as their engine solved them
    (:attr:`.base_yaw.BaseYaw.fit`, :attr:`.base_centre.BaseCentre.fit`); ``T_wv`` (N, 4, 4):
    the base's recorded Vicon poses at the arm's samples, ``T_wt`` the tool's, ``T_ae`` the
    forward kinematics at their joints; ``cov_tool`` (N, 6, 6): each arm residual's covariance
    (:func:`.chain.residual_covariance`; None: ``sigma``), estimated with ``noise_dof``.
    ``T_ba``, ``T_et``: the arm's blocks (priors, fixed components, bounds); ``start``: start
    values by block (the separate solves' estimates: ``theta``, ``r_v_bv``, ``T_ba``, ...);
    ``active_zero_pose``: ``Z_0`` while recording (identity: raw poses); ``loss``: the arm
    term's robust loss (the base's terms keep their own solves'); ``gate``: the engine's
    fit-quality gate over every term.

    ``cov_T_wv`` (N, 6, 6): the covariances of the base's window means (their noise estimated
    with ``base_noise_dof``); given, ``cov_tool`` is the tool's own (the base's is added here
    through the chain for ``base = "per_window"``), else ``cov_tool`` is the whole chain's.
    ``base = "still"`` (needs ``cov_T_wv``): one base pose for the arm's windows (module
    docstring), unless their chi2 about it says the base moved: then a FitQualityWarning and
    one pose per window."""
    T_v = lie.as_transforms(T_wv, "T_wv")
    n = len(T_v)
    T_t = lie.as_transforms(T_wt, "T_wt", n)
    T_a = lie.as_transforms(T_ae, "T_ae", n)
    still: StillBase | None = None
    if base == "still":
        if cov_T_wv is None:
            raise InputError("a still base needs the covariances of the base's window means "
                             "(cov_T_wv)")
        still = still_base(T_v, cov_T_wv, base_noise_dof)
        if not still.still:
            warn(f"the base moved while the arm was recorded: {still.describe()}; solved with "
                 "each window's own base pose (fix the base, or solve it as it is: "
                 '[options] base = "per_window")', FitQualityWarning, stacklevel=2)
            base = "per_window"
    if cov_T_wv is not None and cov_tool is not None and base == "per_window":
        cov_tool = np.asarray(cov_tool, dtype=float) + residual_covariance(
            T_v, T_t, np.zeros((n, 6, 6)), cov_T_wv)
    problem = robot_problem(yaw, centre, T_ba, T_et, constraints, sigma, backend, loss, base)
    data = {name: _relabelled(d, BASE_TERMS.get(name, name))
            for fit in (yaw, centre) for name, d in fit.data.items()}
    nominal: dict[str, Any] = {**yaw.nominal, **centre.nominal}
    if still is not None and base == "still":
        data["still_base"] = Observations(
            _top_rows(T_v), covariance=np.ascontiguousarray(cov_T_wv, dtype=float),
            noise_dof=base_noise_dof, noise_source="arm_base")
        nominal["T_wv"] = still.T_wv
        samples = still_samples(T_t, T_a)
    else:
        samples = arm_samples(T_v, T_t, T_a)
    data["tool"] = samples if cov_tool is None else Observations(
        samples, covariance=np.ascontiguousarray(cov_tool), noise_dof=noise_dof,
        noise_source="arm")
    initial: dict[str, Any] = {}
    for name, value in start.items():
        block = {"T_ba": T_ba, "T_et": T_et}.get(name)
        if block is not None and _free_nominal(block):
            nominal[name] = np.asarray(value, dtype=float)
        else:
            initial[name] = np.asarray(value, dtype=float)
    result = problem.solve(data, nominal=nominal, initial=initial, gate=gate)
    theta = float(np.asarray(result["theta"].value).ravel()[0])
    r = np.asarray(result["r_v_bv"].value).ravel()
    T_vb = lie.transform(np.asarray(lie.rpy_to_rotation(np.array([0.0, 0.0, theta]))), r)
    labels = list(result.labels)
    base_rows = [labels.index("theta.theta_vb") if "theta.theta_vb" in labels else -1] + [
        labels.index(f"r_v_bv.{c}") if f"r_v_bv.{c}" in labels else -1 for c in "xyz"]
    P = np.where(np.isfinite(result.covariance), result.covariance, 0.0)

    def rows(block: str) -> list[int]:
        return [labels.index(f"{block}.{c}") if f"{block}.{c}" in labels else -1 for c in _SE3]

    def picked(a: list[int], b: list[int]) -> np.ndarray:
        out = np.zeros((len(a), len(b)))
        for i, ia in enumerate(a):
            for j, jb in enumerate(b):
                if ia >= 0 and jb >= 0:
                    out[i, j] = P[ia, jb]
        return out

    J = _xi_of_base(theta)
    cov_vb = J @ picked(base_rows, base_rows) @ J.T
    Z0 = np.eye(4) if active_zero_pose is None else np.asarray(active_zero_pose, dtype=float)
    Z = lie.se3_inverse(T_vb) @ Z0
    Ad = adjoint(lie.se3_inverse(Z))
    zero = ZeroPose(Z, Ad @ cov_vb @ Ad.T)
    # xi_Z = -Ad(Z^-1) xi_vb (module docstring): the cross-covariances with the arm's blocks
    cross_ba = -Ad @ J @ picked(base_rows, rows("T_ba"))
    cross_et = -Ad @ J @ picked(base_rows, rows("T_et"))
    return RobotCalibration(result, T_vb, cov_vb, zero, cross_ba, cross_et, base=base,
                            still_base=still)

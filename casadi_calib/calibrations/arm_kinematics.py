"""The arm's own geometry as parameters: joint-angle offsets and joint placements, and the
closed-form Jacobian of the arm's pose error with respect to them and the frames.

With ``T_pred = T_ba T_ae(q + dq; P) T_et`` and the pose error ``e = log(T_pred^-1 A)``
(:mod:`casadi_calib.calibrations.arm`), every parameter moves the predicted tool pose by a right
perturbation ``T_pred exp(u)``, and to first order ``de = -Jl^-1(e) u``:

- ``T_ba exp(xi)``: ``u = Ad(X^-1) xi``, ``X = T_ae T_et``;
- ``T_et exp(xi)``: ``u = xi``;
- ``P_j exp(xi)``, joint j's URDF origin (T_parent,child) perturbed on the right:
  ``u = Ad(S_j^-1) xi``, ``S_j`` the pose of the tool {t} in the frame right after ``P_j``;
- ``q_j + dq_j``: ``M_j(q_j + dq_j) = M_j(q_j) exp(s_j dq_j)`` with ``s_j`` the joint's unit
  screw (``[0; axis]`` revolute, ``[axis; 0]`` prismatic), so ``u = Ad(S'_j^-1) s_j dq_j``,
  ``S'_j`` the pose of {t} in the joint's frame after its motion.

- ``c_j``, joint j's compliance (rad/(N m), or m/N), deflecting it by ``c_j tau_j(q)``
  under the gravity torque ``tau_j`` of the sample (data, :mod:`casadi_calib.robot.gravity`):
  ``q_j + dq_j + c_j tau_j``, so ``c_j``'s column is ``dq_j``'s times ``tau_j``.

``S_j``, ``S'_j`` come from :func:`casadi_calib.robot.kinematics.chain_expression` (one
backward pass over the chain). Which joints and components are free, and their priors, is a
:class:`JointFreedom` per joint.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.engine.parameters import Prior, SE3Block, VectorBlock
from casadi_calib.errors import DataError, InputError, ModelError
from casadi_calib.robot.kinematics import chain_expression, chain_joints, joint_origin
from casadi_calib.robot.model import coordinate_names, describe_joints

Kinematics = Literal["none", "offsets", "placements"]
KINEMATICS = ("none", "offsets", "placements")
PLACEMENT = ("x", "y", "z", "rx", "ry", "rz")
COMPLIANCE = "c"
"""The block of the joints' compliances (rad/(N m)): ``q + dq + c * tau(q)``."""
COMPONENTS = (*PLACEMENT, "dq")
"""A joint's components: its origin's right perturbation (m, rad) and its offset (rad or m)."""


@dataclass(frozen=True)
class KinematicLimits:
    """The 1-sigma above which a retained kinematic parameter is too uncertain to be used:
    ``origin_position`` (m) on a joint origin's x, y, z, ``origin_rotation`` (rad) on its
    rx, ry, rz, ``offset`` (rad) on a revolute joint's offset (a prismatic joint's offset, in
    m, takes ``origin_position``). Defaults: 1 mm, 0.1 deg, 0.1 deg, 1.5-2 times what a
    13-posture recording with 0.5 mm / 0.06 deg tracking noise gives a simulated Panda's
    parameters when every joint moves (origins 0.5-0.7 mm, 0.04-0.06 deg; offsets 0.04-0.07
    deg), and within what a joint's geometry differs from its CAD value by on real arms (a few
    tenths of a mm to a few mm): a parameter known worse than that says little about the
    robot (issue 34's 13 postures in which joint 3 barely moved gave 17-18 mm, 1.1-1.3 deg)."""

    origin_position: float = 1e-3
    origin_rotation: float = float(np.radians(0.1))
    offset: float = float(np.radians(0.1))

    def check(self) -> None:
        """:class:`InputError` unless every limit is finite and > 0."""
        for name in ("origin_position", "origin_rotation", "offset"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"kinematic limit {name} must be finite and > 0, got {v}")

    def of(self, label: str, unit: str) -> float:
        """The limit of a label (``"P_<joint>.<x..rz>"``, ``"dq.<coordinate>"``) whose unit is
        ``unit`` ("m" or "rad")."""
        if label.startswith("dq."):
            return self.offset if unit == "rad" else self.origin_position
        return self.origin_position if unit == "m" else self.origin_rotation


@dataclass(frozen=True)
class JointFreedom:
    """Which of a joint's components are estimated: ``fixed`` ones are held at nominal (the URDF
    origin, offset 0); ``prior_sigma`` gives a Gaussian prior (m or rad, e.g. the manufacturer's
    tolerances) to some, which the base-parameter reduction then never holds. Components:
    ``x y z rx ry rz`` (the origin's right perturbation, in the joint frame) and ``dq``."""

    fixed: tuple[str, ...] = ()
    prior_sigma: Mapping[str, float] = field(default_factory=dict)

    def check(self, joint: str, allowed: Sequence[str]) -> None:
        """:class:`InputError` naming the joint for unknown components or bad sigmas."""
        unknown = [c for c in (*self.fixed, *self.prior_sigma) if c not in allowed]
        if unknown:
            raise InputError(f"joints.{joint}: unknown component(s) {unknown}; components are "
                             f"{', '.join(allowed)}")
        for c, s in self.prior_sigma.items():
            if not (np.isfinite(s) and s > 0):
                raise InputError(f"joints.{joint}.prior_sigma.{c}: must be finite and > 0, "
                                 f"got {s}")
        both = [c for c in self.fixed if c in self.prior_sigma]
        if both:
            raise InputError(f"joints.{joint}: {both} both fixed and given a prior")


def placement_block(joint: str) -> str:
    """The engine block name of a joint's placement: ``P_<joint>``, non-identifier chars -> _."""
    return "P_" + re.sub(r"\W", "_", joint)


def moving_joints(model: Any, arm_base: str, ee: str) -> list[str]:
    """The joints between {a} and {e}, in order from {a}."""
    frame_side, base_side = chain_joints(model, ee, arm_base)
    return [*base_side, *frame_side]


def closed_form_supported(model: Any, arm_base: str, ee: str) -> bool:
    """True when :func:`columns` applies: no joint below {a} off the path to {e}, and every
    joint on it revolute or prismatic (planar and composite joints go through AD)."""
    frame_side, base_side = chain_joints(model, ee, arm_base)
    kinds = {s.name: s.kind for s in describe_joints(model)}
    return not base_side and all(kinds[j] in ("revolute", "prismatic") for j in frame_side)


def parameter_blocks(
    model: Any,
    arm_base: str,
    ee: str,
    kinematics: Kinematics,
    offsets: Sequence[str],
    joints: Mapping[str, JointFreedom] | None,
) -> tuple[VectorBlock | None, list[SE3Block]]:
    """The ``dq`` block (all coordinates; those not in ``offsets`` or fixed by ``joints`` held
    at 0) and, for ``"placements"``, one :class:`SE3Block` per moving joint (nominal its URDF
    origin, right perturbation), with the fixed components and priors of ``joints``."""
    names = coordinate_names(model)
    chain = moving_joints(model, arm_base, ee)
    joints = dict(joints or {})
    allowed = COMPONENTS if kinematics == "placements" else ("dq",)
    for name, freedom in joints.items():
        if not isinstance(freedom, JointFreedom):
            raise InputError(
                f"joints.{name}: expected a JointFreedom, got {type(freedom).__name__}"
            )
        where = chain if kinematics == "placements" else list(offsets)
        if name not in where:
            raise InputError(f"joints.{name}: not a joint whose parameters are estimated; "
                             f"those are {', '.join(where) or 'none'}")
        freedom.check(name, allowed)
    if kinematics == "none":
        return None, []
    if kinematics == "placements":
        if chain_joints(model, ee, arm_base)[1]:
            raise ModelError(f"kinematics 'placements' needs {arm_base!r} above every joint "
                             f"between it and {ee!r} (one path of joints from it)")
        kinds = {s.name: s.kind for s in describe_joints(model)}
        bad = [j for j in chain if kinds[j] not in ("revolute", "prismatic")]
        if bad:
            raise ModelError(f"kinematics 'placements' needs revolute or prismatic joints between "
                             f"{arm_base!r} and {ee!r}; {', '.join(bad)} are not")
    free = [c for c in offsets if "dq" not in joints.get(c, JointFreedom()).fixed]
    sigma = [joints.get(c, JointFreedom()).prior_sigma.get("dq", np.inf) for c in names]
    dq = VectorBlock(
        "dq",
        np.zeros(len(names)),
        names=names,
        units=tuple("m" if k == "prismatic" else "rad" for k in _coordinate_kinds(model)),
        fixed=[c for c in names if c not in free],
        prior=Prior(sigma=sigma, intended=True) if np.isfinite(sigma).any() else None,
    )
    placements = []
    if kinematics == "placements":
        for j in chain:
            freedom = joints.get(j, JointFreedom())
            s = [freedom.prior_sigma.get(c, np.inf) for c in PLACEMENT]
            placements.append(SE3Block(
                placement_block(j),
                joint_origin(model, j),
                fixed=[c for c in freedom.fixed if c in PLACEMENT],
                prior=Prior(sigma=s, intended=True) if np.isfinite(s).any() else None,
            ))
    return dq, placements


def _coordinate_kinds(model: Any) -> list[str]:
    out: list[str] = []
    for spec in describe_joints(model):
        out.extend([spec.kind] * spec.nv)
    return out


def tool_pose(model: Any, arm_base: str, ee: str, values: Mapping[str, Any], q: Any,
              placed: Sequence[str]) -> Any:
    """``T_ba T_ae(q; P) T_et`` (symbolic), ``P`` the blocks of the joints in ``placed``."""
    chain = chain_expression(model, ee, q, arm_base, _placements(values, placed), values["T_et"])
    return ca.mtimes(values["T_ba"], chain.T_bf)


def _placements(values: Mapping[str, Any], placed: Sequence[str]) -> dict[str, Any]:
    return {j: values[placement_block(j)] for j in placed}


def columns(model: Any, arm_base: str, ee: str, values: Mapping[str, Any], q: Any,
            blocks: Sequence[str], placed: Sequence[str], tau: Any = None) -> tuple[Any, Any]:
    """``T_pred`` and ``du / d delta`` (6 x the tangent dims of ``blocks``, in their order):
    the right perturbation ``u`` of the predicted tool pose per parameter perturbation (module
    docstring); ``q`` the coordinates with the offsets (and deflections) added, ``tau`` the
    gravity torques (nv; N m or N) when ``blocks`` holds the compliances ``c``.
    ``de = -Jl^-1(e) du``."""
    chain = chain_expression(model, ee, q, arm_base, _placements(values, placed), values["T_et"])
    X = chain.T_bf
    by_joint = {j.name: j for j in chain.joints}
    names = coordinate_names(model)
    specs = {s.name: s for s in describe_joints(model)}
    out = []
    for b in blocks:
        if b == "T_ba":
            out.append(lie.se3_adjoint(lie.se3_inverse(X)))
        elif b == "T_et":
            out.append(ca.DM.eye(6))
        elif b in ("dq", COMPLIANCE):
            cols = []
            for k, c in enumerate(names):
                if c not in by_joint:
                    cols.append(ca.DM.zeros(6, 1))
                    continue
                column = _screw_column(by_joint[c].T_jf_moved, specs[c])
                cols.append(column if b == "dq" else column * tau[k])
            out.append(ca.horzcat(*cols))
        else:
            joint = next(j for j in placed if placement_block(j) == b)
            out.append(lie.se3_adjoint(lie.se3_inverse(by_joint[joint].T_jf_placed)))
    return ca.mtimes([values["T_ba"], X]), ca.horzcat(*out)


def _screw_column(S: Any, spec: Any) -> Any:
    """``Ad(S^-1) s`` for the joint's unit screw s, written out: with S = (R, p),
    ``Ad(S^-1) [v; w] = [R^T (v - p x w); R^T w]``."""
    Rt = S[0:3, 0:3].T
    axis = ca.DM(spec.axis)
    if spec.kind == "prismatic":
        return ca.vertcat(ca.mtimes(Rt, axis), ca.DM.zeros(3))
    return ca.vertcat(-ca.mtimes(Rt, ca.cross(S[0:3, 3], axis)), ca.mtimes(Rt, axis))


def deflected(values: Mapping[str, Any], q: Any, tau: Any = None) -> Any:
    """``q + dq + c * tau``: the coordinates with the offsets (when ``values`` has ``dq``) and
    the compliances' deflections (when it has ``c``; ``tau`` the gravity torques) added."""
    out = q + values["dq"] if "dq" in values else q
    if COMPLIANCE in values:
        out = out + values[COMPLIANCE] * tau
    return out


def nominal_jacobian(blocks: Sequence[Any], nv: int, predict: Any, closed: Any | None
                     ) -> ca.Function:
    """``(q[, tau]) -> d e / d delta`` (6 x total tangent dim) of the noise-free pose error at
    the blocks' nominal values: ``-du/d delta`` from ``closed(values, q, tau)``
    (:func:`columns`), or by AD of ``log(T_pred(delta)^-1 T_pred(0))`` from ``predict(values,
    q + dq + c tau)`` (``T_pred``; ``predict`` takes the coordinates with the offsets and
    deflections added, as the residual calls it); ``tau`` (the gravity torques) is an input
    when the blocks hold the compliances ``c``."""
    q = ca.SX.sym("q", nv)
    values = {b.name: ca.DM(b.nominal) for b in blocks}
    tau = ca.SX.sym("tau", nv) if COMPLIANCE in values else None
    inputs = [q] if tau is None else [q, tau]
    if closed is not None:
        extra = () if tau is None else (tau,)
        return ca.Function("nominal_jacobian", inputs,
                           [-closed(values, deflected(values, q, tau), *extra)[1]])
    widths = [b.tangent_dim for b in blocks]
    delta = ca.SX.sym("delta", int(np.sum(widths)))
    stepped = {}
    k = 0
    for b, w in zip(blocks, widths, strict=True):
        stepped[b.name] = b.step(ca.DM(b.nominal), delta[k:k + w])
        k += w
    e = lie.pose_error(predict(stepped, deflected(stepped, q, tau)),
                       predict(values, deflected(values, q, tau)))
    J = ca.substitute(ca.jacobian(e, delta), delta, ca.DM.zeros(delta.shape[0]))
    return ca.Function("nominal_jacobian", inputs, [J])


def compliance_block(model: Any, chosen: Sequence[str]) -> VectorBlock:
    """The ``c`` block: a compliance per coordinate (rad/(N m), or m/N for a prismatic
    joint), nominal 0, free for the coordinates in ``chosen``, the others held at 0."""
    names = coordinate_names(model)
    return VectorBlock(
        COMPLIANCE,
        np.zeros(len(names)),
        names=names,
        units=tuple("m/N" if k == "prismatic" else "rad/(N m)" for k in _coordinate_kinds(model)),
        fixed=[c for c in names if c not in chosen],
    )


def held_offsets_block(model: Any) -> VectorBlock:
    """A ``dq`` block with every offset held at 0: the compliances' coordinates path without
    offsets (``kinematics = "none"``)."""
    names = coordinate_names(model)
    return VectorBlock("dq", np.zeros(len(names)), names=names,
                       units=tuple("m" if k == "prismatic" else "rad"
                                   for k in _coordinate_kinds(model)),
                       fixed=list(names))


def check_sample_count(samples: int, parameters: int, frames: int, kinematics: str,
                       compliance: bool = False) -> None:
    """:class:`~casadi_calib.errors.DataError` before the solve unless the samples leave at
    least as many degrees of freedom as the parameters retained (frames included):
    ``6 N - p >= p``, i.e. ``N >= p / 3`` pose samples for ``p`` parameters. Fewer, and the
    residuals left after the fit are too few to estimate the unmodelled error and test the
    fit (the relative error of a variance from ``nu`` residuals is ``sqrt(2 / nu)``: 24 % at
    ``nu = p = 34``, growing fast below), while each parameter rests on fewer than two
    equations of its own."""
    residuals = 6 * samples
    if residuals - parameters >= parameters:
        return
    needed = -(-2 * parameters // 6)
    advice = ('kinematics = "offsets", or hold joints ([parameters.joints.<joint>] fixed)'
              if kinematics == "placements" else
              "hold joints ([parameters.joints.<joint>] fixed = [\"dq\"]), or kinematics "
              '= "none"')
    if compliance:
        advice = ('compliance = "none"' if kinematics == "none"
                  else advice + ', or compliance = "none"')
    raise DataError(
        f"{samples} samples give {residuals} residuals for {parameters} retained parameters "
        f"(T_ba and T_et {frames}, the arm's {parameters - frames}, kinematics "
        f'"{kinematics}"): {residuals - parameters} left, fewer than the {parameters} needed '
        f"(6 N - p >= p); record at least {needed} postures, or use {advice}"
    )

"""The arm's own geometry from tracked points: joint offsets and placements estimated with
``T_ba`` and the markers' offsets (``measurement = "point"`` with ``kinematics = "offsets" |
"placements"``).

A marker is the position part of the tool pose with ``T_et = (I, r_e_mk)``
(:mod:`casadi_calib.calibrations.arm_kinematics`):

    p_i = T_ba T_ae(q_i + dq; P) [r_e_mk; 1]      (m, in {b}),

so the chain's parameters enter as for poses, but each sample gives 3 of the pose's 6
components. What the frames absorb differs: the last joint's offset turns {e} about its axis,
which the markers' offsets absorb exactly (``r_e_mk`` turned with it), so it is a gauge here
too (for a pose, ``T_et`` absorbs it). The base-parameter reduction
(:func:`~casadi_calib.calibrations.identifiable.reduce`) sees the point residual's Jacobian:
``dp / d delta`` by automatic differentiation over every block's tangent (``T_ba``, the
offsets, ``dq``, ``P_<joint>``, right perturbations) at :data:`~casadi_calib.calibrations.
identifiable.CONFIGURATIONS` random configurations (seed 0), whitened by the marker's sigma,
``T_ba`` and the markers' offsets pivoted first. At the offsets' nominal ``0`` a marker on
the last joint's axis would make columns vanish that are not gauges; the reduction takes the
generic offsets :data:`REDUCTION_OFFSETS` instead (the rank is that of almost every offset).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.calibrations import arm_kinematics as kin
from casadi_calib.calibrations.arm import chain_coordinates
from casadi_calib.calibrations.identifiable import CONFIGURATIONS, Reduction, reduce
from casadi_calib.robot.kinematics import fk_expression
from casadi_calib.robot.model import random_q

REDUCTION_OFFSETS = np.array([0.031, 0.052, 0.083])
"""m: marker k's stand-in offset in {e} for the reduction, ``(k + 1)`` times this turned by
``k`` quarter turns about z (distinct, off every axis)."""


def marker_transform(r_e: Any) -> Any:
    """``(I, r_e)``: a marker as a tool frame without rotation (4x4, CasADi)."""
    return ca.vertcat(ca.horzcat(ca.DM.eye(3), r_e), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def predicted_point(model: Any, arm_base: str, ee: str, values: Mapping[str, Any], q: Any,
                    r_e: Any, placed: Sequence[str]) -> Any:
    """``T_ba T_ae(q; P) [r_e; 1]`` (3,) in {b} (m), ``q`` with the offsets added; the chain
    of :func:`~.arm_kinematics.tool_pose` when it applies (revolute and prismatic joints on
    one path), the model's forward kinematics otherwise (offsets only)."""
    T_et = marker_transform(r_e)
    if kin.closed_form_supported(model, arm_base, ee):
        T = kin.tool_pose(model, arm_base, ee, {**values, "T_et": T_et}, q, placed)
    else:
        T = ca.mtimes([values["T_ba"], fk_expression(model, ee, q, base=arm_base), T_et])
    return T[0:3, 3]


def point_function(model: Any, arm_base: str, ee: str, blocks: Sequence[Any],
                   offsets: Sequence[str], placed: Sequence[str]) -> ca.Function:
    """``(q, w, values...) -> (p, dp / d delta)``: the predicted point of the marker chosen by
    the one-hot ``w`` (K,) and its derivative by every block's full tangent (columns in the
    blocks' order, each block's components in order), at the block values given (``T_ba`` and
    placements 4x4, vectors as columns)."""
    nv = int(model.nv)
    q, w = ca.SX.sym("q", nv), ca.SX.sym("w", len(offsets))
    values = {b.name: ca.SX.sym(b.name, *np.asarray(b.nominal).reshape(
        np.asarray(b.nominal).shape[0], -1).shape) for b in blocks}
    widths = [b.tangent_dim for b in blocks]
    delta = ca.SX.sym("delta", int(np.sum(widths)))
    stepped: dict[str, Any] = {}
    k = 0
    for b, width in zip(blocks, widths, strict=True):
        stepped[b.name] = b.step(values[b.name], delta[k:k + width])
        k += width
    r_e = ca.mtimes(ca.horzcat(*(stepped[name] for name in offsets)), w)
    moved = q + stepped["dq"] if "dq" in stepped else q
    p = predicted_point(model, arm_base, ee, stepped, moved, r_e, placed)
    zero = ca.DM.zeros(delta.shape[0])
    J = ca.substitute(ca.jacobian(p, delta), delta, zero)
    return ca.Function("point_prediction", [q, w, *values.values()],
                       [ca.substitute(p, delta, zero), J])


def full_labels(blocks: Sequence[Any]) -> list[str]:
    """Every component's label, the blocks' order (:func:`point_function`'s columns)."""
    return [f"{b.name}.{c}" for b in blocks for c in b.names]


def evaluate(function: ca.Function, blocks: Sequence[Any], values: Mapping[str, Any],
             q: np.ndarray, marker: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`point_function` over samples: points (N, 3), Jacobians (N, 3, tangent)."""
    Q = np.asarray(q, dtype=float).reshape(len(marker), -1)
    W = np.eye(count)[marker]
    args = [ca.DM(np.asarray(values[b.name], dtype=float).reshape(
        np.asarray(b.nominal).shape[0], -1)) for b in blocks]
    p, J = function.map(len(Q))(Q.T, W.T, *args)
    n = len(Q)
    return (np.asarray(p).T.reshape(n, 3),
            np.asarray(J).reshape(3, n, -1).transpose(1, 0, 2))


def structural_reduction(model: Any, function: ca.Function, blocks: Sequence[Any],
                         offsets: Sequence[str], sigma: float) -> Reduction:
    """The base set of the point residual (module docstring): what ``T_ba``, the markers'
    offsets and the other parameters absorb exactly is held. Priors of the joints' components
    (``[parameters.joints]``) keep theirs."""
    rng = np.random.default_rng(0)
    Q = np.stack([random_q(model, rng) for _ in range(CONFIGURATIONS)])
    values = {b.name: np.asarray(b.nominal, dtype=float) for b in blocks}
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for k, name in enumerate(offsets):
        values[name] = (k + 1) * np.linalg.matrix_power(quarter, k) @ REDUCTION_OFFSETS
    rows = []
    for k in range(len(offsets)):
        _, J = evaluate(function, blocks, values, Q, np.full(len(Q), k), len(offsets))
        rows.append(J.reshape(-1, J.shape[2]) / sigma)
    labels = full_labels(blocks)
    free = [labels.index(f"{b.name}.{b.names[i]}") for b in blocks for i in b.free]
    J = np.vstack(rows)[:, free]
    names = [labels[i] for i in free]
    frames = [c for c in names if c.split(".", 1)[0] in ("T_ba", *offsets)]
    prior: dict[str, float] = {}
    for b in blocks:
        if b.name in ("T_ba", *offsets) or b.prior_sqrt_info is None:
            continue
        for i in b.free:
            weight = float(np.asarray(b.prior_sqrt_info)[i, i])
            if weight > 0:
                prior[f"{b.name}.{b.names[i]}"] = weight
    rank = {c: 0 if c.startswith("dq.") else 1 for c in names}
    return reduce(J, names, frames, prior, rank)


def blocks_of(model: Any, arm_base: str, ee: str, kinematics: Any,
              joints: Mapping[str, kin.JointFreedom] | None) -> tuple[list[Any], list[str]]:
    """The ``dq`` block and, for placements, the joints' ``P_<joint>`` blocks, and the joints
    placed (:func:`~.arm_kinematics.parameter_blocks`: every coordinate on the chain gets an
    offset)."""
    chosen = (chain_coordinates(model, arm_base, ee) if kinematics == "offsets"
              else kin.moving_joints(model, arm_base, ee))
    dq, placements = kin.parameter_blocks(model, arm_base, ee, kinematics, chosen, joints)
    placed = kin.moving_joints(model, arm_base, ee) if kinematics == "placements" else []
    return [b for b in (dq, *placements) if b is not None], placed

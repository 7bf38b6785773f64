"""The four calibration procedures as simulated recordings with their ground truth.

- ``base_rotation``: the base turns in place, counter-clockwise (yaw increasing by
  ``2 pi / poses`` a stop), through ``poses`` yaws spread over a full turn (note, sec. 3.1);
  Vicon tracks the base model, ``T_wv = T_wb T_bv``.
- ``base_drive``: the base drives forward in ``poses - 1`` legs, stopping between them (sec. 3.2).
- ``arm``: the base stands still while the arm visits ``poses`` random configurations (its
  ringing on arrival kept within the URDF's position and velocity limits:
  :meth:`.motion.Plan.within`); Vicon tracks base and tool, ``T_wt = T_wb T_ba T_ae(q_a)
  T_et`` (sec. 4, eq. 1), with ``T_ae`` from Pinocchio's numeric forward kinematics of the
  given model, or of the true robot when its joint geometry differs
  (``RobotTruth.joint_placement_xi``, ``joint_offsets``: the joint states then carry ``q_a -
  dq`` and the truth's ``static_poses`` what the encoders read, noise-free).
- ``force``: the arm holds still and a mass is hung on the sensor ``poses`` times (sec. 5):
  each hang and each removal takes 0.6 s, then the load swings (:mod:`.motion`'s ring: 15 %
  overshoot at 1.5 Hz, decaying with a time constant of 0.3 s).

Joint states always carry the arm joints, four wheel joints and a gripper joint, in a shuffled
order, as a real robot's merged ``/joint_states`` would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib import lie
from casadi_calib.errors import InputError, ModelError
from casadi_calib.simulate import sensors as sim
from casadi_calib.simulate.config import SimConfig
from casadi_calib.simulate.joint_errors import offsets_by_index, perturbed_model
from casadi_calib.simulate.motion import Plan
from casadi_calib.simulate.sensors import FloatArray, Recorded

KINDS = ("base_rotation", "base_drive", "arm", "force")
WHEELS = ("front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel")
WHEEL_RADIUS_M = 0.1
WHEEL_LEVER_M = 0.6
"""Half-length plus half-width of a mecanum base: wheel travel per rad of yaw (m)."""


@dataclass(frozen=True)
class Arm:
    """The arm part of a Pinocchio model: chain joints from frame {a} to frame {e}."""

    model: Any
    names: tuple[str, ...]
    q_index: tuple[int, ...]
    lower: FloatArray
    upper: FloatArray
    T_ba_nominal: FloatArray
    T_et_nominal: FloatArray
    arm_base: int
    ee: int
    rate: FloatArray
    """Velocity limits of the chain joints (rad/s, m/s; ``inf`` where the URDF gives none)."""

    @classmethod
    def of(
        cls,
        model: Any,
        tool_xyz: tuple[float, float, float],
        base: str = "base_link",
        arm_base: str = "arm_base",
        ee: str = "ee",
        tool: str = "tool",
    ) -> Arm:
        for name in (arm_base, ee):
            if not model.existFrame(name):
                raise ModelError(f"robot model has no frame {name!r}")
        fa, fe = model.getFrameId(arm_base), model.getFrameId(ee)
        stop = model.frames[fa].parentJoint
        chain, j = [], model.frames[fe].parentJoint
        while j != stop and j != 0:
            chain.append(j)
            j = model.parents[j]
        if j != stop:
            raise ModelError(f"frame {ee!r} is not below frame {arm_base!r} in the robot model")
        joints = list(reversed(chain))
        for j in joints:
            if model.joints[j].nq != 1:
                raise ModelError(
                    f"arm joint {model.names[j]!r} has {model.joints[j].nq} "
                    "coordinates; the simulator moves 1-coordinate joints"
                )
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        T_ba = np.eye(4)
        if model.existFrame(base):
            T_ba = (data.oMf[model.getFrameId(base)].inverse() * data.oMf[fa]).homogeneous
        if model.existFrame(tool):
            T_et = (data.oMf[fe].inverse() * data.oMf[model.getFrameId(tool)]).homogeneous
        else:
            T_et = lie.transform(np.eye(3), np.asarray(tool_xyz))
        q_index = tuple(model.joints[j].idx_q for j in joints)
        lower = np.array([model.lowerPositionLimit[i] for i in q_index])
        upper = np.array([model.upperPositionLimit[i] for i in q_index])
        lower = np.where(np.isfinite(lower), lower, -np.pi)
        upper = np.where(np.isfinite(upper), upper, np.pi)
        rate = np.array([model.velocityLimit[model.joints[j].idx_v] for j in joints], float)
        return cls(
            model,
            tuple(model.names[j] for j in joints),
            q_index,
            lower,
            upper,
            np.asarray(T_ba),
            np.asarray(T_et),
            fa,
            fe,
            np.where(np.isfinite(rate) & (rate > 0), rate, np.inf),
        )

    def deflection(self, q_arm: FloatArray, compliance: float, payload_kg: float,
                   gravity: float) -> FloatArray:
        """``(N, joints)`` joint deflections ``c J_p(q)^T m g`` (rad) of a compliance ``c``
        (rad/(N m)) under a payload at the flange (kg), gravity along -z of {a}: ``J_p`` is
        the flange position's Jacobian in {a} (Pinocchio's, frame {e} oriented as {a})."""
        out = np.zeros_like(q_arm)
        if compliance == 0.0:
            return out
        data = self.model.createData()
        q = pin.neutral(self.model)
        force = np.array([0.0, 0.0, -payload_kg * gravity])
        cols = [self.model.joints[j].idx_v for j in
                (self.model.getJointId(n) for n in self.names)]
        for k, row in enumerate(q_arm):
            q[list(self.q_index)] = row
            pin.computeJointJacobians(self.model, data, q)
            pin.framesForwardKinematics(self.model, data, q)
            J = pin.getFrameJacobian(self.model, data, self.ee, pin.LOCAL_WORLD_ALIGNED)
            C_wa = data.oMf[self.arm_base].rotation
            out[k] = compliance * (J[:3, cols].T @ (C_wa @ force))
        return out

    def T_ae(self, q_arm: FloatArray) -> FloatArray:
        """``(N, 4, 4)`` flange poses in {a} by Pinocchio's numeric forward kinematics."""
        data = self.model.createData()
        q = pin.neutral(self.model)
        out = np.empty((q_arm.shape[0], 4, 4))
        for k, row in enumerate(q_arm):
            q[list(self.q_index)] = row
            pin.framesForwardKinematics(self.model, data, q)
            out[k] = (data.oMf[self.arm_base].inverse() * data.oMf[self.ee]).homogeneous
        return out


def _planar(xy_yaw: FloatArray) -> FloatArray:
    """``T_wb`` (N, 4, 4) of planar base poses ``(x, y, yaw)``."""
    c, s = np.cos(xy_yaw[:, 2]), np.sin(xy_yaw[:, 2])
    T = np.zeros((xy_yaw.shape[0], 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :2, 3] = xy_yaw[:, :2]
    return T


def _matrix(T: FloatArray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T).reshape(4, 4)]


@dataclass(frozen=True)
class Scenario:
    """Messages of every topic and the ground truth (JSON-ready) of one simulated recording."""

    kind: str
    topics: list[Recorded]
    truth: dict[str, Any]


def generate(kind: str, config: SimConfig, model: Any, cdr: bool) -> Scenario:
    """Simulate procedure ``kind`` (one of :data:`KINDS`) on the Pinocchio ``model``."""
    if kind not in KINDS:
        raise InputError(f"unknown procedure {kind!r}; expected one of {', '.join(KINDS)}")
    if config.poses < 2:
        raise InputError(f"a simulated procedure needs at least 2 static poses, not {config.poses}")
    rng = np.random.default_rng(config.seed)
    truth_cfg, sensors, start = config.truth, config.sensors, config.start_stamp_ns
    arm = Arm.of(model, truth_cfg.tool_nominal_xyz)
    # the true arm: the model's joint placements perturbed, its encoders offset (joint_errors)
    true_arm = (
        replace(arm, model=perturbed_model(model, truth_cfg.joint_placement_xi, arm.names))
        if truth_cfg.joint_placement_xi
        else arm
    )
    dq_arm = offsets_by_index(truth_cfg.joint_offsets, arm.names)
    T_ba = arm.T_ba_nominal @ lie.se3_exp(np.asarray(truth_cfg.T_ba_xi))
    T_et = arm.T_et_nominal @ lie.se3_exp(np.asarray(truth_cfg.T_et_xi))
    T_bv = lie.transform(
        lie.rpy_to_rotation(np.asarray(truth_cfg.T_bv_rpy)), np.asarray(truth_cfg.T_bv_xyz)
    )
    C_bf = np.asarray(lie.rpy_to_rotation(np.asarray(truth_cfg.C_bf_rpy)))
    home = (
        np.asarray(config.arm_home, float)
        if config.arm_home
        else np.where((arm.lower <= 0) & (arm.upper >= 0), 0.0, 0.5 * (arm.lower + arm.upper))
    )
    base0 = np.asarray(truth_cfg.base_xy_yaw, float)
    n = config.poses
    profile = config.motion

    base_plan = Plan.through(base0[None], profile)
    arm_plan = Plan.through(home[None], profile)
    load_plan = Plan.through([[0.0]], profile)
    if kind == "base_rotation":
        yaws = base0[2] + 2 * np.pi * np.arange(n) / n
        base_plan = Plan.through(
            np.column_stack([np.tile(base0[:2], (n, 1)), yaws]), profile, config.base_rotation_speed
        )
        plan = base_plan
    elif kind == "base_drive":
        d = config.drive_leg_m * np.arange(n)
        heading = np.array([np.cos(base0[2]), np.sin(base0[2])])
        xy = base0[:2] + d[:, None] * heading
        base_plan = Plan.through(
            np.column_stack([xy, np.full(n, base0[2])]), profile, config.drive_speed
        )
        plan = base_plan
    elif kind == "arm":
        lo = np.maximum(arm.lower, home - config.arm_range_rad)
        hi = np.minimum(arm.upper, home + config.arm_range_rad)
        targets = rng.uniform(lo, hi, (n, len(arm.names)))
        # the servos' ringing within the URDF's position and speed limits
        arm_plan = Plan.through(targets, profile, config.arm_speed).within(
            arm.lower, arm.upper, arm.rate)
        plan = arm_plan
    else:
        hang = replace(profile, move_s=0.6, overshoot=0.15, ring_hz=1.5, ring_decay_s=0.3)
        load_plan = Plan.through(np.r_[0.0, np.tile([1.0, 0.0], n)][:, None], hang)
        plan = load_plan
    duration = plan.duration_s + profile.hold_s * 0.5

    def base_pose(t: FloatArray) -> FloatArray:
        return np.asarray(base_plan(t - profile.hold_s * 0.25))

    def arm_q(t: FloatArray) -> FloatArray:
        return np.asarray(arm_plan(t - profile.hold_s * 0.25))

    def joints(t: FloatArray) -> FloatArray:
        pose = base_pose(t)
        travel = (pose[:, :2] - base0[:2]) @ np.array([np.cos(base0[2]), np.sin(base0[2])])
        turn = WHEEL_LEVER_M * (pose[:, 2] - base0[2])
        wheels = np.column_stack([travel - turn, travel + turn, travel - turn, travel + turn])
        gripper = np.full((t.size, 1), 0.04)
        return np.hstack([arm_q(t) - dq_arm, wheels / WHEEL_RADIUS_M, gripper])

    names = [*arm.names, *WHEELS, "gripper_finger_joint"]
    order = rng.permutation(len(names))

    def published(t: FloatArray) -> FloatArray:
        return joints(t)[:, order]

    def T_wv(t: FloatArray) -> FloatArray:
        return _planar(base_pose(t)) @ T_bv

    # the robot's own error: a pose error per posture, and compliance under gravity
    # (a stream of its own: the recordings without it stay as they were, draw for draw)
    posture_xi = np.random.default_rng([config.seed, 28]).normal(
        size=(len(plan.targets), 6)) * np.repeat(np.asarray(truth_cfg.posture_error, float), 3)
    posture_starts = plan.hold_intervals()[:, 0] + profile.hold_s * 0.25

    def true_q(t: FloatArray) -> FloatArray:
        q = arm_q(t)
        return q + true_arm.deflection(q, truth_cfg.compliance_rad_per_nm,
                                       truth_cfg.payload_kg, truth_cfg.gravity)

    def T_wt(t: FloatArray) -> FloatArray:
        T = _planar(base_pose(t)) @ T_ba @ true_arm.T_ae(true_q(t)) @ T_et
        if not np.any(posture_xi):
            return T
        k = np.clip(np.searchsorted(posture_starts, t, side="right") - 1, 0, len(posture_xi) - 1)
        return T @ np.asarray(lie.se3_exp(posture_xi[k]))

    g_b = np.array([0.0, 0.0, -truth_cfg.gravity])

    def force_f(t: FloatArray) -> FloatArray:
        load = load_plan(t - profile.hold_s * 0.25)[:, 0]
        return truth_cfg.mass_kg * load[:, None] * (C_bf.T @ g_b)[None, :]

    topics = [
        sim.joint_states([names[i] for i in order], published, duration, sensors, start, rng, cdr)
    ]
    hidden: dict[str, list[tuple[float, float]]] = {}
    tracked: dict[str, Callable[[FloatArray], FloatArray]] = {"base": T_wv}
    if kind == "arm":
        tracked["tool"] = T_wt
    for name, fn in tracked.items():
        recorded, hidden[name] = sim.vicon(name, fn, duration, sensors, start, rng, cdr)
        topics.append(recorded)
    if kind == "force":
        topics.append(
            sim.wrench(force_f, np.asarray(truth_cfg.lever_f), duration, sensors, start, rng, cdr)
        )

    holds = plan.hold_intervals() + profile.hold_s * 0.25
    holds[0, 0], holds[-1, 1] = 0.0, duration  # still before the first and after the last move
    static = []
    for i, (t0, t1) in enumerate(holds):
        mid = np.array([0.5 * (t0 + t1)])
        entry: dict[str, Any] = {
            "start_ns": int(start + round(t0 * 1e9)),
            "stop_ns": int(start + round(t1 * 1e9)),
            "joints": dict(zip(names, joints(mid)[0].tolist(), strict=True)),
            "T_wb": _matrix(_planar(base_pose(mid))[0]),
            "T_wv": _matrix(T_wv(mid)[0]),
        }
        if kind == "arm":
            entry["T_wt"] = _matrix(T_wt(mid)[0])
        if kind == "force":
            entry["f_f"] = force_f(mid)[0].tolist()
            entry["loaded"] = bool(load_plan.targets[i, 0] > 0.5)
        static.append(entry)
    truth: dict[str, Any] = {
        "kind": kind,
        "seed": config.seed,
        "arm_joints": list(arm.names),
        "joint_names_published": [names[i] for i in order],
        "T_bv": _matrix(T_bv),
        "T_ba": _matrix(T_ba),
        "T_ba_nominal": _matrix(arm.T_ba_nominal),
        "T_et": _matrix(T_et),
        "T_et_nominal": _matrix(arm.T_et_nominal),
        "C_bf": [list(map(float, row)) for row in C_bf],
        "mass_kg": truth_cfg.mass_kg,
        "gravity": [0.0, 0.0, -truth_cfg.gravity],
        "forward_b": [1.0, 0.0, 0.0],
        "time_offset_s": sensors.vicon_latency_s,
        "occlusions_s": {k: [list(v) for v in vs] for k, vs in hidden.items()},
        "static_poses": static,
        "topics": {r.topic: r.msgtype for r in topics},
    }
    if truth_cfg.joint_placement_xi:
        truth["joint_placement_xi"] = {n: list(xi) for n, xi in truth_cfg.joint_placement_xi}
    if truth_cfg.joint_offsets:
        truth["joint_offsets"] = dict(truth_cfg.joint_offsets)
    if np.any(posture_xi) or truth_cfg.compliance_rad_per_nm:
        truth["posture_error"] = list(truth_cfg.posture_error)
        truth["posture_xi"] = posture_xi.tolist()
        truth["compliance_rad_per_nm"] = truth_cfg.compliance_rad_per_nm
        truth["payload_kg"] = truth_cfg.payload_kg
    return Scenario(kind, topics, truth)

"""The recorded joint positions against the robot model's position limits: a joint beyond
its URDF limit is a hint of the wrong URDF (another variant of the robot), joints mapped to
the wrong names (``/joint_states`` of another arm, a renamed joint) or degrees read as
radians, which otherwise give a wrong calibration or a bad fit with no word of the cause.

For each coordinate the problem reads whose URDF joint has limits
(:func:`~casadi_calib.robot.model.position_limits`: revolute and prismatic joints, not the
continuous ones, nor a ``<limit>`` without ``lower``/``upper``), the excess of message ``k``

    e_k = max(lower - q_k, q_k - upper)          (rad or m)

is compared with a tolerance: :data:`TOLERANCE_RAD` (revolute), :data:`TOLERANCE_M`
(prismatic). The message with the largest ``e_k`` is named when it exceeds the tolerance.

Velocity limits are not checked: a speed from the differences of recorded positions has the
noise ``sqrt(2) sigma_q / dt`` (a snapshot bag's messages minutes apart say nothing of the
speed between them, and a driver's velocity field is often empty or filtered), and a
recording beyond the velocity limit is still a correct recording of where the joints were.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from casadi_calib.io.streams import JointStream, where
from casadi_calib.robot.model import PositionLimit, position_limits

TOLERANCE_RAD = 0.01
"""rad (0.57 deg): how far beyond a revolute joint's limit a reading may lie before it is
named. A joint at its limit reads beyond it by its encoder's noise and resolution (1e-5 to
1e-4 rad on an arm's absolute encoders) plus its zero offset's error (a few mrad: what a
joint-offset calibration finds); 0.01 rad is several times those, and far below what a wrong
URDF, a joint-name mix-up (tenths of a radian and more) or degrees (57.3 times the angle)
give."""
TOLERANCE_M = 0.001
"""m: the same for a prismatic joint (a lift's or a gripper's encoder and homing: tenths of a
millimetre; a gripper reports its opening to about 0.1 mm)."""


def check_joint_limits(joints: JointStream, model: Any) -> list[str]:
    """One line per recorded joint beyond its URDF position limit by more than the tolerance
    (module docstring): the bag file, the topic, the message of the largest excess (index
    and stamp), the joint, its value, the limit, how many messages exceed it, and what to
    check. ``joints``' columns are named by the model's coordinates (:func:`~casadi_calib.
    robot.model.coordinate_names`); columns the model does not limit are skipped.

    A warning, never a :class:`~casadi_calib.errors.DataError`, however gross the excess: a
    URDF's limits are often not the hardware's (the ``joint_limited`` variants of the UR
    descriptions at +-pi for joints that turn +-2 pi, MoveIt's planning limits, a
    safety controller's soft limits), so a recording beyond them can be a correct recording
    that calibrates correctly, since the calibration uses the URDF's kinematics, not its
    limits; a wrong model, joint map or unit shows in the fit (its chi-square gate, the
    result's status "suspect"), and the warning names the likely cause. A calibration that
    solved is never lost to the check. A revolute joint whose values exceed a full turn,
    ``max |q| > 2 pi``, while ``q pi / 180`` lies within its limits (within the tolerance) is
    said to look like degrees."""
    limits = position_limits(model)
    notes = []
    for column, name in enumerate(joints.names):
        limit = limits.get(name)
        if limit is None or len(joints) == 0:
            continue
        q = joints.position[:, column]
        excess = np.maximum(limit.lower - q, q - limit.upper)
        k = int(np.argmax(excess))
        tolerance = TOLERANCE_RAD if limit.kind == "revolute" else TOLERANCE_M
        if excess[k] <= tolerance:
            continue
        notes.append(_note(joints, name, k, limit, excess, tolerance))
    return notes


def _note(joints: JointStream, name: str, k: int, limit: PositionLimit, excess: np.ndarray,
          tolerance: float) -> str:
    """The line of :func:`check_joint_limits` for joint ``name``, its largest excess at
    message ``k``."""
    column = joints.names.index(name)
    q = joints.position[:, column]
    value = float(q[k])
    unit = "rad" if limit.kind == "revolute" else "m"
    bound = limit.lower if value < limit.lower else limit.upper
    side = "lower" if value < limit.lower else "upper"
    beyond = int(np.count_nonzero(excess > tolerance))
    text = (
        f"{where(joints.source, joints.topic, k, int(joints.t_ns[k]))}: joint {name} reads "
        f"{value:.6g} {unit}, {excess[k]:.3g} {unit} beyond its URDF {side} limit {bound:.6g} "
        f"{unit} ({100 * excess[k] / limit.range:.3g} % of its range "
        f"[{limit.lower:.6g}, {limit.upper:.6g}]; {beyond} of {len(q)} messages beyond it by "
        f"more than {tolerance:g} {unit})")
    if limit.kind == "revolute" and _looks_like_degrees(q, limit, tolerance):
        text += ("; its values in degrees would be within the limits: is the recording in "
                 "degrees? JointState positions are radians")
    return text + ("; check the URDF (another variant of the robot?), the joint names "
                   "(joints mapped to the wrong names, or another arm's joint states) and the "
                   "units (radians, metres)")


def _looks_like_degrees(q: np.ndarray, limit: PositionLimit, tolerance: float) -> bool:
    """More than a full turn, ``max |q| > 2 pi``, and within the limits once read as
    degrees, ``q pi / 180`` in ``[lower - tol, upper + tol]``."""
    as_rad = q * (math.pi / 180.0)
    return bool(np.abs(q).max() > 2 * math.pi
                and as_rad.min() >= limit.lower - tolerance
                and as_rad.max() <= limit.upper + tolerance)

"""The true robot's joint geometry where it differs from its model: placements and offsets.

A joint's placement ``P_j = T_parent,child`` (the URDF origin: the joint frame in its parent
joint's frame at zero motion) is truly ``P_j exp(xi_j)``, a right perturbation with
``xi_j = [v; w]`` (m, rad) in the joint frame; its encoder reads ``q_meas = q_true - dq_j``, so
``q_meas + dq_j = q_true`` (rad, or m for a prismatic joint). The true forward kinematics are
Pinocchio's on a copy of the model with ``jointPlacements[j] = P_j exp6(xi_j)``, evaluated at
the true coordinates. These are the quantities a kinematic calibration estimates: its
calibrated model at the measured ``q`` is the original at ``q + dq`` with the calibrated
placements.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib.errors import InputError

Vector6 = tuple[float, float, float, float, float, float]
PlacementErrors = tuple[tuple[str, Vector6], ...]
OffsetErrors = tuple[tuple[str, float], ...]


def _check_joints(names: Sequence[str], allowed: Sequence[str], what: str) -> None:
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise InputError(
            f"{what}: {', '.join(map(repr, unknown))} not a moving arm joint "
            f"({', '.join(allowed)})"
        )
    if len(set(names)) != len(names):
        raise InputError(f"{what}: a joint is named twice in {list(names)}")


def perturbed_model(model: Any, placement_xi: PlacementErrors, arm_joints: Sequence[str]) -> Any:
    """A copy of ``model`` whose joints ``name`` have placements ``P_j exp6(xi)`` (the
    given model is left as it was); ``arm_joints`` are the joints that may be perturbed."""
    _check_joints([name for name, _ in placement_xi], arm_joints, "joint_placement_xi")
    true_model = pin.Model(model)
    for name, xi in placement_xi:
        v = np.asarray(xi, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise InputError(f"joint_placement_xi of {name!r}: 6 finite numbers (m, rad), "
                             f"got {xi!r}")
        j = model.getJointId(name)
        true_model.jointPlacements[j] = model.jointPlacements[j] * pin.exp6(pin.Motion(v))
    return true_model


def offsets_by_index(
    offsets: OffsetErrors, arm_joints: Sequence[str]
) -> np.ndarray:
    """The offsets ``dq`` (rad or m) as an array over ``arm_joints`` (0 where not given)."""
    _check_joints([name for name, _ in offsets], arm_joints, "joint_offsets")
    dq = np.zeros(len(arm_joints))
    for name, value in offsets:
        if not np.isfinite(value):
            raise InputError(f"joint_offsets of {name!r}: a finite number, got {value!r}")
        dq[list(arm_joints).index(name)] = float(value)
    return dq


def random_joint_errors(
    model: Any,
    arm_joints: Sequence[str],
    rng: np.random.Generator,
    position_m: float = 3e-4,
    rotation_rad: float = 5e-4,
    offset_rad: float = 1e-3,
) -> tuple[PlacementErrors, OffsetErrors]:
    """Joint placement errors and offsets of a few tenths of a mm and mrad per joint, drawn
    from ``rng``: per joint of ``arm_joints`` (moving joints of ``model``),
    ``xi = [v; w]`` with ``v ~ N(0, position_m^2 I)`` (m), ``w ~ N(0, rotation_rad^2 I)``
    (rad), and ``dq ~ N(0, offset_rad^2)`` (rad; m for a prismatic joint, scaled by
    ``position_m / rotation_rad``). For :class:`~casadi_calib.simulate.config.RobotTruth`'s
    ``joint_placement_xi`` and ``joint_offsets``."""
    placements: list[tuple[str, Vector6]] = []
    offsets: list[tuple[str, float]] = []
    for name in arm_joints:
        if not model.existJointName(name):
            raise InputError(f"random_joint_errors: the model has no joint {name!r}")
        v = rng.normal(0.0, position_m, 3)
        w = rng.normal(0.0, rotation_rad, 3)
        x, y, z = (float(c) for c in v)
        rx, ry, rz = (float(c) for c in w)
        placements.append((name, (x, y, z, rx, ry, rz)))
        prismatic = "JointModelP" in model.joints[model.getJointId(name)].shortname()
        scale = position_m / rotation_rad if prismatic else 1.0
        offsets.append((name, float(rng.normal(0.0, offset_rad * scale))))
    return tuple(placements), tuple(offsets)

"""Gravity torques at the joints, numeric per configuration: what a joint compliance deflects
under (:mod:`casadi_calib.calibrations.arm`'s ``compliance``).

With Pinocchio's generalized gravity ``g(q) = dV/dq`` (``computeGeneralizedGravity``: the
torque the motors hold against gravity, N m or N per coordinate) of the model's links and a
payload, the torque gravity applies at the joints is ``tau(q) = -g(q)``; for a point payload
of mass ``m`` at ``p`` alone ``tau = J_p(q)^T m g_w``, ``J_p`` the point's position Jacobian
in the world and ``g_w`` the model's gravity (``[0, 0, -9.81]`` m/s^2 in its root frame). A
joint of compliance ``c`` (rad/(N m)) then deflects by ``c tau`` (the link yields to the load,
the encoder on the motor side does not see it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot.model import to_pinocchio_q

ROUNDING = 1e-12
"""m: a torque below this times the weight (N) gravity acts on is rounding, and read as 0."""


@dataclass(frozen=True)
class Payload:
    """A point mass carried by a frame: ``mass_kg`` (kg) with its centre of mass ``com_m``
    (m) in that frame (the flange {e}, for the arm)."""

    mass_kg: float
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def check(self) -> None:
        """:class:`InputError` unless the mass is finite and >= 0 and the centre finite."""
        if not (np.isfinite(self.mass_kg) and self.mass_kg >= 0):
            raise InputError(f"payload mass_kg must be finite and >= 0, got {self.mass_kg}")
        com = np.asarray(self.com_m, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputError(f"payload com_m must be 3 finite numbers (m), got {self.com_m}")


class GravityTorques:
    """``tau(q)`` (N, nv) of ``model``'s links and ``payload`` carried by frame ``frame``
    (module docstring): a copy of the model with the payload appended to the frame's joint,
    so ``model`` itself is left as it is."""

    def __init__(self, model: Any, frame: str, payload: Payload | None) -> None:
        self.model = pin.Model(model)
        if payload is not None:
            payload.check()
            if not model.existFrame(frame):
                raise ModelError(f"robot model has no frame {frame!r} to carry the payload")
            placement = model.frames[model.getFrameId(frame)]
            com_joint = placement.placement.act(np.asarray(payload.com_m, dtype=float))
            joint = placement.parentJoint
            if payload.mass_kg > 0:
                self.model.appendBodyToJoint(
                    joint, pin.Inertia(float(payload.mass_kg), com_joint, np.zeros((3, 3))),
                    pin.SE3.Identity())
        self.mass_kg = float(sum(inertia.mass for inertia in self.model.inertias))
        """The total mass gravity acts on (kg): 0 means every torque is 0."""

    def __call__(self, q: Any) -> np.ndarray:
        """``tau`` (N, nv) at coordinates ``q`` (N, nv) (casadi_calib's, not Pinocchio's)."""
        Q = np.asarray(q, dtype=float).reshape(-1, self.model.nv)
        out = np.empty_like(Q)
        data = self.model.createData()  # one per call: a calibrator may solve in threads
        for k, row in enumerate(Q):
            out[k] = -pin.computeGeneralizedGravity(self.model, data,
                                                    to_pinocchio_q(self.model, row))
        # rounding (a joint whose axis is along gravity gets 1e-15 N m, not 0): to 0, so that
        # its compliance has no column rather than one of rounding errors
        weight = self.mass_kg * float(np.linalg.norm(self.model.gravity.linear))
        out[np.abs(out) <= ROUNDING * weight] = 0.0
        return out

"""The faults ``casadi-calib verify`` is for, applied to a simulated robot's truth.

Each fault changes one calibrated quantity of :class:`~casadi_calib.simulate.config.RobotTruth`
by a translation of ``position_m`` and a rotation of ``rotation_rad`` in a direction drawn from
``seed`` (unit vectors; "in the plane" where the fault is planar):

- ``tool_remounted``: the tool moved on the flange, ``T_et' = T_et exp([p u; r w])`` (``u``,
  ``w`` random unit vectors);
- ``mount_shifted``: the arm's mount slid on the base, ``T_ba' = exp([p u; 0, 0, +-r]) T_ba``
  with ``u`` horizontal in the base frame (its height, a measured constraint, kept);
- ``vicon_model_recreated``: the base's Vicon model re-created off the old one (the zero pose
  changed), ``T_bv' = T_bv exp([p u; 0, 0, +-r])`` with ``u`` horizontal in {v} (the base
  calibration determines x, y and yaw; the model's height stays);
- ``base_yaw_changed``: the base model's yaw offset changed, ``T_bv' = T_bv exp([0; 0, 0, +-r])``
  (``position_m`` unused).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.simulate import default_model
from casadi_calib.simulate.config import RobotTruth
from casadi_calib.simulate.procedures import Arm

FAULTS = ("tool_remounted", "mount_shifted", "vicon_model_recreated", "base_yaw_changed")
DEFAULT_SIZE = {"tool_remounted": (1e-3, 0.0), "mount_shifted": (1e-3, 0.0),
                "vicon_model_recreated": (2e-3, 0.0), "base_yaw_changed": (0.0, 3.5e-3)}
"""Per fault its default (m, rad) when none is given."""


@dataclass(frozen=True)
class Fault:
    """A fault by name (:data:`FAULTS`), its size (m, rad) and the seed of its direction."""

    name: str
    position_m: float
    rotation_rad: float
    seed: int = 0

    def __post_init__(self) -> None:
        if self.name not in FAULTS:
            raise InputError(f"unknown fault {self.name!r}; expected one of {', '.join(FAULTS)}")
        if not (self.position_m >= 0.0 and self.rotation_rad >= 0.0):
            raise InputError(f"fault {self.name}: sizes must be >= 0, got {self.position_m} m, "
                             f"{self.rotation_rad} rad")

    def delta(self) -> np.ndarray:
        """The perturbation ``[v; w]`` (m, rad) of the module doc."""
        rng = np.random.default_rng([self.seed, 31])
        if self.name == "tool_remounted":
            u, w = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
            return np.concatenate([self.position_m * u, self.rotation_rad * w])
        angle = rng.uniform(0.0, 2.0 * np.pi)
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        p = 0.0 if self.name == "base_yaw_changed" else self.position_m
        return np.array([p * np.cos(angle), p * np.sin(angle), 0.0, 0.0, 0.0,
                         sign * self.rotation_rad])

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "position_m": self.position_m,
                "rotation_rad": self.rotation_rad, "seed": self.seed,
                "delta": self.delta().tolist()}


def fault(name: str, position_mm: float | None = None, rotation_deg: float | None = None,
          seed: int = 0) -> Fault:
    """:class:`Fault` from a command line's units (mm, deg; None: the fault's default)."""
    if name not in FAULTS:
        raise InputError(f"unknown fault {name!r}; expected one of {', '.join(FAULTS)}")
    p, r = DEFAULT_SIZE[name]
    if position_mm is not None or rotation_deg is not None:
        p = 0.0 if position_mm is None else position_mm * 1e-3
        r = 0.0 if rotation_deg is None else np.radians(rotation_deg)
    return Fault(name, float(p), float(r), seed)


def _vector6(xi: np.ndarray) -> tuple[float, float, float, float, float, float]:
    a, b, c, d, e, f = (float(v) for v in np.asarray(xi).ravel())
    return a, b, c, d, e, f


def apply(truth: RobotTruth, f: Fault, T_ba_nominal: np.ndarray | None = None) -> RobotTruth:
    """``truth`` with the fault ``f`` (module doc); ``T_ba_nominal``: the model's nominal mount
    (the bundled robot's when None), of which ``truth.T_ba_xi`` is the right perturbation."""
    d = f.delta()
    if f.name == "tool_remounted":
        T = lie.se3_exp(np.asarray(truth.T_et_xi)) @ lie.se3_exp(d)
        return replace(truth, T_et_xi=_vector6(lie.se3_log(T)))
    if f.name == "mount_shifted":
        if T_ba_nominal is None:
            T_ba_nominal = Arm.of(default_model(), truth.tool_nominal_xyz).T_ba_nominal
        N = np.asarray(T_ba_nominal, dtype=float)
        T = lie.se3_exp(d) @ N @ lie.se3_exp(np.asarray(truth.T_ba_xi))
        return replace(truth, T_ba_xi=_vector6(lie.se3_log(lie.se3_inverse(N) @ T)))
    T_bv = np.asarray(lie.transform(lie.rpy_to_rotation(np.asarray(truth.T_bv_rpy)),
                                    np.asarray(truth.T_bv_xyz)))
    T = T_bv @ lie.se3_exp(d)
    xyz = tuple(float(v) for v in T[:3, 3])
    rpy = tuple(float(v) for v in lie.rotation_to_rpy(T[:3, :3]))
    return replace(truth, T_bv_xyz=xyz, T_bv_rpy=rpy)  # type: ignore[arg-type]

"""The estimates of a solve as typed records, each with its result.json data (``to_json``) and
units (``units``), and :class:`Estimates`, the base of each kind's record of what it estimates.

Conventions (CONTRIBUTING.md): a transform ``T`` (4x4) is that of the child frame in the
parent; its 1-sigma are those of the right perturbation ``T = T_hat exp(xi)``,
``xi = (x, y, z: m; rx, ry, rz: rad)``; None marks a sigma the data leave undetermined
(infinite or not a number). Quaternions are ``(x, y, z, w)``; roll-pitch-yaw as URDF.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Protocol

import numpy as np
import numpy.typing as npt

from casadi_calib import lie
from casadi_calib.problem_file.declarations import SE3_COMPONENTS
from casadi_calib.records.frames import Picture
from casadi_calib.records.json_types import Json, JsonObject

FloatArray = npt.NDArray[np.float64]

TRANSFORM_UNITS: JsonObject = {
    "xyz": "m", "rpy": "rad (URDF: R = Rz(yaw) Ry(pitch) Rx(roll))",
    "quat_xyzw": "1 (x, y, z, w)", "matrix": "m (last column), 1 (rotation)",
    "std": "1 sigma of xi = (x, y, z: m; rx, ry, rz: rad), T = T_hat exp(xi)"}
ZERO_POSE_UNITS: JsonObject = {"position": "m", "orientation_xyzw": "1 (x, y, z, w)",
                               "std": "1 sigma (x, y, z: m; rx, ry, rz: rad)"}
LIST_UNITS = "1 (quaternion x, y, z, w)"
"""result.json's unit of an estimate written as a list (a quaternion; also ``dq_held``,
a list of joint names, as result.json has always said)."""


def finite(v: float) -> float | None:
    """``v`` as a float, None when infinite or not a number (an undetermined sigma)."""
    return float(v) if np.isfinite(v) else None


def sigmas(std: Sequence[float] | FloatArray) -> tuple[float | None, ...]:
    """1-sigma as result.json writes them: None where undetermined."""
    return tuple(finite(float(s)) for s in np.asarray(std, dtype=float).ravel())


class Estimate(Protocol):
    """One estimated quantity: its result.json data and their units."""

    def to_json(self) -> Json: ...

    def units(self) -> Json: ...


@dataclass(frozen=True)
class TransformEstimate:
    """A rigid transform ``T`` (4x4; m, rotation) and the 1-sigma of its right perturbation
    (x, y, z: m; rx, ry, rz: rad; None: undetermined). ``urdf_origin``: a joint's origin in
    the URDF (the arm's placements), which result.json marks; ``perturbation``: the right
    perturbation ``xi = log(T_nominal^-1 T)`` from the nominal it was solved about (x, y, z:
    m; rx, ry, rz: rad; the components ``std`` is of), when result.json prints it."""

    T: FloatArray
    std: tuple[float | None, ...]
    urdf_origin: bool = False
    perturbation: tuple[float, ...] | None = None

    @classmethod
    def of(cls, T: FloatArray, std: Sequence[float] | FloatArray,
           urdf_origin: bool = False, perturbation: Sequence[float] | FloatArray | None = None,
           ) -> TransformEstimate:
        xi = None if perturbation is None else tuple(
            float(v) for v in np.asarray(perturbation, dtype=float).ravel())
        return cls(np.asarray(T, dtype=float), sigmas(std), urdf_origin, xi)

    @property
    def xyz(self) -> FloatArray:
        """The translation (m)."""
        return np.asarray(self.T[:3, 3], dtype=float)

    def std_of(self, component: str) -> float | None:
        """The 1-sigma of ``component`` (``x`` ... ``rz``)."""
        return self.std[SE3_COMPONENTS.index(component)]

    def to_json(self) -> JsonObject:
        """``xyz`` (m), ``rpy`` (rad), ``quat_xyzw``, ``matrix`` (4x4) and ``std`` by
        component; ``urdf_origin: true`` for a joint's origin, then its ``perturbation`` by
        component when known."""
        C = self.T[:3, :3]
        out: JsonObject = {
            "xyz": self.T[:3, 3].tolist(),
            "rpy": lie.rotation_to_rpy(C).tolist(),
            "quat_xyzw": lie.rotation_to_quat_xyzw(C).tolist(),
            "matrix": self.T.tolist(),
            "std": dict(zip(SE3_COMPONENTS, self.std, strict=True)),
        }
        if self.urdf_origin:
            out["urdf_origin"] = True
        if self.perturbation is not None:
            out["perturbation"] = dict(zip(SE3_COMPONENTS, self.perturbation, strict=True))
        return out

    def units(self) -> Json:
        return TRANSFORM_UNITS


@dataclass(frozen=True)
class VectorEstimate:
    """Named components (``names``) of one vector with their 1-sigma (None: undetermined),
    all in ``unit`` (``m`` for positions, ``rad`` for joint offsets)."""

    names: tuple[str, ...]
    value: tuple[float, ...]
    std: tuple[float | None, ...]
    unit: str

    @classmethod
    def of(cls, value: Sequence[float] | FloatArray, std: Sequence[float] | FloatArray,
           unit: str, names: Sequence[str]) -> VectorEstimate:
        values = tuple(float(v) for v in np.asarray(value, dtype=float).ravel())
        return cls(tuple(names), values, sigmas(std), unit)

    def __post_init__(self) -> None:
        if not len(self.names) == len(self.value) == len(self.std):
            raise ValueError(f"VectorEstimate: {len(self.names)} names, {len(self.value)} "
                             f"values and {len(self.std)} sigmas")

    def component(self, name: str) -> tuple[float, float | None]:
        """The value and 1-sigma of component ``name`` (``unit``)."""
        k = self.names.index(name)
        return self.value[k], self.std[k]

    def to_json(self) -> JsonObject:
        return {"value": dict(zip(self.names, self.value, strict=True)),
                "std": dict(zip(self.names, self.std, strict=True)), "unit": self.unit}

    def units(self) -> Json:
        return {"value": self.unit, "std": f"{self.unit} (1 sigma)"}


@dataclass(frozen=True)
class ScalarEstimate:
    """One number and its 1-sigma (None: undetermined) in ``unit`` (``rad`` for angles)."""

    value: float
    std: float | None
    unit: str

    def to_json(self) -> JsonObject:
        return {"value": self.value, "std": self.std, "unit": self.unit}

    def units(self) -> Json:
        return {"value": self.unit, "std": f"{self.unit} (1 sigma)"}


@dataclass(frozen=True)
class ZeroPoseEstimate:
    """vicon_bridge's zero pose ``T_wv^0``: position (m), orientation quaternion
    ``(x, y, z, w)`` and the 1-sigma of its right perturbation (x, y, z: m; rx, ry, rz: rad;
    None: unknown, as for a zero pose from a given ``T_vr``)."""

    position: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]
    std: tuple[float | None, ...]

    def to_json(self) -> JsonObject:
        return {"position": list(self.position),
                "orientation_xyzw": list(self.orientation_xyzw),
                "std": dict(zip(SE3_COMPONENTS, self.std, strict=True))}

    def units(self) -> Json:
        return ZERO_POSE_UNITS


@dataclass(frozen=True)
class QuaternionEstimate:
    """A rotation as a unit quaternion ``(x, y, z, w)``, without its sigma."""

    xyzw: tuple[float, float, float, float]

    def to_json(self) -> Json:
        return list(self.xyzw)

    def units(self) -> Json:
        return LIST_UNITS


@dataclass(frozen=True)
class NumberEstimate:
    """A dimensionless number without its sigma (a ratio)."""

    value: float

    def to_json(self) -> Json:
        return self.value

    def units(self) -> Json:
        return "1"


@dataclass(frozen=True)
class NamesEstimate:
    """Names the solve decided (the joint offsets held at zero)."""

    names: tuple[str, ...]

    def to_json(self) -> Json:
        return list(self.names)

    def units(self) -> Json:
        return LIST_UNITS


@dataclass(frozen=True)
class ReductionEstimate:
    """The base-parameter reduction of a kinematic calibration: the parameters estimated
    (``retained``), those held at nominal because the others absorb them exactly (``held``),
    the retained ones the recorded configurations leave undetermined, those held because the
    recording cannot determine them, per retained parameter ``beta_i`` the combination it
    stands for, ``beta_i = theta_i + sum_h c_ih theta_h`` (held ``h`` -> ``c_ih``), and those
    held because their 1-sigma exceeded their limit (``[options] hold_sigma_*``: label -> that
    1-sigma, m or rad; result.json writes them before the combinations)."""

    retained: tuple[str, ...]
    held: tuple[str, ...]
    undetermined_by_data: tuple[str, ...]
    held_by_data: tuple[str, ...]
    combinations: Mapping[str, Mapping[str, float]]
    held_uncertain: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> JsonObject:
        return {"retained": list(self.retained), "held": list(self.held),
                "undetermined_by_data": list(self.undetermined_by_data),
                "held_by_data": list(self.held_by_data),
                "held_uncertain": dict(self.held_uncertain),
                "combinations": {k: dict(v) for k, v in self.combinations.items()}}

    def units(self) -> Json:
        return "1"


@dataclass(frozen=True)
class PlacementsEstimate:
    """Per joint its calibrated URDF origin (:class:`TransformEstimate`, in its parent link)."""

    joints: Mapping[str, TransformEstimate]

    def to_json(self) -> JsonObject:
        return {joint: T.to_json() for joint, T in self.joints.items()}

    def units(self) -> Json:
        return "1"


@dataclass(frozen=True)
class Estimates:
    """What a solve estimated, one field per quantity (None: not estimated by this problem);
    each kind has its subclass. Readers go through :meth:`entries`, never by string key."""

    def entries(self) -> Iterator[tuple[str, Estimate]]:
        """The estimated quantities by name (result.json's keys), in the record's order."""
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                yield f.name, value

    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.entries())

    def to_json(self) -> JsonObject:
        """result.json's ``estimates``."""
        return {name: e.to_json() for name, e in self.entries()}

    def units(self) -> JsonObject:
        """result.json's ``units.estimates``."""
        return {name: e.units() for name, e in self.entries()}

    def headline(self) -> str:
        """The main estimates in one line (mm and deg) for the summary table."""
        return ""

    def picture(self, arrays: Mapping[str, object]) -> Picture | None:
        """What the report draws of the calibration from these estimates and the samples a
        solve kept (``Solved.arrays``), or None (the kind draws nothing)."""
        return None

"""``[verify]``: the practical tolerance ``casadi-calib verify`` holds a calibration to.

A component has moved when its change exceeds the larger of 3 combined sigma and this
tolerance (:mod:`casadi_calib.verify.compare`): translations against ``position_mm``,
rotations (and angles) against ``rotation_deg``. Every kind's file may have the table; only
``verify`` reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from casadi_calib.problem_file.declarations import Key
from casadi_calib.problem_file.tables import Range, Table

DEFAULT_POSITION_MM = 0.5
"""Default practical tolerance on a translation (mm)."""
DEFAULT_ROTATION_DEG = 0.1
"""Default practical tolerance on a rotation or angle (deg)."""
TOLERANCE_RANGE = Range(0.0, 1e4, open_low=True)


@dataclass(frozen=True)
class Tolerance:
    """The tolerance: a translation's (mm) and a rotation's (deg)."""

    position_mm: float = DEFAULT_POSITION_MM
    rotation_deg: float = DEFAULT_ROTATION_DEG

    @property
    def position_m(self) -> float:
        return self.position_mm * 1e-3

    @property
    def rotation_rad(self) -> float:
        return math.radians(self.rotation_deg)


@dataclass(frozen=True)
class ToleranceTable:
    """``{ position_mm = number, rotation_deg = number }``, each > 0, read as a
    :class:`Tolerance` (an absent entry keeps its default)."""

    text: str = "table `{ position_mm, rotation_deg }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.get(name, dict, None, "a table { position_mm, rotation_deg }")
        if value is None:
            return default
        out = {}
        for key, v in value.items():
            if key not in ("position_mm", "rotation_deg"):
                raise table.fail(f"{name}.{key}", "unknown entry; expected position_mm, "
                                 "rotation_deg")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise table.fail(f"{name}.{key}", f"expected a number, got {v!r}")
            table.check_range(f"{name}.{key}", float(v), TOLERANCE_RANGE)
            out[str(key)] = float(v)
        return Tolerance(**out)


@dataclass(frozen=True)
class VerifySettings:
    """``[verify]`` of every kind, read from :data:`KEYS`."""

    tolerance: Tolerance
    """A component has moved when its change exceeds the larger of this (mm, deg) and 3
    combined sigma."""


KEYS = (
    Key("tolerance", ToleranceTable(), Tolerance(),
        "the practical tolerance of `casadi-calib verify`: a component moved when its change "
        "exceeds the larger of this and 3 combined sigma", "mm, deg",
        doc_default=f"{{ position_mm = {DEFAULT_POSITION_MM}, rotation_deg = "
        f"{DEFAULT_ROTATION_DEG} }}"),
)
"""``[verify]`` keys of every kind."""

"""Extra constraints on parameter values: ``lower <= g(values) <= upper`` (equality when equal).

In Python any CasADi expression of the block values is accepted; for problem files a small
named set is plain data: ``"T_ba.z"`` (translation x, y, z in m, of an SE(3) block's value),
``"T_ba.yaw"`` (roll, pitch, yaw in rad, URDF convention, of an SE(3) or SO(3) block), or a
vector block's component by name. Example, a known mount height:
``Constraint.named("T_ba.z", equals=0.72)``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError

_TRANSLATION = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Constraint:
    """``lower <= function(values) <= upper``; ``values`` maps block names to CasADi values.

    A named constraint (:meth:`named`) has ``target = "block.component"`` instead of a
    function; the problem resolves it against its blocks."""

    name: str
    function: Callable[[Mapping[str, Any]], Any] | None = None
    lower: float | np.ndarray = -np.inf
    upper: float | np.ndarray = np.inf
    target: str | None = None

    @staticmethod
    def named(
        target: str,
        *,
        equals: float | None = None,
        lower: float | None = None,
        upper: float | None = None,
    ) -> Constraint:
        """A constraint on ``"block.component"`` given as plain data (see the module docstring)."""
        if target.count(".") != 1 or not all(target.split(".")):
            raise InputError(f"constraint target {target!r} must read 'block.component'")
        if equals is not None and (lower is not None or upper is not None):
            raise InputError(f"constraint {target}: give equals, or lower and/or upper")
        if equals is None and lower is None and upper is None:
            raise InputError(f"constraint {target}: needs equals, lower or upper")
        lo = equals if equals is not None else (-np.inf if lower is None else lower)
        hi = equals if equals is not None else (np.inf if upper is None else upper)
        if not lo <= hi:
            raise InputError(f"constraint {target}: lower {lo} is above upper {hi}")
        return Constraint(target, None, float(lo), float(hi), target)

    def expression(self, values: Mapping[str, Any], names: Mapping[str, tuple[str, ...]]) -> Any:
        """The constrained quantity as a column; ``names`` gives each block's component names."""
        if self.target is None:
            if self.function is None:
                raise InputError(f"constraint {self.name}: needs a function or a target")
            out = self.function(values)
        else:
            block, component = self.target.split(".")
            if block not in values:
                raise InputError(
                    f"constraint {self.target}: unknown block {block!r}; blocks are "
                    f"{sorted(values)}"
                )
            out = select(values[block], names[block], component, self.target)
        return ca.reshape(out, -1, 1)

    def bounds(self, size: int) -> tuple[np.ndarray, np.ndarray]:
        lo = np.broadcast_to(np.asarray(self.lower, dtype=float), (size,)).copy()
        hi = np.broadcast_to(np.asarray(self.upper, dtype=float), (size,)).copy()
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise InputError(f"constraint {self.name}: bounds {lo} .. {hi} are not ordered")
        return lo, hi


def select(value: Any, names: tuple[str, ...], component: str, target: str) -> Any:
    """The named component of a block value (4x4 transform, 3x3 rotation or vector)."""
    rows, cols = value.shape
    if (rows, cols) == (4, 4):
        if component in _TRANSLATION:
            return value[_TRANSLATION.index(component), 3]
        if component in _RPY:
            return lie.rotation_to_rpy(value[0:3, 0:3])[_RPY.index(component)]
        raise InputError(
            f"constraint {target}: an SE(3) block has components "
            f"{list(_TRANSLATION + _RPY)}, not {component!r}"
        )
    if (rows, cols) == (3, 3):
        if component in _RPY:
            return lie.rotation_to_rpy(value)[_RPY.index(component)]
        raise InputError(
            f"constraint {target}: an SO(3) block has components {list(_RPY)}, not {component!r}"
        )
    if component not in names:
        raise InputError(f"constraint {target}: components are {list(names)}, not {component!r}")
    return value[names.index(component)]

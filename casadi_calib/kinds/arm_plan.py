"""The ``[plan]`` table of an arm problem file: which configurations to record, and how many.

    [plan]
    poses = 6                                  # K, the poses to record
    home = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # rad (m: prismatic), one per coordinate
    span = 0.5                                 # rad about home, or { joint = rad, ... }
    candidates = 2000                          # sampled uniformly in home +- span
    tool_box = { min = [0.2, -0.6, 0.5], max = [1.2, 0.6, 1.8] }   # m, the tool in {b}
    min_distance = 0.2                         # rad between any two poses (joint space)

The keys are declared as the kinds' keys are
(:class:`~casadi_calib.problem_file.declarations.Key`), so the parser reads and checks them with
the file's line in every error and the documentation's key tables list them;
:func:`validate_plan` checks them against the robot model (home's length, the URDF's joint
limits, the joints a span table names)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from casadi_calib.problem_file.declarations import (
    ANGLE,
    DISTANCE,
    REQUIRED,
    ErrorAt,
    Key,
    Number,
    Text,
)
from casadi_calib.problem_file.tables import Range, Table, describe
from casadi_calib.robot.model import describe_joints


@dataclass(frozen=True)
class Numbers:
    """A list of numbers of any length (checked against the model later), each in ``within``."""

    within: Range = ANGLE

    @property
    def text(self) -> str:
        return f"list of numbers in {self.within.text}"

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.get(name, list, None, "a list of numbers")
        if value is None:
            return default
        if not value or not all(_is_number(v) for v in value):
            raise table.fail(name, f"expected a list of numbers, got {describe(value)}")
        for v in value:
            table.check_range(name, float(v), self.within)
        return tuple(float(v) for v in value)


SPAN = Range(0.0, 7.0)
"""A span about home (rad, or m for a prismatic joint)."""


@dataclass(frozen=True)
class Span:
    """A number (every coordinate) or a table ``{ coordinate = number }`` (the coordinates it
    does not name stay at home), each in ``within``."""

    within: Range = SPAN
    text: str = "number, or table `{ coordinate = number }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.get(name, (int, float, dict), None, "a number or a table of numbers")
        if value is None:
            return default
        if isinstance(value, dict):
            out = {}
            for joint, v in value.items():
                if not _is_number(v):
                    raise table.fail(f"{name}.{joint}", f"expected a number, got {describe(v)}")
                table.check_range(f"{name}.{joint}", float(v), self.within)
                out[joint] = float(v)
            if not out:
                raise table.fail(name, "expected at least one coordinate")
            return out
        table.check_range(name, float(value), self.within)
        return float(value)


@dataclass(frozen=True)
class Box:
    """``{ min = [x, y, z], max = [x, y, z] }`` (m), read as ``(min, max)`` numpy arrays."""

    text: str = "table `{ min = [3], max = [3] }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        if not table.has(name):
            table.get(name, dict, None, "a table")
            return default
        t = table.table(name)
        low, high = t.vector("min", 3, DISTANCE), t.vector("max", 3, DISTANCE)
        t.finish()
        if low is None or high is None:
            raise table.fail(name, "expected both min = [x, y, z] and max = [x, y, z] (m)")
        empty = [a for a, lo, hi in zip("xyz", low, high, strict=True) if not lo < hi]
        if empty:
            raise table.fail(name, f"empty box: min is not below max in {', '.join(empty)}")
        return np.array(low), np.array(high)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


KEYS = (
    Key("poses", Number(within=Range(1, 1000)), REQUIRED, "K, how many poses to record",
        missing="how many poses to record (K)"),
    Key("home", Numbers(), REQUIRED,
        "the home configuration, one number per model coordinate (`[robot] joints` order)",
        "rad (m)", missing="the home configuration, one number per model coordinate"),
    Key("span", Span(), REQUIRED,
        "how far each coordinate may move from home (a table: the others stay at home); "
        "home +- span must lie within the URDF's limits", "rad (m)",
        missing="how far the joints may move from home (rad), a number or a table"),
    Key("candidates", Number(within=Range(10, 50000)), 2000,
        "configurations sampled uniformly in home +- span, the poses are chosen from"),
    Key("tool_box", Box(), None, "the box in {b} the tool frame {t} must stay in (the mocap "
        "volume)", "m", doc_default="none"),
    Key("min_distance", Number(within=Range(0.0, 10.0)), 0.0,
        "smallest joint-space distance (Euclidean norm) between two poses", "rad (m)"),
    Key("criterion", Text(("A", "D")), "A",
        "A-optimal: the sum of the variances relative to all candidates'; D-optimal: the "
        "determinant of the covariance"),
    Key("seed", Number(within=Range(0, 1e9)), 0, "seed of the candidates' sampling"),
)
"""``[plan]``: read only when the file has the table."""


@dataclass(frozen=True)
class ArmPlan:
    """``[plan]`` of an arm problem (:data:`KEYS`)."""

    poses: float
    """K, the poses to record (a whole number: :func:`validate_plan`)."""
    home: tuple[float, ...]
    """The home configuration, one value per model coordinate (rad, m)."""
    span: float | Mapping[str, float]
    """How far every coordinate, or each one named, may move from home (rad, m)."""
    candidates: float
    """Configurations sampled uniformly in home +- span."""
    tool_box: tuple[np.ndarray, np.ndarray] | None
    """``(min, max)`` corners of the box in {b} the tool must stay in (m); ``None``: any."""
    min_distance: float
    """The smallest joint-space distance between two poses (rad, m)."""
    criterion: Literal["A", "D"]
    """A-optimal (variances relative to all candidates') or D-optimal (the determinant)."""
    seed: float
    """The seed of the candidates' sampling."""


def coordinate_limits(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits of each coordinate (``model.nv``) from the URDF; infinite for
    continuous joints, planar bases and composites."""
    lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    for spec in describe_joints(model):
        if spec.nv == 1 and spec.nq == 1:
            lower[spec.idx_v] = model.lowerPositionLimit[spec.idx_q]
            upper[spec.idx_v] = model.upperPositionLimit[spec.idx_q]
    return lower, upper


def span_vector(plan: ArmPlan, names: list[str]) -> np.ndarray:
    """The span of every coordinate (rad or m), in the model's order."""
    span = plan.span
    if isinstance(span, Mapping):
        return np.array([span.get(n, 0.0) for n in names])
    return np.full(len(names), float(span))


def validate_plan(plan: ArmPlan, model: Any, names: list[str], error: ErrorAt) -> None:
    """``[plan]`` against the model: home's length, the span table's coordinates, home +- span
    within the URDF's limits; ``names`` are the coordinates as the file names them."""
    if float(plan.poses) != int(plan.poses):
        raise error("plan", "poses", f"expected a whole number, got {plan.poses:g}")
    home = plan.home
    if len(home) != len(names):
        raise error("plan", "home", f"expected {len(names)} numbers, one per coordinate "
                    f"({', '.join(names)}), got {len(home)}")
    if isinstance(plan.span, Mapping):
        unknown = [n for n in plan.span if n not in names]
        if unknown:
            raise error("plan", "span", f"unknown coordinate {unknown[0]!r}; expected one of "
                        f"{', '.join(names)}")
    span = span_vector(plan, names)
    lower, upper = coordinate_limits(model)
    h = np.asarray(home)
    for k, name in enumerate(names):
        if h[k] - span[k] < lower[k] - 1e-9 or h[k] + span[k] > upper[k] + 1e-9:
            raise error("plan", "span", f"{name}: home {h[k]:g} +- {span[k]:g} leaves the URDF's "
                        f"limits [{lower[k]:g}, {upper[k]:g}]")
    if not np.any(span > 0):
        raise error("plan", "span", "every coordinate stays at home: nothing to choose from")

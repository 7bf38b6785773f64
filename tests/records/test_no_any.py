"""No ``Any``-typed field in the result records (issue 26): ``Solved`` and every record it
holds, the kinds' estimates and exports included, walked through their type hints. Not walked:
the engine's ``Result`` (its solver statistics and block descriptions are the engine's), the
``ProblemSpec`` a solve was given (the problem file's tables, typed on their own: ``Solved``
holds a spec of any kind, ``AnySpec``, its type parameters ``Any`` as bare ``ProblemSpec``'s
are), and numpy's array shapes (``NDArray`` is ``ndarray[tuple[Any, ...], dtype]`` in numpy
itself)."""

from __future__ import annotations

import dataclasses
import types
import typing

import numpy as np
import pytest

from casadi_calib import kinds
from casadi_calib.engine import Result
from casadi_calib.problem_file.declarations import ProblemSpec
from casadi_calib.records import estimates as estimate_records
from casadi_calib.records.estimates import Estimates
from casadi_calib.records.exports import Exports
from casadi_calib.records.solved import SolveArrays, Solved

NOT_WALKED = (Result, ProblemSpec)


def any_fields(cls: type, seen: set[type] | None = None) -> list[str]:
    """``Class.field`` of each dataclass field, here or in the dataclasses its type names,
    whose type holds ``Any``."""
    seen = set() if seen is None else seen
    if cls in seen or cls in NOT_WALKED or not dataclasses.is_dataclass(cls):
        return []
    seen.add(cls)
    found = []
    for name, hint in typing.get_type_hints(cls).items():
        for t in _types(hint):
            if t is typing.Any:
                found.append(f"{cls.__name__}.{name}")
            elif isinstance(t, type):
                found += any_fields(t, seen)
    return found


def _types(hint: object) -> list[object]:
    if typing.get_origin(hint) is np.ndarray:
        return [np.ndarray, *_types(typing.get_args(hint)[1])]  # the dtype, not the shape
    if typing.get_origin(hint) in NOT_WALKED:
        return [typing.get_origin(hint)]  # ProblemSpec[...]: its kind's records, not walked
    args = typing.get_args(hint)
    out: list[object] = [typing.get_origin(hint) or hint]
    for a in args:
        out += _types(a)
    return [t for t in out if not isinstance(t, types.UnionType)]


def _subclasses(cls: type) -> list[type]:
    return [c for s in cls.__subclasses__() for c in (s, *_subclasses(s))]


@dataclasses.dataclass
class Inner:
    data: dict[str, typing.Any]
    values: np.ndarray[tuple[int, ...], np.dtype[np.float64]]


@dataclasses.dataclass
class Outer:
    inner: list[Inner] | None
    loose: typing.Any
    spec: ProblemSpec[typing.Any, typing.Any, typing.Any, typing.Any, typing.Any, typing.Any]
    specs: list[typing.Any]


def test_the_walk_finds_an_any_field() -> None:
    """Any anywhere in a hint but inside ``ProblemSpec[...]``'s parameters."""
    assert any_fields(Outer) == ["Inner.data", "Outer.loose", "Outer.specs"]


@pytest.mark.parametrize("name", ["Solved", "estimates", "exports", "arrays"])
def test_no_result_record_has_an_any_field(name: str) -> None:
    assert kinds.KINDS  # every kind's module imported: its records are subclasses below
    assert estimate_records.TransformEstimate
    classes = {"Solved": [Solved], "estimates": [Estimates, *_subclasses(Estimates)],
               "exports": [Exports, *_subclasses(Exports)],
               "arrays": _subclasses(SolveArrays)}[name]
    assert len(classes) > (1 if name in ("estimates", "exports") else 0)
    assert [f for cls in classes for f in any_fields(cls)] == []

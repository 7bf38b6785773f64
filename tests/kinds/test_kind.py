"""kinds/kind.py: what a kind that declares and overrides nothing but its solve answers (the
parser, ``check``, ``export`` and ``verify`` ask it), against the declarations written here."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.kinds.kind import Kind
from casadi_calib.problem_file.declarations import REQUIRED, Key, Number
from casadi_calib.records.estimates import Estimates, ScalarEstimate
from casadi_calib.records.solved import Solved

VALUE = Key("value", Number(), REQUIRED, "a number", "m")


class Plain(Kind):
    name = "plain"
    keys = {"options": (VALUE,)}  # noqa: RUF012  (declarations, never mutated)
    provides = ("base",)
    outputs = ("a.txt", "b.txt")
    verified = ("theta",)


@dataclass(frozen=True)
class Angle(Estimates):
    theta: ScalarEstimate

    def headline(self) -> str:
        return "theta 0.1 rad"


def test_a_kind_answers_from_its_declarations() -> None:
    spec: Any = SimpleNamespace(path=Path("p.toml"), kind="plain", uses={})
    kind = Plain()
    assert kind.can_provide(spec, "base") and not kind.can_provide(spec, "yaw")
    assert kind.possible_outputs({}) == (("a.txt", "b.txt"), "")
    assert kind.samples(spec) == {} and kind.unwritable_outputs(spec) == {}
    assert kind.table_keys("options") == (VALUE,) and kind.table_keys("data") == ()
    assert kind.verified_in({"theta": 0.0, "x": 1.0}, {"theta": 0.1}) == ("theta",)
    angle = Angle(ScalarEstimate(0.1, None, "rad"))
    assert kind.headline(angle) == "theta 0.1 rad"
    assert kind.evaluate(Solved(spec, estimates=angle), {}) is None
    with pytest.raises(NotImplementedError):
        kind.solve(spec, {}, ())


def test_export_of_a_kind_without_an_engine_problem_says_so_in_one_line() -> None:
    spec: Any = SimpleNamespace(path=Path("dir/p.toml"), kind="plain")
    with pytest.raises(SpecError) as err:
        Plain().engine_problem(spec)
    assert str(err.value) == (
        f"{Path('dir/p.toml')}: export covers arm and force problems, not plain (its problem "
        "depends on the recordings and is solved quickly without compiled code)")

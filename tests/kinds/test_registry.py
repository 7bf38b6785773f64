"""The kinds layout: the documentation's key tables are the kinds' declarations, a new kind is
one module and a registry entry, and nothing outside ``casadi_calib/kinds`` names a kind."""

from __future__ import annotations

import ast
import dataclasses
import json
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import kinds
from casadi_calib.batch import run_batch
from casadi_calib.engine import Constraint, Problem, Residual, VectorBlock
from casadi_calib.engine import Noise as EngineNoise
from casadi_calib.kinds import KINDS, kind_named
from casadi_calib.kinds.docs import render
from casadi_calib.kinds.kind import Kind, Solved, Uses
from casadi_calib.outputs.calibration_files import atomic_write
from casadi_calib.pipeline import load_problem
from casadi_calib.problem_file.declarations import (
    REQUIRED,
    Flag,
    Key,
    Noise,
    Number,
    ProblemSpec,
    Text,
    Vector,
)
from casadi_calib.problem_file.spec import SETTINGS_TABLES, settings_keys, settings_record
from casadi_calib.records.estimates import Estimates, ScalarEstimate

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "casadi_calib"


def test_the_documented_key_tables_are_the_declarations() -> None:
    """docs/problem-files.md's generated parts equal what the kinds declare now (renew them
    with ``python -m casadi_calib.kinds.docs docs/problem-files.md``)."""
    doc = (ROOT / "docs" / "problem-files.md").read_text(encoding="utf-8")
    assert render(doc) == doc
    for kind in KINDS.values():
        for keys in (kind.bags, *kind.keys.values()):
            for key in keys:
                assert f"| `{key.name}` |" in doc and key.meaning in doc, (kind.name, key.name)


LOSS_NAMES = ("loss", "loss_scale", "gate")
"""The ``[noise]`` keys every kind has (problem_file/spec.py's LOSS_KEYS)."""


def _record_names(kind: Kind, table: str) -> set[str]:
    """What the settings record of ``table`` must hold, by the rule ProblemSpec documents:
    every declared key, but [data]'s topics and time_offset and [robot]'s URDF (ProblemSpec's
    own fields), and with the loss keys in [noise]."""
    names = set()
    for key in kind.table_keys(table):
        if table == "data" and type(key.type).__name__ in ("Topic", "TimeOffset"):
            continue
        if table == "robot" and type(key.type).__name__ == "ModelPath":
            continue
        names.add(key.name)
    return names | set(LOSS_NAMES) if table == "noise" else names


@pytest.mark.parametrize("name", list(KINDS))
def test_each_kinds_settings_fields_are_its_declared_keys(name: str) -> None:
    """Issue 26: per table, the record's fields and the declared keys are the same names (so
    neither can drift), no field has a default (the declarations hold them), and a choice or a
    flag is typed as such: a Literal of exactly the choices, bool, float (None allowed where
    the declared default is None)."""
    kind = KINDS[name]
    assert set(kind.settings) <= set(SETTINGS_TABLES), kind.settings
    for table in SETTINGS_TABLES:
        record = settings_record(kind, table)
        fields = dataclasses.fields(record)
        assert {f.name for f in fields} == _record_names(kind, table), (name, table)
        assert {k.name for k in settings_keys(kind, table)} == _record_names(kind, table)
        assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                   for f in fields), (name, table)
        hints = typing.get_type_hints(record)
        for key in settings_keys(kind, table):
            hint = hints[key.name]
            union = typing.get_origin(hint) in (typing.Union, types.UnionType)
            options = set(typing.get_args(hint)) if union else {hint}
            optional = type(None) in options
            # loss_scale's None is "the loss's own", which the parser fills in
            assert optional == (key.default is None and key.name != "loss_scale"), (
                name, table, key.name, hint)
            options.discard(type(None))
            if isinstance(key.type, Text) and key.type.choices:
                literal = [o for o in options if typing.get_origin(o) is typing.Literal]
                assert len(literal) == 1, (name, key.name, hint)
                assert typing.get_args(literal[0]) == key.type.choices, (name, key.name)
            elif isinstance(key.type, Text):
                assert options == {str}, (name, key.name, hint)
            elif isinstance(key.type, Flag):
                assert options == {bool}, (name, key.name, hint)
            elif isinstance(key.type, Number):
                assert options == {float}, (name, key.name, hint)


@dataclasses.dataclass(frozen=True)
class MeanOptions:  # a kind's settings: a field per declared key, no defaults
    values: tuple[float, float, float]
    """The three measurements (m)."""


@dataclasses.dataclass(frozen=True)
class MeanNoise(Noise):
    sigma: float
    """The noise of one measurement (m)."""


class MeanKind(Kind):
    """A kind written the way CONTRIBUTING.md says: the mean of measured numbers, weighted by
    their sigma, as an engine problem (no recordings: the numbers are in the file)."""

    name = "mean"
    summary = "the mean of measured values"
    keys = {  # noqa: RUF012  (declarations, never mutated)
        "options": (Key("values", Vector(3), REQUIRED, "three measurements", "m"),),
        "noise": (Key("sigma", Number(positive=True), 0.01, "noise of one measurement", "m"),),
    }
    settings = {"options": MeanOptions, "noise": MeanNoise}  # noqa: RUF012  (as keys)
    outputs = ("mean.txt",)

    def solve(self, spec: ProblemSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:  # no held-out validation to skip
        fit = Residual("m", ("mu",), 1, 1, lambda v, d: v["mu"] - d,
                       EngineNoise(sigma=[spec.noise.sigma]))
        problem = Problem([VectorBlock("mu", [0.0], names=["mu"])], [fit])
        result = problem.solve({"m": np.asarray(spec.options.values).reshape(-1, 1)})
        mu = float(result["mu"].value[0])
        std = float(result["mu"].std[0])
        solved = Solved(spec, {"mean": result}, MeanEstimates(ScalarEstimate(mu, std, "m")))
        solved.writers.append(("mean.txt", lambda p: atomic_write(p, f"{mu!r}\n")))
        return solved


@dataclass(frozen=True)
class MeanEstimates(Estimates):
    """What the mean kind estimates: ``mu`` (m)."""

    mu: ScalarEstimate

    def headline(self) -> str:
        return f"mu {1e3 * self.mu.value:+.2f} mm"


def test_each_kind_is_found_by_its_name() -> None:
    for name, kind in KINDS.items():
        assert kind_named(name) is kind and kind.name == name
    with pytest.raises(KeyError):
        kind_named("nope")


def test_a_new_kind_is_one_module_and_a_registry_entry(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Registered, the kind is parsed (its keys checked with file and line), solved by the
    batch and written, with no change anywhere else."""
    monkeypatch.setitem(kinds.KINDS, "mean", MeanKind())
    path = tmp_path / "m.toml"
    path.write_text('kind = "mean"\n[options]\nvalues = [0.19, 0.2, 0.21]\n[noise]\nsigma = 0.01\n')
    spec = load_problem(path)
    assert spec.options == MeanOptions((0.19, 0.2, 0.21)) and spec.outputs == ("mean.txt",)
    assert spec.noise.sigma == 0.01 and spec.noise.loss == "squared"
    (outcome,) = run_batch([path], tmp_path / "results")
    assert outcome.status == "ok", outcome.error
    assert float((tmp_path / "results" / "m" / "mean.txt").read_text()) == pytest.approx(0.2)
    assert outcome.headline == "mu +200.00 mm"
    doc = json.loads((tmp_path / "results" / "m" / "result.json").read_text())
    # the weighted mean of three equal-sigma values, and its sigma sigma / sqrt(3)
    assert doc["estimates"]["mu"] == {"value": pytest.approx(0.2, abs=1e-12),
                                      "std": pytest.approx(0.01 / np.sqrt(3), rel=1e-9),
                                      "unit": "m"}
    assert doc["units"]["estimates"]["mu"] == {"value": "m", "std": "m (1 sigma)"}
    bad = tmp_path / "b.toml"
    bad.write_text('kind = "mean"\n[options]\nvalues = [0.1, 0.2]\n')
    (outcome,) = run_batch([bad], tmp_path / "results")
    assert outcome.status == "failed"
    assert f"{bad}:3: options.values: expected a list of 3 numbers" in outcome.error


def _kind_comparisons(path: Path) -> list[str]:
    names = set(KINDS)
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Compare):
            for operand in [node.left, *node.comparators]:
                consts = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [
                    operand]
                for c in consts:
                    if isinstance(c, ast.Constant) and c.value in names:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {c.value!r}")
    return found


def test_no_kind_name_is_compared_outside_the_kinds() -> None:
    """Kinds are named in casadi_calib/kinds only. The simulator is left out: its procedures
    are motions of the robot (``arm``, ``force``, ...), named like the kinds that use them."""
    modules = [p for p in PACKAGE.rglob("*.py")
               if not p.is_relative_to(PACKAGE / "kinds")
               and not p.is_relative_to(PACKAGE / "simulate")]
    assert modules
    assert [hit for p in modules for hit in _kind_comparisons(p)] == []


def test_errors_from_inside_a_solve_name_the_problem_file(tmp_path: Path) -> None:
    """Issue 16: errors raised by a calibration or the solver ("streams do not overlap",
    IPOPT's status) now begin with the problem file, their type kept."""
    from casadi_calib.errors import DataError
    from casadi_calib.pipeline import naming

    spec = load_problem(ROOT / "problems" / "force.toml")
    with pytest.raises(DataError) as info, naming(spec):
        raise DataError("streams do not overlap")
    assert str(info.value) == f"{spec.path}: streams do not overlap"
    with pytest.raises(DataError) as info, naming(spec):
        raise DataError(f"{spec.path}: already named")
    assert str(info.value) == f"{spec.path}: already named"

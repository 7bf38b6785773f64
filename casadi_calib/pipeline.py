"""One problem file solved: the dispatcher over the kinds.

:func:`solve_problem` takes a validated :class:`~casadi_calib.problem_file.spec.ProblemSpec` and the
results of the problems it uses (solving them first when they are not given), asks the file's
kind (:mod:`casadi_calib.kinds`) to read its recordings and calibrate, and returns its
:class:`~casadi_calib.kinds.kind.Solved` with the warnings raised on the way and the time taken.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from casadi_calib.engine import Constraint, Problem
from casadi_calib.engine import solve as solve_engine
from casadi_calib.engine.chunks import CHUNK
from casadi_calib.engine.native.codegen import CompileError, find_compiler, no_compiler_reason
from casadi_calib.errors import CalibError, ProblemError, collecting
from casadi_calib.kinds import KINDS, kind_named
from casadi_calib.problem_file import spec as parser
from casadi_calib.problem_file.spec import ProblemSpec
from casadi_calib.records.solved import Solved, Uses, exports_of

__all__ = [
    "Solved",
    "engine_problem",
    "export_problem",
    "load_problem",
    "load_problems",
    "solve",
    "solve_problem",
    "used_input_files",
]


def load_problem(path: str | Path) -> ProblemSpec:
    """Read and validate one problem file and, recursively, the problems it uses: the parser
    (:func:`casadi_calib.problem_file.spec.load_problem`) handed the kinds' registry."""
    return parser.load_problem(path, KINDS)


def used_input_files(spec: ProblemSpec) -> dict[str, list[Path]]:
    """Per role of ``[uses]``, the input files (:meth:`ProblemSpec.input_files`) of the
    problem used and, recursively, of the problems it uses: what that role's estimates were
    solved from (``result.json``'s ``uses_inputs``; ``casadi-calib verify`` compares them)."""
    out: dict[str, list[Path]] = {}
    for role, path in spec.uses.items():
        used = load_problem(path)
        files = list(used.input_files())
        for more in used_input_files(used).values():
            files.extend(f for f in more if f not in files)
        out[role] = files
    return out


def load_problems(paths: list[str | Path] | list[Path]) -> dict[Path, ProblemSpec]:
    """Every file and the problems they use, validated, in an order where uses come first."""
    return parser.load_problems(paths, KINDS)


def solve_problem(
    spec: ProblemSpec,
    uses: Uses | None = None,
    *,
    constraints: Sequence[Constraint] = (),
    validate: bool = True,
) -> Solved:
    """Solve one problem. ``uses`` maps each role of ``spec.uses`` to that problem's
    :class:`Solved` (or its ``exports``); without it, the problems used are solved first
    (without their held-out validation, as only their exports are used, but for the kind's
    ``validated_uses``: whole_robot's base, whose validation is its own; they are not
    returned). ``constraints`` are added to the file's (arm problems: any CasADi expression of
    the blocks ``T_ba``, ``T_et``, e.g. ``Constraint("reach", lambda v: v["T_et"][2, 3],
    upper=0.2)``). ``validate``: the held-out validation (``solved.validation``, result.json's
    ``validation``); False skips its fits (``casadi-calib verify``, which compares the
    estimates alone: :meth:`~casadi_calib.kinds.kind.Kind.solve`)."""
    kind = kind_named(spec.kind)
    if constraints and not kind.blocks:
        raise ProblemError(f"{spec.path}: a {spec.kind} problem takes no constraints")
    uses = dict(uses or {})
    for role, path in spec.uses.items():
        if role not in uses:
            uses[role] = solve_problem(load_problem(path),
                                       validate=validate and role in kind.validated_uses)
    started = time.perf_counter()
    with collecting() as caught, naming(spec):  # context-local: the host's filters untouched
        solved = kind.solve(spec, uses, constraints, validate=validate)
    solved.warnings = list(dict.fromkeys(n.message for n in caught))
    solved.uses_variances = kind.shared_variances(solved, uses)
    for role, dep in uses.items():
        if exports_of(dep).status == "suspect":
            solved.uses_suspect = True
            solved.warnings.append(f"it uses {spec.uses[role].name} ({role}), whose fit is suspect")
    solved.exports.status = solved.status
    solved.time_s = time.perf_counter() - started
    return solved


@contextlib.contextmanager
def naming(spec: ProblemSpec) -> Iterator[None]:
    """Errors raised inside name the problem file: a message that does not begin with it (the
    solver's, a calibration's) is given the file as its first word, its type kept."""
    try:
        yield
    except CalibError as err:
        if str(err).startswith(str(spec.path)):
            raise
        err.args = (f"{spec.path}: {err}", *err.args[1:])
        raise


def solve(problem: Any, data: Mapping[str, Any] | None = None, **options: Any) -> Any:
    """``casadi_calib.solve``: a loaded problem file (:class:`ProblemSpec`, from
    ``load_problem``) is solved with :func:`solve_problem` (``options``: its keywords) and gives
    a :class:`Solved` (``.results``: the engine's :class:`Result` per estimate); an engine
    :class:`~casadi_calib.engine.Problem` is solved on ``data`` by
    :func:`casadi_calib.engine.solve` and gives its :class:`Result`."""
    if isinstance(problem, ProblemSpec):
        if data is not None:
            raise ProblemError(f"{problem.path}: a problem file brings its own data")
        return solve_problem(problem, **options)
    if data is None:
        raise ProblemError("solving an engine Problem needs its data (per residual term)")
    return solve_engine(problem, data, **options)


def engine_problem(spec: ProblemSpec) -> Problem:
    """The engine problem a file solves, unsolved: what ``casadi-calib export`` generates
    (the kinds whose problem does not depend on the recordings)."""
    return kind_named(spec.kind).engine_problem(spec)


def export_problem(spec: ProblemSpec, out_dir: Path) -> dict[str, Path]:
    """C code, header, compiled library and description of a file's residuals (one sample, and
    mapped over a chunk of samples as the solver calls them) in ``out_dir``."""
    if find_compiler() is None:  # before the problem is built (its "using the VM" notice)
        stem = spec.path.stem.replace("-", "_")
        raise CompileError(f"{spec.path}: cannot export lib{stem}.so: {no_compiler_reason()}")
    problem = engine_problem(spec)
    return problem.export(out_dir, counts=(CHUNK,), name=spec.path.stem.replace("-", "_"))

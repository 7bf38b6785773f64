"""What a problem kind is: its keys, what it reads, how it solves, what it exports and writes.

A kind is one module under :mod:`casadi_calib.kinds` holding one :class:`Kind` (``KIND``): the
parser (:mod:`casadi_calib.problem_file.spec`) asks it for the keys of each table and its cross-key
checks, the dispatcher (:mod:`casadi_calib.pipeline`) asks it to solve a validated file, and
the solve returns a :class:`~casadi_calib.records.solved.Solved`: the engine's results, the
kind's typed records of its estimates and of what problems that use it take from it
(``exports``), and the writers of its output files.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from casadi_calib.errors import SpecError
from casadi_calib.problem_file.declarations import AnySpec, ErrorAt, Key, Use
from casadi_calib.records.estimates import Estimates
from casadi_calib.records.solved import Solved, Uses, exports_of

if TYPE_CHECKING:
    from casadi_calib.engine import Constraint, Problem


@dataclass(frozen=True)
class Example:
    """How ``casadi-calib simulate`` makes an example of the kind: the simulated procedures
    whose recordings it reads (by bag key), the example problems it needs first, and the text
    of its problem file from the recordings' relative paths, the simulator's truth and the
    URDF to name."""

    recordings: Mapping[str, str]
    """Bag key -> simulated procedure (``casadi_calib.simulate``)."""
    needs: tuple[str, ...]
    problem: Callable[[Mapping[str, list[str]], Mapping[str, Any], str], str]


class Kind:
    """One problem kind. Subclasses fill the declarations and implement :meth:`solve`.

    Declarations (read by the parser and the generated documentation):
    ``name``; ``summary`` (what it estimates, with the note's section); ``bags`` (the bag keys
    of ``[data]``); ``keys`` by table (``data``, ``robot``, ``options``, ``noise``,
    ``outputs``); ``uses`` (roles of ``[uses]``); ``provides`` (roles it can fill for other
    problems); ``outputs`` (the files it can write); ``blocks`` (parameter blocks that
    ``[parameters.<block>]`` and ``[[constraints]]`` may name; none: the kind takes neither);
    ``refused`` (keys it does not take, with the reason said when one is given).

    ``settings`` by table: the frozen dataclass the parser reads the table's keys into
    (``ProblemSpec.data``, ``robot``, ``options``, ``noise``, ``output_options``, ``plan``),
    one field per key of :func:`~casadi_calib.problem_file.spec.settings_keys`, without
    defaults (the declarations hold them); a table not named has none
    (:class:`~casadi_calib.problem_file.declarations.Empty`; ``noise``: the loss keys'
    :class:`~casadi_calib.problem_file.declarations.Noise`)."""

    name: str = ""
    summary: str = ""
    bags: tuple[Key, ...] = ()
    keys: Mapping[str, tuple[Key, ...]] = {}
    settings: Mapping[str, type] = {}
    uses: tuple[Use, ...] = ()
    provides: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    outputs_note: str = ""
    blocks: tuple[str, ...] = ()
    joint_parameters: bool = False
    """Whether ``[parameters.joints.<joint>]`` configures the robot's joints (the arm)."""
    validated_uses: tuple[str, ...] = ()
    """The roles of ``uses`` whose held-out validation is part of this kind's own (whole_robot:
    the base's recordings): :func:`~casadi_calib.pipeline.solve_problem` solves those used
    problems with their validation when it validates this one (the others without)."""
    refused: Mapping[tuple[str, str], str] = {}
    example: Example | None = None
    verified: tuple[str, ...] = ()
    """The estimates that describe the robot and outlast the recording: what ``casadi-calib
    verify`` compares with an earlier result (not those of the recording itself, such as where
    the base stood); :meth:`verified_in` adds those named by a problem's own settings."""

    def can_provide(self, spec: AnySpec, role: str) -> bool:
        """Whether the problem ``spec`` (of this kind) can fill ``role`` for another."""
        return role in self.provides

    def possible_outputs(self, uses: Mapping[str, Path]) -> tuple[tuple[str, ...], str]:
        """The files a problem with these ``uses`` can write, and why the others cannot."""
        return self.outputs, ""

    def validate(self, spec: AnySpec, error: ErrorAt) -> None:
        """Checks across keys, after every table was read (``error(table, key, message)``)."""

    def samples(self, spec: AnySpec) -> dict[str, Any]:
        """The calibration samples of each recording, by name (``"drive"``, ``"arm"``, ...), read
        and cut as :meth:`solve` reads them: what ``casadi-calib check`` counts."""
        return {}

    def unwritable_outputs(self, spec: AnySpec) -> dict[str, str]:
        """Per output file of ``spec`` that :meth:`solve`'s writers will not be able to write
        whatever the estimates (the model cannot take them), why: what ``casadi-calib check``
        warns of before anything is solved."""
        return {}

    def solve(self, spec: AnySpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        """Read the recordings, calibrate, and return the estimates, exports and writers.
        ``validate``: the held-out validation too (``solved.validation``); False skips its
        fits (and reading ``[data] validation_bags``), ``solved.validation`` then saying so
        (:func:`~casadi_calib.kinds.common.not_asked`): what ``casadi-calib verify``'s
        re-estimate asks, which uses the estimates alone. The estimates, exports and status do
        not depend on it."""
        raise NotImplementedError

    def engine_problem(self, spec: AnySpec) -> Problem:
        """The engine problem the file solves, unsolved (``casadi-calib export``)."""
        raise SpecError(
            f"{spec.path}: export covers arm and force problems, not {spec.kind} (its problem "
            "depends on the recordings and is solved quickly without compiled code)"
        )

    def evaluate(self, solved: Solved, old: Mapping[str, Any]) -> Mapping[str, Any] | None:
        """``casadi-calib verify``: the recordings of ``solved`` (the new solve) under an
        earlier calibration (``old``: its result.json) with every estimated quantity held at
        its old values (residuals, chi2, per-sample errors); None when the kind cannot (verify
        then compares the components only)."""
        return None

    def shared_variances(self, solved: Solved, uses: Uses) -> dict[str, dict[str, float]]:
        """``casadi-calib verify``: per role of ``uses``, the variance (per component label,
        ``"T_ba.x"``, in the units of result.json's 1-sigma squared) that the used problem's
        estimate adds to the estimates of ``solved``. When the old and the new result used one
        solve of the same recordings for that role, this error is common to both and is left
        out of their difference's sigma; none by default (the comparison then takes the two
        results as independent)."""
        return {}

    def verified_in(self, old: Mapping[str, Any], new: Mapping[str, Any]) -> tuple[str, ...]:
        """The estimates ``casadi-calib verify`` compares, given the old and the new
        result.json's ``estimates``: :attr:`verified`, and those a kind names after the
        problem's settings (the arm's markers of a cluster); compared where both have them."""
        return self.verified

    def headline(self, estimates: Estimates) -> str:
        """The main estimates in one line (mm and deg) for the summary table: the kind's
        record's (:meth:`~casadi_calib.records.estimates.Estimates.headline`)."""
        return estimates.headline()

    def table_keys(self, table: str) -> tuple[Key, ...]:
        return tuple(self.keys.get(table, ()))


__all__ = ["Example", "Kind", "Solved", "Uses", "exports_of"]

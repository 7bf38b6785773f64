"""What a problem kind is: its keys, what it reads, how it solves, what it exports and writes.

A kind is one module under :mod:`casadi_calib.kinds` holding one :class:`Kind` (``KIND``): the
parser (:mod:`casadi_calib.io.spec`) asks it for the keys of each table and its cross-key
checks, the dispatcher (:mod:`casadi_calib.pipeline`) asks it to solve a validated file, and
the solve returns a :class:`Solved`: the engine's results, the estimates as JSON-ready data,
what problems that use it take from it (``exports``), and the writers of its output files.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from casadi_calib.errors import CalibError, SpecError
from casadi_calib.io.declarations import ErrorAt, Key, ProblemSpec, Use

if TYPE_CHECKING:
    from casadi_calib.engine import Constraint, Problem, Result

Uses = Mapping[str, "Solved | Mapping[str, Any]"]
"""The problems a problem uses, by role: solved, or just their exports."""


@dataclass
class Solved:
    """A solved problem. ``results`` are the engine's, by solve (``"yaw"``, ``"centre"``,
    ``"arm"``, ``"force"``); ``estimates`` the quantities a user copies, as JSON-ready data;
    ``exports`` what dependent problems use (plain data); ``samples`` per recording the
    number of samples found and why candidates were dropped."""

    spec: ProblemSpec
    results: dict[str, Result] = field(default_factory=dict)
    estimates: dict[str, Any] = field(default_factory=dict)
    exports: dict[str, Any] = field(default_factory=dict)
    samples: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    time_s: float = 0.0
    validation: dict[str, Any] = field(default_factory=dict)
    """Held-out validation (:mod:`casadi_calib.calibrations.validation`), by solve when several."""
    frames: dict[str, Any] = field(default_factory=dict)
    """Per estimated transform its parent and child frame names."""
    time_offsets: dict[str, Any] = field(default_factory=dict)
    """Per recording the mocap-minus-joints time offset used (s), and whether estimated."""
    writers: list[tuple[str, Callable[[Path], Any]]] = field(default_factory=list, repr=False)
    uses_suspect: bool = False
    noise: dict[str, Any] = field(default_factory=dict)
    """Per recording: where the samples' weights came from and the noise estimated from it."""
    sampling: dict[str, Any] = field(default_factory=dict)
    """Per recording: the sampling mode, messages per source, samples and the time offset."""
    arrays: dict[str, Any] = field(default_factory=dict, repr=False)
    """Per solve the samples it was solved on (numpy; not written to result.json), for
    :meth:`Kind.evaluate` (``casadi-calib verify``) to reuse instead of reading them again."""

    @property
    def status(self) -> str:
        """``"suspect"`` when a solve failed its fit-quality gate (or a problem it uses did),
        else ``"weak"`` when a solve has a component above its weak threshold or a direction
        only a prior determines (:attr:`weakness` names them), ``"ok"`` otherwise."""
        suspect = any(r.status == "suspect" for r in self.results.values())
        if suspect or self.uses_suspect:
            return "suspect"
        return "weak" if self.weakness else "ok"

    @property
    def weakness(self) -> list[str]:
        """What makes the calibration weak, per solve (``<solve>: <component or direction>``)."""
        return [f"{name}: {w}" for name, r in self.results.items()
                for w in getattr(r, "weakness", ())]

    def write(self, folder: Path) -> tuple[list[str], dict[str, str]]:
        """Write the output files the problem asks for into ``folder``: the names written, and
        per file that could not be written why (one line). A writer's failure, bad input
        (:class:`CalibError`: a URDF it cannot place a frame in), the file system's
        (:class:`OSError`) or a bug, costs that file only: the calibration is solved, and the
        other files and result.json are still written."""
        names: list[str] = []
        unwritten: dict[str, str] = {}
        for name, writer in self.writers:
            if name not in self.spec.outputs:
                continue
            try:
                writer(folder / name)
            except (CalibError, OSError) as err:
                unwritten[name] = " ".join(str(err).split())
            except Exception as err:  # a bug in one writer must not lose the calibration
                unwritten[name] = (f"internal error (please report): {type(err).__name__}: "
                                   + " ".join(str(err).split()))
            else:
                names.append(name)
        return names, unwritten


def exports_of(dep: Solved | Mapping[str, Any]) -> Mapping[str, Any]:
    """What a used problem gives: its exports, whether it was solved here or in a worker."""
    return dep.exports if isinstance(dep, Solved) else dep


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
    one field per key of :func:`~casadi_calib.io.spec.settings_keys`, without defaults (the
    declarations hold them); a table not named has none
    (:class:`~casadi_calib.io.declarations.Empty`; ``noise``: the loss keys'
    :class:`~casadi_calib.io.declarations.Noise`)."""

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
    refused: Mapping[tuple[str, str], str] = {}
    example: Example | None = None
    verified: tuple[str, ...] = ()
    """The estimates that describe the robot and outlast the recording: what ``casadi-calib
    verify`` compares with an earlier result (not those of the recording itself, such as where
    the base stood)."""

    def can_provide(self, spec: ProblemSpec, role: str) -> bool:
        """Whether the problem ``spec`` (of this kind) can fill ``role`` for another."""
        return role in self.provides

    def possible_outputs(self, uses: Mapping[str, Path]) -> tuple[tuple[str, ...], str]:
        """The files a problem with these ``uses`` can write, and why the others cannot."""
        return self.outputs, ""

    def validate(self, spec: ProblemSpec, error: ErrorAt) -> None:
        """Checks across keys, after every table was read (``error(table, key, message)``)."""

    def samples(self, spec: ProblemSpec) -> dict[str, Any]:
        """The calibration samples of each recording, by name (``"drive"``, ``"arm"``, ...), read
        and cut as :meth:`solve` reads them: what ``casadi-calib check`` counts."""
        return {}

    def unwritable_outputs(self, spec: ProblemSpec) -> dict[str, str]:
        """Per output file of ``spec`` that :meth:`solve`'s writers will not be able to write
        whatever the estimates (the model cannot take them), why: what ``casadi-calib check``
        warns of before anything is solved."""
        return {}

    def solve(self, spec: ProblemSpec, uses: Uses, constraints: Sequence[Constraint]) -> Solved:
        """Read the recordings, calibrate, and return the estimates, exports and writers."""
        raise NotImplementedError

    def engine_problem(self, spec: ProblemSpec) -> Problem:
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

    def headline(self, estimates: Mapping[str, Any]) -> str:
        """The main estimates in one line (mm and deg) for the summary table."""
        return ""

    def table_keys(self, table: str) -> tuple[Key, ...]:
        return tuple(self.keys.get(table, ()))

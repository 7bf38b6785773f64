"""A solved problem (:class:`Solved`): the engine's results, the typed records of what it
estimated and recorded, what dependent problems take from it, and the writers of its files."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from casadi_calib.calibrations.validation import HeldOut, NotValidated
from casadi_calib.engine import Result
from casadi_calib.errors import CalibError
from casadi_calib.problem_file.declarations import AnySpec
from casadi_calib.records.estimates import Estimates
from casadi_calib.records.exports import Exports
from casadi_calib.records.frames import Frame
from casadi_calib.records.recording import (
    NoiseRecord,
    SamplesInfo,
    SamplingRecord,
    TimeOffsetRecord,
)

Validation = HeldOut | NotValidated
"""Held-out validation of one solve (:mod:`casadi_calib.calibrations.validation`)."""
EstimatesT = TypeVar("EstimatesT", bound=Estimates)


class SolveArrays:
    """The base of what a kind keeps of the samples it solved on (numpy; never written), for
    :meth:`~casadi_calib.kinds.kind.Kind.evaluate` (``casadi-calib verify``) to reuse."""


@dataclass
class Solved:
    """A solved problem."""

    spec: AnySpec
    results: dict[str, Result] = field(default_factory=dict)
    """The engine's results, by solve (``"yaw"``, ``"centre"``, ``"arm"``, ``"force"``)."""
    estimates: Estimates = field(default_factory=Estimates)
    """The quantities a user copies: the kind's subclass of :class:`Estimates`."""
    exports: Exports = field(default_factory=Exports)
    """What dependent problems use: the kind's subclass of :class:`Exports` (picklable)."""
    samples: dict[str, SamplesInfo] = field(default_factory=dict)
    """Per recording the number of samples found and why candidates were dropped."""
    warnings: list[str] = field(default_factory=list)
    time_s: float = 0.0
    validation: dict[str, Validation] = field(default_factory=dict)
    """Held-out validation (:mod:`casadi_calib.calibrations.validation`), by solve."""
    frames: dict[str, Frame] = field(default_factory=dict)
    """Per estimated transform its parent and child frame names (the zero pose: its meaning
    and vicon_bridge's subject and segment)."""
    time_offsets: dict[str, TimeOffsetRecord] = field(default_factory=dict)
    """Per recording the mocap-minus-joints time offset used (s), and whether estimated."""
    writers: list[tuple[str, Callable[[Path], object]]] = field(default_factory=list,
                                                               repr=False)
    """Per output file its writer, called with the file's path (:meth:`write`)."""
    uses_suspect: bool = False
    noise: dict[str, NoiseRecord] = field(default_factory=dict)
    """Per recording: where the samples' weights came from and the noise estimated from it."""
    sampling: dict[str, SamplingRecord] = field(default_factory=dict)
    """Per recording: the sampling mode, messages per source, samples and the time offset."""
    uses_variances: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per role of ``[uses]``, the variance (per component label, ``"T_ba.x"``; result.json's
    1-sigma units squared) that the used problem's error adds to these estimates
    (:meth:`~casadi_calib.kinds.kind.Kind.shared_variances`; result.json's
    ``uses_variances``): what two results of one solve of that role carry in common."""
    arrays: dict[str, SolveArrays] = field(default_factory=dict, repr=False)
    """Per solve the samples it was solved on (not written to result.json), for
    :meth:`~casadi_calib.kinds.kind.Kind.evaluate` (``casadi-calib verify``) to reuse instead
    of reading them again."""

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
        return [f"{name}: {w}" for name, r in self.results.items() for w in r.weakness]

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

    def estimates_as(self, cls: type[EstimatesT]) -> EstimatesT:
        """The estimates as the kind's record ``cls`` (a bug otherwise, said in one line)."""
        return estimates_as(self.estimates, cls)


def estimates_as(estimates: Estimates, cls: type[EstimatesT]) -> EstimatesT:
    """``estimates`` as the kind's record ``cls``: what the kind's solve made; anything else
    is a bug, said in one line."""
    if not isinstance(estimates, cls):
        raise CalibError(f"internal error (please report): estimates "
                         f"{type(estimates).__name__}, expected {cls.__name__}")
    return estimates


Uses = Mapping[str, Solved | Exports]
"""The problems a problem uses, by role: solved, or just their exports."""


def exports_of(dep: Solved | Exports) -> Exports:
    """What a used problem gives: its exports, whether it was solved here or in a worker."""
    return dep.exports if isinstance(dep, Solved) else dep

"""Batch solves: many problem files, dependencies first, one folder of results per problem.

    outcomes = run_batch(["problems/arm.toml", "problems/force.toml"], out=Path("results"))

Every file is validated first; a file that fails validation, whose data are bad or whose solve
fails becomes a failed :class:`Outcome` with a one-line error, and the others go on (a problem
whose dependency failed fails too). Each solved problem gets ``<out>/<name>/`` holding its
output files and ``result.json`` (:func:`result_document`); an output file that cannot be
written (a URDF the transform cannot be placed in, a full disk) is a warning naming it and why,
and the others and ``result.json`` are still written (:attr:`Outcome.unwritten`). The folder
is assembled under a temporary name and swapped in by one atomic exchange where the system has
it (two renames, recovered at the next start, otherwise), so an existing result folder is never
half-overwritten or lost.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from casadi_calib.errors import CalibError
from casadi_calib.io.paths import resolved
from casadi_calib.kinds import kind_named
from casadi_calib.kinds.common import residual_rms, sampling_headline
from casadi_calib.outputs.calibration_files import atomic_write
from casadi_calib.outputs.folders import recover_folder, write_folder
from casadi_calib.outputs.json_data import dumps, plain
from casadi_calib.outputs.provenance import describe, package_version
from casadi_calib.outputs.report import write_index, write_report
from casadi_calib.outputs.summary import outcome_details, validation_warnings
from casadi_calib.pipeline import load_problems, solve_problem, used_input_files
from casadi_calib.problem_file.spec import ProblemSpec
from casadi_calib.records.exports import Exports
from casadi_calib.records.solved import Solved

RESULT_FORMAT = "casadi_calib.result/1"


@dataclass
class Outcome:
    """What happened to one problem file: ``status`` is ``"ok"``, ``"weak"`` (solved and not
    in doubt, but a component is weaker than its threshold or only a prior determines it: the
    warnings name them), ``"suspect"`` (solved, but a
    fit failed its quality gate or a problem it uses is suspect: the warnings say why) or
    ``"failed"`` (``error`` then says why, in one line); ``folder`` is the result folder of a
    solved problem."""

    file: Path
    name: str
    kind: str
    status: str
    error: str = ""
    folder: Path | None = None
    time_s: float = 0.0
    headline: str = ""
    exports: Exports = field(default_factory=Exports)
    """What the problems that use this one take from it (a solved problem's)."""
    warnings: list[str] = field(default_factory=list)
    chi2: str = ""
    """chi2/dof of each solve, for the table (:mod:`casadi_calib.outputs.provenance`)."""
    estimates: list[str] = field(default_factory=list)
    summary: str = ""
    unwritten: dict[str, str] = field(default_factory=dict)
    """Per output file of a solved problem that could not be written (a full disk, a model
    the file cannot hold), why in one line: the command then exits 5; the calibration's other
    files are in ``folder``."""
    created_utc: str = ""
    """When its result.json was written (ISO 8601, UTC), for index.html."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "file": str(self.file),
            "name": self.name,
            "kind": self.kind,
            "status": self.status,
            "error": self.error or None,
            "folder": None if self.folder is None else str(self.folder),
            "time_s": round(self.time_s, 3),
            "headline": self.headline,
            "warnings": self.warnings,
            "chi2_per_dof": self.chi2 or None,
            "not_written": self.unwritten,
        }


_HASHED: dict[tuple[str, int, int, int], str] = {}
"""sha256 of the files this process hashed, by (path, inode, size, modification time in ns):
a batch's result.json lists a used problem's recordings again in each problem that uses it
(``uses_inputs``), and verify hashes them once more; a file written since hashes anew."""


def sha256(path: Path) -> str:
    """The file's SHA-256 (hex), read once per process while it stays unchanged."""
    info = path.stat()
    key = (str(path.resolve()), info.st_ino, info.st_size, info.st_mtime_ns)
    if key not in _HASHED:
        digest = hashlib.sha256()
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
        _HASHED[key] = digest.hexdigest()
    return _HASHED[key]


def _input(path: Path) -> dict[str, Any]:
    """An input file as result.json lists it: ``path``, ``bytes``, ``sha256``."""
    return {"path": str(path), "bytes": path.stat().st_size, "sha256": sha256(path)}


def result_document(solved: Solved, outputs: Sequence[str],
                    unwritten: Mapping[str, str] | None = None) -> dict[str, Any]:
    """``result.json``, as plain JSON data (:func:`casadi_calib.outputs.json_data.plain`): see
    ``docs/problem-files.md`` for the meaning of each entry; ``unwritten``: per output file
    asked for but not written, why."""
    spec = solved.spec
    return plain({
        "format": RESULT_FORMAT,
        "casadi_calib": package_version(),
        "problem": spec.name,
        "kind": spec.kind,
        "file": str(spec.path),
        "status": solved.status,
        "weak": solved.weakness,
        "inputs": [_input(p) for p in spec.input_files()],
        "uses": {role: str(p) for role, p in spec.uses.items()},
        "uses_inputs": {role: [_input(p) for p in files]
                        for role, files in used_input_files(spec).items()},
        "uses_variances": solved.uses_variances,
        "samples": {name: info.to_json() for name, info in solved.samples.items()},
        "noise": {name: noise.to_json() for name, noise in solved.noise.items()},
        "sampling": {name: record.to_json() for name, record in solved.sampling.items()},
        "estimates": solved.estimates.to_json(),
        "solves": {name: {**r.as_dict(), **residual_rms(r)}
                   for name, r in solved.results.items()},
        "warnings": solved.warnings,
        "outputs": list(outputs),
        "outputs_not_written": dict(unwritten or {}),
        "time_s": solved.time_s,
        **describe(solved),
    })


def headline(solved: Solved) -> str:
    """The main estimates in one line (mm and deg) for the summary table, as the kind says."""
    line = kind_named(solved.spec.kind).headline(solved.estimates)
    return "; ".join([line, *sampling_headline(solved.sampling)]) if line else line


def _solve_and_write(
    spec: ProblemSpec, uses: dict[str, Exports], out: Path, report: bool = True
) -> Outcome:
    """One problem, in a worker or in-process; errors become a failed :class:`Outcome`."""
    try:
        solved = solve_problem(spec, uses)
        folder = out / spec.name
        unwritten: dict[str, str] = {}
        created: list[str] = []

        def fill(tmp: Path) -> None:
            names, failed = solved.write(tmp)
            unwritten.update(failed)
            document = result_document(solved, names, unwritten)
            created.append(str(document.get("created_utc", "")))
            atomic_write(tmp / "result.json", dumps(document) + "\n")
            if report:
                try:
                    write_report(tmp, solved, document)
                except Exception as err:  # a full disk, or a bug in the page: the calibration
                    # is kept, and the exit code says a file is missing
                    why = (err.strerror or str(err)) if isinstance(err, OSError) else (
                        f"{type(err).__name__}: {_one_line(err)}")
                    unwritten["report.html"] = why
                    document = result_document(solved, names, unwritten)
                    atomic_write(tmp / "result.json", dumps(document) + "\n")

        try:
            write_folder(folder, fill, ours=is_result_folder)
        except OSError as err:  # nothing could be written: the estimates still reach stdout
            message = (f"{spec.path}: cannot write the result folder {folder}: {err} (the "
                       "problem solved: its estimates are in the summary, nothing was saved)")
            chi2, lines, summary = outcome_details(solved)
            return Outcome(spec.path, spec.name, spec.kind, "failed", _one_line(message),
                           None, solved.time_s, headline(solved), chi2=chi2, estimates=lines,
                           summary=summary)
    except CalibError as err:
        return Outcome(spec.path, spec.name, spec.kind, "failed", _one_line(err))
    except OSError as err:  # reading, not writing: the recordings or the model
        return Outcome(spec.path, spec.name, spec.kind, "failed", _one_line(f"{spec.path}: {err}"))
    except Exception as err:  # a bug, not bad input: still one line, and the others go on
        message = f"internal error (please report): {type(err).__name__}: {err}"
        return Outcome(spec.path, spec.name, spec.kind, "failed", _one_line(message))
    notes = [f"{name} not written: {why}" for name, why in unwritten.items()]
    return Outcome(
        spec.path, spec.name, spec.kind, solved.status, "", folder, solved.time_s,
        headline(solved), solved.exports, solved.warnings + validation_warnings(solved) + notes,
        *outcome_details(solved), unwritten=dict(unwritten),
        created_utc=created[-1] if created else "",
    )


def is_result_folder(folder: Path) -> bool:
    """True when ``folder`` is a result folder this package wrote (its ``result.json`` says
    so), which a new solve of the problem may replace; a user's file or folder is not."""
    try:
        document = json.loads((folder / "result.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(document, dict) and document.get("format") == RESULT_FORMAT


def _not_ours(folder: Path) -> str | None:
    """Why the result folder ``folder`` cannot be written (something that is not a result
    folder of ours is in its place), or None."""
    if not os.path.lexists(folder) or (folder.is_dir() and not folder.is_symlink()
                                        and is_result_folder(folder)):
        return None
    what = ("a symbolic link" if folder.is_symlink() else "a folder" if folder.is_dir()
            else "a file")
    return (f"{folder} is {what} that is not a casadi_calib result folder: not replaced "
            "(move it, or give another --out)")


def _one_line(err: object) -> str:
    return " ".join(str(err).split())


def load_batch(paths: Sequence[str | Path]) -> tuple[list[ProblemSpec], list[Outcome]]:
    """Validate ``paths`` and the problems they use: specs in dependency order, and failures."""
    specs: dict[Path, ProblemSpec] = {}
    failed: dict[Path, Outcome] = {}

    for raw in paths:
        try:
            path = resolved(Path(raw))
        except OSError as err:
            message = f"{raw}: cannot read: {err.strerror or err}"
            failed[Path(raw)] = Outcome(Path(raw), Path(raw).stem, "?", "failed", message)
            continue
        try:
            tree = load_problems([path])
        except CalibError as err:
            failed[path] = Outcome(path, path.stem, "?", "failed", _one_line(err))
            continue
        for p, spec in tree.items():
            specs.setdefault(p, spec)
    names: dict[str, Path] = {}
    for spec in list(specs.values()):
        if spec.name in names and names[spec.name] != spec.path:
            failed[spec.path] = Outcome(
                spec.path, spec.name, spec.kind, "failed",
                f"{spec.path}: name {spec.name!r} is also the name of {names[spec.name]}: "
                "their result folders would collide",
            )
            del specs[spec.path]
        names.setdefault(spec.name, spec.path)
    return list(specs.values()), list(failed.values())


def run_batch(
    paths: Sequence[str | Path],
    out: Path,
    *,
    jobs: int = 1,
    progress: Callable[[str], None] | None = None,
    report: bool = True,
) -> list[Outcome]:
    """Validate, order and solve every problem; one :class:`Outcome` per problem file given or
    used, in the order they finished validation (failures first) and solving."""
    say = progress or (lambda _message: None)
    specs, outcomes = load_batch(paths)
    for spec in specs:  # folders a killed earlier batch left aside come back first
        recover_folder(out / spec.name)
    done: dict[Path, Outcome] = {o.file: o for o in outcomes}
    pending = list(specs)
    total = len(specs)
    running: dict[Future[Outcome], ProblemSpec] = {}
    pool = None
    if jobs > 1 and total > 1:
        # imported here: multiprocessing adds an atexit handler (joining its workers) to the
        # process that imports it, which an in-process batch has no need of
        import multiprocessing  # here: see above
        from concurrent.futures import ProcessPoolExecutor  # with it

        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
    started = 0
    try:
        while pending or running:
            for spec in list(pending):
                deps = [done.get(p) for p in spec.uses.values()]
                if any(d is None for d in deps):
                    continue
                pending.remove(spec)
                broken = [d for d in deps if d is not None and d.status == "failed"]
                if broken:
                    outcome = Outcome(
                        spec.path, spec.name, spec.kind, "failed",
                        f"{spec.path}: not solved: it uses {broken[0].name}, which failed",
                    )
                    done[spec.path] = outcome
                    outcomes.append(outcome)
                    continue
                blocked = _not_ours(out / spec.name)
                if blocked is not None:  # refused before solving: no solve is lost
                    outcome = Outcome(spec.path, spec.name, spec.kind, "failed",
                                      f"{spec.path}: {blocked}")
                    done[spec.path] = outcome
                    outcomes.append(outcome)
                    continue
                uses = {role: done[p].exports for role, p in spec.uses.items()}
                started += 1
                say(f"[{started}/{total}] solving {spec.name} ({spec.kind}, {spec.path.name})")
                if pool is None:
                    outcome = _solve_and_write(spec, uses, out, report)
                    done[spec.path] = outcome
                    outcomes.append(outcome)
                    say(_status_line(outcome))
                else:
                    running[pool.submit(_solve_and_write, spec, uses, out, report)] = spec
            if running:
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for future in finished:
                    spec = running.pop(future)
                    try:
                        outcome = future.result()
                    except Exception as err:  # a worker died (out of memory, killed)
                        outcome = Outcome(spec.path, spec.name, spec.kind, "failed",
                                          f"{spec.path}: worker failed: {err}")
                    done[spec.path] = outcome
                    outcomes.append(outcome)
                    say(_status_line(outcome))
            elif pending and not any(all(p in done for p in s.uses.values()) for s in pending):
                break  # load_batch rejects cycles, so this does not happen; never spin
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    if report and any(o.status in SOLVED for o in outcomes):
        try:
            write_index(out, outcomes)
        except OSError as err:  # the result folders are written: said, not raised
            solved = [o for o in outcomes if o.status != "failed"]
            solved[-1].unwritten[str(out / "index.html")] = str(err.strerror or err)
    return outcomes


SOLVED = ("ok", "weak", "suspect")
"""The statuses of a solved problem (``"failed"`` the other)."""


def _status_line(outcome: Outcome) -> str:
    if outcome.status != "failed":
        return f"      {outcome.name}: {outcome.status} in {outcome.time_s:.1f} s"
    return f"      {outcome.name}: FAILED"


def summary_table(outcomes: Sequence[Outcome]) -> str:
    """The batch as a short table, then its warnings (errors go to stderr, see the CLI)."""
    rows = [("problem", "kind", "status", "chi2/dof", "time", "result")]
    for o in outcomes:
        solved = o.status != "failed"
        rows.append((o.name, o.kind, o.status, o.chi2 if solved else "-",
                     f"{o.time_s:.1f} s" if solved else "-",
                     o.headline if solved else "(error on stderr)" if not o.estimates
                     else f"{o.headline} (not saved: error on stderr)"))
    widths = [max(len(r[k]) for r in rows) for k in range(5)]
    lines = []
    for k, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:5], widths, strict=True)) + "  "
                     + r[5])
        if k:  # a solved problem whose folder could not be written has them too
            lines += [f"    {e}" for e in outcomes[k - 1].estimates]
    for o in outcomes:
        for w in o.warnings:
            lines.append(f"warning: {o.name}: {_one_line(w)}")
    return "\n".join(lines)


def print_progress(message: str) -> None:
    with contextlib.suppress(OSError):
        print(f"casadi-calib: {message}", file=sys.stderr, flush=True)

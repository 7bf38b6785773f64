"""``casadi-calib verify FILE --against DIR``: a new recording against an earlier result.

1. The old result: ``DIR/result.json`` as ``solve`` wrote it (its format, kind and estimates
   checked; a missing, unreadable or foreign folder is one clear error).
2. The new recording re-solved as ``solve`` would (:func:`~casadi_calib.pipeline.solve_problem`,
   the problems it uses solved from their files; without the held-out validation, which the
   comparison does not use: ``validate=False``), its persisting estimates
   (:meth:`~casadi_calib.kinds.kind.Kind.verified_in`) compared with the old ones
   (:mod:`~casadi_calib.verify.compare`); a problem it uses that is solved from the same files
   as the old result's (:func:`shared_uses`) puts one error in both, which the comparison
   leaves out where the kind says how much it is
   (:meth:`~casadi_calib.kinds.kind.Kind.shared_variances`).
3. Where the kind can (:meth:`~casadi_calib.kinds.kind.Kind.evaluate`), the new recording under
   the old calibration: residuals and chi2 with every estimated quantity held at its old value.
4. The decision (:func:`decide`): ``suspect`` when the new fit fails its own fit-quality gate
   (its estimates cannot be trusted to judge the old ones); ``drifted`` when a component moved
   beyond its threshold (named, with the output files to replace); ``holds`` otherwise (a
   chi2 under the old calibration outside its range, with every change within tolerance, is
   a note, on the sides the file's ``[noise] gate`` tests: above, the changes are significant
   but small; below, the noise model is pessimistic).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from casadi_calib.batch import sha256
from casadi_calib.errors import InputError
from casadi_calib.kinds import kind_named
from casadi_calib.outputs.json_data import plain
from casadi_calib.pipeline import load_problem, solve_problem, used_input_files
from casadi_calib.problem_file.declarations import ProblemSpec
from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.records.solved import Solved
from casadi_calib.verify.compare import Change, compare

RESULT_FORMAT = "casadi_calib.result/1"
"""The result.json format ``verify`` reads (``batch.RESULT_FORMAT``)."""
EXIT = {"holds": 0, "suspect": 3, "drifted": 4}
"""The command's exit code per decision (1: an error, 2: usage, as elsewhere)."""


@dataclass
class OldResult:
    """The earlier result ``verify`` judges: its folder and result.json."""

    folder: Path
    document: dict[str, Any]

    @property
    def estimates(self) -> dict[str, Any]:
        return dict(self.document.get("estimates", {}))

    @property
    def inputs(self) -> dict[str, str]:
        """sha256 of each input file it read, by path."""
        return {str(i.get("path")): str(i.get("sha256")) for i in self.document.get("inputs", [])
                if isinstance(i, Mapping)}


@dataclass
class Verification:
    """What ``verify`` found. ``status``: "holds", "drifted" or "suspect"; ``reasons`` say
    why in a line each; ``changes`` per component; ``evaluation`` the new recording under the
    old calibration (None: the kind cannot); ``replace`` the output files to replace when
    drifted; ``notes`` warnings that do not change the decision."""

    spec: ProblemSpec
    old: OldResult
    solved: Solved
    tolerance: Tolerance
    changes: list[Change]
    evaluation: dict[str, Any] | None
    status: str = "holds"
    reasons: list[str] = field(default_factory=list)
    replace: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    shared_inputs: list[str] = field(default_factory=list)
    shared_uses: dict[str, bool] = field(default_factory=dict)
    """Per role of ``[uses]`` solved from the same files as the old result's
    (:func:`shared_uses`), whether its error in common was left out of the combined sigma
    (the kind says how much it adds: :meth:`~casadi_calib.kinds.kind.Kind.shared_variances`)."""
    time_s: float = 0.0

    @property
    def exit_code(self) -> int:
        return EXIT[self.status]

    @property
    def moved(self) -> list[Change]:
        return [c for c in self.changes if c.moved]

    @property
    def too_weak(self) -> list[Change]:
        return [c for c in self.changes if c.too_weak]


def load_old(folder: Path, spec: ProblemSpec) -> OldResult:
    """``folder/result.json`` of an earlier ``solve`` of the same kind (one-line errors)."""
    path = Path(folder) / "result.json"
    verified = kind_named(spec.kind).verified
    if not verified:
        raise InputError(f"verify: {spec.path}: a {spec.kind} problem has no estimate a new "
                         "recording could check (it reads no recording)")
    if not Path(folder).is_dir():
        raise InputError(f"verify: --against {folder}: no such result folder (give the folder "
                         "casadi-calib solve wrote for the problem, e.g. results/<name>)")
    if not path.is_file():
        raise InputError(f"verify: {path}: missing; {folder} is not a result folder of "
                         "casadi-calib solve (it writes result.json there)")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"verify: {path}: cannot read it: {err}") from err
    except json.JSONDecodeError as err:
        raise InputError(f"verify: {path}: not valid JSON (line {err.lineno}, column "
                         f"{err.colno}: {err.msg}); solve the old problem again") from err
    if not isinstance(document, dict) or document.get("format") != RESULT_FORMAT:
        found = document.get("format") if isinstance(document, dict) else type(document).__name__
        raise InputError(f"verify: {path}: format {found!r}, expected {RESULT_FORMAT!r} (a "
                         "result.json of casadi-calib solve)")
    if document.get("kind") != spec.kind:
        raise InputError(f"verify: {path}: the result of a problem of kind "
                         f"{document.get('kind')!r}, but {spec.path} is of kind {spec.kind!r}: "
                         "verify a problem against a result of its own kind")
    estimates = document.get("estimates")
    if not isinstance(estimates, dict):
        raise InputError(f"verify: {path}: key 'estimates' missing or not a table")
    if not any(name in estimates for name in verified):
        raise InputError(f"verify: {path}: key 'estimates' has none of "
                         f"{', '.join(verified)} (a result of another problem?)")
    return OldResult(Path(folder), document)


def shared_uses(spec: ProblemSpec, old: OldResult) -> list[str]:
    """The roles of ``[uses]`` whose problem the new file solves from the same files (by
    sha256, wherever they lie) as the old result's did (its ``uses_inputs``): both results
    then hold one estimate of that role, and its error in common. None for an old result
    without ``uses_inputs`` (written before it was recorded)."""
    recorded = old.document.get("uses_inputs")
    if not isinstance(recorded, Mapping):
        return []
    roles = []
    for role, files in used_input_files(spec).items():
        before = recorded.get(role)
        if not isinstance(before, list):
            continue
        hashes = sorted(str(i.get("sha256")) for i in before if isinstance(i, Mapping))
        if hashes and hashes == sorted(sha256(f) for f in files):
            roles.append(role)
    return roles


def shared_inputs(spec: ProblemSpec, old: OldResult) -> list[str]:
    """The new problem's recordings that the old result read too (same sha256)."""
    old_hashes = set(old.inputs.values())
    shared = []
    for paths in spec.bags.values():
        for p in paths:
            files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
            if any(f.is_file() and sha256(f) in old_hashes for f in files):
                shared.append(str(p))
    return shared


def _use_name(v: Verification, role: str) -> str:
    """The file name of the problem the new file uses as ``role``."""
    path = v.spec.uses.get(role)
    return role if path is None else Path(path).name


def decide(v: Verification) -> Verification:
    """Fill ``status``, ``reasons``, ``replace`` and ``notes`` (module doc, step 4)."""
    old_status = v.old.document.get("status")
    if old_status not in ("ok", None):
        v.notes.append(f"the old result was itself {old_status}")
    if v.shared_inputs:
        v.notes.append(f"the new problem reads recordings the old result read too "
                       f"({', '.join(v.shared_inputs)}): the comparison takes them as "
                       "independent, so its combined sigma is too large")
    for role, removed in v.shared_uses.items():
        what = _use_name(v, role)
        v.notes.append(
            f"[uses] {role} ({what}) was solved from the same files as the old result's: "
            + ("its error, common to both results, is left out of the combined sigma"
               if removed else "the comparison takes the two results as independent, so its "
               "combined sigma is too large"))
    for c in v.changes:
        if c.sigma is None:
            v.notes.append(f"{c.label}: undetermined in the old or the new result, not compared")
    weak = [c for c in v.too_weak if c.sigma is not None]
    if weak:
        v.notes.append("too weak to detect the tolerance: " + ", ".join(
            f"{c.label} (smallest change detectable at 3 sigma {c.shown(c.detectable)}, "
            f"tolerance {c.shown(c.tolerance)})" for c in weak))
    ev = v.evaluation
    if v.solved.status == "suspect":
        v.status = "suspect"
        v.reasons.append("the new recording's own fit is doubtful (its fit-quality gate: "
                         + "; ".join(v.solved.warnings[:2] or ["suspect"]) + ")")
        return v
    if v.moved:
        v.status = "drifted"
        names = list(dict.fromkeys(c.estimate for c in v.moved))
        for c in v.moved:
            v.reasons.append(f"{c.label} moved {c.shown(c.change)} ({c.n_sigma:.1f} combined "
                             f"sigma of {c.shown(c.sigma)}; threshold {c.shown(c.threshold)})")
        v.replace = [str(o) for o in v.old.document.get("outputs", [])]
        v.reasons.append(f"{', '.join(names)} changed: solve {v.spec.path.name} and replace "
                         f"{', '.join(v.replace) or 'its outputs'} from {v.old.folder}")
        return v
    v.status = "holds"
    v.reasons.append(f"no component moved beyond max(3 combined sigma, tolerance "
                     f"{v.tolerance.position_mm:g} mm / {v.tolerance.rotation_deg:g} deg)")
    gate = v.spec.noise.gate
    side = None if ev is None else ev.get("status")
    if ev is not None and ((side == "above" and gate != "off")
                           or (side == "below" and gate == "two-sided")):
        # the file's [noise] gate says which side of the range counts, as in its solve
        if side == "above":
            meaning = "the changes are significant but within the tolerance"
        elif v.shared_inputs:  # the old fit's own residuals: 6 N - p dof, not the range's 6 N
            meaning = ("as expected of recordings the old calibration was fitted to (their "
                       "residuals have fewer degrees of freedom than the range assumes)")
        else:
            meaning = ("it fits better than its noise model predicts (is the [noise] too "
                       'pessimistic, or the poses noise-free? gate = "upper" leaves this side '
                       "out)")
        v.notes.append(f"under the old calibration the new recording's chi2 "
                       f"{ev['chi2']:.4g} is {side} its range [{ev['range'][0]:.4g}, "
                       f"{ev['range'][1]:.4g}]: {meaning}")
    return v


def verify_problem(spec: ProblemSpec, against: Path) -> Verification:
    """Verify the old result in ``against`` with the new recording of ``spec`` (module doc)."""
    started = time.perf_counter()
    old = load_old(against, spec)
    kind = kind_named(spec.kind)
    # the estimates alone are compared: neither solve's held-out fits are needed
    uses = {role: solve_problem(_load(path), validate=False) for role, path in spec.uses.items()}
    solved = solve_problem(spec, uses, validate=False)
    new_estimates = plain(solved.estimates.to_json())
    tolerance = spec.verify.tolerance
    names = kind.verified_in(old.estimates, new_estimates)
    roles = shared_uses(spec, old)
    parts = solved.uses_variances
    common = shared_variances(roles, recorded_uses_variances(old.document), parts)
    changes = compare(names, old.estimates, new_estimates, tolerance, common)
    alone = one_sided(names, old.estimates, new_estimates)
    evaluation = kind.evaluate(solved, old.document)
    v = Verification(spec, old, solved, tolerance, changes,
                     None if evaluation is None else dict(evaluation), notes=alone,
                     shared_inputs=shared_inputs(spec, old),
                     shared_uses={role: bool(parts.get(role)) for role in roles})
    decide(v)
    v.time_s = time.perf_counter() - started
    return v


def one_sided(names: Sequence[str], old: Mapping[str, Any], new: Mapping[str, Any]
              ) -> list[str]:
    """A note per estimate of ``names`` in one of the two results only (a marker of the
    cluster added or taken off), which is not compared."""
    return [f"{n}: in the {'old' if n in old else 'new'} result only, not compared"
            for n in names if (n in old) != (n in new)]


def recorded_uses_variances(document: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """A result.json's ``uses_variances`` (per role and component label, a variance), what of
    it is readable: empty for a result written before it was recorded."""
    recorded = document.get("uses_variances")
    out: dict[str, dict[str, float]] = {}
    if isinstance(recorded, Mapping):
        for role, parts in recorded.items():
            if isinstance(parts, Mapping):
                out[str(role)] = {str(k): float(v) for k, v in parts.items()
                                  if isinstance(v, (int, float)) and not isinstance(v, bool)
                                  and math.isfinite(v) and v >= 0}
    return out


def shared_variances(roles: Sequence[str], old: Mapping[str, Mapping[str, float]],
                     new: Mapping[str, Mapping[str, float]]) -> dict[str, tuple[float, float]]:
    """Per component label, the variances ``(c_old, c_new)`` of the error the shared
    ``roles`` put in the old and the new estimates (summed over the roles): the new result's
    own (``new``, :attr:`Solved.uses_variances`), the old result's recorded one (``old``,
    its result.json's ``uses_variances``), or the new one for both when the old result did
    not record it. A role the new kind gives no variance for adds nothing (independent)."""
    out: dict[str, tuple[float, float]] = {}
    for role in roles:
        mine = new.get(role, {})
        theirs = old.get(role, {})
        for label, c_new in mine.items():
            c_old = theirs.get(label, c_new)
            before = out.get(label, (0.0, 0.0))
            out[label] = (before[0] + c_old, before[1] + c_new)
    return out


def _load(path: Path) -> ProblemSpec:
    return load_problem(path)

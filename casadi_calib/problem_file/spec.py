"""Problem files: one calibration as a TOML file you can version, check and re-run.

    kind = "arm"                       # see casadi_calib.kinds for every kind
    [data]
    bags = ["recordings/arm.bag"]      # relative to this file
    joints_topic = "/joint_states"
    tool_topic = "/vicon/tool/tool"
    base_topic = "/vicon/base/base"
    [uses]
    base = "base.toml"                 # the base zero pose gives T_wb from the base's Vicon pose
    [robot]
    urdf = "bundled:mobile_ur10"       # the package's data/mobile_ur10.urdf, or a path
    [parameters.T_ba]
    fixed = ["rx"]
    [[constraints]]
    target = "T_ba.z"
    equals = 0.72

The parser reads the tables every file has (the top level, ``[data]``'s bags, ``stamp`` and
``[data.static]``, ``[uses]``, ``[parameters.<block>]``, ``[[constraints]]``, the loss of
``[noise]``, ``[outputs] files``) and asks the file's kind for the keys of each table and for
its checks across keys: the caller hands it the kinds' registry (``kinds``, name -> kind;
:func:`casadi_calib.pipeline.load_problem` passes :data:`casadi_calib.kinds.KINDS`), so this
module imports no kind. The full format is in
``docs/problem-files.md``, whose key tables are generated from the same declarations.
:func:`load_problem` validates every key before any recording is read: an unknown key, a wrong
type, a number outside its documented range, a missing bag, URDF, frame or joint, a dependency
of the wrong kind or a cycle is one :class:`~casadi_calib.errors.SpecError` naming the file,
the key, its line where it can be found, and what was expected.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from casadi_calib.errors import SpecError
from casadi_calib.io.paths import resolved, unreadable
from casadi_calib.io.windows import SETTLE_TEST_S, StaticConfig
from casadi_calib.problem_file.declarations import (
    ANGLE,
    CONSTRAINT_COMPONENTS,
    DISTANCE,
    JOINT_COMPONENTS,
    SE3_COMPONENTS,
    ConstraintSpec,
    Empty,
    Key,
    ModelPath,
    Noise,
    Number,
    Offset,
    ParameterSpec,
    ProblemSpec,
    Strings,
    Text,
    TimeOffset,
    Topic,
)
from casadi_calib.problem_file.tables import File, Range, Table, describe, find_line
from casadi_calib.problem_file.verify_keys import KEYS as VERIFY_KEYS
from casadi_calib.problem_file.verify_keys import VerifySettings

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

__all__ = ["ConstraintSpec", "ParameterSpec", "ProblemSpec", "find_line", "load_problem",
           "load_problems", "parse_problem", "read_problem", "settings_keys", "settings_record"]

ROOT_KEYS = (
    Key("kind", Text(), None, "one of the kinds above", doc_default="required"),
    Key("name", Text(), None, "the result folder's name (letters, digits, `_-.`)",
        doc_default="the file's stem"),
    Key("description", Text(), "", "free text"),
)
"""The top level of every file."""
TABLES = ("data", "uses", "robot", "parameters", "constraints", "options", "noise", "outputs",
          "plan", "verify")
"""The tables a file may hold (each kind takes some of them)."""
STAMP = Key("stamp", Text(("header", "receive")), "header", "which time stamps to use")
_DEFAULTS = StaticConfig()


def _static(name: str, unit: str, meaning: str, low: float, high: float,
            doc_default: str | None = None) -> Key:
    within = Range(low, high, open_low=low == 0.0)
    return Key(name, Number(positive=True, within=within), None, meaning, unit,
               doc_default=doc_default or f"`{getattr(_DEFAULTS, name):g}`")


STATIC_KEYS = (
    _static("joint_speed_max", "rad/s", "joints move faster than this (m/s: prismatic)", 0, 10),
    _static("linear_speed_max", "m/s", "a Vicon body moves faster than this", 0, 10),
    _static("angular_speed_max", "rad/s", "a Vicon body turns faster than this", 0, 10),
    _static("force_rate_max", "N/s", "a force changes faster than this", 0, 1e4),
    _static("span_s", "s", "speeds are differences over at least this (noise averages out)",
            1e-3, 60),
    _static("settle_s", "s", "left out at the start of every still stretch (ringing); given, a "
            "fixed margin", 0, 60,
            doc_default=f"from the data: the first `{SETTLE_TEST_S:g}` s where it differs from the "
            "rest by more than the noise"),
    _static("dwell_s", "s", "shortest window kept after settling", 0.05, 3600),
    _static("max_gap_s", "s", "longest gap in a stream within a window (at least 3 periods)",
            1e-4, 60),
    _static("min_fill", "-", "fraction of a stream's expected messages a window needs", 0, 1),
    _static("min_messages", "-", "fewest messages of a stream in a window", 1, 1e6),
)
"""``[data.static]``: static-window detection (``casadi_calib.io.windows.StaticConfig``);
absent keys take its defaults."""
LOSS_SCALES = {"huber": 1.345, "cauchy": 2.385}
"""``loss_scale`` when not given, per loss (95 % efficiency on Gaussian noise)."""
LOSS_KEYS = (
    Key("loss", Text(("squared", "huber", "cauchy")), "squared", "robust loss of the residuals"),
    Key("loss_scale", Number(positive=True, within=Range(0.1, 100.0)), None,
        "where the robust loss bends",
        "sigma", doc_default=", ".join(f"{v:g} ({k})" for k, v in LOSS_SCALES.items())),
    Key("gate", Text(("two-sided", "upper", "off")), "two-sided",
        "the fit-quality gate: suspect outside chi2's two-sided 99.9 % range, only above it, or "
        "never"),
)
"""``[noise]`` keys of every kind, after the kind's own."""
OUTPUT_FILES = Key("files", Strings(), None, "a subset of the kind's output files",
                   doc_default="all of them")
PRIOR_SIGMA = Range(0.0, 100.0, open_low=True)
"""A prior's sigma on a perturbation component (m or rad)."""
SETTINGS_TABLES = ("data", "robot", "options", "noise", "outputs", "plan")
"""The tables whose keys a kind declares, each read into one settings record."""


def settings_keys(kind: Any, table: str) -> tuple[Key, ...]:
    """The keys of ``table`` that ``kind``'s settings record of it holds, one field each: the
    declared keys, but for ``[data]``'s topics and ``time_offset`` (``ProblemSpec.topics``,
    ``time_offset``) and ``[robot]``'s model (``ProblemSpec.urdf``); ``[noise]`` adds the loss
    keys every kind has (:data:`LOSS_KEYS`)."""
    keys = kind.table_keys(table)
    if table == "data":
        return tuple(k for k in keys if not isinstance(k.type, (Topic, TimeOffset)))
    if table == "robot":
        return tuple(k for k in keys if not isinstance(k.type, ModelPath))
    if table == "noise":
        return (*keys, *LOSS_KEYS)
    return tuple(keys)


def settings_record(kind: Any, table: str) -> Any:
    """The record class ``kind`` reads ``table`` into (:attr:`Kind.settings`); a table it does
    not name: :class:`~casadi_calib.problem_file.declarations.Empty` (``[noise]``:
    :class:`~casadi_calib.problem_file.declarations.Noise`, the loss keys alone)."""
    return kind.settings.get(table, Noise if table == "noise" else Empty)


def _settings(kind: Any, table: str, values: Mapping[str, object]) -> object:
    """The kind's record of ``table`` from its keys' values (every field given: the records
    have no defaults, the declarations do)."""
    record = settings_record(kind, table)
    try:
        return record(**values)
    except TypeError as err:  # a kind's record and its declarations disagree: a bug
        raise TypeError(f"kind {kind.name!r}: [{table}] settings {record.__name__} do not match "
                        f"its declared keys ({', '.join(values)}): {err}") from err


def _refuse(kind: Any, table: Table, key: str, default: str) -> SpecError:
    return table.fail(key, kind.refused.get((table.name, key), default))


def _declared(kind: Any, table: Table, keys: tuple[Key, ...]) -> dict[str, Any]:
    """The kind's keys of ``table``, read in the order declared; unknown keys are refused."""
    table.expect(key.name for key in keys)
    values = {key.name: key.read(table) for key in keys}
    for key in table.data:
        if key not in values and (table.name, key) in kind.refused:
            raise _refuse(kind, table, key, "")
    table.finish()
    return values


def _unrecorded(file: File, kind: Any) -> dict[str, Any]:
    """``[data]``'s settings of a file without the table: its keys' defaults."""
    empty = Table(file, "data", {})
    return {key.name: key.read(empty) for key in settings_keys(kind, "data")}


def _data(file: File, root: Table, kind: Any) -> tuple[dict, dict, Offset, dict, dict]:
    if not root.has("data") and root.has("plan") and kind.table_keys("plan"):
        # a plan of the recording: nothing is recorded yet
        return {}, {"stamp": STAMP.default}, 0, {}, _unrecorded(file, kind)
    if not kind.bags:
        if root.has("data"):
            raise root.fail("data", f"a {kind.name} problem reads no recordings")
        return {}, {}, 0, {}, _unrecorded(file, kind)
    data = root.table("data")
    data.expect(key.name for key in (*kind.bags, *kind.table_keys("data"), STAMP))
    data.expect(("static",))
    read = {key.name: key.read(data) for key in kind.bags}
    bags = {name: paths for name, paths in read.items() if paths}  # an optional one not given
    values = {key.name: key.read(data) for key in kind.table_keys("data")}
    topics = {}
    other = {}
    offset: Offset = 0
    for key in kind.table_keys("data"):
        value = values[key.name]
        if isinstance(key.type, TimeOffset):
            offset = value
        elif isinstance(key.type, Topic):
            if value is not None:
                topics[key.name] = value
        else:
            other[key.name] = value
    first: dict[str, str] = {}  # topic -> the role naming it first in the file
    for role in sorted(topics, key=lambda r: find_line(file.text, "data", r) or 0):
        if topics[role] in first:  # read as two streams, it is neither
            raise data.fail(role, f"{topics[role]!r} is also data.{first[topics[role]]}: each "
                            "role reads its own topic (the tool's and the base's poses, the "
                            "joints are different streams)")
        first[topics[role]] = role
    static_table = data.table("static")
    static = {}
    for key in STATIC_KEYS:
        value = key.read(static_table)
        if value is not None:
            static[key.name] = value
    static_table.finish()
    topics["stamp"] = STAMP.read(data)
    for key in data.data:
        if key not in data.seen and ("data", key) in kind.refused:
            raise _refuse(kind, data, key, "")
    data.finish()
    return bags, topics, offset, static, other


def _robot(root: Table, kind: Any) -> tuple[Path | None, dict[str, Any]]:
    keys = kind.table_keys("robot")
    if not keys:
        if root.has("robot"):
            raise root.fail("robot", f"a {kind.name} problem takes no robot model")
        return None, {}
    values = _declared(kind, root.table("robot"), keys)
    urdf = next((values.pop(k.name) for k in keys if isinstance(k.type, ModelPath)), None)
    return urdf, values


def _fixed(t: Table, components: tuple[str, ...]) -> tuple[str, ...]:
    """A table's ``fixed = [...]``, each one of ``components``."""
    fixed = t.strings("fixed")
    bad = [c for c in fixed if c not in components]
    if bad:
        raise t.fail("fixed", f"unknown component {bad[0]!r}; expected {', '.join(components)}")
    return fixed


def _joint_parameters(table: Table, kind: Any) -> dict[str, ParameterSpec]:
    """``[parameters.joints.<joint>]``: ``fixed`` components and ``prior_sigma`` (m, rad) of
    each named joint (the joints themselves are checked against the URDF by the kind)."""
    if not table.has("joints"):
        table.seen.add("joints")
        return {}
    if not kind.joint_parameters:
        raise table.fail("joints", f"a {kind.name} problem has no joint parameters")
    joints = table.table("joints")
    out = {}
    for name in list(joints.data):
        t = joints.table(name)
        fixed = _fixed(t, JOINT_COMPONENTS)
        prior = t.components("prior_sigma", JOINT_COMPONENTS, positive=True, within=PRIOR_SIGMA)
        both = [c for c in fixed if c in prior]
        if both:
            raise t.fail("prior_sigma", f"{both[0]}: fixed and given a prior; choose one")
        out[name] = ParameterSpec(fixed=fixed, prior_sigma=prior)
        t.finish()
    joints.finish(tuple(out))
    return out


def _parameters(root: Table, kind: Any
                ) -> tuple[dict[str, ParameterSpec], dict[str, ParameterSpec]]:
    """``[parameters.<block>]`` of the kind's blocks, and ``[parameters.joints.<joint>]``."""
    table = root.table("parameters")
    if not kind.blocks:
        for key in table.data:
            raise table.fail(key, f"a {kind.name} problem has no parameter blocks to configure")
        return {}, {}
    joints = _joint_parameters(table, kind)
    out = {}
    for block in kind.blocks:
        if not table.has(block):
            table.seen.add(block)
            continue
        t = table.table(block)
        fixed = _fixed(t, SE3_COMPONENTS)
        out[block] = ParameterSpec(
            t.vector("xyz", 3, DISTANCE), t.vector("rpy", 3, ANGLE),  # type: ignore[arg-type]
            fixed,
            t.components("lower", SE3_COMPONENTS, within=DISTANCE),
            t.components("upper", SE3_COMPONENTS, within=DISTANCE),
            t.components("prior_sigma", SE3_COMPONENTS, positive=True, within=PRIOR_SIGMA),
            t.get("prior_intended", bool, False, "true or false"),
        )
        for c, lo in out[block].lower.items():
            if c in out[block].upper and lo > out[block].upper[c]:
                raise t.fail("lower", f"{c}: lower {lo} is above upper {out[block].upper[c]}")
        t.finish()
    table.finish()
    return out, joints


def _constraints(file: File, root: Table, kind: Any) -> tuple[ConstraintSpec, ...]:
    raw = root.get("constraints", list, [], "an array of tables [[constraints]]")
    if raw and not kind.blocks:
        raise root.fail("constraints", f"a {kind.name} problem takes no constraints")
    out = []
    for k, entry in enumerate(raw):
        if not isinstance(entry, dict):
            raise root.fail("constraints", f"entry {k}: expected a table, got {describe(entry)}")
        t = Table(file, "constraints", entry, k)
        t.expect(("target", "equals", "lower", "upper"))
        target = t.string("target", None)
        if target is None:
            raise t.missing("target", f"e.g. target = \"{kind.blocks[0]}.z\" (entry {k})")
        block, _, component = target.partition(".")
        if block not in kind.blocks or component not in CONSTRAINT_COMPONENTS:
            raise t.fail("target", f"{target!r}: expected {' or '.join(kind.blocks)} and a "
                         f"component of {', '.join(CONSTRAINT_COMPONENTS)}, e.g. "
                         f"\"{kind.blocks[0]}.z\"")
        equals = t.get("equals", (int, float), None, "a number")
        lower = t.get("lower", (int, float), None, "a number")
        upper = t.get("upper", (int, float), None, "a number")
        for key, value in (("equals", equals), ("lower", lower), ("upper", upper)):
            if value is not None:
                t.check_range(key, float(value), DISTANCE)
        t.finish()
        if equals is not None and (lower is not None or upper is not None):
            raise t.fail("equals", f"{target}: give equals, or lower and/or upper, not both")
        if equals is None and lower is None and upper is None:
            raise t.fail("target", f"{target}: needs equals, lower or upper")
        lo = equals if equals is not None else (-math.inf if lower is None else lower)
        hi = equals if equals is not None else (math.inf if upper is None else upper)
        if lo > hi:
            raise t.fail("lower", f"{target}: lower {lo} is above upper {hi}")
        out.append(ConstraintSpec(target, float(lo), float(hi)))
    return tuple(out)


def _noise(root: Table, kind: Any) -> dict[str, Any]:
    t = root.table("noise")
    noise = {key.name: key.read(t) for key in settings_keys(kind, "noise")}
    if noise["loss_scale"] is None:
        noise["loss_scale"] = LOSS_SCALES.get(noise["loss"], LOSS_SCALES["cauchy"])
    t.finish()
    return noise


def _outputs(root: Table, kind: Any, uses: dict[str, Path]) -> tuple[tuple[str, ...], dict]:
    t = root.table("outputs")
    possible, why = kind.possible_outputs(uses)
    files = t.strings("files", possible)
    for f in files:
        if f not in possible:
            hint = why if f in kind.outputs else ""
            raise t.fail("files", f"{f!r}: this {kind.name} problem writes "
                         f"{', '.join(possible)}{hint}")
    options = _declared(kind, t, kind.table_keys("outputs"))
    return files, options


def _verify(root: Table) -> VerifySettings:
    """``[verify]`` (every kind): what ``casadi-calib verify`` reads."""
    t = root.table("verify")
    values = {key.name: key.read(t) for key in VERIFY_KEYS}
    t.finish()
    return VerifySettings(**values)


def _uses(file: File, root: Table, kind: Any) -> dict[str, Path]:
    t = root.table("uses")
    allowed = [u.role for u in kind.uses]
    out = {}
    for role in list(t.data):
        if role not in allowed:
            expect = (f"expected {', '.join(allowed)}" if allowed
                      else f"a {kind.name} problem uses none")
            raise t.fail(role, f"unknown dependency; {expect}")
        out[role] = file.resolve(t, role, t.string(role, None), directory=False)
    t.finish()
    return out


def parse_problem(path: Path, text: str, kinds: Mapping[str, Any]) -> ProblemSpec:
    """Validate the text of one problem file, a problem of one of ``kinds`` (name -> kind);
    its dependencies are checked by :func:`load_problem`."""
    file = File(path, text)
    if text.startswith("\ufeff"):  # tomllib: "Invalid statement (at line 1, column 1)"
        raise SpecError(f"{path}:1: the file begins with a UTF-8 byte-order mark (BOM), which "
                        "TOML does not allow: save it as UTF-8 without a BOM", path=path, line=1)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: not valid TOML: {err}", path=path) from err
    root = Table(file, "", raw)
    root.expect(key.name for key in ROOT_KEYS)
    root.expect(TABLES)
    name = root.string("kind", None, tuple(kinds))
    if name is None:
        raise root.missing("kind", f"one of {', '.join(kinds)}")
    kind = kinds[name]
    problem = root.string("name", path.stem)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", problem) or problem.startswith("."):
        raise root.fail("name", f"{problem!r}: use letters, digits, '_', '-', '.' (a folder name)")
    root.string("description", "")
    bags, topics, offset, static, data = _data(file, root, kind)
    uses = _uses(file, root, kind)
    urdf, robot = _robot(root, kind)
    parameters, joints = _parameters(root, kind)
    constraints = _constraints(file, root, kind)
    options = _declared(kind, root.table("options"), kind.table_keys("options"))
    noise = _noise(root, kind)
    outputs, output_options = _outputs(root, kind, uses)
    plan = None
    if root.has("plan") and kind.table_keys("plan"):
        plan = _settings(kind, "plan",
                         _declared(kind, root.table("plan"), kind.table_keys("plan")))
    verify = _verify(root)
    root.finish()
    given = frozenset(f"{table}.{key}" for table, value in raw.items() if isinstance(value, dict)
                      for key in value)
    spec: ProblemSpec = ProblemSpec(
        path=path, name=problem, kind=name, bags=bags, topics=topics, time_offset=offset,
        static=static, uses=uses, urdf=urdf, robot=_settings(kind, "robot", robot),
        options=_settings(kind, "options", options), parameters=parameters,
        constraints=constraints, noise=_settings(kind, "noise", noise), outputs=outputs,
        output_options=_settings(kind, "outputs", output_options), given=given, plan=plan,
        joints=joints, data=_settings(kind, "data", data), verify=verify)
    kind.validate(spec, lambda table, key, message: file.error(table, key, message))
    return spec

def load_problem(path: str | Path, kinds: Mapping[str, Any]) -> ProblemSpec:
    """Read and validate one problem file and, recursively, the problems it uses."""
    specs = load_problems([path], kinds)
    return specs[_problem_path(path)]


def load_problems(
    paths: list[str | Path] | list[Path], kinds: Mapping[str, Any]
) -> dict[Path, ProblemSpec]:
    """Every file and the problems they use, validated, in an order where uses come first."""
    ordered: dict[Path, ProblemSpec] = {}
    for p in paths:
        _load(_problem_path(p), ordered, (), kinds)
    return ordered


def _problem_path(path: str | Path) -> Path:
    try:
        return resolved(Path(path))
    except OSError as err:
        raise SpecError(f"{path}: cannot read: {err.strerror or err}", path=Path(path)) from err


def _load(path: Path, ordered: dict[Path, ProblemSpec], stack: tuple[Path, ...],
          kinds: Mapping[str, Any]) -> ProblemSpec:
    if path in stack:
        chain = " -> ".join(p.name for p in (*stack, path))
        raise SpecError(f"{stack[-1]}: uses: dependency cycle {chain}", path=stack[-1], key="uses")
    if path in ordered:
        return ordered[path]
    spec = read_problem(path, kinds)
    for role, dep in spec.uses.items():
        other = _load(dep, ordered, (*stack, path), kinds)
        (use,) = [u for u in kinds[spec.kind].uses if u.role == role]
        if other.kind not in use.kinds or not kinds[other.kind].can_provide(other, role):
            text = path.read_text(encoding="utf-8")
            line = find_line(text, "uses", role)
            where = f"{path}:{line}" if line else str(path)
            need = " or ".join(use.kinds) + use.note
            raise SpecError(
                f"{where}: uses.{role}: {dep.name} is a {other.kind} problem, expected {need}",
                path=path, key=f"uses.{role}", line=line,
            )
    ordered[path] = spec
    return spec


def read_problem(path: Path, kinds: Mapping[str, Any]) -> ProblemSpec:
    """Read one file from disk and :func:`parse_problem` it."""
    if path.suffix != ".toml":
        raise SpecError(f"{path}: a problem file ends in .toml", path=path)
    reason = unreadable(path, directory=False)
    if reason == "no such file":
        raise SpecError(f"{path}: no such problem file", path=path)
    if reason is not None:
        raise SpecError(f"{path}: cannot read: it {reason}" if reason.startswith("is ")
                        else f"{path}: cannot read: {reason}", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise SpecError(f"{path}: no such problem file", path=path) from err
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(f"{path}: cannot read: {err}", path=path) from err
    return parse_problem(path, text, kinds)

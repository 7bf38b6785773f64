"""Problem files: one calibration as a TOML file you can version, check and re-run.

    kind = "arm"                       # base_yaw | base_centre | base | arm | force
    [data]
    bags = ["recordings/arm.bag"]      # relative to this file
    joints_topic = "/joint_states"
    tool_topic = "/vicon/tool/tool"
    base_topic = "/vicon/base/base"
    [uses]
    base = "base.toml"                 # the base zero pose gives T_wb from the base's Vicon pose
    [robot]
    urdf = "../casadi_calib/data/mobile_ur10.urdf"
    [parameters.T_ba]
    fixed = ["rx"]
    [[constraints]]
    target = "T_ba.z"
    equals = 0.72

The full format is in ``docs/problem-files.md``. :func:`load_problem` validates every key before
any recording is read: an unknown key, a wrong type, a missing bag, URDF, frame or joint, a
dependency of the wrong kind or a cycle is one :class:`~casadi_calib.errors.SpecError` naming
the file, the key, its line where it can be found, and what was expected.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from casadi_calib.errors import CalibError, SpecError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

KINDS = ("base_yaw", "base_centre", "base", "arm", "force", "zero_pose")
SE3_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
CONSTRAINT_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
OUTPUTS = {
    "base_yaw": ("calibration.yaml",),
    "base_centre": ("calibration.yaml", "zero_pose.yaml", "zero_pose.launch"),
    "base": ("calibration.yaml", "zero_pose.yaml", "zero_pose.launch"),
    "arm": ("calibration.yaml", "urdf_origins.xml"),
    "force": ("force.yaml",),
    "zero_pose": ("zero_pose.yaml", "zero_pose.launch"),
}
"""Output files each kind can write (all of them unless ``[outputs] files`` picks some)."""
BUNDLED_PREFIX = "bundled:"
Offset = int | Literal["estimate"]


@dataclass(frozen=True)
class ParameterSpec:
    """``[parameters.<block>]`` of an arm problem: nominal value (xyz m, rpy rad; ``None`` to
    take the URDF's), fixed components, bounds and prior sigmas on the perturbation ``xi``."""

    xyz: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None
    fixed: tuple[str, ...] = ()
    lower: dict[str, float] = field(default_factory=dict)
    upper: dict[str, float] = field(default_factory=dict)
    prior_sigma: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ConstraintSpec:
    """One ``[[constraints]]`` entry: ``lower <= target <= upper`` (``equals`` sets both)."""

    target: str
    lower: float
    upper: float


@dataclass(frozen=True)
class ProblemSpec:
    """A validated problem file. Paths are absolute; ``uses`` maps roles (``"base"``,
    ``"yaw"``) to the problem files solved first; ``options`` are the kind's settings with
    their defaults filled in."""

    path: Path
    name: str
    kind: str
    bags: dict[str, tuple[Path, ...]]
    topics: dict[str, str]
    time_offset: Offset
    static: dict[str, float]
    uses: dict[str, Path]
    urdf: Path | None
    frames: dict[str, str]
    joints: tuple[str, ...]
    options: dict[str, Any]
    parameters: dict[str, ParameterSpec]
    constraints: tuple[ConstraintSpec, ...]
    noise: dict[str, Any]
    outputs: tuple[str, ...]
    vicon: dict[str, str]

    def input_files(self) -> list[Path]:
        """The problem file, its recordings' files and the URDF: what ``result.json`` hashes."""
        files = [self.path]
        for paths in self.bags.values():
            for p in paths:
                files.extend(sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p])
        if self.urdf is not None:
            files.append(self.urdf)
        return files


def find_line(text: str, table: str, key: str, entry: int = 0) -> int | None:
    """Line (1-based) of ``key = ...`` inside ``[table]`` (``""``: the top level), if found;
    ``entry`` picks the entry of an array of tables ``[[table]]``; ``key=""`` the header."""
    current, seen = "", 0 if table == "" else -1
    pattern = re.compile(rf"^\s*(\"?){re.escape(key)}\1\s*=")
    header = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?")
    for number, line in enumerate(text.splitlines(), 1):
        m = header.match(line)
        if m:
            current = m.group(1).replace('"', "").replace(" ", "")
            seen += current == table
            if not key and current == table and seen == entry:
                return number
            continue
        if key and current == table and seen == entry and pattern.match(line):
            return number
    return None


class _Table:
    """One table of the file: typed access to its keys, and unknown keys reported at the end."""

    def __init__(self, file: _File, name: str, data: Mapping[str, Any], entry: int = 0) -> None:
        self.file, self.name, self.data, self.entry = file, name, dict(data), entry
        self.seen: set[str] = set()

    def fail(self, key: str, message: str) -> SpecError:
        return self.file.error(self.name, key, message, self.entry)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, kind: type | tuple[type, ...], default: Any, what: str) -> Any:
        self.seen.add(key)
        if key not in self.data:
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if not ok:
            raise self.fail(key, f"expected {what}, got {_describe(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(key, f"expected {what}, got {value}")
        return float(value) if kinds == (int, float) else value

    def number(self, key: str, default: float, positive: bool = False) -> float:
        value = float(self.get(key, (int, float), default, "a number"))
        if positive and not value > 0:
            raise self.fail(key, f"expected a positive number, got {value}")
        return value

    def string(self, key: str, default: str | None, choices: tuple[str, ...] = ()) -> Any:
        value = self.get(key, str, default, "a string")
        if choices and value is not None and value not in choices:
            raise self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, key: str, default: tuple[str, ...] = ()) -> tuple[str, ...]:
        value = self.get(key, list, None, "a list of strings")
        if value is None:
            return default
        if not all(isinstance(v, str) for v in value):
            raise self.fail(key, f"expected a list of strings, got {_describe(value)}")
        return tuple(value)

    def vector(self, key: str, size: int) -> tuple[float, ...] | None:
        value = self.get(key, list, None, f"a list of {size} numbers")
        if value is None:
            return None
        if len(value) != size or not all(_is_number(v) for v in value):
            raise self.fail(key, f"expected a list of {size} numbers, got {_describe(value)}")
        return tuple(float(v) for v in value)

    def components(self, key: str, allowed: tuple[str, ...], positive: bool = False) -> dict:
        value = self.get(key, dict, {}, "a table of component = number")
        out = {}
        for name, v in value.items():
            if name not in allowed:
                raise self.fail(key, f"unknown component {name!r}; expected {', '.join(allowed)}")
            if not _is_number(v) or (positive and not v > 0):
                raise self.fail(
                    f"{key}.{name}", f"expected a {'positive ' if positive else ''}number, "
                    f"got {_describe(v)}"
                )
            out[name] = float(v)
        return out

    def table(self, key: str) -> _Table:
        value = self.get(key, dict, {}, "a table")
        return _Table(self.file, f"{self.name}.{key}" if self.name else key, value)

    def finish(self, allowed_elsewhere: tuple[str, ...] = ()) -> None:
        for key in self.data:
            if key not in self.seen:
                known = sorted(self.seen | set(allowed_elsewhere))
                hint = f"; known keys: {', '.join(known)}" if known else ""
                raise self.fail(key, f"unknown key{hint}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _describe(value: Any) -> str:
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list",
            dict: "table"}.get(type(value), type(value).__name__)
    return f"{kind} {value!r}" if not isinstance(value, dict) else kind


class _File:
    def __init__(self, path: Path, text: str) -> None:
        self.path, self.text = path, text

    def error(self, table: str, key: str, message: str, entry: int = 0) -> SpecError:
        top = key.split(".")[0]
        line = find_line(self.text, table, top, entry)
        if line is None and table:
            line = find_line(self.text, table, "", entry)
        where = f"{self.path}:{line}" if line else str(self.path)
        full = f"{table}.{key}" if table else key
        return SpecError(f"{where}: {full}: {message}", path=self.path, key=full, line=line)

    def resolve(self, table: _Table, key: str, value: str, directory: bool = True) -> Path:
        path = Path(value).expanduser()
        path = path if path.is_absolute() else (self.path.parent / path)
        path = Path(str(path.resolve()))
        if not path.exists():
            raise table.fail(key, f"{value!r}: no such file ({path})")
        if not directory and path.is_dir():
            raise table.fail(key, f"{value!r} is a directory, expected a file")
        return path


_DATA_KEYS = {
    "base_yaw": (("drive_bags",), ("base_topic", "joints_topic")),
    "base_centre": (("rotation_bags",), ("base_topic",)),
    "base": (("rotation_bags", "drive_bags"), ("base_topic", "joints_topic")),
    "arm": (("bags",), ("joints_topic", "tool_topic")),
    "force": (("bags",), ("wrench_topic",)),
    "zero_pose": ((), ()),
}
_OPTIONAL_TOPICS = {
    "base_yaw": (),
    "base_centre": ("joints_topic",),
    "base": (),
    "arm": ("base_topic",),
    "force": ("joints_topic",),
    "zero_pose": (),
}
_STATIC_KEYS = (
    "joint_speed_max", "linear_speed_max", "angular_speed_max", "force_rate_max", "span_s",
    "settle_s", "dwell_s", "max_gap_s", "min_fill", "min_messages",
)
_USES: dict[str, dict[str, tuple[str, ...]]] = {
    "arm": {"base": ("base", "base_centre")},
    "base_centre": {"yaw": ("base_yaw",)},
    "zero_pose": {"base": ("base", "base_centre")},
}
"""Which problems a kind can use, and the kinds that can provide each role."""


def _data(file: _File, root: _Table, kind: str) -> tuple[dict, dict, Offset, dict]:
    if kind == "zero_pose":
        if root.has("data"):
            raise root.fail("data", "a zero_pose problem reads no recordings")
        return {}, {}, 0, {}
    data = root.table("data")
    bag_keys, required = _DATA_KEYS[kind]
    bags = {}
    for key in bag_keys:
        if not data.has(key):
            raise data.fail(key, "missing: the recording's bag files (relative to this file)")
        names = data.strings(key)
        if not names:
            raise data.fail(key, "expected at least one bag")
        bags[key] = tuple(file.resolve(data, key, n) for n in names)
    topics = {}
    for key in required + _OPTIONAL_TOPICS[kind]:
        value = data.string(key, None)
        if value is None and key in required:
            raise data.fail(key, "missing: the topic name")
        if value is not None:
            topics[key] = value
    if kind == "force" and data.has("time_offset"):
        raise data.fail("time_offset", "a force problem reads one sensor: no time offset")
    raw_offset = data.get("time_offset", (str, int, float), "estimate" if kind == "arm" else 0,
                          '"estimate" or a number of seconds')
    offset: Offset = "estimate"
    if isinstance(raw_offset, str):
        if raw_offset != "estimate":
            raise data.fail("time_offset", f'expected "estimate" or seconds, got {raw_offset!r}')
    else:
        offset = round(float(raw_offset) * 1e9)
    static_table = data.table("static")
    static = {}
    for key in _STATIC_KEYS:
        if static_table.has(key):
            static[key] = static_table.number(key, 0.0, positive=True)
    static_table.finish()
    stamp = data.string("stamp", "header", ("header", "receive"))
    topics["stamp"] = stamp
    data.finish()
    return bags, topics, offset, static


def _robot(file: _File, root: _Table, kind: str) -> tuple[Path | None, dict, tuple[str, ...]]:
    if kind not in ("arm",):
        if root.has("robot"):
            raise root.fail("robot", f"a {kind} problem takes no robot model")
        return None, {}, ()
    robot = root.table("robot")
    value = robot.string("urdf", None)
    if value is None:
        raise robot.fail("urdf", "missing: the robot's URDF (relative path, or bundled:NAME)")
    if value.startswith(BUNDLED_PREFIX):
        from casadi_calib.robot import bundled_urdf

        try:
            urdf = bundled_urdf(value[len(BUNDLED_PREFIX):])
        except CalibError as err:
            raise robot.fail("urdf", str(err)) from err
    else:
        urdf = file.resolve(robot, "urdf", value, directory=False)
    frames = {
        "arm_base": robot.string("arm_base", "arm_base"),
        "ee": robot.string("ee", "ee"),
        "base": robot.string("base_frame", "base_link"),
        "tool": robot.string("tool_frame", "tool"),
    }
    joints = robot.strings("joints")
    robot.finish()
    _check_model(robot, urdf, frames, joints)
    return urdf, frames, joints


def _check_model(robot: _Table, urdf: Path, frames: dict[str, str], joints: tuple) -> None:
    from casadi_calib.robot import coordinate_names, load_urdf

    try:
        model = load_urdf(urdf)
    except CalibError as err:
        raise robot.fail("urdf", str(err)) from err
    names = [model.frames[i].name for i in range(len(model.frames))]
    for key, frame in (("arm_base", frames["arm_base"]), ("ee", frames["ee"])):
        if frame not in names:
            raise robot.fail(key, f"frame {frame!r} is not in {urdf.name}")
    coordinates = coordinate_names(model)
    if joints and len(joints) != len(coordinates):
        raise robot.fail("joints", f"expected {len(coordinates)} names, one per coordinate of "
                         f"{urdf.name} ({', '.join(coordinates)}), got {len(joints)}")


def _parameters(root: _Table, kind: str) -> dict[str, ParameterSpec]:
    table = root.table("parameters")
    if kind != "arm":
        for key in table.data:
            raise table.fail(key, f"a {kind} problem has no parameter blocks to configure")
        return {}
    out = {}
    for block in ("T_ba", "T_et"):
        if not table.has(block):
            table.seen.add(block)
            continue
        t = table.table(block)
        fixed = t.strings("fixed")
        bad = [c for c in fixed if c not in SE3_COMPONENTS]
        if bad:
            raise t.fail("fixed", f"unknown component {bad[0]!r}; expected "
                         f"{', '.join(SE3_COMPONENTS)}")
        out[block] = ParameterSpec(
            t.vector("xyz", 3), t.vector("rpy", 3), fixed,  # type: ignore[arg-type]
            t.components("lower", SE3_COMPONENTS), t.components("upper", SE3_COMPONENTS),
            t.components("prior_sigma", SE3_COMPONENTS, positive=True),
        )
        for c, lo in out[block].lower.items():
            if c in out[block].upper and lo > out[block].upper[c]:
                raise t.fail("lower", f"{c}: lower {lo} is above upper {out[block].upper[c]}")
        t.finish()
    table.finish()
    return out


def _constraints(file: _File, root: _Table, kind: str) -> tuple[ConstraintSpec, ...]:
    raw = root.get("constraints", list, [], "an array of tables [[constraints]]")
    if raw and kind != "arm":
        raise root.fail("constraints", f"a {kind} problem takes no constraints")
    out = []
    for k, entry in enumerate(raw):
        if not isinstance(entry, dict):
            raise root.fail("constraints", f"entry {k}: expected a table, got {_describe(entry)}")
        t = _Table(file, "constraints", entry, k)
        target = t.string("target", None)
        if target is None:
            raise t.fail("target", f"entry {k}: missing, e.g. target = \"T_ba.z\"")
        block, _, component = target.partition(".")
        if block not in ("T_ba", "T_et") or component not in CONSTRAINT_COMPONENTS:
            raise t.fail("target", f"{target!r}: expected T_ba or T_et and a component of "
                         f"{', '.join(CONSTRAINT_COMPONENTS)}, e.g. \"T_ba.z\"")
        equals = t.get("equals", (int, float), None, "a number")
        lower = t.get("lower", (int, float), None, "a number")
        upper = t.get("upper", (int, float), None, "a number")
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


def _options(root: _Table, kind: str) -> dict[str, Any]:
    t = root.table("options")
    opts: dict[str, Any] = {}
    if kind in ("base_centre", "base"):
        opts = {"planar": t.get("planar", bool, True, "true or false"),
                "height": t.number("height", 0.0),
                "active_zero_pose": _pose(t.table("active_zero_pose"))}
    if kind in ("base_yaw", "base"):
        opts["frame"] = t.string("frame", "body", ("body", "world"))
        opts["command_direction"] = t.number("command_direction", 0.0)
    if kind == "arm":
        opts["mode"] = t.string("mode", "both", ("both", "T_et", "T_ba"))
        opts["joint_offsets"] = t.get("joint_offsets", bool, False, "true or false")
    if kind == "zero_pose":
        opts["T_vr"] = _pose(t.table("T_vr"))
        opts["active_zero_pose"] = _pose(t.table("active_zero_pose"))
    if kind == "force":
        opts["mode"] = t.string("mode", "tilt", ("tilt", "orientation"))
        if not t.has("mass_kg"):
            raise t.fail("mass_kg", "missing: the hanging mass in kg")
        opts["mass_kg"] = t.number("mass_kg", 0.0, positive=True)
        opts["gravity"] = t.number("gravity", 9.81, positive=True)
        opts["sensor_rpy"] = t.vector("sensor_rpy", 3) or (0.0, 0.0, 0.0)
        opts["bias"] = t.get("bias", bool, False, "true or false")
        opts["scale"] = t.get("scale", bool, False, "true or false")
        if opts["mode"] == "tilt" and (opts["bias"] or opts["scale"]):
            raise t.fail("bias", 'bias and scale need mode = "orientation"')
    t.finish()
    return opts


def _pose(t: _Table) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """``{ xyz = [..], quat_xyzw = [..] }`` (m, unit quaternion x, y, z, w), or None if empty."""
    if not t.data:
        return None
    xyz = t.vector("xyz", 3) or (0.0, 0.0, 0.0)
    quat = t.vector("quat_xyzw", 4) or (0.0, 0.0, 0.0, 1.0)
    t.finish()
    norm = math.sqrt(sum(v * v for v in quat))
    if abs(norm - 1.0) > 1e-3:
        raise t.fail("quat_xyzw", f"expected a unit quaternion (x, y, z, w), got norm {norm:.6g}")
    return xyz, tuple(v / norm for v in quat)


def _noise(root: _Table, kind: str) -> dict[str, Any]:
    t = root.table("noise")
    if kind == "force":
        noise: dict[str, Any] = {"sigma_force": t.number("sigma_force", 0.1, positive=True)}
    else:
        noise = {"sigma_position": t.number("sigma_position", 5e-4, positive=True),
                 "sigma_rotation": t.number("sigma_rotation", 1e-3, positive=True)}
    noise["loss"] = t.string("loss", "squared", ("squared", "huber", "cauchy"))
    noise["loss_scale"] = t.number("loss_scale", 1.345 if noise["loss"] == "huber" else 2.385,
                                   positive=True)
    t.finish()
    return noise


def _outputs(
    root: _Table, kind: str, uses: dict[str, Path]
) -> tuple[tuple[str, ...], dict[str, str]]:
    t = root.table("outputs")
    possible = OUTPUTS[kind]
    if kind == "base_centre" and "yaw" not in uses:
        possible = ("calibration.yaml",)
    files = t.strings("files", possible)
    for f in files:
        if f not in possible:
            why = " (the zero pose needs [uses] yaw)" if f in OUTPUTS[kind] else ""
            raise t.fail("files", f"{f!r}: this {kind} problem writes {', '.join(possible)}{why}")
    vicon = {"subject": t.string("vicon_subject", "base"),
             "segment": t.string("vicon_segment", "base")}
    t.finish()
    return files, vicon


def _uses(file: _File, root: _Table, kind: str) -> dict[str, Path]:
    t = root.table("uses")
    allowed = _USES.get(kind, {})
    out = {}
    for role in list(t.data):
        if role not in allowed:
            expect = f"expected {', '.join(allowed)}" if allowed else f"a {kind} problem uses none"
            raise t.fail(role, f"unknown dependency; {expect}")
        out[role] = file.resolve(t, role, t.string(role, None), directory=False)
    t.finish()
    return out


def parse_problem(path: Path, text: str) -> ProblemSpec:
    """Validate the text of one problem file (dependencies are checked by :func:`load_problem`)."""
    file = _File(path, text)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: not valid TOML: {err}", path=path) from err
    root = _Table(file, "", raw)
    kind = root.string("kind", None, KINDS)
    if kind is None:
        raise root.fail("kind", f"missing: one of {', '.join(KINDS)}")
    name = root.string("name", path.stem)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
        raise root.fail("name", f"{name!r}: use letters, digits, '_', '-', '.' (a folder name)")
    root.string("description", "")
    bags, topics, offset, static = _data(file, root, kind)
    uses = _uses(file, root, kind)
    if kind == "arm" and "base" in uses and "base_topic" not in topics:
        raise file.error("data", "base_topic", "missing: [uses] base needs the base's Vicon topic")
    urdf, frames, joints = _robot(file, root, kind)
    parameters = _parameters(root, kind)
    constraints = _constraints(file, root, kind)
    options = _options(root, kind)
    if kind == "zero_pose":
        if ("base" in uses) == (options["T_vr"] is not None):
            raise file.error("options", "T_vr", "give the model's calibrated pose [options] "
                             "T_vr = { xyz, quat_xyzw } or [uses] base, exactly one")
        if "base" in uses and options["active_zero_pose"] is not None:
            raise file.error("options", "active_zero_pose",
                             "with [uses] base, the base problem's own active zero pose applies")
    noise = _noise(root, kind)
    outputs, vicon = _outputs(root, kind, uses)
    root.finish()
    return ProblemSpec(path, name, kind, bags, topics, offset, static, uses, urdf, frames,
                       joints, options, parameters, constraints, noise, outputs, vicon)


def load_problem(path: str | Path) -> ProblemSpec:
    """Read and validate one problem file and, recursively, the problems it uses."""
    specs = load_problems([path])
    return specs[Path(str(Path(path).resolve()))]


def load_problems(paths: list[str | Path] | list[Path]) -> dict[Path, ProblemSpec]:
    """Every file and the problems they use, validated, in an order where uses come first."""
    ordered: dict[Path, ProblemSpec] = {}
    for p in paths:
        _load(Path(str(Path(p).resolve())), ordered, ())
    return ordered


def _load(path: Path, ordered: dict[Path, ProblemSpec], stack: tuple[Path, ...]) -> ProblemSpec:
    if path in stack:
        chain = " -> ".join(p.name for p in (*stack, path))
        raise SpecError(f"{stack[-1]}: uses: dependency cycle {chain}", path=stack[-1], key="uses")
    if path in ordered:
        return ordered[path]
    spec = read_problem(path)
    for role, dep in spec.uses.items():
        other = _load(dep, ordered, (*stack, path))
        kinds = _USES[spec.kind][role]
        if other.kind not in kinds or (other.kind == "base_centre" and "yaw" not in other.uses):
            text = path.read_text(encoding="utf-8")
            line = find_line(text, "uses", role)
            where = f"{path}:{line}" if line else str(path)
            need = " or ".join(kinds) + (" (with [uses] yaw)" if "base_centre" in kinds else "")
            raise SpecError(
                f"{where}: uses.{role}: {dep.name} is a {other.kind} problem, expected {need}",
                path=path, key=f"uses.{role}", line=line,
            )
    ordered[path] = spec
    return spec


def read_problem(path: Path) -> ProblemSpec:
    """Read one file from disk and :func:`parse_problem` it."""
    if path.suffix != ".toml":
        raise SpecError(f"{path}: a problem file ends in .toml", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise SpecError(f"{path}: no such problem file", path=path) from err
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(f"{path}: cannot read: {err}", path=path) from err
    return parse_problem(path, text)

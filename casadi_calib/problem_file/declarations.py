"""What a problem file holds: the validated :class:`ProblemSpec`, and the declarations a problem
kind makes of its keys (:class:`Key`, one per key: name, type, default, unit, meaning).

The parser (:mod:`casadi_calib.problem_file.spec`) reads the tables every file has and asks
the file's kind (:mod:`casadi_calib.kinds`) for the keys of each table; each key's type reads
and checks its value from the table, and the documentation's key tables are generated from the same
declarations (:mod:`casadi_calib.kinds.docs`), so a key cannot exist without its meaning.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeVar

from casadi_calib.errors import CalibError
from casadi_calib.problem_file.tables import ANY, POSITIVE, Range, Table
from casadi_calib.robot.model import bundled_urdf

if TYPE_CHECKING:
    from casadi_calib.problem_file.verify_keys import VerifySettings

DISTANCE = Range(-100.0, 100.0)
"""Positions and lengths in a problem file (m): a lab is smaller than this."""
ANGLE = Range(-7.0, 7.0)
"""Angles in a problem file (rad): a turn and a bit either way."""
TIME_OFFSET = Range(-600.0, 600.0)
"""A clock offset between mocap and joints (s): ten minutes either way."""

SE3_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
JOINT_COMPONENTS = (*SE3_COMPONENTS, "dq")
"""A joint's calibrated components: its origin's right perturbation (m, rad) and its angle
offset (rad; m for a prismatic joint)."""
"""Components of an SE(3) block's perturbation ``xi = [v; w]`` (m, rad)."""
CONSTRAINT_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
"""What a ``[[constraints]]`` target may name: translation (m) or URDF roll-pitch-yaw (rad)."""
BUNDLED_PREFIX = "bundled:"
Offset = int | Literal["estimate"]
PoseValue = tuple[tuple[float, float, float], tuple[float, float, float, float]]
"""A :class:`Pose` key's value: ``(xyz, quat_xyzw)`` (m; unit quaternion x, y, z, w)."""
TfPath = tuple[str, str, tuple[str, ...]]
"""A :class:`TfSource` key's value: ``(frame, reference, topics)``."""
ErrorSize = tuple[float | None, float | None]
"""An :class:`ErrorSizes` key's table: ``(position m, rotation rad)``, a component not given
``None``."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""The default of a key that must be given."""


class KeyType(Protocol):
    """How one key's value is read: ``read`` returns it (``default`` when absent) or raises the
    table's error; ``text`` is the type column of the documentation."""

    text: str

    def read(self, table: Table, name: str, default: Any) -> Any: ...


@dataclass(frozen=True)
class Text:
    """A string, optionally one of ``choices``."""

    choices: tuple[str, ...] = ()

    @property
    def text(self) -> str:
        return "/".join(f'`"{c}"`' for c in self.choices) if self.choices else "string"

    def read(self, table: Table, name: str, default: Any) -> Any:
        return table.string(name, default, self.choices)


@dataclass(frozen=True)
class Topic:
    """A topic name; ``types`` are the message types it may carry (``casadi-calib check``)."""

    types: tuple[str, ...]
    text: str = "topic"

    def read(self, table: Table, name: str, default: Any) -> Any:
        return table.string(name, default)


@dataclass(frozen=True)
class Number:
    """A number in its documented range ``within`` (``positive`` alone: in (0, 1e6])."""

    positive: bool = False
    within: Range | None = None

    @property
    def range(self) -> Range:
        return self.within or (POSITIVE if self.positive else ANY)

    @property
    def text(self) -> str:
        return f"number in {self.range.text}"

    def read(self, table: Table, name: str, default: Any) -> Any:
        if not table.has(name):
            table.get(name, (int, float), None, "a number")
            return default
        return table.number(name, 0.0, positive=self.positive, within=self.range)


@dataclass(frozen=True)
class Flag:
    text: str = "bool"

    def read(self, table: Table, name: str, default: Any) -> Any:
        return table.get(name, bool, default, "true or false")


@dataclass(frozen=True)
class Strings:
    text: str = "list of strings"

    def read(self, table: Table, name: str, default: Any) -> Any:
        return table.strings(name, default)


@dataclass(frozen=True)
class Vector:
    size: int
    within: Range = ANY

    @property
    def text(self) -> str:
        return f"{self.size} numbers in {self.within.text}"

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.vector(name, self.size, self.within)
        return default if value is None else value


@dataclass(frozen=True)
class Pose:
    """``{ xyz = [..], quat_xyzw = [..] }`` (m, unit quaternion x, y, z, w), read as
    ``(xyz, quat_xyzw)`` with the quaternion normalised, or ``None`` when absent or empty."""

    text: str = "table `{ xyz = [3], quat_xyzw = [4] }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        t = table.table(name)
        if not t.has("xyz") and not t.has("quat_xyzw"):
            t.finish()
            return default
        xyz = t.vector("xyz", 3, DISTANCE) or (0.0, 0.0, 0.0)
        quat = t.vector("quat_xyzw", 4, Range(-2.0, 2.0)) or (0.0, 0.0, 0.0, 1.0)
        t.finish()
        norm = math.sqrt(sum(v * v for v in quat))
        if abs(norm - 1.0) > 1e-3:
            raise t.fail(
                "quat_xyzw", f"expected a unit quaternion (x, y, z, w), got norm {norm:.6g}"
            )
        return xyz, tuple(v / norm for v in quat)


@dataclass(frozen=True)
class PayloadMass:
    """``{ mass_kg = .., com_m = [x, y, z] }``: a point mass (kg, > 0, at most 1000) and its
    centre (m, default the frame's origin), read as ``(mass_kg, com_m)``, or ``None`` when
    absent."""

    text: str = "table `{ mass_kg, com_m = [3] }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        if not table.has(name):
            return default
        t = table.table(name)
        if not t.has("mass_kg"):
            raise t.missing("mass_kg", "the payload's mass (kg)")
        mass = t.number("mass_kg", 0.0, positive=True, within=Range(0.0, 1000.0, open_low=True))
        com = t.vector("com_m", 3, DISTANCE) or (0.0, 0.0, 0.0)
        t.finish()
        return mass, com


@dataclass(frozen=True)
class NumberTable:
    """``{ name = number, ... }``: numbers by name (e.g. joint values), each in ``within``."""

    within: Range = ANY
    text: str = "table `{ name = number }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.get(name, dict, None, "a table of name = number")
        if value is None:
            return default
        out = {}
        for key, v in value.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise table.fail(f"{name}.{key}", f"expected a number, got {v!r}")
            table.check_range(f"{name}.{key}", float(v), self.within)
            out[str(key)] = float(v)
        return out


@dataclass(frozen=True)
class ErrorSizes:
    """``{ position_mm = .., rotation_deg = .. }``, read as ``(m, rad)`` (a component not
    given: ``None``), or one of ``words`` (e.g. ``"estimate"``, ``"none"``) read as itself."""

    words: tuple[str, ...] = ()

    @property
    def text(self) -> str:
        words = "/".join(f'`"{w}"`' for w in self.words)
        return (f"{words} or " if words else "") + "table `{ position_mm, rotation_deg }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        what = " or ".join([*(f'"{w}"' for w in self.words), "{ position_mm, rotation_deg }"])
        raw = table.get(name, (str, dict) if self.words else dict, None, what)
        if raw is None:
            return default
        if isinstance(raw, str):
            if raw not in self.words:
                raise table.fail(name, f"expected {what}, got {raw!r}")
            return raw
        sizes = table.components(name, ("position_mm", "rotation_deg"),
                                 within=Range(0.0, 1000.0))
        if not sizes:
            raise table.fail(name, "expected position_mm and/or rotation_deg")
        if sizes.get("rotation_deg", 0.0) > 180.0:
            raise table.fail(f"{name}.rotation_deg", "expected a number in [0, 180], got "
                             f"{sizes['rotation_deg']:g}")
        position = sizes.get("position_mm")
        rotation = sizes.get("rotation_deg")
        return (None if position is None else position / 1e3,
                None if rotation is None else math.radians(rotation))


@dataclass(frozen=True)
class TfSource:
    """``{ frame = "...", reference = "...", topics = [...] }``: the pose of ``frame`` in
    ``reference`` composed along the TF tree of ``topics`` (default ``/tf`` and ``/tf_static``);
    read as ``(frame, reference, topics)``, leading slashes dropped, or ``None`` when absent."""

    text: str = "table `{ frame, reference, topics }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        if not table.has(name):
            table.seen.add(name)
            return default
        t = table.table(name)
        t.expect(("frame", "reference", "topics"))
        frame, reference = t.string("frame", None), t.string("reference", None)
        for key, value in (("frame", frame), ("reference", reference)):
            if value is None:
                raise t.missing(key, "a TF frame name")
            if not value.strip("/"):
                raise t.fail(key, "missing: a TF frame name")
        topics = t.strings("topics", ("/tf", "/tf_static"))
        if not topics:
            raise t.fail("topics", "expected at least one TF topic")
        t.finish()
        return str(frame).lstrip("/"), str(reference).lstrip("/"), tuple(topics)


@dataclass(frozen=True)
class Bags:
    """The bag files of one recording, relative to the problem file."""

    text: str = "list of paths"

    def read(self, table: Table, name: str, default: Any) -> Any:
        if not table.has(name):
            if default is None:  # an optional recording (e.g. a separate validation one)
                return ()
            raise table.missing(name, "the recording's bag files (relative to this file)")
        names = table.strings(name)
        if not names:
            raise table.fail(name, "expected at least one bag")
        return tuple(table.resolve(name, n) for n in names)


@dataclass(frozen=True)
class TimeOffset:
    """``"estimate"`` or a number of seconds, read as integer nanoseconds."""

    text: str = f'`"estimate"` or s in {TIME_OFFSET.text}'

    def read(self, table: Table, name: str, default: Any) -> Any:
        raw = table.get(name, (str, int, float), default, '"estimate" or a number of seconds')
        if isinstance(raw, str):
            if raw != "estimate":
                raise table.fail(name, f'expected "estimate" or seconds, got {raw!r}')
            return raw
        table.check_range(name, float(raw), TIME_OFFSET)
        return round(float(raw) * 1e9)


@dataclass(frozen=True)
class ModelPath:
    """A URDF: a path relative to the problem file, or ``bundled:NAME``."""

    text: str = 'path or `"bundled:NAME"`'

    def read(self, table: Table, name: str, default: Any) -> Any:
        value = table.string(name, None)
        if value is None:
            return default
        if value.startswith(BUNDLED_PREFIX):
            try:
                return bundled_urdf(value[len(BUNDLED_PREFIX):])
            except CalibError as err:
                raise table.fail(name, str(err)) from err
        return table.resolve(name, value, directory=False)


@dataclass(frozen=True)
class Names:
    """A table renaming some of ``allowed`` (the transforms a kind writes) to the keys a lab's
    robot description reads, e.g. ``{ T_ba = "base_to_arm_transform" }``: plain YAML keys."""

    allowed: tuple[str, ...]

    @property
    def text(self) -> str:
        return "table `{ " + ", ".join(f'{a} = "..."' for a in self.allowed) + " }`"

    def read(self, table: Table, name: str, default: Any) -> Any:
        t = table.table(name)
        out = {}
        for key in self.allowed:
            value = t.string(key, None)
            if value is None:
                continue
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_./-]*", value):
                raise t.fail(key, f"{value!r}: a YAML key of letters, digits, '_', '-', '.', '/'")
            out[key] = value
        t.finish()
        if len(set(out.values())) != len(out):
            raise table.fail(name, f"two transforms would get the same name: {out}")
        return out


@dataclass(frozen=True)
class Key:
    """One key of one table: read by ``type``; ``default`` when absent (:data:`REQUIRED`: it
    must be given, else ``missing`` says what it is); ``doc_default`` is the default as the
    documentation shows it when the value alone does not say it."""

    name: str
    type: Any
    default: Any = None
    meaning: str = ""
    unit: str = ""
    missing: str = ""
    doc_default: str | None = None

    def read(self, table: Table) -> Any:
        if self.default is REQUIRED:
            if not table.has(self.name):
                table.get(self.name, object, None, "")
                raise table.missing(self.name, self.missing or self.meaning)
            return self.type.read(table, self.name, None)
        return self.type.read(table, self.name, self.default)


@dataclass(frozen=True)
class Use:
    """A role in ``[uses]``: the problem kinds that can fill it (``provides`` of theirs must
    name the role) and what it is for."""

    role: str
    kinds: tuple[str, ...]
    meaning: str
    note: str = ""
    """Said after the kinds in errors, e.g. ``" (with [uses] yaw)"``."""


@dataclass(frozen=True)
class ParameterSpec:
    """``[parameters.<block>]``: nominal value (xyz m, rpy rad; ``None`` to take the URDF's),
    fixed components, bounds and prior sigmas on the perturbation ``xi``."""

    xyz: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None
    fixed: tuple[str, ...] = ()
    lower: dict[str, float] = field(default_factory=dict)
    upper: dict[str, float] = field(default_factory=dict)
    prior_sigma: dict[str, float] = field(default_factory=dict)
    prior_intended: bool = False
    """The prior is meant to fix directions the data cannot (no warning for them)."""


@dataclass(frozen=True)
class ConstraintSpec:
    """One ``[[constraints]]`` entry: ``lower <= target <= upper`` (``equals`` sets both)."""

    target: str
    lower: float
    upper: float


DataT = TypeVar("DataT", covariant=True)
RobotT = TypeVar("RobotT", covariant=True)
OptionsT = TypeVar("OptionsT", covariant=True)
NoiseT = TypeVar("NoiseT", covariant=True)
OutputsT = TypeVar("OutputsT", covariant=True)
PlanT = TypeVar("PlanT", covariant=True)


@dataclass(frozen=True)
class Empty:
    """The settings of a table the kind does not take (no keys)."""


@dataclass(frozen=True)
class Noise:
    """``[noise]`` of every kind (:data:`casadi_calib.problem_file.spec.LOSS_KEYS`); a kind's
    own noise settings extend it with its keys."""

    loss: Literal["squared", "huber", "cauchy"]
    """The robust loss of the whitened residuals."""
    loss_scale: float
    """Where the robust loss bends (whitened units, sigma); the parser fills the loss's own
    when not given (1.345 huber, 2.385 cauchy)."""
    gate: Literal["two-sided", "upper", "off"]
    """The fit-quality gate: chi2's two-sided 99.9 % range, only its upper end, or none."""


@dataclass(frozen=True)
class ProblemSpec(Generic[DataT, RobotT, OptionsT, NoiseT, OutputsT, PlanT]):
    """A validated problem file. Paths are absolute; ``uses`` maps roles (``"base"``,
    ``"yaw"``) to the problem files solved first. The kind's declared keys are read into
    ``topics`` (``[data]`` topics and ``stamp``) and into the kind's typed settings, one frozen
    record per table (:attr:`Kind.settings <casadi_calib.kinds.kind.Kind.settings>`: a field
    per declared key, every field filled, defaults from the declarations): ``data`` (``[data]``
    besides bags, topics and ``time_offset``), ``robot`` (``[robot]`` besides ``urdf``),
    ``options``, ``noise`` (with the loss keys, :class:`Noise`), ``output_options``
    (``[outputs]`` besides ``files``), ``plan`` (``None`` without the table) and ``verify``.
    The type parameters are those records' types, per kind."""

    path: Path
    name: str
    kind: str
    bags: dict[str, tuple[Path, ...]]
    topics: dict[str, str]
    time_offset: Offset
    static: dict[str, float]
    uses: dict[str, Path]
    urdf: Path | None
    robot: RobotT
    options: OptionsT
    parameters: dict[str, ParameterSpec]
    constraints: tuple[ConstraintSpec, ...]
    noise: NoiseT
    outputs: tuple[str, ...]
    output_options: OutputsT
    given: frozenset[str]
    """The keys the file itself sets, as ``table.key`` (the others took their defaults)."""
    plan: PlanT
    """``[plan]`` (``casadi-calib plan``): ``None`` unless the file has the table and its kind
    plans."""
    joints: dict[str, ParameterSpec]
    """``[parameters.joints.<joint>]``: per URDF joint, the components of
    :data:`JOINT_COMPONENTS` held fixed and their prior sigmas (kinds with joint parameters)."""
    data: DataT
    """``[data]``'s other declared keys (``sampling``, ``stamps``, TF sources), defaults filled."""
    verify: VerifySettings
    """``[verify]`` (:mod:`casadi_calib.problem_file.verify_keys`): ``casadi-calib verify``'s
    tolerance."""

    def input_files(self) -> list[Path]:
        """The problem file, its recordings' files and the URDF: what ``result.json`` hashes."""
        files = [self.path]
        for paths in self.bags.values():
            for p in paths:
                files.extend(sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p])
        if self.urdf is not None:
            files.append(self.urdf)
        return files


AnySpec = ProblemSpec[Any, Any, Any, Any, Any, Any]
"""A problem file of any kind (what bare ``ProblemSpec`` means, written out for mypy's
``disallow_any_generics``): its tables' records are its kind's, whose functions take their
own ``ProblemSpec[...]`` (e.g. ``kinds/arm_settings.py``'s ``ArmSpec``)."""


ErrorAt = Callable[[str, str, str], Exception]
"""``error(table, key, message)``: the parser's error naming the file, the key and its line."""

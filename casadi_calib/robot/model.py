"""Robot models: loading URDFs into Pinocchio, and the joint coordinates ``q`` used everywhere.

The coordinate vector ``q``
---------------------------
casadi_calib uses one coordinate per degree of freedom, in the model's joint order (joint 1, 2,
... of the ``pinocchio.Model``; ``model.nv`` entries), as ROS ``sensor_msgs/JointState`` reports
them:

- revolute and continuous joints: the angle θ [rad];
- prismatic joints: the displacement d [m] along the joint axis;
- a planar joint: (x, y, yaw) [m, m, rad] of the child frame in the joint's x-y plane;
- a composite joint (e.g. a mobile base ``PX + PY + RZ``): its components' coordinates in order.

Pinocchio stores some of these differently: a continuous joint as (cos θ, sin θ) (nq = 2, nv = 1)
and a planar joint as (x, y, cos yaw, sin yaw). :func:`to_pinocchio_q` converts, so that
``pinocchio.framesForwardKinematics(model, data, to_pinocchio_q(model, q))`` can be compared with
:mod:`.kinematics`. :func:`coordinate_names` names the entries: a 1-DoF joint by its
joint name, a multi-DoF joint as ``<joint>/x``, ``<joint>/y``, ``<joint>/yaw`` (or ``<joint>/<k>``
for components without an obvious label); :func:`joint_positions_to_q` uses those names to read a
JointState.

Supported joint types (Pinocchio short names): ``RX RY RZ RevoluteUnaligned``, the continuous
``RUBX RUBY RUBZ RevoluteUnboundedUnaligned``, ``PX PY PZ PrismaticUnaligned``, ``Planar`` and
``Composite`` of these. URDF fixed joints are not joints in Pinocchio but frames, and are handled
by the kinematics through the frame tree.
"""

from __future__ import annotations

import contextlib
import difflib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pinocchio as pin

from casadi_calib.errors import InputError, ModelError

BUNDLED_MODELS = ("ur10", "arm7_prismatic", "mobile_ur10")

JointKind = Literal["revolute", "prismatic", "planar", "composite"]

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
_LABELS = {"PX": "x", "PY": "y", "PZ": "z", "RX": "roll", "RY": "pitch", "RZ": "yaw"}


@dataclass(frozen=True)
class JointSpec:
    """One joint as the kinematics sees it.

    ``axis`` is the unit axis in the joint frame (revolute, prismatic; zero otherwise).
    ``idx_v``/``nv`` locate the joint's coordinates in casadi_calib's ``q``, ``idx_q``/``nq`` in
    Pinocchio's. For a composite, ``components`` are its sub-joints (their indices relative to the
    composite) and ``component_placements`` the 4x4 pose of each in the previous one's frame.
    """

    name: str
    shortname: str
    kind: JointKind
    idx_v: int
    nv: int
    idx_q: int
    nq: int
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unbounded: bool = False
    components: tuple[JointSpec, ...] = ()
    component_placements: tuple[np.ndarray, ...] = ()
    labels: tuple[str, ...] = ()


def _spec(joint: Any, name: str, idx_v: int, idx_q: int) -> JointSpec:
    short = joint.shortname().removeprefix("JointModel")
    if short in ("RX", "RY", "RZ", "RUBX", "RUBY", "RUBZ"):
        unbounded = short.startswith("RUB")
        return JointSpec(name, short, "revolute", idx_v, 1, idx_q, 2 if unbounded else 1,
                         axis=_AXES[short[-1]], unbounded=unbounded)
    if short in ("PX", "PY", "PZ"):
        return JointSpec(name, short, "prismatic", idx_v, 1, idx_q, 1, axis=_AXES[short[-1]])
    if short in ("RevoluteUnaligned", "RevoluteUnboundedUnaligned", "PrismaticUnaligned"):
        # The motion subspace S = [v; w] of these joints is constant and set when their data is
        # created, so it carries the axis even where the Python binding hides the `axis` member.
        S = np.asarray(joint.createData().S, dtype=float).reshape(6)
        prismatic = short == "PrismaticUnaligned"
        unbounded = short == "RevoluteUnboundedUnaligned"
        x, y, z = (float(v) for v in (S[:3] if prismatic else S[3:]))
        return JointSpec(name, short, "prismatic" if prismatic else "revolute", idx_v, 1, idx_q,
                         2 if unbounded else 1, axis=(x, y, z), unbounded=unbounded)
    if short == "Planar":
        return JointSpec(name, short, "planar", idx_v, 3, idx_q, 4, labels=("x", "y", "yaw"))
    if short == "Composite":
        composite = joint.extract()
        parts: list[JointSpec] = []
        dv = dq = 0
        for k, sub in enumerate(composite.joints):
            part = _spec(sub, f"{name}/{k}", dv, dq)
            parts.append(part)
            dv += part.nv
            dq += part.nq
        labels = [lab for p in parts for lab in (p.labels or (_LABELS.get(p.shortname, ""),))]
        if "" in labels or len(set(labels)) != len(labels):
            labels = [str(k) for k in range(dv)]
        return JointSpec(name, short, "composite", idx_v, dv, idx_q, dq, components=tuple(parts),
                         component_placements=tuple(np.array(M.homogeneous)
                                                    for M in composite.jointPlacements),
                         labels=tuple(labels))
    raise ModelError(
        f"joint {name!r} has type {joint.shortname()}, which casadi_calib does not support "
        "(supported: revolute, continuous, prismatic, planar, fixed and composites of these)"
    )


def describe_joints(model: Any) -> list[JointSpec]:
    """The joints 1 .. njoints-1 of ``model`` (index 0, the universe, is left out), in order.

    Raises :class:`ModelError` naming the first joint of an unsupported type.
    """
    return [_spec(model.joints[i], model.names[i], model.joints[i].idx_v, model.joints[i].idx_q)
            for i in range(1, model.njoints)]


def coordinate_names(model: Any) -> list[str]:
    """Names of the entries of ``q`` (see the module docstring), ``model.nv`` of them."""
    names = []
    for spec in describe_joints(model):
        if spec.nv == 1:
            names.append(spec.name)
        else:
            names.extend(f"{spec.name}/{label}" for label in spec.labels)
    return names


def check_q(model: Any, q: Any) -> np.ndarray:
    """``q`` as a float vector of length ``model.nv``; :class:`InputError` saying what is wrong."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f"q must be a vector of numbers: {err}") from err
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1 or arr.size != model.nv:
        raise InputError(
            f"q has shape {arr.shape}; model {model.name!r} expects {model.nv} coordinates "
            f"({', '.join(coordinate_names(model))})"
        )
    if not np.all(np.isfinite(arr)):
        raise InputError(f"q has non-finite entries: {arr}")
    return arr


def pinocchio_coordinates(specs: Sequence[JointSpec], q: Any, cos: Callable[[Any], Any] = np.cos,
                          sin: Callable[[Any], Any] = np.sin) -> list[Any]:
    """Pinocchio's configuration entries for ``q``, as a list; ``cos``/``sin`` may be CasADi's.

    ``q`` is indexed relative to the first spec's ``idx_v`` (the joints, or one composite's parts).
    """
    out: list[Any] = []
    for spec in specs:
        x = q[spec.idx_v:spec.idx_v + spec.nv]
        if spec.kind == "composite":
            out.extend(pinocchio_coordinates(spec.components, x, cos, sin))
        elif spec.kind == "planar":
            out.extend((x[0], x[1], cos(x[2]), sin(x[2])))
        elif spec.unbounded:
            out.extend((cos(x[0]), sin(x[0])))
        else:
            out.append(x[0])
    return out


def to_pinocchio_q(model: Any, q: Any) -> np.ndarray:
    """Pinocchio's configuration vector (length ``model.nq``) for casadi_calib's ``q``."""
    return np.array(pinocchio_coordinates(describe_joints(model), check_q(model, q)), dtype=float)


def joint_positions_to_q(model: Any, names: Sequence[str],
                         positions: Sequence[float] | np.ndarray) -> np.ndarray:
    """``q`` in model order from a JointState's ``name`` and ``position`` lists.

    Names the model does not have are ignored (a JointState often carries grippers and wheels);
    a coordinate of the model missing from ``names`` raises :class:`InputError` listing all the
    missing ones. Multi-DoF joints are read from their :func:`coordinate_names` (``base/x``, ...).
    """
    if len(names) != len(positions):
        raise InputError(f"JointState has {len(names)} names but {len(positions)} positions")
    wanted = coordinate_names(model)
    index = {name: k for k, name in enumerate(wanted)}
    q = np.full(len(wanted), np.nan)
    for name, value in zip(names, positions, strict=True):
        k = index.get(name)
        if k is None:
            continue
        if not np.isnan(q[k]):
            raise InputError(f"JointState names {name!r} twice")
        q[k] = float(value)
    missing = [wanted[k] for k in np.flatnonzero(np.isnan(q))]
    if missing:
        raise InputError(f"JointState lacks joints of model {model.name!r}: {', '.join(missing)}")
    return check_q(model, q)


def random_q(model: Any, rng: np.random.Generator, angle: float = np.pi,
             distance: float = 1.0) -> np.ndarray:
    """A random ``q``: angles uniform in [-angle, angle], displacements in [-distance, distance]."""

    def scales(specs: Sequence[JointSpec]) -> list[float]:
        out: list[float] = []
        for spec in specs:
            if spec.kind == "composite":
                out.extend(scales(spec.components))
            elif spec.kind == "planar":
                out.extend((distance, distance, angle))
            else:
                out.append(angle if spec.kind == "revolute" else distance)
        return out

    scale = np.array(scales(describe_joints(model)))
    return rng.uniform(-1.0, 1.0, scale.size) * scale


@dataclass(frozen=True)
class PositionLimit:
    """A coordinate's position limits from the URDF's ``<limit lower upper>``: ``lower``,
    ``upper`` in rad (revolute) or m (prismatic, ``kind``)."""

    lower: float
    upper: float
    kind: JointKind

    @property
    def range(self) -> float:
        """``upper - lower`` (rad or m)."""
        return self.upper - self.lower


def position_limits(model: Any) -> dict[str, PositionLimit]:
    """The coordinates (:func:`coordinate_names`) whose URDF joint limits bound them: the
    revolute and prismatic joints with ``lower < upper``, both finite, as Pinocchio read them
    (``model.lowerPositionLimit``, ``upperPositionLimit`` at the joint's ``idx_q``).

    Left out, as having no limits: continuous joints (Pinocchio stores ``(cos, sin)`` and
    bounds those by +-1.01, not the angle), planar and composite joints (a mobile base's root
    joint: Pinocchio gives +-1.797e308, the largest double, for its coordinates), a limit
    that is infinite or the largest double, and ``lower = upper`` (``<limit>`` without
    ``lower``/``upper``: urdfdom's default 0, 0, the placeholder a URDF writes for "no
    limits" on a joint whose type requires the tag)."""
    big = np.finfo(np.float64).max
    out: dict[str, PositionLimit] = {}
    for spec in describe_joints(model):
        if spec.kind not in ("revolute", "prismatic") or spec.unbounded:
            continue
        lower = float(model.lowerPositionLimit[spec.idx_q])
        upper = float(model.upperPositionLimit[spec.idx_q])
        if all(np.isfinite(v) and abs(v) < big for v in (lower, upper)) and lower < upper:
            out[spec.name] = PositionLimit(lower, upper, spec.kind)
    return out


def frame_names(model: Any) -> list[str]:
    """The model's frame names (links, joints, Pinocchio's ``universe``), in its order, each
    once."""
    return list(dict.fromkeys(model.frames[i].name for i in range(len(model.frames))))


def frames_like(model: Any, name: str, most: int = 12) -> str:
    """The URDF's frames for an error about a frame ``name`` the model lacks, at most ``most``
    and how many more: those spelled like it first (:func:`difflib.get_close_matches`, ratio
    at least 0.6, the closest first), then the links and then the joints in the model's order
    (Pinocchio's own ``universe`` left out), e.g. ``"tool, base_link, ... (7 more)"``."""
    frames = [model.frames[i] for i in range(len(model.frames))]
    names = [n for n in frame_names(model) if n != "universe"]
    links = [f.name for f in frames if f.type == pin.FrameType.BODY and f.name in names]
    close = difflib.get_close_matches(name, names, n=most, cutoff=0.6)
    ranked = list(dict.fromkeys([*close, *links, *names]))
    rest = len(ranked) - most
    return ", ".join(ranked[:most]) + (f" ({rest} more)" if rest > 0 else "")


def bundled_urdf(name: str) -> Path:
    """Path of a URDF shipped with casadi_calib: one of :data:`BUNDLED_MODELS`."""
    if name not in BUNDLED_MODELS:
        raise ModelError(f"no bundled model {name!r}; bundled: {', '.join(BUNDLED_MODELS)}")
    return Path(str(resources.files("casadi_calib") / "data" / f"{name}.urdf"))


def _root_joint(root_joint: str | Any) -> Any:
    if root_joint == "planar":
        return pin.JointModelPlanar()
    if root_joint == "xy_yaw":
        composite = pin.JointModelComposite(pin.JointModelPX())
        composite.addJoint(pin.JointModelPY())
        composite.addJoint(pin.JointModelRZ())
        return composite
    if isinstance(root_joint, str):
        raise InputError(f"root_joint {root_joint!r}: use 'planar', 'xy_yaw' or a JointModel")
    return root_joint


@contextlib.contextmanager
def _stderr_lines() -> Iterator[list[str]]:
    """Collect what C++ code writes to file descriptor 2 meanwhile.

    urdfdom reports why it rejects a URDF only on stderr (Pinocchio's exception just says "not a
    valid URDF"), so the reason is taken from there and put into our error message.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to redirect: parse without collecting the reason
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


def _check_xml(xml: str, source: str) -> None:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ModelError(f"{source}: not a URDF: invalid XML: {err}") from err
    if root.tag != "robot":
        raise ModelError(f"{source}: not a URDF: the root element is <{root.tag}>, not <robot>")
    _check_tree(root, source)
    for joint in root.findall("joint"):
        if joint.get("type") in ("revolute", "continuous", "prismatic"):
            _check_axis(joint, source)
    for joint in root.iter("joint"):
        if joint.get("type") != "planar":
            continue
        axis_el = joint.find("axis")
        text = axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0"
        try:
            axis = np.array([float(v) for v in text.split()])
            ok = axis.shape == (3,) and np.allclose(axis / np.linalg.norm(axis), [0, 0, 1])
        except (ValueError, ZeroDivisionError):
            ok = False
        if not ok:
            # Pinocchio ignores a planar joint's axis and always moves in the x-y plane of the
            # joint frame, which would silently give the wrong kinematics for any other normal.
            raise ModelError(
                f"{source}: planar joint {joint.get('name')!r} has axis {text!r}; only the plane "
                "normal '0 0 1' is supported (Pinocchio ignores the axis): rotate the joint origin"
            )


def _check_tree(root: ET.Element, source: str) -> None:
    """The joints make a tree of links (Pinocchio crashes, SIGSEGV, on a loop): each joint
    has a parent and a child link, different ones; no link is the child of two joints; and
    following parents from any link never comes back to it."""
    parent_of: dict[str, tuple[str, str]] = {}  # child link -> (parent link, joint)
    for joint in root.findall("joint"):
        name = joint.get("name", "?")
        parent_el, child_el = joint.find("parent"), joint.find("child")
        parent = None if parent_el is None else parent_el.get("link")
        child = None if child_el is None else child_el.get("link")
        if parent is None or child is None:
            raise ModelError(f"{source}: joint {name!r} has no <parent link=...> or "
                             "<child link=...>")
        if parent == child:
            raise ModelError(f"{source}: joint {name!r}: its parent and its child are the "
                             f"same link {parent!r}; a URDF's joints make a tree")
        if child in parent_of:
            raise ModelError(
                f"{source}: link {child!r} is the child of two joints, "
                f"{parent_of[child][1]!r} and {name!r}: a URDF's joints make a tree (a "
                "kinematic loop cannot be described; remove the joint that closes it)")
        parent_of[child] = (parent, name)
    for start in parent_of:
        chain, link = [start], start
        while link in parent_of:
            link = parent_of[link][0]
            if link in chain:
                joints = [parent_of[c][1] for c in chain[chain.index(link):]]
                raise ModelError(f"{source}: joints {', '.join(map(repr, joints))} form a "
                                 f"loop through link {link!r}: a URDF's joints make a tree")
            chain.append(link)


def _check_axis(joint: ET.Element, source: str) -> None:
    """A moving joint's ``<axis xyz>`` is three numbers, not all zero (URDF's default 1 0 0
    when absent)."""
    axis_el = joint.find("axis")
    text = "1 0 0" if axis_el is None else axis_el.get("xyz", "1 0 0")
    try:
        axis = np.array([float(v) for v in text.split()])
        ok = axis.shape == (3,) and bool(np.all(np.isfinite(axis))) and np.linalg.norm(axis) > 0
    except ValueError:
        ok = False
    if not ok:
        raise ModelError(f"{source}: joint {joint.get('name')!r} has axis xyz={text!r}: "
                         "expected three numbers, not all zero (its direction, e.g. '0 0 1')")


def load_urdf_string(xml: str, root_joint: str | Any | None = None,
                     root_joint_name: str = "base_joint", source: str = "<URDF string>") -> Any:
    """A ``pinocchio.Model`` from URDF text.

    ``root_joint`` puts a joint between the world and the URDF's root link: ``"planar"``
    (Pinocchio's planar joint), ``"xy_yaw"`` (the composite PX + PY + RZ) or any
    ``pinocchio.JointModel``; it is named ``root_joint_name``. ``source`` names the text in errors.
    """
    _check_xml(xml, source)
    root = None if root_joint is None else _root_joint(root_joint)
    failure: Exception | None = None
    with _stderr_lines() as lines:
        try:
            if root is None:
                model = pin.buildModelFromXML(xml)
            else:
                model = pin.buildModelFromXML(xml, root, root_joint_name)
        except (ValueError, RuntimeError) as err:  # raised below, once the reason is collected
            failure = err
    if failure is not None:
        reasons = [ln.strip().removeprefix("Error:").strip() for ln in lines
                   if ln.strip() and not ln.strip().startswith("at line")]
        reason = "; ".join(reasons) or str(failure)
        raise ModelError(f"{source}: Pinocchio cannot read this URDF: {reason}") from failure
    if lines:  # warnings of a successful parse stay visible
        print("\n".join(lines), file=sys.stderr)
    return model


def load_urdf(path: str | os.PathLike[str], root_joint: str | Any | None = None,
              root_joint_name: str = "base_joint") -> Any:
    """A ``pinocchio.Model`` from a URDF file (see :func:`load_urdf_string` for ``root_joint``)."""
    path = Path(path)
    try:
        xml = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise ModelError(f"{path}: no such URDF file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(f"{path}: cannot read the URDF: {err}") from err
    return load_urdf_string(xml, root_joint, root_joint_name, source=str(path))

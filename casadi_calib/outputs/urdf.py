"""The arm's calibration written into its URDF: ``robot_calibrated.urdf`` and ``urdf_origins.xml``.

``T_ba`` (pose of {a} in {b}) goes into the joint whose child link is {a}: with ``P`` that joint's
parent link and ``T_Pb`` the pose of {b} in ``P`` through fixed joints, its origin becomes
``T_Pa = T_Pb T_ba``; likewise ``T_et`` into the joint whose child is {t} (``T_Pt = T_Pe T_et``).
When the URDF has no link {t}, a link and a fixed joint ``<e>_to_<t>`` are added under {e}.
When {a} is the URDF's root (``panda_link0``, an arm-only URDF's ``base_link``), no joint places
it: a new root link {b} is added, named ``[robot] base_frame`` or, when that is {a}'s own name
(the tracked frame named as the arm's base), :data:`DEFAULT_ROOT`, with a fixed joint
``<root>_to_<a>`` whose origin is ``T_ba``; the calibrated URDF's FK from the new root is then
``T_ba T_ae(q) T_et``.
Calibrated joint placements ``P_j`` (a kinematic calibration's joint origins, T_parent,child:
the pose of the joint frame at zero motion in its parent link) replace the ``<origin>`` of the
moving joints they belong to. Joint offsets ``dq`` are folded into the same origins, composed
after the placement: a revolute joint's origin becomes ``P_j Rot(axis, dq)`` and a prismatic
one's ``P_j Trans(axis dq)`` (``P_j`` the URDF's own origin when only the offset was
calibrated), so that the calibrated URDF at ``q`` is the calibrated model at ``q + dq``: no
``<calibration>`` element, which URDF parsers read but do not apply to the kinematics. The
joints with a calibrated placement are also written, whole and with the same origin, into
``urdf_origins.xml``. The rest of the file is kept as it was
(comments included); origins are written with the shortest text that reads back as the same
float, roll-pitch-yaw nearest to the joint's original ones.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import atomic_write, number, rpy_near

MOVING = ("revolute", "continuous", "prismatic", "floating", "planar")
DEFAULT_ROOT = "calibration_base"
"""The new root link's name when {a} is the URDF's root and ``base_frame`` is {a}'s own name."""


@dataclass(frozen=True)
class Placement:
    """A calibrated transform ``T`` of ``child`` in ``parent_frame`` written as the origin
    ``origin`` of joint ``joint`` (parent link ``parent_link``); ``added``: the joint is new.
    For a moving joint's calibrated placement (block ``P_<joint>``) ``T`` is the placement and
    ``origin`` the placement with the joint's offset folded in."""

    block: str
    parent_frame: str
    child: str
    joint: str
    parent_link: str
    origin: np.ndarray
    rpy: np.ndarray
    T: np.ndarray
    added: bool
    element: ET.Element | None = None
    """For a moving joint's calibrated placement: the joint as written (type, axis, limits)."""


def _origin_of(joint: ET.Element) -> np.ndarray:
    o = joint.find("origin")
    xyz = np.zeros(3) if o is None else np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if o is None else np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
    return np.asarray(lie.transform(lie.rpy_to_rotation(rpy), xyz))


def _set_origin(joint: ET.Element, T: np.ndarray) -> np.ndarray:
    o = joint.find("origin")
    if o is None:
        o = ET.SubElement(joint, "origin")
    nominal = [float(v) for v in o.get("rpy", "0 0 0").split()]
    rpy = rpy_near(T[:3, :3], nominal)
    o.set("xyz", " ".join(number(v) for v in T[:3, 3]))
    o.set("rpy", " ".join(number(v) for v in rpy))
    return rpy


class _Tree:
    def __init__(self, robot: ET.Element, source: str) -> None:
        self.robot = robot
        self.source = source
        self.links = {link.get("name", "") for link in robot.findall("link")}
        self.joints = {j.get("name", ""): j for j in robot.findall("joint")}
        self.by_child: dict[str, ET.Element] = {}
        for j in robot.findall("joint"):
            child = j.find("child")
            if child is not None:
                self.by_child[child.get("link", "")] = j

    def parent(self, joint: ET.Element) -> str:
        p = joint.find("parent")
        return "" if p is None else p.get("link", "")

    def fixed_pose(self, link: str) -> tuple[list[str], np.ndarray]:
        """The chain of links from the root to ``link`` and ``T_root_link`` at zero motion."""
        chain, T = [link], np.eye(4)
        while link in self.by_child:
            j = self.by_child[link]
            T = _origin_of(j) @ T
            link = self.parent(j)
            chain.append(link)
        return chain[::-1], T

    def relative_fixed(self, parent: str, frame: str, block: str) -> np.ndarray:
        """``T_parent_frame`` through fixed joints only (else the calibration would be wrong away
        from zero motion)."""
        if parent == frame:
            return np.eye(4)
        chain_p, T_rp = self.fixed_pose(parent)
        chain_f, T_rf = self.fixed_pose(frame)
        common = 0
        while common < min(len(chain_p), len(chain_f)) and chain_p[common] == chain_f[common]:
            common += 1
        for link in chain_p[common:] + chain_f[common:]:
            j = self.by_child[link]
            if j.get("type") in MOVING:
                raise InputError(
                    f"{self.source}: {block}: joint {j.get('name')!r} ({j.get('type')}) moves "
                    f"between {parent!r} and {frame!r}: the calibrated transform cannot be "
                    "written into a fixed origin"
                )
        return np.asarray(lie.se3_inverse(T_rp) @ T_rf)


def _indent_append(parent: ET.Element, element: ET.Element) -> None:
    children = list(parent)
    if children:
        element.tail = children[-1].tail
        children[-1].tail = "\n  "
    else:
        element.tail = "\n"
    parent.append(element)


def _placement_matrix(name: str, T: npt.ArrayLike, source: str) -> np.ndarray:
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InputError(f"{source}: placement of joint {name!r}: a finite 4x4 transform, got "
                         f"shape {M.shape}")
    R = M[:3, :3]
    if (not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0
            or not np.allclose(M[3], [0, 0, 0, 1], atol=1e-12)):
        raise InputError(f"{source}: placement of joint {name!r}: not a rigid transform "
                         "(rotation not orthonormal, or bottom row not 0 0 0 1)")
    return M


def calibrated_urdf(
    xml: str,
    transforms: Mapping[str, tuple[str, str, np.ndarray]],
    joint_offsets: Mapping[str, float] | None = None,
    source: str = "<URDF>",
    placements: Mapping[str, np.ndarray] | None = None,
) -> tuple[str, list[Placement]]:
    """The URDF text with ``transforms`` (block -> (parent frame, child frame, T)) written into
    the joints that place the child frames, ``placements`` (moving joint -> its calibrated
    origin T_parent,child, 4x4) and ``joint_offsets`` (joint -> offset, rad or m) into the
    moving joints' origins (``P Rot(axis, dq)``, module docstring); the text and where each
    transform and placement went."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        robot = ET.fromstring(xml, parser=parser)
    except ET.ParseError as err:
        raise InputError(f"{source}: not valid XML: {err}") from err
    tree = _Tree(robot, source)
    written = []
    for block, (parent_frame, child, T) in transforms.items():
        T = np.asarray(T, dtype=float)
        joint = tree.by_child.get(child)
        if joint is None:
            root = child in tree.links
            if root:
                parent_link = _new_root(tree, block, parent_frame, child)
                link = ET.Element("link", {"name": parent_link})
            else:
                parent_link = parent_frame
                link = ET.Element("link", {"name": child})
            joint = ET.Element("joint", {"name": f"{parent_link}_to_{child}", "type": "fixed"})
            ET.SubElement(joint, "parent", {"link": parent_link})
            ET.SubElement(joint, "child", {"link": child})
            _indent_append(robot, link)
            _indent_append(robot, joint)
            tree = _Tree(robot, source)
            added = True
            if root:  # T is {a} in the new root {b}: the origin as it is
                rpy = _set_origin(joint, T)
                written.append(Placement(block, parent_frame, child, joint.get("name", ""),
                                         parent_link, T, rpy, T, added))
                continue
        else:
            if joint.get("type") in MOVING:
                raise InputError(f"{source}: {block}: joint {joint.get('name')!r} placing "
                                 f"{child!r} is {joint.get('type')}, not fixed")
            added = False
        parent_link = tree.parent(joint)
        origin = T if parent_link == parent_frame else (
            tree.relative_fixed(parent_link, parent_frame, block) @ T)
        rpy = _set_origin(joint, origin)
        written.append(Placement(block, parent_frame, child, joint.get("name", ""),
                                 parent_link, origin, rpy, T, added))
    calibrated = dict(placements or {})
    offsets = dict(joint_offsets or {})
    for name in [*calibrated, *(n for n in offsets if n not in calibrated)]:
        joint = tree.joints.get(name)
        if joint is None or joint.get("type") not in ("revolute", "continuous", "prismatic"):
            what = "placement of joint" if name in calibrated else "joint offset of"
            raise InputError(f"{source}: {what} {name!r}: no revolute, continuous or "
                             "prismatic joint of that name")
        P = (_placement_matrix(name, calibrated[name], source) if name in calibrated
             else _origin_of(joint))
        origin = P @ _offset_motion(joint, offsets.get(name, 0.0))
        rpy = _set_origin(joint, origin)
        if name in calibrated:
            child_el = joint.find("child")
            written.append(Placement(f"P_{name}", tree.parent(joint),
                                     "" if child_el is None else child_el.get("link", ""),
                                     name, tree.parent(joint), origin, rpy, P, False, joint))
    # ElementTree keeps comments inside the root only: the prologue is kept as it was
    start = xml.find(f"<{robot.tag}")
    prologue = xml[:start] if start >= 0 else ""
    if not prologue.lstrip().startswith("<?xml"):
        prologue = '<?xml version="1.0"?>\n' + prologue
    return prologue + ET.tostring(robot, encoding="unicode") + "\n", written


def _new_root(tree: _Tree, block: str, parent_frame: str, child: str) -> str:
    """The name of the root link added above the root ``child``: ``parent_frame``, or
    :data:`DEFAULT_ROOT` when ``parent_frame`` is ``child`` itself; any other link of the URDF
    lies below the root and cannot carry it (a loop)."""
    name = DEFAULT_ROOT if parent_frame == child else parent_frame
    if name in tree.links:
        hint = (f"{name!r} is a link of the URDF already" if name == DEFAULT_ROOT else
                f"its parent frame {name!r} is a link below it in the URDF: a joint from it to "
                "the root would close a loop (name the frame T_ba is in with [robot] "
                "base_frame, a name the URDF does not have)")
        raise InputError(f"{tree.source}: {block}: link {child!r} is the root, and the new root "
                         f"above it cannot be added: {hint}")
    return name


def _offset_motion(joint: ET.Element, dq: float) -> np.ndarray:
    """The joint's motion at ``dq``: ``Rot(axis, dq)`` (revolute, continuous) or
    ``Trans(axis dq)`` (prismatic), the axis in the joint frame (URDF default x)."""
    axis_el = joint.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if axis_el is None else np.array(
        [float(v) for v in axis_el.get("xyz", "1 0 0").split()])
    axis = axis / np.linalg.norm(axis)
    motion = np.eye(4)
    if joint.get("type") == "prismatic":
        motion[:3, 3] = axis * dq
    else:
        motion[:3, :3] = np.asarray(lie.so3_exp(axis * dq))
    return motion


def urdf_origins_xml(placements: list[Placement], urdf: str) -> str:
    """Valid XML: one URDF ``<joint>`` per calibrated transform and per calibrated joint
    placement (the whole joint, its offset folded in, as in the calibrated URDF), to paste over
    the URDF's."""
    root = ET.Element("calibrated_joints", {"generator": "casadi_calib", "urdf": urdf})
    root.text = "\n  "
    for k, p in enumerate(placements):
        if p.element is not None:
            comment = ET.Comment(
                f" {p.block}: joint {p.joint}'s calibrated origin, {{{p.child}}} in "
                f"{{{p.parent_link}}} at zero motion (m, rad), its offset folded in "
                "(origin Rot(axis, dq)); replaces the joint; rpy is ambiguous near pitch "
                "+-90 deg "
            )
            comment.tail = "\n  "
            root.append(comment)
            joint = copy.deepcopy(p.element)
            joint.text = "\n    "
            children = list(joint)
            for i, child in enumerate(children):
                child.tail = "\n    " if i < len(children) - 1 else "\n  "
            joint.tail = "\n  " if k < len(placements) - 1 else "\n"
            root.append(joint)
            continue
        comment = ET.Comment(
            f" {p.block}: {{{p.child}}} in {{{p.parent_frame}}} (m, rad); "
            f"{'a new fixed joint' if p.added else 'replaces joint ' + p.joint}; "
            "rpy is ambiguous near pitch +-90 deg "
        )
        comment.tail = "\n  "
        root.append(comment)
        joint = ET.SubElement(root, "joint", {"name": p.joint, "type": "fixed"})
        joint.text = "\n    "
        ET.SubElement(joint, "parent", {"link": p.parent_link}).tail = "\n    "
        ET.SubElement(joint, "child", {"link": p.child}).tail = "\n    "
        origin = ET.SubElement(joint, "origin")
        origin.set("xyz", " ".join(number(v) for v in p.origin[:3, 3]))
        origin.set("rpy", " ".join(number(v) for v in p.rpy))
        origin.tail = "\n  "
        joint.tail = "\n  " if k < len(placements) - 1 else "\n"
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_arm_urdfs(
    urdf_path: Path,
    calibrated: Path | None,
    origins: Path | None,
    transforms: Mapping[str, tuple[str, str, np.ndarray]],
    joint_offsets: Mapping[str, float] | None = None,
    placements: Mapping[str, np.ndarray] | None = None,
) -> list[Placement]:
    """Write ``robot_calibrated.urdf`` and/or ``urdf_origins.xml`` (atomically): the
    ``transforms``, the moving joints' calibrated ``placements`` (joint -> origin
    T_parent,child, 4x4) and ``joint_offsets`` as :func:`calibrated_urdf` writes them."""
    text, written = calibrated_urdf(
        urdf_path.read_text(encoding="utf-8"), transforms, joint_offsets, str(urdf_path),
        placements,
    )
    if calibrated is not None:
        atomic_write(calibrated, text)
    if origins is not None:
        atomic_write(origins, urdf_origins_xml(written, urdf_path.name))
    return written


def frames_of(placements: list[Placement]) -> dict[str, dict[str, str | bool]]:
    """Frame names per block, for result.json."""
    return {
        p.block: {"parent": p.parent_frame, "child": p.child, "urdf_joint": p.joint,
                  "urdf_joint_parent": p.parent_link, "added": p.added}
        for p in placements
    }

"""Symbolic forward kinematics of a Pinocchio model as CasADi expressions.

For a frame {f} and a base frame {b} of a ``pinocchio.Model``, :func:`forward_kinematics` returns
the ``casadi.Function`` ``q -> T_bf(q)``, the 4x4 pose of {f} in {b}; ``q`` is casadi_calib's
coordinate vector, one entry per degree of freedom in the model's joint order as a ROS JointState
reports it: the angle of a revolute or continuous joint, the displacement of a prismatic one,
(x, y, yaw) of a planar one; not Pinocchio's q, which stores cos and sin of continuous and planar
angles (:mod:`casadi_calib.robot.model` converts, and reads JointStates). :func:`fk_expression`
gives the same as an expression of a given SX or MX ``q``, to embed in a residual.

The recursion is Pinocchio's (Featherstone's): with ``P_j`` joint j's placement in its parent
joint (``model.jointPlacements[j]``) and ``M_j(q_j)`` its motion,

    T_0j = T_0,parent(j) @ P_j @ M_j(q_j),        T_0f = T_0,joint(f) @ F_f,

``F_f`` being the frame's placement in its joint (``model.frames[f].placement``; URDF fixed joints
and links are such frames). With a base, T_bf = T_kb^-1 @ T_kf where {k} is the deepest joint both
hang from, so that joints above {k} do not appear in the expression at all. ``pinocchio.casadi``
evaluates the same recursion when the installed Pinocchio has it (conda builds; the PyPI wheel
``pin`` does not) and ``backend`` allows; results are checked against
``pinocchio.framesForwardKinematics`` in the tests either way.

Symbolic placements
-------------------
``placements`` maps names to 4x4 transforms (numpy, DM, SX or MX) that replace a pose of the model:

- a URDF joint, moving or fixed: its ``<origin>``, i.e. the pose of the joint frame (= child link
  at zero joint motion) in the parent link, T_parent,child;
- an operational or sensor frame added to the model: its pose in its parent frame;
- a joint without a frame in the model's frame tree: its placement in its parent joint.

Everything downstream moves with the replaced pose, including the joints and frames Pinocchio
composed through a fixed joint. A link (BODY frame) is not a key: name the joint attaching it.
Example, the arm mount T_ba of a mobile manipulator as the nominal mount perturbed by xi::

    xi = casadi.SX.sym("xi", 6)
    T_ba = casadi.mtimes(T_ba_nominal, lie.se3_exp(xi))
    fk = forward_kinematics(model, "tool", placements={"arm_mount": T_ba}, parameters={"xi": xi})
    T_wt = evaluate_pose(fk, q, numpy.zeros(6))     # fk(q, xi) -> T_universe,tool

The chain's joint frames
------------------------
:func:`chain_expression` walks the same recursion from the frame back to the base and keeps, for
each joint j on the way (base to frame), the pose of {f} in the frame right after its placement
``P_j`` (before its motion) and right after its motion ``M_j``: the levers of a perturbation of
``P_j`` (``T_bf exp(Ad(S_j^-1) xi)`` for ``P_j exp(xi)``) and of an angle offset. The products
run from the frame backwards, so each joint adds two 4x4 products, not a chain of its own.
:func:`joint_origin` is the URDF ``<origin>`` of a joint (the nominal of a replaced placement).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
import pinocchio as pin

from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot.model import (
    JointSpec,
    coordinate_names,
    describe_joints,
    frame_names,
    frames_like,
    pinocchio_coordinates,
    to_pinocchio_q,
)

Backend = Literal["auto", "casadi", "pinocchio"]
Transform = Any  # 4x4: numpy.ndarray while constant, casadi SX or MX once symbolic


def _pinocchio_casadi() -> Any | None:
    try:
        import pinocchio.casadi as cpin  # optional: a Pinocchio built without CasADi lacks it
    except ImportError:
        return None
    return cpin


def _parent_joint(frame: Any) -> int:
    # Pinocchio 3 renamed Frame.parent to parentJoint and previousFrame to parentFrame.
    return int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)


def _parent_frame(frame: Any) -> int:
    return int(frame.parentFrame if hasattr(frame, "parentFrame") else frame.previousFrame)


def _mul(A: Transform, B: Transform) -> Transform:
    if isinstance(A, np.ndarray) and isinstance(B, np.ndarray):
        return A @ B
    return ca.mtimes(A, B)


def _inverse(T: Transform) -> Transform:
    """T^-1 = [R^T, -R^T p; 0, 1], exact for a rigid transform."""
    if isinstance(T, np.ndarray):
        out = np.eye(4)
        out[:3, :3] = T[:3, :3].T
        out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
        return out
    Rt = T[:3, :3].T
    return ca.vertcat(ca.horzcat(Rt, -ca.mtimes(Rt, T[:3, 3])), ca.DM([[0, 0, 0, 1]]))


def _homogeneous(R: Any, p: Any) -> Transform:
    return ca.vertcat(ca.horzcat(R, p), ca.DM([[0, 0, 0, 1]]))


def _rotation(axis: tuple[float, float, float], c: Any, s: Any) -> Any:
    """Rotation by θ about a unit axis, from c = cos θ and s = sin θ (Rodrigues' formula)."""
    for k in range(3):
        for sign in (1.0, -1.0):
            if axis == tuple(sign * float(i == k) for i in range(3)):
                # Written out so that the fixed entries are exact 0 and 1, as Pinocchio's.
                ss = sign * s
                i, j = (k + 1) % 3, (k + 2) % 3
                R = ca.SX.zeros(3, 3) if isinstance(c, ca.SX) else ca.MX.zeros(3, 3)
                R[k, k] = 1
                R[i, i], R[j, j], R[i, j], R[j, i] = c, c, -ss, ss
                return R
    a = np.array(axis).reshape(3, 1)
    K = np.array([[0, -a[2, 0], a[1, 0]], [a[2, 0], 0, -a[0, 0]], [-a[1, 0], a[0, 0], 0]])
    return c * ca.DM(np.eye(3)) + s * ca.DM(K) + (1 - c) * ca.DM(a @ a.T)


def _motion(spec: JointSpec, x: Any) -> Transform:
    """M_j(x): the joint's motion for its coordinates x (a casadi vector of length spec.nv)."""
    if spec.kind == "revolute":
        return _homogeneous(_rotation(spec.axis, ca.cos(x[0]), ca.sin(x[0])), ca.DM.zeros(3, 1))
    if spec.kind == "prismatic":
        return _homogeneous(ca.DM.eye(3), ca.DM(spec.axis) * x[0])
    if spec.kind == "planar":
        return _homogeneous(_rotation((0.0, 0.0, 1.0), ca.cos(x[2]), ca.sin(x[2])),
                            ca.vertcat(x[0], x[1], 0))
    T: Transform = np.eye(4)
    for part, P in zip(spec.components, spec.component_placements, strict=True):
        T = _mul(_mul(T, P), _motion(part, x[part.idx_v:part.idx_v + part.nv]))
    return T


def _frame_id(model: Any, name: str, role: str) -> int:
    if not isinstance(name, str) or not model.existFrame(name):
        available = (f"its frames, nearest first: {frames_like(model, name)}"
                     if isinstance(name, str) else f"its frames: {', '.join(frame_names(model))}")
        raise ModelError(f"{role} {name!r} is not a frame of model {model.name!r}; {available}")
    ids = [k for k, f in enumerate(model.frames) if f.name == name]
    first = model.frames[ids[0]]
    for k in ids[1:]:
        # A URDF joint and its child link may share a name; their frames then coincide.
        other = model.frames[k]
        if _parent_joint(other) != _parent_joint(first) or not np.allclose(
                other.placement.homogeneous, first.placement.homogeneous, rtol=0, atol=1e-15):
            raise ModelError(f"{role} {name!r} is ambiguous: model {model.name!r} has several "
                             "frames of that name at different poses")
    return ids[0]


def _as_transform(name: str, T: Any) -> Transform:
    if isinstance(T, ca.SX | ca.MX):
        value: Transform = T
    else:
        try:
            value = np.array(T, dtype=float)
        except (TypeError, ValueError) as err:
            raise InputError(f"placement {name!r} is not a 4x4 transform: {err}") from err
    if value.shape != (4, 4):
        raise InputError(f"placement {name!r} has shape {value.shape}, expected (4, 4)")
    return value


class _Tree:
    """Poses along a model's joints and frames, with some placements replaced (memoised)."""

    def __init__(self, model: Any, placements: Mapping[str, Any]) -> None:
        self.model = model
        self.specs = describe_joints(model)
        frames = model.frames
        self.joint_frame: dict[int, int] = {}
        for fid, f in enumerate(frames):
            if f.type == pin.FrameType.JOINT:
                self.joint_frame.setdefault(_parent_joint(f), fid)
        self.frame_over: dict[int, Transform] = {}
        self.joint_over: dict[int, Transform] = {}
        names = list(model.names)
        body = pin.FrameType.BODY
        for name, T in placements.items():
            ids = [k for k, f in enumerate(frames) if f.name == name and f.type != body]
            if ids and frames[ids[0]].type == pin.FrameType.JOINT:
                self.joint_over[_parent_joint(frames[ids[0]])] = _as_transform(name, T)
            elif ids:
                self.frame_over[ids[0]] = _as_transform(name, T)
            elif name in names[1:]:
                self.joint_over[names.index(name)] = _as_transform(name, T)
            elif model.existFrame(name):
                parent = frames[_parent_frame(frames[_frame_id(model, name, "placement")])].name
                raise ModelError(f"placement {name!r} is a link; name the joint that attaches it "
                                 f"({parent!r}): its origin is the link's pose in its parent")
            else:
                keys = [f.name for f in frames if f.type != pin.FrameType.BODY]
                raise ModelError(f"placement {name!r} names no joint or frame of model "
                                 f"{model.name!r}; available: {', '.join(keys)}")
        self._frames: dict[int, tuple[Transform, bool]] = {}
        self._joints: dict[int, tuple[Transform, bool]] = {}

    def _in_parent(self, fid: int, parent_joint: int) -> int | None:
        """The frame's parent frame if it hangs from ``parent_joint`` (a frame chain to follow)."""
        p = _parent_frame(self.model.frames[fid])
        if p == fid or _parent_joint(self.model.frames[p]) != parent_joint:
            return None
        return p

    def _replaced(self, fid: int | None, parent_joint: int, nominal: np.ndarray,
                  override: Transform | None) -> tuple[Transform, bool]:
        """Pose in ``parent_joint`` of a frame or joint placement, ``fid`` being its own frame.

        The element hangs from its parent frame p (pose T_jp in the joint, nominal N_p) if ``fid``
        has one in the same joint, else directly from the joint. An override S gives T_jp @ S;
        otherwise a changed parent gives T_jp @ (N_p^-1 @ nominal) and an unchanged one the
        nominal (numeric) pose itself.
        """
        p = None if fid is None else self._in_parent(fid, parent_joint)
        if p is None:
            return (nominal, False) if override is None else (override, True)
        T_jp, changed = self.frame_in_joint(p)
        if override is not None:
            return _mul(T_jp, override), True
        if not changed:
            return nominal, False
        N_p = np.array(self.model.frames[p].placement.homogeneous)
        return _mul(T_jp, _inverse(N_p) @ nominal), True

    def frame_in_joint(self, fid: int) -> tuple[Transform, bool]:
        """F_f: pose of frame ``fid`` in its parent joint, and whether a replacement changed it."""
        if fid not in self._frames:
            f = self.model.frames[fid]
            nominal = np.array(f.placement.homogeneous)
            if f.type == pin.FrameType.JOINT:  # the joint's own frame: replaced via its joint
                self._frames[fid] = (nominal, False)
            else:
                self._frames[fid] = self._replaced(fid, _parent_joint(f), nominal,
                                                   self.frame_over.get(fid))
        return self._frames[fid]

    def joint_placement(self, j: int) -> tuple[Transform, bool]:
        """P_j: placement of joint j in its parent joint, and whether a replacement changed it."""
        if j not in self._joints:
            nominal = np.array(self.model.jointPlacements[j].homogeneous)
            self._joints[j] = self._replaced(self.joint_frame.get(j), int(self.model.parents[j]),
                                             nominal, self.joint_over.get(j))
        return self._joints[j]

    def chain(self, j: int, k: int, q: Any) -> Transform:
        """T_kj(q): pose of joint j's frame in joint k's frame, k an ancestor of j (or j)."""
        path = []
        while j != k:
            path.append(j)
            j = int(self.model.parents[j])
        T: Transform = np.eye(4)
        for i in reversed(path):
            spec = self.specs[i - 1]
            T = _mul(_mul(T, self.joint_placement(i)[0]),
                     _motion(spec, q[spec.idx_v:spec.idx_v + spec.nv]))
        return T

    def ancestors(self, j: int) -> list[int]:
        out = [j]
        while j != 0:
            j = int(self.model.parents[j])
            out.append(j)
        return out


def _pinocchio_backend(cpin: Any, tree: _Tree, fid: int, bid: int | None, q: Any) -> Transform:
    """The same pose through pinocchio.casadi, on a cast copy carrying the replaced placements."""
    cmodel = cpin.Model(tree.model)
    for j in range(1, tree.model.njoints):
        P, changed = tree.joint_placement(j)
        if changed:
            cmodel.jointPlacements[j] = cpin.SE3(ca.SX(P))
    for f in (fid, bid):
        if f is not None and tree.frame_in_joint(f)[1]:
            frame = cmodel.frames[f]
            frame.placement = cpin.SE3(ca.SX(tree.frame_in_joint(f)[0]))
            cmodel.frames[f] = frame
    cdata = cmodel.createData()
    cpin.framesForwardKinematics(cmodel, cdata,
                                 ca.vertcat(*pinocchio_coordinates(tree.specs, q, ca.cos, ca.sin)))
    T_0f = cdata.oMf[fid].homogeneous
    return T_0f if bid is None else ca.mtimes(_inverse(cdata.oMf[bid].homogeneous), T_0f)


def fk_expression(model: Any, frame: str, q: Any, base: str | None = None,
                  placements: Mapping[str, Any] | None = None, backend: Backend = "auto") -> Any:
    """T_bf(q): pose of ``frame`` in ``base`` (the world, Pinocchio's universe, when None).

    ``q`` is an SX or MX vector of ``model.nv`` coordinates; the result is a 4x4 of the same kind.
    ``placements`` replaces poses of the model (module docstring). ``backend``: ``"casadi"`` builds
    the recursion here, ``"pinocchio"`` uses ``pinocchio.casadi`` (SX only), ``"auto"`` the latter
    when it is importable and ``q`` is SX.
    """
    if not isinstance(q, ca.SX | ca.MX) or not q.is_vector() or q.numel() != model.nv:
        shape = q.shape if hasattr(q, "shape") else type(q).__name__
        raise InputError(f"q must be an SX or MX vector of {model.nv} coordinates "
                         f"({', '.join(coordinate_names(model))}); got {shape}")
    q = ca.vec(q)
    fid = _frame_id(model, frame, "frame")
    bid = None if base is None else _frame_id(model, base, "base")
    tree = _Tree(model, placements or {})
    for T in (*tree.frame_over.values(), *tree.joint_over.values()):
        if isinstance(T, ca.SX | ca.MX) and type(T) is not type(q):
            raise InputError(f"placements are {type(T).__name__} but q is {type(q).__name__}")
    cpin = _pinocchio_casadi() if backend != "casadi" else None
    if backend == "pinocchio" and (cpin is None or not isinstance(q, ca.SX)):
        raise InputError("backend 'pinocchio' needs pinocchio.casadi (absent here) and an SX q")
    if cpin is not None and isinstance(q, ca.SX):
        return _pinocchio_backend(cpin, tree, fid, bid, q)

    jf = _parent_joint(model.frames[fid])
    if bid is None:
        T = _mul(tree.chain(jf, 0, q), tree.frame_in_joint(fid)[0])
    else:
        jb = _parent_joint(model.frames[bid])
        base_side = set(tree.ancestors(jb))
        k = next(j for j in tree.ancestors(jf) if j in base_side)
        T_kf = _mul(tree.chain(jf, k, q), tree.frame_in_joint(fid)[0])
        T_kb = _mul(tree.chain(jb, k, q), tree.frame_in_joint(bid)[0])
        T = _mul(_inverse(T_kb), T_kf)
    return type(q)(ca.DM(T)) if isinstance(T, np.ndarray) else T


@dataclass(frozen=True)
class ChainJoint:
    """One joint j on the path from the base {b} to the frame {f} (:func:`chain_expression`).

    ``T_jf_placed``: pose of {f} in the frame right after the joint's placement ``P_j`` (before
    its motion); ``T_jf_moved``: in the joint's frame after its motion, ``M_j(q_j) T_jf_moved =
    T_jf_placed``."""

    name: str
    spec: JointSpec
    T_jf_placed: Transform
    T_jf_moved: Transform


@dataclass(frozen=True)
class Chain:
    """``T_bf`` and the joints between {b} and {f}, in order from the base."""

    T_bf: Transform
    joints: tuple[ChainJoint, ...]


def chain_joints(model: Any, frame: str, base: str) -> tuple[list[str], list[str]]:
    """Names of the joints between ``base`` and ``frame``: those on the frame's side of the
    deepest joint both hang from (in order from the base), and those on the base's side."""
    fid = _frame_id(model, frame, "frame")
    bid = _frame_id(model, base, "base")
    tree = _Tree(model, {})
    jf = _parent_joint(model.frames[fid])
    jb = _parent_joint(model.frames[bid])
    base_side = tree.ancestors(jb)
    k = next(j for j in tree.ancestors(jf) if j in set(base_side))
    frame_side = tree.ancestors(jf)
    names = list(model.names)
    return ([names[j] for j in reversed(frame_side[: frame_side.index(k)])],
            [names[j] for j in base_side[: base_side.index(k)]])


def chain_expression(model: Any, frame: str, q: Any, base: str,
                     placements: Mapping[str, Any] | None = None, tool: Any = None) -> Chain:
    """``T_bf(q)`` as :func:`fk_expression` (its own recursion, SX or MX ``q``) together with
    the poses of {f} in each joint's frames (module docstring, "The chain's joint frames").
    ``tool``: a pose ``T_ft`` of a further frame {t} in {f}; all poses are then {t}'s.

    ``base`` must hang above every joint of the path (no joint between the deepest common joint
    and the base: :func:`chain_joints`' second list empty); :class:`ModelError` otherwise."""
    if not isinstance(q, ca.SX | ca.MX) or not q.is_vector() or q.numel() != model.nv:
        raise InputError(f"q must be an SX or MX vector of {model.nv} coordinates")
    q = ca.vec(q)
    _, below_base = chain_joints(model, frame, base)
    if below_base:
        raise ModelError(f"base {base!r} hangs below joint(s) {', '.join(below_base)} that do "
                         f"not carry {frame!r}: the chain from {base!r} to {frame!r} has no "
                         "single path of joints")
    fid = _frame_id(model, frame, "frame")
    bid = _frame_id(model, base, "base")
    tree = _Tree(model, placements or {})
    k = _parent_joint(model.frames[bid])
    j = _parent_joint(model.frames[fid])
    T: Transform = tree.frame_in_joint(fid)[0]
    if tool is not None:
        T = _mul(T, tool)
    joints: list[ChainJoint] = []
    while j != k:
        spec = tree.specs[j - 1]
        placed = _mul(_motion(spec, q[spec.idx_v:spec.idx_v + spec.nv]), T)
        joints.append(ChainJoint(str(model.names[j]), spec, placed, T))
        T = _mul(tree.joint_placement(j)[0], placed)
        j = int(model.parents[j])
    T_bf = _mul(_inverse(tree.frame_in_joint(bid)[0]), T)
    if isinstance(T_bf, np.ndarray):
        T_bf = type(q)(ca.DM(T_bf))
    return Chain(T_bf, tuple(reversed(joints)))


def joint_origin(model: Any, joint: str) -> np.ndarray:
    """The URDF ``<origin>`` of ``joint``: the pose of its frame (at zero motion) in its parent
    link, T_parent,child (4x4), the value :func:`fk_expression`'s ``placements`` replace."""
    names = list(model.names)
    if joint not in names[1:]:
        raise ModelError(f"{joint!r} is not a moving joint of model {model.name!r}; joints: "
                         f"{', '.join(names[1:])}")
    j = names.index(joint)
    tree = _Tree(model, {})
    P = np.array(model.jointPlacements[j].homogeneous)
    fid = tree.joint_frame.get(j)
    p = None if fid is None else tree._in_parent(fid, int(model.parents[j]))
    if p is None:
        return P
    return np.asarray(_inverse(np.asarray(tree.frame_in_joint(p)[0])) @ P)


def _identifier(name: str) -> str:
    return re.sub(r"\W", "_", name)


def forward_kinematics(model: Any, frame: str, base: str | None = None,
                       placements: Mapping[str, Any] | None = None,
                       parameters: Mapping[str, Any] | None = None,
                       backend: Backend = "auto") -> ca.Function:
    """The ``casadi.Function`` ``(q, *parameters) -> T_bf``, the pose of ``frame`` in ``base``.

    ``q`` has ``model.nv`` entries (:mod:`.model`). Symbols that ``placements`` depend
    on must be given as ``parameters`` (name -> SX symbol): they become the further inputs, in
    order. Evaluate numerically with :func:`evaluate_pose`, which checks the input sizes.
    """
    params = dict(parameters or {})
    q = ca.SX.sym("q", model.nv)
    T = fk_expression(model, frame, q, base, placements, backend)
    name = f"fk_{_identifier(frame)}"
    out = f"T_{_identifier(base or 'universe')}_{_identifier(frame)}"
    try:
        return ca.Function(name, [q, *params.values()], [T], ["q", *params], [out])
    except RuntimeError as err:  # free symbols, or parameters that are not plain SX symbols
        detail = str(err).strip().splitlines()[-1].split(": ")[-1]
        raise InputError(f"cannot build {name}: every symbol of the placements must be one of the "
                         f"parameters, each a plain SX symbol (CasADi: {detail})") from err


def evaluate_pose(fk: ca.Function, q: Any, *parameters: Any) -> np.ndarray:
    """Numeric T = fk(q, *parameters) as a (4, 4) array; ``q`` of shape (N, nq) gives (N, 4, 4).

    Raises :class:`InputError` naming the expected sizes instead of CasADi's dimension errors.
    """
    try:
        Q = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f"q must be a vector of numbers: {err}") from err
    n = fk.numel_in(0)
    if Q.ndim not in (1, 2) or Q.shape[-1] != n:
        raise InputError(f"q has shape {Q.shape}; {fk.name()} expects {n} coordinates "
                         "(or N rows of them)")
    if len(parameters) != fk.n_in() - 1:
        raise InputError(f"{fk.name()} takes {fk.n_in() - 1} parameters "
                         f"({', '.join(fk.name_in()[1:])}), got {len(parameters)}")
    args = []
    for k, value in enumerate(parameters, start=1):
        arr = np.asarray(value, dtype=float)
        if arr.size != fk.numel_in(k):
            raise InputError(f"parameter {fk.name_in(k)!r} has {arr.size} entries, "
                             f"expected {fk.numel_in(k)}")
        args.append(arr.reshape(fk.size_in(k), order="F"))
    if Q.ndim == 1:
        return np.array(fk(Q, *args))
    # one mapped call over the rows (the parameters broadcast), not a call per row
    rows = Q.reshape(-1, n)
    out = np.asarray(fk.map(len(rows))(rows.T, *args), dtype=float)
    return out.reshape(4, len(rows), 4).transpose(1, 0, 2)


def pinocchio_pose(model: Any, frame: str, q: Any, base: str | None = None) -> np.ndarray:
    """T_bf from ``pinocchio.framesForwardKinematics`` (numeric reference for the above)."""
    fid = _frame_id(model, frame, "frame")
    data = model.createData()
    pin.framesForwardKinematics(model, data, to_pinocchio_q(model, q))
    T_0f = np.array(data.oMf[fid].homogeneous)
    if base is None:
        return T_0f
    return _inverse(np.array(data.oMf[_frame_id(model, base, "base")].homogeneous)) @ T_0f

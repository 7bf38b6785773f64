"""Text users paste into robot configurations: YAML for xacro, URDF origins, vicon_bridge zero
poses, force-sensor orientations. Every writer replaces its file atomically.

Transforms. ``T_ab`` (pose of {b} in {a}) is written as

    T_ab:
      xyz: [x, y, z]                  # m: a URDF <origin xyz>
      rpy: [roll, pitch, yaw]         # rad: R = Rz(yaw) Ry(pitch) Rx(roll)
      origin:                         # the same, as URDF attribute strings
        xyz: "x y z"
        rpy: "roll pitch yaw"
      quat_xyzw: [x, y, z, w]
      matrix:                         # the 4x4, row by row
      - [...]
      std: {x: .., y: .., z: .., rx: .., ry: .., rz: ..}   # m, rad; T = T_hat exp(xi)

under a name of the caller's choice (``names``: the robot's own key, e.g.
``base_to_arm_transform``), so that xacro pastes it by component or whole::

    <xacro:property name="calib" value="${xacro.load_yaml('calibration.yaml')}"/>
    <xacro:property name="T" value="${calib['T_ab']}"/>
    <origin xyz="${T['xyz'][0]} ${T['xyz'][1]} ${T['xyz'][2]}"
            rpy="${T['rpy'][0]} ${T['rpy'][1]} ${T['rpy'][2]}"/>
    <origin xyz="${T['origin']['xyz']}" rpy="${T['origin']['rpy']}"/>

Roll-pitch-yaw has two solutions for every rotation and a continuum at pitch = +-pi/2; the one
written is the closest to a nominal rpy (the URDF's, when given), and the quaternion is
authoritative. The YAML is plain data written by PyYAML's safe dumper (:func:`yaml_text`: block
maps, the innermost lists and maps in flow style, floats as ``repr`` so they read back to the
bit, ``.inf``/``.nan``), under comment lines written here. PyYAML is imported at the first file
written, not with the module (35-45 ms of imports on a 2-core machine, load 10, which
``casadi-calib verify`` and ``check`` never write a YAML file with).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.force import ForceCalibration
from casadi_calib.calibrations.zero_pose import ZeroPose, check_transform
from casadi_calib.engine.result import BlockEstimate
from casadi_calib.errors import InputError

GIMBAL_MARGIN = np.radians(5.0)
"""Within this of pitch = +-pi/2 the file says that rpy is ill-conditioned."""


def atomic_write(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same directory and
    ``os.replace``: readers see the old file or the new one, never a partial one."""
    target = Path(path)
    if not target.parent.is_dir():
        raise InputError(f"cannot write {target}: directory {target.parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return target


def number(v: float) -> str:
    """Shortest text that reads back as the same float."""
    f = float(v)
    if not np.isfinite(f):
        return ".nan" if np.isnan(f) else (".inf" if f > 0 else "-.inf")
    return repr(f)


class Quoted(str):
    """A string written in double quotes (an URDF attribute's text, ``"x y z"``), so that it
    reads as one string at a glance."""


@functools.cache
def _yaml() -> tuple[Any, Any]:
    """PyYAML and the safe dumper writing :class:`Quoted` in double quotes, on first use."""
    import yaml  # at the first file written: 35-45 ms of imports (module docstring)

    class Dumper(yaml.SafeDumper):
        pass

    Dumper.add_representer(Quoted, lambda dumper, text: dumper.represent_scalar(
        "tag:yaml.org,2002:str", text, style='"'))
    return yaml, Dumper


def yaml_text(data: Mapping[str, object]) -> str:
    """``data`` (maps, lists, str, float, int, bool) as YAML: block maps, lists and maps holding
    only scalars in flow style (``xyz: [x, y, z]``), keys in the order given, one line each."""
    yaml, dumper = _yaml()
    return str(yaml.dump(dict(data), Dumper=dumper, sort_keys=False, default_flow_style=None,
                         width=math.inf))


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def _comments(*lines: str) -> str:
    return "".join(f"# {line}\n" for line in lines)


def _name(name: str) -> str:
    if not name or any(c in name for c in ":#{}[],&*!|>'\"%@` \n"):
        raise InputError(f"name {name!r} must be a plain YAML key (no spaces or punctuation)")
    return name


def _wrap_near(angle: float, reference: float) -> float:
    return float(reference + (angle - reference + np.pi) % (2 * np.pi) - np.pi)


def rpy_near(C: np.ndarray, nominal_rpy: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """Roll, pitch, yaw of ``C`` (URDF convention) closest to ``nominal_rpy`` (rad).

    Of the two solutions ``(r, p, y)`` and ``(r + pi, pi - p, y + pi)`` the nearer is taken, each
    angle within pi of the nominal; at gimbal lock (``|cos p| < 1e-9``) roll keeps its nominal
    value and yaw takes the rest. Without a nominal value: :func:`lie.rotation_to_rpy`."""
    rpy = np.asarray(lie.rotation_to_rpy(np.asarray(C, dtype=float)), dtype=float)
    if nominal_rpy is None:
        return rpy
    ref = np.asarray(nominal_rpy, dtype=float).ravel()
    if ref.size != 3 or not np.all(np.isfinite(ref)):
        raise InputError(f"nominal rpy must be 3 finite angles, got {nominal_rpy}")
    r, p, y = rpy
    if abs(np.cos(p)) < 1e-9:
        # R depends on yaw - roll (pitch +pi/2) or yaw + roll (pitch -pi/2) only.
        combo = y - r if p > 0 else y + r
        roll = ref[0]
        yaw = combo + roll if p > 0 else combo - roll
        return np.array([roll, _wrap_near(p, ref[1]), _wrap_near(yaw, ref[2])])
    candidates = [
        np.array([_wrap_near(a, b) for a, b in zip(c, ref, strict=True)])
        for c in ((r, p, y), (r + np.pi, np.pi - p, y + np.pi))
    ]
    return min(candidates, key=lambda c: float(np.sum((c - ref) ** 2)))


def urdf_origin(T: Any, nominal_rpy: Sequence[float] | np.ndarray | None = None) -> str:
    """``<origin xyz="x y z" rpy="roll pitch yaw"/>`` of a transform."""
    T = check_transform(T, "transform")
    xyz = " ".join(number(v) for v in T[:3, 3])
    rpy = " ".join(number(v) for v in rpy_near(T[:3, :3], nominal_rpy))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def transform_yaml(
    name: str,
    T: Any,
    *,
    std: Sequence[float] | np.ndarray | None = None,
    nominal_rpy: Sequence[float] | np.ndarray | None = None,
    description: str | None = None,
) -> str:
    """YAML block for one transform (module docstring); ``std`` is (x, y, z, rx, ry, rz)."""
    T = check_transform(T, name)
    rpy = rpy_near(T[:3, :3], nominal_rpy)
    notes = [description] if description else []
    if abs(abs(rpy[1]) - np.pi / 2) < GIMBAL_MARGIN:
        notes.append(f"{name}: pitch is within {np.degrees(GIMBAL_MARGIN):.0f} deg of +-90 deg: "
                     "rpy is ill-conditioned there, use quat_xyzw (authoritative)")
    xyz_text, rpy_text = (" ".join(number(v) for v in values) for values in (T[:3, 3], rpy))
    entry: dict[str, object] = {
        "xyz": _floats(T[:3, 3]),
        "rpy": _floats(rpy),
        "origin": {"xyz": Quoted(xyz_text), "rpy": Quoted(rpy_text)},
        "quat_xyzw": _floats(lie.rotation_to_quat_xyzw(T[:3, :3])),
        "matrix": [_floats(row) for row in T],
    }
    if std is not None:
        s = np.asarray(std, dtype=float).ravel()
        if s.size != 6:
            raise InputError(f"{name}: std must have 6 entries (x, y, z, rx, ry, rz), got {s.size}")
        entry["std"] = dict(zip(("x", "y", "z", "rx", "ry", "rz"), _floats(s), strict=True))
    return _comments(*notes) + yaml_text({_name(name): entry})


def entry_names(transforms: Mapping[str, Any], names: Mapping[str, str] | None) -> dict[str, str]:
    """The file's key for each transform: ``names[key]`` where given, else the key itself."""
    chosen = dict(names or {})
    unknown = sorted(set(chosen) - set(transforms))
    if unknown:
        raise InputError(
            f"names for unknown transforms {unknown}; the transforms are {list(transforms)}"
        )
    out = {key: _name(chosen.get(key, key)) for key in transforms}
    seen: dict[str, str] = {}
    for key, name in out.items():
        if name in seen:
            raise InputError(f"transforms {seen[name]!r} and {key!r} are both named {name!r}")
        seen[name] = key
    return out


def calibration_yaml(
    transforms: Mapping[str, Any],
    *,
    nominal_rpy: Mapping[str, Sequence[float]] | None = None,
    names: Mapping[str, str] | None = None,
    header: str = "casadi_calib calibration",
    joint_offsets: Mapping[str, tuple[float, float | None]] | None = None,
    joint_origins: Mapping[str, Any] | None = None,
) -> str:
    """Several transforms in one file. ``transforms`` maps names to a 4x4 array, or to a
    :class:`~casadi_calib.engine.result.BlockEstimate` of an SE(3) block (its std is written).
    ``names`` maps some of those names to the keys written (the robot's own, e.g.
    ``{"T_ba": "base_to_arm_transform"}``); ``nominal_rpy`` is keyed like ``transforms``.
    ``joint_offsets``: joint name -> (offset, std) in rad, written as ``joint_offsets``
    (``q_model = q_measured + offset``; a joint held by the gauge has std 0).
    ``joint_origins``: joint name -> its calibrated URDF origin (4x4, or the
    :class:`~casadi_calib.engine.result.BlockEstimate` of its ``P_<joint>`` block), written
    under ``joint_origins`` like the transforms (a component held at the URDF's value has
    std 0)."""
    keys = entry_names(transforms, names)
    parts = [
        f"# {header}",
        "# xyz in m, rpy in rad (URDF origin: R = Rz(yaw) Ry(pitch) Rx(roll)), as lists and as",
        "# origin strings; quat_xyzw is (x, y, z, w) and authoritative where rpy is ambiguous",
        "# (pitch near +-90 deg); std is of the right perturbation T = T_hat exp(xi),",
        "# xi = (x, y, z, rx, ry, rz) in m and rad.",
        "",
    ]
    for name, value in transforms.items():
        if isinstance(value, BlockEstimate):
            std, T = value.std, value.value
        else:
            std, T = None, value
        ref = (nominal_rpy or {}).get(name)
        parts.append(transform_yaml(keys[name], T, std=std, nominal_rpy=ref))
    if joint_origins:
        parts.append("# the joints' calibrated <origin> (pose of the joint frame in its parent "
                     "link), the offsets below not folded in")
        parts.append("joint_origins:")
        for joint, value in joint_origins.items():
            std, T = ((value.std, value.value) if isinstance(value, BlockEstimate)
                      else (None, value))
            text = transform_yaml(_name(joint), T, std=std)
            parts.append("\n".join("  " + line if line else line
                                   for line in text.split("\n")))
    if joint_offsets:
        parts.append("# rad: the model's joint angle is the measured one plus the offset")
        parts.append(yaml_text({"joint_offsets": {
            _name(joint): {"offset": float(offset),
                           "std": float("inf") if sigma is None else float(sigma)}
            for joint, (offset, sigma) in joint_offsets.items()}}))
    return "\n".join(parts)


def vicon_zero_pose_params(zero: ZeroPose, subject: str, segment: str) -> dict[str, float]:
    """vicon_bridge's parameters ``<subject>/<segment>/zero_pose/{position,orientation}/...``."""
    prefix = f"{_name(subject)}/{_name(segment)}/zero_pose"
    out = {f"{prefix}/position/{k}": float(v) for k, v in zip("xyz", zero.position, strict=True)}
    out.update(
        {
            f"{prefix}/orientation/{k}": float(v)
            for k, v in zip("xyzw", zero.orientation_xyzw, strict=True)
        }
    )
    return out


def vicon_zero_pose_yaml(zero: ZeroPose, subject: str, segment: str) -> str:
    """The zero pose as YAML for ``rosparam load`` in vicon_bridge's namespace."""
    std = zero.std
    spread = (f"std (m, rad; right perturbation): {_floats(std)}" if np.all(np.isfinite(std))
              else "std: not known (the calibrated pose was given without an uncertainty)")
    pose = {"position": dict(zip("xyz", _floats(zero.position), strict=True)),
            "orientation": dict(zip("xyzw", _floats(zero.orientation_xyzw), strict=True))}
    return (_comments(f"vicon_bridge zero pose of {subject}/{segment} (casadi_calib); "
                      "quaternion (x, y, z, w)", spread)
            + yaml_text({_name(subject): {_name(segment): {"zero_pose": pose}}}))


def force_yaml(cal: ForceCalibration, name: str = "force_sensor") -> str:
    """The force sensor's correction ``dC`` and orientation ``C_bf`` as quaternions (x, y, z, w)."""
    rx = cal.result["dC"]
    side = "C_bf = dC Cbar_bf" if cal.mode == "tilt" else "C_bf = Cbar_bf dC"
    return (_comments(f"force sensor calibration (casadi_calib, {cal.mode} mode): {side};",
                      "quaternions (x, y, z, w); tilt in rad; std of the perturbation of dC in "
                      "rad.")
            + yaml_text({_name(name): {
                "delta_C_quat_xyzw": _floats(cal.delta_quat_xyzw),
                "C_bf_quat_xyzw": _floats(cal.C_bf_quat_xyzw),
                "tilt": float(cal.tilt),
                "tilt_std": float(cal.tilt_std),
                "delta_C_std": dict(zip(rx.components, _floats(rx.std), strict=True)),
                "magnitude_mismatch": float(cal.magnitude_mismatch)}}))


def write_calibration_yaml(
    path: str | os.PathLike[str],
    transforms: Mapping[str, Any],
    *,
    nominal_rpy: Mapping[str, Sequence[float]] | None = None,
    names: Mapping[str, str] | None = None,
    joint_offsets: Mapping[str, tuple[float, float | None]] | None = None,
    joint_origins: Mapping[str, Any] | None = None,
) -> Path:
    """:func:`calibration_yaml` written atomically to ``path``."""
    return atomic_write(path, calibration_yaml(transforms, nominal_rpy=nominal_rpy, names=names,
                                               joint_offsets=joint_offsets,
                                               joint_origins=joint_origins))


def write_vicon_zero_pose(
    path: str | os.PathLike[str], zero: ZeroPose, subject: str, segment: str
) -> Path:
    """The zero pose as YAML for ``rosparam load``, written atomically (the launch document is
    :func:`casadi_calib.outputs.launch.write_vicon_zero_pose_launch`)."""
    return atomic_write(path, vicon_zero_pose_yaml(zero, subject, segment))


def write_force_yaml(
    path: str | os.PathLike[str], cal: ForceCalibration, name: str = "force_sensor"
) -> Path:
    """:func:`force_yaml` written atomically to ``path``."""
    return atomic_write(path, force_yaml(cal, name))

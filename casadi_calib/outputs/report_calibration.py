"""The opening section of ``report.html``, what a user pastes: the calibrated transforms as a
table (x, y, z in mm; roll, pitch, yaw in deg, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; each with
the 1-sigma of its right-perturbation component beside it, "fixed" where held), the other
estimates (angles in deg, lengths in mm), the status with its reason, and where each output
file goes (the destination its own header or docs/problem-files.md gives).

Built from the typed records (:class:`~casadi_calib.records.estimates.Estimates`, the solves'
fit quality), never from string keys of result.json.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from html import escape

import numpy as np

from casadi_calib import lie
from casadi_calib.outputs.numbers import FIXED_DECIMALS, held, significant, with_sigma
from casadi_calib.outputs.provenance import fit_quality
from casadi_calib.records.estimates import (
    Estimate,
    NumberEstimate,
    PlacementsEstimate,
    QuaternionEstimate,
    ScalarEstimate,
    TransformEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.frames import FramePair, ZeroPoseFrame
from casadi_calib.records.solved import Solved

DEG = float(np.degrees(1.0))
"""Degrees per radian."""

DESTINATIONS: Mapping[str, str] = {
    "calibration.yaml": "the robot description's xacro: xacro.load_yaml('calibration.yaml'), "
    "each transform's xyz / rpy into its joint's <origin> (docs/problem-files.md, "
    "\"calibration.yaml in the lab's own xacro\")",
    "robot_calibrated.urdf": "robot_description: load it instead of the robot's URDF (not "
    "together with the static transform launch files)",
    "urdf_origins.xml": "the robot's URDF: each <joint> replaces the joint of the same name",
    "static_transforms.launch": "ROS1: roslaunch it (tf2_ros static_transform_publisher), or "
    "load the calibrated URDF, not both",
    "static_transforms.launch.py": "ROS2: ros2 launch it (tf2_ros static_transform_publisher), "
    "or load the calibrated URDF, not both",
    "zero_pose.yaml": "vicon_bridge: rosparam load it in vicon_bridge's namespace",
    "zero_pose.launch": "vicon_bridge: its <param> lines go inside vicon_bridge's <node> "
    "element",
    "force.yaml": "the force sensor's parameters (its force_sensor: entry): rosparam load it "
    "where the sensor's node reads them",
}
"""Per output file where it goes, as its header or docs/problem-files.md says."""

TRANSFORM_HEADER = ("estimate", "frames", "x (mm)", "y (mm)", "z (mm)", "roll (deg)",
                    "pitch (deg)", "yaw (deg)")
OTHER_HEADER = ("estimate", "frames", "value ± 1 sigma")

TableFn = Callable[[Sequence[str], Sequence[Sequence[str]], int], str]
"""The report's table drawer: ``(header, rows, left) -> html``."""


def cell(value: float, sigma: float | None, given: bool = False) -> str:
    """One value (already in mm or deg) with its 1-sigma (:func:`with_sigma`), "fixed" for a
    sigma of 0 and "(sigma not determined)" for None; a value ``given`` without a sigma (a
    zero pose from a given T_vr) to :data:`FIXED_DECIMALS` decimals and "(no sigma)"."""
    if sigma is None and given:
        return f"{value:.{FIXED_DECIMALS}f} (no sigma)"
    return with_sigma(value, sigma)


def _scaled(v: float | None, scale: float) -> float | None:
    return None if v is None else scale * v


def _frames(solved: Solved, name: str) -> str:
    frame = solved.frames.get(name)
    if isinstance(frame, FramePair):
        return f"{frame.child} in {frame.parent}"
    if isinstance(frame, ZeroPoseFrame):
        return f"vicon_bridge {frame.vicon_subject}/{frame.vicon_segment}"
    return ""


POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
"""The columns of a transform's row, named as a constraint's target names them."""


def _pose_cells(T: np.ndarray, std: Sequence[float | None], given: bool = False,
                constrained: frozenset[str] = frozenset()) -> list[str]:
    """x, y, z (mm) and roll, pitch, yaw (deg) of ``T`` with the 1-sigma of ``std`` (x, y, z:
    m; rx, ry, rz: rad); ``given``: a None sigma is one not known (:func:`cell`);
    ``constrained``: the components an equality constraint sets, printed as
    ``value (constraint)``: their sigma in the problem's frame is 0, while ``std`` is the right
    perturbation's, along the child's axes, which the other components move (T_ba.z set:
    0.16 um from a 0.3 deg tilt on the bundled arm)."""
    rpy = np.asarray(lie.rotation_to_rpy(T[:3, :3]), dtype=float).ravel()
    values = [*(1e3 * T[:3, 3]), *(DEG * rpy)]
    scales = [1e3] * 3 + [DEG] * 3
    return [held(float(v), "constraint") if c in constrained
            else cell(float(v), _scaled(s, k), given)
            for c, v, s, k in zip(POSE_COMPONENTS, values, std, scales, strict=True)]


def _constrained(solved: Solved, name: str) -> frozenset[str]:
    """The components of the block ``name`` that an equality ``[[constraints]]`` sets."""
    return frozenset(c.target.partition(".")[2] for c in solved.spec.constraints
                     if c.lower == c.upper and c.target.partition(".")[0] == name)


def _rows(solved: Solved) -> tuple[list[list[str]], list[list[str]], bool]:
    """The transforms' rows, the other estimates' rows, and whether a sigma is unknown."""
    transforms: list[list[str]] = []
    others: list[list[str]] = []
    unknown = False
    for name, est in solved.estimates.entries():
        rows = _estimate_rows(solved, name, est)
        if rows is None:
            continue
        kind, lines = rows
        (transforms if kind == "transform" else others).extend(lines)
        unknown |= any("(no sigma)" in c for line in lines for c in line)
    return transforms, others, unknown


def _estimate_rows(solved: Solved, name: str,
                   est: Estimate) -> tuple[str, list[list[str]]] | None:
    label = escape(name)
    where = escape(_frames(solved, name) or "-")
    if isinstance(est, TransformEstimate):
        return "transform", [[label, where, *_pose_cells(est.T, est.std,
                                                         constrained=_constrained(solved, name))]]
    if isinstance(est, ZeroPoseEstimate):
        T = np.asarray(lie.transform(
            lie.quat_xyzw_to_rotation(np.asarray(est.orientation_xyzw, dtype=float)),
            np.asarray(est.position, dtype=float)), dtype=float)
        return "transform", [[label, where, *_pose_cells(T, est.std, given=True)]]
    if isinstance(est, PlacementsEstimate):
        return "transform", [[escape(f"{name}.{joint}"), escape(f"origin of joint {joint}"),
                              *_pose_cells(T.T, T.std)] for joint, T in est.joints.items()]
    if isinstance(est, VectorEstimate):
        scale, unit = _display(est.unit)
        if scale == 1e3 and set(est.names) <= {"x", "y", "z"}:
            by = dict(zip(est.names, zip(est.value, est.std, strict=True), strict=True))
            xyz = [cell(1e3 * by[c][0], _scaled(by[c][1], 1e3)) if c in by else "-"
                   for c in "xyz"]
            return "transform", [[label, where, *xyz, "-", "-", "-"]]
        text = ", ".join(f"{escape(c)} {cell(scale * v, _scaled(s, scale))} {unit}"
                         for c, v, s in zip(est.names, est.value, est.std, strict=True))
        return "other", [[label, where, text]]
    if isinstance(est, ScalarEstimate):
        scale, unit = _display(est.unit)
        return "other", [[label, where, f"{cell(scale * est.value, _scaled(est.std, scale))}"
                                        + (f" {unit}" if unit else "")]]
    if isinstance(est, QuaternionEstimate):
        rpy = DEG * np.asarray(lie.rotation_to_rpy(
            lie.quat_xyzw_to_rotation(np.asarray(est.xyzw, dtype=float))), dtype=float).ravel()
        quat = ", ".join(f"{v:.6f}" for v in est.xyzw)
        return "other", [[label, where, "roll, pitch, yaw " + ", ".join(
            f"{v:.{FIXED_DECIMALS}f}" for v in rpy) + f" deg (quat_xyzw {quat}); 1-sigma: "
            "see the Estimates section"]]
    if isinstance(est, NumberEstimate):
        return "other", [[label, where, significant(est.value, 4)]]
    return None  # names, the base-parameter reduction: in their own sections


def _zero_pose_line(solved: Solved, name: str, zero: ZeroPoseEstimate) -> str:
    """The zero pose as zero_pose.yaml writes it: position (m) and quaternion (x, y, z, w),
    under vicon_bridge's subject and segment."""
    frame = solved.frames.get(name)
    under = (f" under {frame.vicon_subject}/{frame.vicon_segment}/zero_pose"
             if isinstance(frame, ZeroPoseFrame) else "")
    position = ", ".join(f"{v:.6f}" for v in zero.position)
    quat = ", ".join(f"{v:.6f}" for v in zero.orientation_xyzw)
    return (f"<p>{escape(name)} as zero_pose.yaml writes it{escape(under)}: position "
            f"[{position}] m, orientation (x, y, z, w) [{quat}].</p>")


def _display(unit: str) -> tuple[float, str]:
    """The display scale and unit of an SI unit (m: mm, rad: deg)."""
    if unit == "m":
        return 1e3, "mm"
    if unit == "rad":
        return DEG, "deg"
    return 1.0, unit


def status_reason(solved: Solved, status: str, weak: Sequence[str]) -> str:
    """Why the status is what it is: which solve failed which test (suspect), the weak
    components or directions (``weak``, by solve), or that every test passed (ok)."""
    reasons = []
    for solve, result in solved.results.items():
        q = fit_quality(result)
        if q.status == "suspect":
            reasons.append(f"{solve}: {q.test}")
    if solved.uses_suspect:
        reasons.append("a problem it uses is suspect")
    if status == "suspect":
        return "; ".join(reasons) or "a solve failed its fit-quality test"
    if status == "weak":
        return "; ".join(weak)
    if not solved.results:
        return "nothing solved here: computed from the given values or a used problem's"
    untested = [s for s, r in solved.results.items() if fit_quality(r).range is None]
    text = "every solve's chi2 inside its two-sided 99.9 % range, every component determined"
    if untested:
        text += " (chi2 not tested: " + ", ".join(untested) + ")"
    return text


def calibration_section(solved: Solved, outputs: Sequence[str], table: TableFn) -> str:
    """The section's tables (module docstring); ``table(header, rows, left)`` draws one."""
    transforms, others, unknown = _rows(solved)
    parts = []
    if transforms:
        parts.append(table(TRANSFORM_HEADER, transforms, 2))
        parts.append('<p class="note">Each transform is the child frame in the parent; '
                     "roll, pitch, yaw as URDF (R = Rz(yaw) Ry(pitch) Rx(roll)); beside each "
                     "value the 1-sigma of the right perturbation's component (x, y, z, rx, "
                     "ry, rz), to the digits it justifies." + (
                         " \"(no sigma)\": the value was given without an uncertainty."
                         if unknown else "") + "</p>")
    if others:
        parts.append(table(OTHER_HEADER, others, 3))
    parts += [_zero_pose_line(solved, name, est) for name, est in solved.estimates.entries()
              if isinstance(est, ZeroPoseEstimate)]
    rows = [[f"<code>{escape(f)}</code>", escape(DESTINATIONS.get(f, "-"))] for f in outputs]
    if rows:
        parts.append("<h3>Where the files go</h3>" + table(("file", "where it goes"), rows, 2))
    return "".join(parts)


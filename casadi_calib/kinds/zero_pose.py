"""``kind = "zero_pose"``: the vicon_bridge zero pose ``T_wv^0 = T_vr^-1 Z_0`` of any tracked
model (note sec. 2), from its calibrated ``T_vr`` or re-written from a base problem's."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib.calibrations import ZeroPose
from casadi_calib.calibrations.validation import NotValidated
from casadi_calib.calibrations.zero_pose import zero_pose
from casadi_calib.engine import Constraint
from casadi_calib.errors import ProblemError
from casadi_calib.kinds import common
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses, exports_of
from casadi_calib.problem_file.declarations import (
    Empty,
    ErrorAt,
    Key,
    Noise,
    Pose,
    PoseValue,
    ProblemSpec,
    Use,
)
from casadi_calib.records.estimates import Estimates, ZeroPoseEstimate
from casadi_calib.records.exports import exports_as


@dataclass(frozen=True)
class ZeroPoseEstimates(Estimates):
    """What a zero_pose problem gives: vicon_bridge's zero pose of the model."""

    zero_pose: ZeroPoseEstimate

    def headline(self) -> str:
        return "; ".join(common.headline_zero_pose(self.zero_pose))

TOOL_T_VR = ((0.012, -0.004, 0.153), (0.0, 0.0, 0.7071067811865476, 0.7071067811865476))
"""The example: the tool's frame {r} in its Vicon model {v} (m; x, y, z, w), as a CAD drawing
would give it."""


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    xyz, quat = TOOL_T_VR
    return "\n".join([
        'kind = "zero_pose"',
        'description = "vicon_bridge zero pose of the tool model from its CAD offset"',
        "",
        "[options]",
        "# the tool frame {r} in the Vicon tool model {v}: xyz (m), quat_xyzw",
        f"T_vr = {{ xyz = {list(xyz)!r}, quat_xyzw = {list(quat)!r} }}",
        "",
        "[outputs]",
        'vicon_subject = "tool"',
        'vicon_segment = "tool"',
    ]) + "\n"


@dataclass(frozen=True)
class ZeroPoseOptions(common.ActiveZeroPose):
    """``[options]`` of a zero_pose problem."""

    T_vr: PoseValue | None
    """The tracked frame {r} in the Vicon model frame {v}, ``(xyz m, quat_xyzw)``; ``None``
    with ``[uses] base``."""


ZeroPoseSpec = ProblemSpec[Empty, Empty, ZeroPoseOptions, Noise, common.ViconNames, None]


class ZeroPoseKind(Kind):
    name = "zero_pose"
    summary = ("the vicon_bridge zero pose `T_wv^0 = T_vr^-1 Z_0` of any tracked model (sec. 2), "
               "from its calibrated `T_vr` given in `[options]`, or re-written from a `base` "
               "problem's")
    keys = {
        "options": (
            Key("T_vr", Pose(), None,
                "the tracked frame {r} in the Vicon model frame {v} (m; unit quaternion x, y, z, "
                "w), e.g. from CAD or another calibration; its uncertainty is reported as not "
                "known", "m, quaternion", doc_default="-"),
            Key("active_zero_pose", Pose(), None,
                "the zero pose vicon_bridge applied when `T_vr` was determined (`T_vr` is then "
                "relative to the frame it published; with `T_vr` only)", "m, quaternion",
                doc_default="identity"),
        ),
        "outputs": common.VICON_NAMES,
    }
    settings = {"options": ZeroPoseOptions, "outputs": common.ViconNames}
    uses = (Use("base", ("base", "base_centre"), "the base zero pose to write (instead of "
                "`T_vr`)", " (with [uses] yaw)"),)
    outputs = ("zero_pose.yaml", "zero_pose.launch")
    example = Example({}, (), _example)

    def validate(self, spec: ZeroPoseSpec, error: ErrorAt) -> None:
        if ("base" in spec.uses) == (spec.options.T_vr is not None):
            raise error("options", "T_vr", "give the model's calibrated pose [options] "
                        "T_vr = { xyz, quat_xyzw } or [uses] base, exactly one")
        if "base" in spec.uses and spec.options.active_zero_pose is not None:
            raise error("options", "active_zero_pose",
                        "with [uses] base, the base problem's own active zero pose applies")

    def solve(self, spec: ZeroPoseSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        """Note sec. 2: ``T_wv^0 = T_vr^-1`` (composed with the zero pose active while
        recording), from a given ``T_vr`` or from the base problem this one uses."""
        solved = Solved(spec)
        solved.validation["zero_pose"] = NotValidated(
            "no recording: the zero pose follows from a given T_vr or a used problem",
            reason_last=True)
        if "base" in uses:
            used = exports_as(exports_of(uses["base"]), BaseExports, "base").zero_pose
            if used is None:
                raise ProblemError(f"{spec.path}: [uses] base: {spec.uses['base']} gives no "
                                   "zero pose (it needs [uses] yaw)")
            solved.estimates = ZeroPoseEstimates(common.add_zero_pose(solved, used))
            solved.exports = BaseExports(zero_pose=used)
            return solved
        T_vr = common.pose_matrix(spec.options.T_vr)
        zero = zero_pose(T_vr, active_zero_pose=common.active_zero_pose(spec))
        # A T_vr given as numbers carries no uncertainty: its sigma is unknown, not zero.
        unknown = ZeroPose(zero.T, np.full((6, 6), np.nan))
        solved.estimates = ZeroPoseEstimates(
            common.add_zero_pose(solved, unknown, std_known=False))
        solved.exports = BaseExports(zero_pose=unknown)
        return solved


KIND = ZeroPoseKind()

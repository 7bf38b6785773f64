"""``kind = "base"``: the base's forward direction and centre of rotation together, and its
Vicon zero pose (note secs. 2, 3.1, 3.2), from a rotation and a drive recording."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from casadi_calib.calibrations.planar import EngineFit
from casadi_calib.engine import Constraint
from casadi_calib.kinds import common
from casadi_calib.kinds.base_centre import (
    CENTRE_OPTIONS,
    ROTATION_BAGS,
    ZERO_POSE_FILES,
    CentreOptions,
    centre_estimates,
    centre_picture,
    example_options,
    finish_base,
    rotation_samples,
    solve_centre,
)
from casadi_calib.kinds.base_yaw import (
    DRIVE_BAGS,
    DRIVE_JOINTS,
    TIME_OFFSET,
    YAW_OPTIONS,
    YawOptions,
    check_offset,
    drive_samples,
    example_data,
    example_noise_and_outputs,
    solve_yaw,
    yaw_estimate,
    yaw_export,
)
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses
from casadi_calib.problem_file.declarations import AnySpec, Empty, ErrorAt, ProblemSpec
from casadi_calib.records.estimates import (
    Estimates,
    ScalarEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.frames import Picture
from casadi_calib.records.solved import SolveArrays


@dataclass(frozen=True)
class BaseEstimates(Estimates):
    """What a base problem estimates: the forward direction ``theta_vb`` (rad), the centre of
    rotation ``r_v_bv`` in the Vicon model {v} and where the base turned, ``r_w_bw`` (m), and
    vicon_bridge's zero pose."""

    theta_vb: ScalarEstimate
    r_v_bv: VectorEstimate
    r_w_bw: VectorEstimate
    zero_pose: ZeroPoseEstimate | None = None

    def headline(self) -> str:
        return "; ".join(common.headline_yaw(self.theta_vb)
                         + common.headline_centre(self.r_v_bv))

    def picture(self, arrays: Mapping[str, object]) -> Picture | None:
        return centre_picture(self.r_v_bv, self.r_w_bw, arrays, self.theta_vb.value)


@dataclass(frozen=True)
class BaseArrays(SolveArrays):
    """What a base problem's solves were (``solved.arrays["base"]``): the yaw's and the
    centre's engine problems with their weighted samples and nominal values, for a joint
    problem (:mod:`casadi_calib.kinds.whole_robot`) to solve them again with the arm."""

    yaw: EngineFit
    centre: EngineFit


@dataclass(frozen=True)
class BaseOptions(CentreOptions, YawOptions):
    """``[options]`` of the base: the centre's and the yaw's."""


BaseSpec = ProblemSpec[common.RecordingData, Empty, BaseOptions, common.PoseNoise,
                       common.ZeroPoseOutputs, None]


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    lines = [
        'kind = "base"', 'description = "simulated base calibration (casadi-calib)"',
        "", *example_data(bags, ["rotation_bags", "drive_bags"]),
        f'base_topic = "{common.EXAMPLE_BASE_TOPIC}"',
        f'joints_topic = "{common.EXAMPLE_JOINTS_TOPIC}"',
        *example_options(truth), *example_noise_and_outputs(True),
    ]
    return "\n".join(lines) + "\n"


class BaseKind(Kind):
    name = "base"
    summary = "both, and the base's Vicon zero pose (sec. 2)"
    bags = (ROTATION_BAGS, DRIVE_BAGS)
    keys = {
        "data": (common.base_topic(True), DRIVE_JOINTS, TIME_OFFSET, common.STAMPS),
        "options": (*CENTRE_OPTIONS, *YAW_OPTIONS),
        "noise": common.POSE_NOISE,
        "outputs": (common.output_names(("T_vb",)), *common.VICON_NAMES),
    }
    settings = {"data": common.RecordingData, "options": BaseOptions, "noise": common.PoseNoise,
                "outputs": common.ZeroPoseOutputs}
    provides = ("base",)
    outputs = ("calibration.yaml", *ZERO_POSE_FILES)
    verified = ("theta_vb", "r_v_bv", "zero_pose")
    outputs_note = "`calibration.yaml` (`T_vb`), `zero_pose.yaml`, `zero_pose.launch`"
    example = Example({"rotation_bags": "base_rotation", "drive_bags": "base_drive"}, (),
                      _example)

    def validate(self, spec: AnySpec, error: ErrorAt) -> None:
        check_offset(spec, error)

    def samples(self, spec: BaseSpec) -> dict[str, Any]:
        return {"drive": drive_samples(spec), "rotation": rotation_samples(spec)}

    def solve(self, spec: BaseSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        solved = Solved(spec)
        yaw = solve_yaw(spec, solved, drive_samples(spec), validate)
        centre = solve_centre(spec, solved, rotation_samples(spec), validate)
        zero, exports = finish_base(spec, solved, centre, yaw)
        if yaw.fit is not None and centre.fit is not None:
            solved.arrays["base"] = BaseArrays(yaw.fit, centre.fit)
        exports.yaw = yaw_export(yaw)
        solved.exports = exports
        solved.estimates = BaseEstimates(yaw_estimate(yaw), *centre_estimates(centre),
                                         zero_pose=zero)
        return solved


KIND = BaseKind()

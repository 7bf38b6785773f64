"""``kind = "base_yaw"``: the base's forward direction ``theta_vb`` in its Vicon model {v}
(note sec. 3.2, eq. 3) from straight drives."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import BaseYaw, calibrate_base_yaw
from casadi_calib.calibrations.validation import (
    HeldOut,
    NotValidated,
    chi2_per_dof,
    cross_validate,
    summary,
)
from casadi_calib.engine import Constraint, Result
from casadi_calib.io import BaseDriveSamples, base_drive_samples
from casadi_calib.io.drives import drive_covariances
from casadi_calib.kinds import common
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses
from casadi_calib.outputs.calibration_files import write_calibration_yaml
from casadi_calib.problem_file.declarations import (
    ANGLE,
    REQUIRED,
    AnySpec,
    Bags,
    Empty,
    ErrorAt,
    Key,
    Number,
    ProblemSpec,
    Text,
    TimeOffset,
)
from casadi_calib.records.estimates import Estimates, FloatArray, ScalarEstimate, finite
from casadi_calib.records.exports import Exports
from casadi_calib.records.frames import FramePair, Picture
from casadi_calib.records.solved import SolveArrays

DRIVE_BAGS = Key("drive_bags", Bags(), REQUIRED, "the drive recording's bag files",
                 missing="the recording's bag files (relative to this file)")
TIME_OFFSET = Key("time_offset", TimeOffset(), 0,
                  "mocap stamps minus joint stamps (vicon_bridge latency)", "s")
DRIVE_JOINTS = common.joints_topic(
    False, "`sensor_msgs/JointState` of the wheels: drives are where they turn (without it, the "
    "steady Vicon segments between stops)",
)
YAW_OPTIONS = (
    Key("frame", Text(("body", "world")), "body", "frame of the drive command"),
    Key("command_direction", Number(within=ANGLE), 0.0,
        "commanded direction of motion in that frame (0 = along x)", "rad"),
)


@dataclass(frozen=True)
class YawOptions:
    """``[options]`` of the yaw (:data:`YAW_OPTIONS`)."""

    frame: Literal["body", "world"]
    """The frame the drives were commanded in."""
    command_direction: float
    """The commanded direction of motion in that frame (rad; 0: along x)."""


YawSpec = ProblemSpec[common.RecordingData, object, YawOptions, common.PoseNoise, object, object]
"""A problem solving the yaw: a base_yaw or a base problem."""
BaseYawSpec = ProblemSpec[common.RecordingData, Empty, YawOptions, common.PoseNoise,
                          common.TransformNames, None]


def drive_samples(spec: YawSpec) -> BaseDriveSamples:
    """The straight drives of the problem's drive recording."""
    s = common.read_base(spec, "drive_bags")
    samples = base_drive_samples(
        s["base"], s.get("q"), config=common.static_config(spec),
        time_offset_ns=spec.time_offset, sigma_position=common.pose_sigmas(spec)[0],
    )
    common.require_noise(spec, samples.static.noise, "data.base_topic", s["base"])
    return samples


def held_out_yaw(spec: YawSpec, drives: list[np.ndarray], yaw: BaseYaw,
                 covariances: Sequence[np.ndarray] | None = None) -> HeldOut | NotValidated:
    """Leave-one-drive-out (deg): each drive's own direction ``theta_k`` (the yaw fitted to it
    alone) less the yaw fitted to the other drives, against ``std_k^2 + std_in^2``; the fits
    weighted as the full one (``covariances`` per drive, or the file's sigmas)."""
    sigma_p, sigma_r = common.pose_sigmas(spec)
    options: dict[str, Any] = {"frame": spec.options.frame,
               "command_direction": spec.options.command_direction,
               "sigma_position": sigma_p, "sigma_rotation": sigma_r, "loss": common.loss(spec),
               "gate": "off"}
    if len(drives) < 2:
        return NotValidated("one drive: nothing to hold out")

    def cov(indices: Any) -> list[np.ndarray] | None:
        return None if covariances is None else [covariances[i] for i in indices]

    def fit(held_in: np.ndarray) -> BaseYaw:
        return calibrate_base_yaw([drives[i] for i in held_in], covariances=cov(held_in),
                                  **options)

    def predict(fitted: BaseYaw, out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        own = [calibrate_base_yaw([drives[i]], covariances=cov([i]), **options) for i in out]
        e = np.array([[float(np.angle(np.exp(1j * (o.theta_vb - fitted.theta_vb))))]
                      for o in own])
        return e, np.array([[[o.std**2 + fitted.std**2]] for o in own])

    method, errors, covs, skipped = cross_validate(len(drives), fit, predict)
    if method.startswith("leave-one"):
        method = "leave-one-drive-out"
    return summary(method, errors, covs, skipped,
                   {"direction": ((0,), float(np.degrees(1.0)), "deg")}, ("theta_vb",),
                   chi2_per_dof(yaw.result))


@dataclass(frozen=True)
class YawExport:
    """The yaw a base_yaw problem gives a base_centre problem: ``theta_vb`` and its 1-sigma
    (rad)."""

    theta_vb: float
    std: float


@dataclass
class YawExports(Exports):
    """What a base_yaw problem exports (role ``yaw``)."""

    yaw: YawExport | None = None


@dataclass(frozen=True)
class BaseYawEstimates(Estimates):
    """What a base_yaw problem estimates: the base's forward direction ``theta_vb`` in its
    Vicon model {v} (rad)."""

    theta_vb: ScalarEstimate

    def headline(self) -> str:
        return "; ".join(common.headline_yaw(self.theta_vb))

    def picture(self, arrays: Mapping[str, object]) -> Picture | None:
        return yaw_picture(self.theta_vb.value, arrays)


def yaw_estimate(yaw: BaseYaw) -> ScalarEstimate:
    """``theta_vb`` (rad) and its 1-sigma (None: undetermined)."""
    return ScalarEstimate(float(yaw.theta_vb), finite(yaw.std), "rad")


def yaw_export(yaw: BaseYaw) -> YawExport:
    return YawExport(float(yaw.theta_vb), float(yaw.std))


def solve_yaw(spec: YawSpec, solved: Solved, samples: BaseDriveSamples,
              validate: bool = True) -> BaseYaw:
    """The yaw from the problem's drives, into ``solved`` (result, noise, samples, time offset,
    validation: leave-one-drive-out, or with ``validate`` False none, :func:`common.not_asked`);
    the caller makes its estimate and export (:func:`yaw_estimate`, :func:`yaw_export`)."""
    sigma_p, sigma_r = common.pose_sigmas(spec)
    covariances = None if common.hand_noise(spec) else drive_covariances(samples)
    yaw = calibrate_base_yaw(
        list(samples.drives),
        frame=spec.options.frame,
        command_direction=spec.options.command_direction,
        sigma_position=sigma_p,
        sigma_rotation=sigma_r,
        loss=common.loss(spec),
        gate=spec.noise.gate,
        covariances=covariances,
        noise_dof=samples.static.noise.dof,
    )
    solved.noise["drive"] = common.noise_record(spec, {"base": samples.static.noise.summary()})
    solved.samples["drive"] = common.samples_info(samples)
    common.record_time_offset(solved, "drive", samples)
    solved.validation["yaw"] = (held_out_yaw(spec, list(samples.drives), yaw, covariances)
                                if validate else common.not_asked())
    solved.results["yaw"] = yaw.result
    solved.arrays["yaw"] = YawArrays(tuple(np.asarray(d, dtype=float) for d in samples.drives))
    return yaw


@dataclass
class YawArrays(SolveArrays):
    """The drives the yaw was solved on: per drive the poses ``T_wv`` (K, 4, 4; m) in the
    order driven."""

    drives: tuple[FloatArray, ...]


def yaw_picture(theta_vb: float, arrays: Mapping[str, object]) -> Picture | None:
    """The drives from above, in {w}: the model's origin along every drive and, at the first
    drive's first pose, the base's orientation ``C_wb = C_wv C_z(theta_vb)`` (drawn at {v}'s
    origin: the yaw alone does not place {b}), whose x should run along the drives when the
    base drove forward."""
    yaw = arrays.get("yaw")
    if not isinstance(yaw, YawArrays) or not yaw.drives or not len(yaw.drives[0]):
        return None
    first = np.array(yaw.drives[0][0], dtype=float)
    C_vb = np.asarray(lie.rpy_to_rotation(np.array([0.0, 0.0, theta_vb])), dtype=float)
    T_wb = first.copy()
    T_wb[:3, :3] = first[:3, :3] @ C_vb
    origins = np.concatenate([d[:, :3, 3] for d in yaw.drives])
    return Picture("{w}", (("{b}", T_wb),), (("{v} origins", origins),),
                   "From above, in {w}: {v}'s origin at every pose of every drive, and the "
                   "base's orientation through the calibrated yaw at the first one: its x axis "
                   "(red) runs along the drives when the base drove forward.", views=("xy",))


def check_offset(spec: AnySpec, error: ErrorAt) -> None:
    """A clock offset is estimated from the joints' motion against the mocap's."""
    if spec.time_offset == "estimate" and "joints_topic" not in spec.topics:
        raise error("data", "time_offset", '"estimate" needs joints_topic (without joints, '
                    "give the offset in seconds, e.g. 0)")


def yaw_from(export: YawExport) -> BaseYaw:
    """The yaw a base_yaw problem exported, as :func:`base_zero_pose` takes it."""
    theta, std = export.theta_vb, export.std
    return BaseYaw(cast(Result, None), theta, std, theta, ())


def example_data(bags: Mapping[str, list[str]], keys: Sequence[str]) -> list[str]:
    """The ``[data]`` lines of a simulated base example: bag keys, then its topics."""
    lines = ["[data]"] + [f"{key} = {_paths(bags[key])}" for key in keys]
    return lines


def _paths(bags: list[str]) -> str:
    return "[" + ", ".join(json.dumps(b) for b in bags) + "]"


def example_noise_and_outputs(zero_pose: bool) -> list[str]:
    lines = ["", "[noise]", common.EXAMPLE_NOISE_NOTE, "", "[outputs]"]
    if zero_pose:
        lines += ['vicon_subject = "base"', 'vicon_segment = "base"']
    return lines


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    lines = ['kind = "base_yaw"', 'description = "simulated base_yaw calibration (casadi-calib)"',
             "", *example_data(bags, ["drive_bags"]),
             f'base_topic = "{common.EXAMPLE_BASE_TOPIC}"',
             f'joints_topic = "{common.EXAMPLE_JOINTS_TOPIC}"',
             *example_noise_and_outputs(False)]
    return "\n".join(lines) + "\n"


class BaseYawKind(Kind):
    name = "base_yaw"
    summary = "the base's forward direction `theta_vb` in its Vicon model {v} (3.2, eq. 3)"
    bags = (DRIVE_BAGS,)
    keys = {
        "data": (common.base_topic(True), DRIVE_JOINTS, TIME_OFFSET, common.STAMPS),
        "options": YAW_OPTIONS,
        "noise": common.POSE_NOISE,
        "outputs": (common.output_names(("C_vb",)),),
    }
    settings = {"data": common.RecordingData, "options": YawOptions, "noise": common.PoseNoise,
                "outputs": common.TransformNames}
    provides = ("yaw",)
    outputs = ("calibration.yaml",)
    verified = ("theta_vb",)
    outputs_note = "`calibration.yaml` (`C_vb`)"
    example = Example({"drive_bags": "base_drive"}, (), _example)

    def validate(self, spec: AnySpec, error: ErrorAt) -> None:
        check_offset(spec, error)

    def samples(self, spec: BaseYawSpec) -> dict[str, Any]:
        return {"drive": drive_samples(spec)}

    def solve(self, spec: BaseYawSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        solved = Solved(spec)
        yaw = solve_yaw(spec, solved, drive_samples(spec), validate)
        solved.estimates = BaseYawEstimates(yaw_estimate(yaw))
        solved.exports = YawExports(yaw=yaw_export(yaw))
        transforms = {"C_vb": lie.transform(yaw.C_vb, np.zeros(3))}
        solved.frames["C_vb"] = FramePair("Vicon model {v} of the base", "base {b}")
        solved.writers.append(
            ("calibration.yaml", lambda p: write_calibration_yaml(
                p, transforms, names=spec.output_options.names))
        )
        return solved


KIND = BaseYawKind()

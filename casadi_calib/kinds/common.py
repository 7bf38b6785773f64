"""What several kinds share: key declarations, reading a recording, the records of samples,
noise and time offsets, zero poses passed between problems, and pieces of the summary line."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import ZeroPose
from casadi_calib.calibrations.validation import NOT_ASKED, NotValidated
from casadi_calib.engine import Loss, Result
from casadi_calib.errors import CalibWarning, DataError, warn
from casadi_calib.io import JointTopic, PoseTopic, Recording, StaticConfig
from casadi_calib.io.requests import POSE_TYPES
from casadi_calib.outputs.calibration_files import write_vicon_zero_pose
from casadi_calib.outputs.launch import write_vicon_zero_pose_launch
from casadi_calib.problem_file.declarations import (
    REQUIRED,
    AnySpec,
    Bags,
    Key,
    Names,
    Noise,
    Number,
    Pose,
    PoseValue,
    ProblemSpec,
    Range,
    Text,
)
from casadi_calib.problem_file.declarations import Topic as TopicType
from casadi_calib.records.estimates import (
    ScalarEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
    sigmas,
)
from casadi_calib.records.frames import ZeroPoseFrame
from casadi_calib.records.recording import (
    NoiseRecord,
    SamplesInfo,
    SamplingRecord,
    TimeOffsetRecord,
)
from casadi_calib.records.solved import Solved

JOINT_TYPES = ("sensor_msgs/msg/JointState",)
WRENCH_TYPES = ("geometry_msgs/msg/WrenchStamped",)

POSE_TYPES_TEXT = "TransformStamped, PoseStamped, PoseWithCovarianceStamped, Odometry"


def topic(name: str, types: tuple[str, ...], required: bool, meaning: str, doc: str = "") -> Key:
    """A ``[data]`` topic key (``doc``: the default column when optional, e.g. when it is
    required after all)."""
    return Key(
        name, TopicType(types), REQUIRED if required else None, meaning,
        missing="the topic name", doc_default=doc or (None if required else "none"),
    )


def base_topic(required: bool, doc: str = "") -> Key:
    return topic("base_topic", POSE_TYPES, required, f"the base's Vicon pose ({POSE_TYPES_TEXT})",
                 doc)


def joints_topic(required: bool, meaning: str = "") -> Key:
    return topic(
        "joints_topic", JOINT_TYPES, required,
        meaning or "`sensor_msgs/JointState`; joints must be still in static windows",
    )


BAGS_WITH_VALIDATION = (
    Key("bags", Bags(), REQUIRED, "the recording's bag files",
        missing="the recording's bag files (relative to this file)"),
    Key("validation_bags", Bags(), None,
        "a separate recording (same topics, another session: a file of `bags` or samples "
        "overlapping theirs in time are refused) predicted by the calibration, not fitted",
        doc_default="none"),
)
"""``[data]`` bags of a kind with one recording and an optional held-out one."""
SIGMA = Number(positive=True, within=Range(1e-7, 1.0))
"""A Vicon noise sigma (m or rad)."""
FROM_DATA = "from the data"
SIGMA_POSITION = Key(
    "sigma_position", SIGMA, None,
    "given: the Vicon position noise of one sample (window mean), instead of each window's "
    "covariance estimated from its messages", "m", doc_default=FROM_DATA,
)
SIGMA_ROTATION = Key(
    "sigma_rotation", SIGMA, None,
    "given: the Vicon rotation noise of one sample (window mean), as `sigma_position`", "rad",
    doc_default=FROM_DATA,
)
POSE_NOISE = (SIGMA_POSITION, SIGMA_ROTATION)
FALLBACK_POSITION, FALLBACK_ROTATION = 5e-4, 1e-3
"""Sigmas (m, rad) that stand in for a given one where a check needs a scale (the drive-length
check of the yaw) or for the one not given when only the other is."""


@dataclass(frozen=True)
class RecordingData:
    """``[data]`` of a kind that reads recordings (:data:`STAMPS`)."""

    stamps: Literal["strict", "repair"]
    """Duplicate or decreasing stamps: the topic refused, or those messages dropped (counted)."""


@dataclass(frozen=True)
class PoseNoise(Noise):
    """``[noise]`` of a kind weighting Vicon poses (:data:`POSE_NOISE`)."""

    sigma_position: float | None
    """Given: the Vicon position noise of one sample, a window mean (m); ``None``: each
    window's covariance from its messages."""
    sigma_rotation: float | None
    """Given: the Vicon rotation noise of one sample (rad), as ``sigma_position``."""


@dataclass(frozen=True)
class TransformNames:
    """``[outputs]`` of a kind writing calibration.yaml (:func:`output_names`)."""

    names: Mapping[str, str]
    """calibration.yaml's key of each transform the file renames (e.g. ``T_ba`` ->
    ``base_to_arm_transform``); the others keep their own."""


@dataclass(frozen=True)
class ViconNames:
    """``[outputs]`` of a kind writing vicon_bridge's zero pose files (:data:`VICON_NAMES`)."""

    vicon_subject: str
    vicon_segment: str


@dataclass(frozen=True)
class ZeroPoseOutputs(ViconNames, TransformNames):
    """``[outputs]`` of the base kinds writing calibration.yaml and the zero pose files."""


@dataclass(frozen=True)
class ActiveZeroPose:
    """``[options]`` of a kind writing a zero pose: the one applied while recording."""

    active_zero_pose: PoseValue | None
    """``(xyz m, quat_xyzw)`` of vicon_bridge's zero pose ``Z_0`` then; ``None``: identity."""


PoseNoiseSpec = ProblemSpec[object, object, object, PoseNoise, object, object]
"""A problem weighting Vicon poses (its other tables any kind's)."""
NoiseSpec = ProblemSpec[object, object, object, Noise, object, object]
RecordedSpec = ProblemSpec[RecordingData, object, object, object, object, object]


def hand_noise(spec: PoseNoiseSpec) -> bool:
    """Whether the file gives the Vicon noise by hand (either sigma): then its sigmas weight
    the samples; otherwise each sample's covariance estimated from the recording does."""
    return spec.noise.sigma_position is not None or spec.noise.sigma_rotation is not None


def given_sigmas(noise: Noise) -> dict[str, float]:
    """The ``[noise] sigma_*`` the file gives (m, rad, N), by key."""
    values = {f.name: getattr(noise, f.name) for f in fields(noise)}
    return {k: v for k, v in values.items() if k.startswith("sigma_") and v is not None}


def pose_sigmas(spec: PoseNoiseSpec) -> tuple[float, float]:
    """The file's sigma_position, sigma_rotation (m, rad), fallbacks for those not given."""
    p, r = spec.noise.sigma_position, spec.noise.sigma_rotation
    return (FALLBACK_POSITION if p is None else p, FALLBACK_ROTATION if r is None else r)


CONSTANT_SIGMA = 1e-9
"""m, rad: a pooled per-message sigma below this is no noise but rounding (float64 poses
round at ~1e-16 m and rad; motion capture's noise is 1e-6 or more): the messages are constant."""


def require_noise(spec: PoseNoiseSpec, estimate: Any, what: str, stream: Any) -> None:
    """Refuse a pose noise estimate from the data that cannot weight a fit: a component's
    pooled per-message sigma below :data:`CONSTANT_SIGMA`, or a covariance without a Cholesky
    factor (the engine's whitening): every message of every window the same, a logged table of
    poses replayed or a driver repeating its last value. The error names the components and the
    ``[noise]`` keys that give the noise instead; nothing to check when the file gives them."""
    if hand_noise(spec):
        return
    cov = np.asarray(estimate.cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        return  # no window at all: the window search has said so
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    still = [label for label, s in zip(estimate.labels, sd, strict=True) if s < CONSTANT_SIGMA]
    if not still:
        try:
            np.linalg.cholesky(cov)
            return
        except np.linalg.LinAlgError:
            pass
    which = f"its {', '.join(still)} never change" if still else "its components move together"
    source = getattr(stream, "source", "") or "the recording"
    topic = getattr(stream, "topic", "") or "?"
    raise DataError(
        f"{spec.path}: {what}: topic {topic} in {source}: the messages averaged into each of "
        f"the {len(estimate.n)} samples are all the same ({which}): a logged table of poses "
        "replayed, or "
        "a driver repeating its last value; no noise to estimate from the data: give [noise] "
        "sigma_position (m) and sigma_rotation (rad), the noise of one sample"
    )


def noise_record(spec: NoiseSpec, estimated: Mapping[str, Mapping[str, object]]
                 ) -> NoiseRecord:
    """result.json's ``noise``: where the weights came from, and what the recording showed."""
    given = given_sigmas(spec.noise)
    return NoiseRecord("problem file" if given else "data", given, dict(estimated))


def output_names(allowed: tuple[str, ...]) -> Key:
    """``[outputs] names``: the keys calibration.yaml writes the transforms under."""
    return Key("names", Names(allowed), {},
               "calibration.yaml's key for each transform, as the robot's xacro reads it "
               "(`xacro.load_yaml`, `${T['xyz'][0]}`)", doc_default="the transforms' own")


VICON_NAMES = (
    Key("vicon_subject", Text(), "base", "vicon_bridge's subject name in the zero pose files"),
    Key("vicon_segment", Text(), "base", "vicon_bridge's segment name in the zero pose files"),
)

ACTIVE_ZERO_POSE = Key(
    "active_zero_pose", Pose(), None,
    "the zero pose vicon_bridge applied while recording (the zero pose written is then "
    "`T_vb^-1 Z_0`; an arm problem using this one takes its base poses as recorded under the "
    "same `Z_0`)", "m, quaternion", doc_default="identity",
)


def read_base(spec: RecordedSpec, key: str) -> dict[str, Any]:
    """The base's Vicon poses (``"base"``) and, when the file names a joints topic, its
    joints (``"q"``) from recording ``key``: what the base problems read."""
    requests: dict[str, Any] = {"base": PoseTopic(spec.topics["base_topic"])}
    if "joints_topic" in spec.topics:
        requests["q"] = JointTopic(spec.topics["joints_topic"])
    return read(spec, key, requests)


def read(spec: RecordedSpec, key: str, requests: dict[str, Any],
         notes: list[str] | None = None) -> dict[str, Any]:
    """The requested streams of one of the problem's recordings (untyped: by request); with
    ``[data] stamps = "repair"`` what was dropped is a warning (and added to ``notes``)."""
    stamp: Any = spec.topics["stamp"]
    stamps = spec.data.stamps
    with Recording(spec.bags[key]) as rec:
        streams = dict(rec.read(requests, stamp=stamp, stamps=stamps))
    for note in rec.notes:
        warn(note, CalibWarning, stacklevel=2)
    if notes is not None:
        notes.extend(rec.notes)
    return streams


STAMPS = Key(
    "stamps", Text(("strict", "repair")), "strict",
    "duplicate or decreasing stamps: refuse the topic, or drop those messages with a counted "
    "warning (per topic, the first offending message)",
)


def static_config(spec: AnySpec) -> StaticConfig:
    values: dict[str, Any] = dict(spec.static)
    if "min_messages" in values:
        values["min_messages"] = int(values["min_messages"])
    return StaticConfig(**values)


def loss(spec: NoiseSpec) -> Loss:
    return Loss(spec.noise.loss, spec.noise.loss_scale)


def not_asked() -> NotValidated:
    """A solve's validation when its caller asked for none (``validate=False``: the held-out
    fits, and reading ``validation_bags``, skipped)."""
    return NotValidated(NOT_ASKED)


def samples_info(samples: Any) -> SamplesInfo:
    """result.json's ``samples`` of a recording's samples (any of ``io``'s: windows, summary,
    rejected candidates)."""
    return SamplesInfo(len(samples.windows), str(samples.summary),
                       tuple(r.reason for r in samples.rejected))


def record_time_offset(solved: Solved, name: str, samples: Any) -> None:
    """The time offset a recording's samples were cut with (s), for result.json."""
    solved.time_offsets[name] = TimeOffsetRecord(float(samples.time_offset_ns) * 1e-9,
                                                 solved.spec.time_offset == "estimate")


def pose_matrix(pose: tuple[Any, Any] | None) -> np.ndarray:
    """A declared :class:`~casadi_calib.problem_file.declarations.Pose` value as a 4x4
    (identity: none)."""
    if pose is None:
        return np.eye(4)
    xyz, quat_xyzw = pose
    C = lie.quat_xyzw_to_rotation(np.asarray(quat_xyzw))
    return np.asarray(lie.transform(C, np.asarray(xyz)))


def active_zero_pose(spec: ProblemSpec[object, object, ActiveZeroPose, object, object, object]
                     ) -> np.ndarray:
    """The zero pose vicon_bridge applied while the model was recorded (identity: raw poses)."""
    return pose_matrix(spec.options.active_zero_pose)


def add_zero_pose(solved: Solved, zero: ZeroPose, std_known: bool = True) -> ZeroPoseEstimate:
    """vicon_bridge's zero pose files and frame entry of a zero pose, and its estimate (the
    kind puts it and ``zero`` in its estimates and exports)."""
    names = solved.spec.output_options
    subject, segment = names.vicon_subject, names.vicon_segment
    solved.writers.append(
        ("zero_pose.yaml", lambda p: write_vicon_zero_pose(p, zero, subject, segment)))
    solved.writers.append(
        ("zero_pose.launch", lambda p: write_vicon_zero_pose_launch(p, zero, subject, segment)))
    solved.frames["zero_pose"] = ZeroPoseFrame(
        f"vicon_bridge's zero pose T_wv^0 of {subject}/{segment} (note sec. 2)", subject, segment)
    x, y, z = (float(v) for v in zero.position)
    qx, qy, qz, qw = (float(v) for v in zero.orientation_xyzw)
    return ZeroPoseEstimate((x, y, z), (qx, qy, qz, qw),
                            sigmas(zero.std) if std_known else (None,) * 6)


def deg(v: float | None) -> str:
    return "inf" if v is None else f"{57.29577951308232 * v:.4f}"


def mm(v: float | None) -> str:
    return "inf" if v is None else f"{1e3 * v:.2f}"


def headline_yaw(t: ScalarEstimate | None) -> list[str]:
    """The yaw ``theta_vb`` (rad, shown in deg) with its 1-sigma."""
    if t is None:
        return []
    return [f"theta_vb {deg(t.value)} ± {deg(t.std)} deg"]


def headline_centre(r_v_bv: VectorEstimate | None) -> list[str]:
    """The centre's x, y (m, shown in mm) with their 1-sigma."""
    if r_v_bv is None:
        return []
    (x, sx), (y, sy) = r_v_bv.component("x"), r_v_bv.component("y")
    return [f"r_v_bv x,y {1e3 * x:+.2f}, {1e3 * y:+.2f} ± {mm(sx)}/{mm(sy)} mm"]


def headline_zero_pose(zero: ZeroPoseEstimate | None) -> list[str]:
    """The zero pose's position (m, shown in mm)."""
    if zero is None:
        return []
    xyz = ", ".join(f"{1e3 * v:+.1f}" for v in zero.position)
    return [f"zero pose xyz [{xyz}] mm"]


EXAMPLE_BASE_TOPIC, EXAMPLE_TOOL_TOPIC = "/vicon/base/base", "/vicon/tool/tool"
EXAMPLE_JOINTS_TOPIC, EXAMPLE_WRENCH_TOPIC = "/joint_states", "/ft_sensor/wrench"
"""The topics of the simulated examples (``casadi-calib simulate``)."""
EXAMPLE_NOISE_NOTE = ("# each window's noise is estimated from its messages; sigma_position and "
                      "sigma_rotation override")


POSITION_COMPONENTS, ROTATION_COMPONENTS = ("x", "y", "z"), ("rx", "ry", "rz")


def residual_rms(result: Result) -> dict[str, float | None]:
    """result.json's ``residual_rms_mm`` / ``residual_rms_deg`` of one solve: the root mean
    square, over the included samples of every term, of the norm of the position (x, y, z;
    m, shown in mm) and rotation (rx, ry, rz; rad, shown in degrees) residual after the solve;
    ``None`` when no term has such components."""
    out: dict[str, float | None] = {}
    for key, names, scale in (("residual_rms_mm", POSITION_COMPONENTS, 1e3),
                              ("residual_rms_deg", ROTATION_COMPONENTS, 57.29577951308232)):
        squares = []
        for term in result.residuals.values():
            columns = [term.components.index(c) for c in names if c in term.components]
            if columns:
                values = np.asarray(term.raw_after)[np.asarray(term.mask, bool)][:, columns]
                squares.append(np.sum(values**2, axis=1))
        total = np.concatenate(squares) if squares else np.zeros(0)
        out[key] = scale * float(np.sqrt(np.mean(total))) if total.size else None
    return out


def sampling_headline(sampling: Mapping[str, SamplingRecord]) -> list[str]:
    """The summary line's part of result.json's ``sampling``: the estimated clock offset with
    its 1-sigma, the mode when not ``static``, and the samples' correlation in time when the
    sigmas allow for it (``g``: the variance factor, over the lag window)."""
    parts = []
    for record in sampling.values():
        if record.mode != "static":
            parts.append(f"{record.mode}: {record.samples} samples")
        c = record.correlation
        if c is not None and c.lags:
            parts.append(f"noise correlated over {1e3 * c.window_s:.0f} ms: g "
                         f"{c.inefficiency_g:.3g} (1-sigma x{c.sigma_factor:.3g}), "
                         f"kappa {c.kappa:.3g}")
        if record.time_offset_source == "estimated":
            std = record.time_offset_std_s
            text = f"clock {1e3 * record.time_offset_s:+.2f}"
            parts.append(text + (f" ± {1e3 * std:.2f} ms" if std is not None else " ms"))
    return parts

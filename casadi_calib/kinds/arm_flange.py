"""An arm problem whose end effector's pose comes from the robot's controller
(``[data] ee_topic`` or ``ee_tf``: ``T_ae``, the flange {e} in the arm's base {a}) instead of
joint states and a URDF: its keys, its checks, its samples and the flange poses' noise in the
residual's weights. ``T_ba`` and ``T_et`` are then estimated with the same residual, weighting,
gate and validation as from joints; there is no robot model to calibrate or write."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from casadi_calib.errors import DataError, silenced
from casadi_calib.io import PoseTopic, TfLookup
from casadi_calib.io.flange import flange_covariance, flange_samples
from casadi_calib.io.requests import POSE_TYPES
from casadi_calib.io.samples import ArmSamples
from casadi_calib.io.sampling import rotation_offset
from casadi_calib.kinds import common
from casadi_calib.kinds.arm_samples import ReadRecord, checked_samples
from casadi_calib.kinds.arm_samples import calibrate as solve
from casadi_calib.kinds.arm_settings import ArmSpec
from casadi_calib.problem_file.declarations import ErrorAt, Key, TfSource
from casadi_calib.records.recording import CorrelationRecord, SamplingRecord

DATA_KEYS = (
    common.topic("ee_topic", POSE_TYPES, False,
                 "instead of `joints_topic` and `[robot] urdf`: the end effector {e}'s pose in "
                 "the arm's base {a} as the controller computes it (e.g. a Franka driver's "
                 "`O_T_EE`); samples are its static windows, its noise their scatter",
                 "none"),
    Key("ee_tf", TfSource(), None, "instead of `ee_topic`: {e} in {a} from TF, "
        "`{ frame = \"ee\", reference = \"arm_base\" }`", doc_default="none"),
)
NOISE_KEYS = (
    Key("sigma_ee_position", common.SIGMA, None,
        "given: the flange pose's position noise of one sample (window mean), instead of its "
        "windows' scatter", "m", doc_default=common.FROM_DATA),
    Key("sigma_ee_rotation", common.SIGMA, None,
        "given: the flange pose's rotation noise of one sample, as `sigma_ee_position`", "rad",
        doc_default=common.FROM_DATA),
)
NO_URDF_NOTE = ("the flange poses replace the robot model: no robot_calibrated.urdf or "
                "urdf_origins.xml is written (T_ba and T_et are in calibration.yaml and the "
                "static transform launch files)")


def uses_flange(spec: ArmSpec) -> bool:
    """Whether the file reads the flange poses (``ee_topic`` or ``ee_tf``)."""
    return "ee_topic" in spec.topics or spec.data.ee_tf is not None


def validate(spec: ArmSpec, error: ErrorAt, kinematics: str) -> None:
    """The keys that go with flange poses: one source, no joints or robot model, static
    windows of pose measurements, the frames alone."""
    if "ee_topic" in spec.topics and spec.data.ee_tf is not None:
        raise error("data", "ee_tf", "give ee_topic or ee_tf, not both")
    topic = spec.topics.get("ee_topic")
    if topic is not None and topic.strip("/") in ("tf", "tf_static"):
        raise error("data", "ee_topic", f"{topic} is the TF tree, not a pose topic: use "
                    'ee_tf = { frame = "...", reference = "..." }')
    if "joints_topic" in spec.topics:
        raise error("data", "joints_topic", "not with the flange poses (ee_topic or ee_tf): "
                    "give one source of the end effector's pose")
    if spec.urdf is not None:
        raise error("robot", "urdf", "not with the flange poses (ee_topic or ee_tf): they "
                    "replace the robot model's kinematics; leave urdf out, or read joints_topic")
    for key in ("joints", "fixed_joints"):
        if f"robot.{key}" in spec.given:
            raise error("robot", key, "not with the flange poses (ee_topic or ee_tf): there "
                        "are no joint states to read")
    if kinematics != "none":
        key = "kinematics" if "options.kinematics" in spec.given else "joint_offsets"
        raise error("options", key, f'"{kinematics}" needs joint states and a robot model; '
                    'with flange poses (ee_topic or ee_tf) only kinematics = "none"')
    if spec.options.compliance != "none":
        raise error("options", "compliance", "needs joint states and a robot model (the "
                    "gravity torques); not with flange poses (ee_topic or ee_tf)")
    if spec.options.measurement != "pose":
        raise error("options", "measurement", "flange poses (ee_topic or ee_tf) are read with "
                    'a tool pose, measurement = "pose"')
    if spec.data.sampling != "static":
        raise error("data", "sampling", 'flange poses (ee_topic or ee_tf) are read in static '
                    'windows: sampling = "static"')
    if spec.joints:
        name = next(iter(spec.joints))
        raise error(f"parameters.joints.{name}", "fixed" if spec.joints[name].fixed else
                    "prior_sigma", "no joints with flange poses (ee_topic or ee_tf)")


def read_samples(spec: ArmSpec, record: ReadRecord | None = None,
                 key: str = "bags") -> ArmSamples:
    """The file's samples of recording ``key``: static windows of the flange poses, the
    tool's and the base's (topics or TF); the clock offset
    estimated, when asked, from the turning speeds of the flange and the tool
    (:func:`~casadi_calib.io.sampling.rotation_offset`, the same signal whatever ``T_ba`` and
    ``T_et``). ``record`` gets what result.json says of them."""
    if not spec.bags:
        raise DataError(f"{spec.path}: data: missing: nothing is recorded yet")
    tf = spec.data.ee_tf
    requests: dict[str, Any] = {}
    for name, source in (("tool", spec.data.tool_tf), ("base", spec.data.base_tf)):
        if source is not None:
            requests[name] = TfLookup(source[0], source[1], source[2])
        elif f"{name}_topic" in spec.topics:
            requests[name] = PoseTopic(spec.topics[f"{name}_topic"])
    requests["ee"] = (TfLookup(tf[0], tf[1], tf[2]) if tf is not None
                      else PoseTopic(spec.topics["ee_topic"]))
    notes: list[str] = []
    s = common.read(spec, key, requests, notes)
    if spec.data.tool_pose == "inverse":
        s["tool"] = s["tool"].inverted()
    base = s.get("base")
    T_base = None
    if base is not None and len(base) == 1:
        T_base, base = base.matrices()[0], None
    offset, std = spec.time_offset, None
    if offset == "estimate":
        offset, std = rotation_offset(s["ee"], s["tool"], base)
    samples = flange_samples(s["ee"], s["tool"], base, config=common.static_config(spec),
                             time_offset_ns=int(offset))
    samples = checked_samples(spec, samples, s, T_base)
    if record is not None:
        record.notes = notes
        sources = {"ee": len(s["ee"]), "tool": len(s["tool"])}
        if "base" in s:
            sources["base"] = len(s["base"])
        record.sampling = SamplingRecord(
            mode="static",
            samples=len(samples.q_a),
            messages_per_source=sources,
            time_offset_s=samples.time_offset_ns / 1e9,
            time_offset_std_s=std,
            time_offset_source=("problem file" if spec.time_offset != "estimate"
                                else "estimated"),
            time_offset_segments=[],
            summary=samples.summary,
        )
    return samples


def ee_covariance(spec: ArmSpec, samples: ArmSamples) -> np.ndarray:
    """The covariance of each sample's flange pose (N, 6, 6; m^2, m rad, rad^2): the given
    ``sigma_ee_*`` (one missing: the window's own for that part), else its windows' scatter
    (``cov_q``)."""
    cov = np.array(samples.cov_q, dtype=float).reshape(-1, 6, 6)
    given = (spec.noise.sigma_ee_position, spec.noise.sigma_ee_rotation)
    for part, sigma in zip((slice(0, 3), slice(3, 6)), given, strict=True):
        if sigma is not None:
            cov[:, part, :] = 0.0
            cov[:, :, part] = 0.0
            for i in range(part.start, part.stop):
                cov[:, i, i] = float(sigma) ** 2
    return cov


def with_flange_noise(tool_cov: np.ndarray, ee_cov: np.ndarray, T_et: np.ndarray) -> np.ndarray:
    """The tool's covariances (N, 6, 6) with the flange poses' added as the residual sees them
    at ``T_et`` (:func:`~casadi_calib.io.flange.flange_covariance`)."""
    return np.asarray(np.asarray(tool_cov, dtype=float) + flange_covariance(ee_cov, T_et),
                      dtype=float)


def calibrate(spec: ArmSpec, calibrator: Any, samples: ArmSamples, T_wb: np.ndarray | None,
              cov_T_wb: np.ndarray | None, *, hand: bool, noise_dof: float,
              model_error: Any = None, max_model_error: Any = None,
              ) -> tuple[Any, np.ndarray | None, np.ndarray | None, CorrelationRecord | None]:
    """:func:`~casadi_calib.kinds.arm_samples.calibrate` with the flange poses' noise in the
    weights: their term (:func:`with_flange_noise`) depends on ``T_et``, so a first solve
    (closed-form start, gate off, silenced) gives ``T_et`` and the second, started there, is
    weighted at it (a further pass moves ``T_et`` by a fraction of its sigma: the term is the
    flange noise rotated and levered by ``T_et``). The tool's covariances are the windows'
    (``[noise]`` sigmas when given), the flange's its windows' or ``sigma_ee_*``; the gate's
    degrees of freedom include the flange estimate's when it weighs. ``model_error``,
    ``max_model_error``: the unmodelled error per sample and its limit, as there."""

    gate, start = spec.noise.gate, spec.options.start
    ee_cov = ee_covariance(spec, samples)
    n = len(samples.q_a)
    sp, sr = common.pose_sigmas(spec)
    tool = (np.broadcast_to(np.diag([sp**2] * 3 + [sr**2] * 3), (n, 6, 6)) if hand
            else samples.cov_T_wt)
    given = (spec.noise.sigma_ee_position is not None
             or spec.noise.sigma_ee_rotation is not None)
    sd = np.sqrt(np.clip(np.diagonal(ee_cov, axis1=1, axis2=2), 0.0, None))
    if not np.any(sd >= common.CONSTANT_SIGMA):  # rounding, not noise: the URDF's own FK
        return solve(calibrator, samples, T_wb, cov_T_wb, gate=gate, initial=start,
                     hand=hand, noise_dof=noise_dof, model_error=model_error,
                     max_model_error=max_model_error)
    if not given and "flange" in samples.noise:
        noise_dof = min(noise_dof, float(samples.noise["flange"].dof))
    with silenced():
        first, _, _, _ = solve(calibrator, samples, T_wb, cov_T_wb, gate="off", initial=start,
                               hand=hand, noise_dof=math.inf, model_error=model_error,
                               max_model_error=max_model_error)
    weighted = replace(samples, cov_T_wt=with_flange_noise(tool, ee_cov, first.T_et))
    return solve(calibrator, weighted, T_wb, None if hand else cov_T_wb, gate=gate,
                 initial={"T_ba": first.T_ba, "T_et": first.T_et}, hand=False,
                 noise_dof=noise_dof, model_error=model_error, max_model_error=max_model_error)

"""What an arm problem reads from its recordings: joint states (with the coordinates held by
``fixed_joints``), the tool's and base's poses (topics or TF) or the tool's marker points, cut
into samples by ``[data] sampling`` (static windows, every mocap message, every joint-state
message) after the clock offset, and the base's poses through the used base's zero pose."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import ZeroPose, apply_zero_pose
from casadi_calib.calibrations.arm_point import PointCalibrator
from casadi_calib.calibrations.clock import ClockFit, refine_arm
from casadi_calib.calibrations.still_base import StillBase, still_base
from casadi_calib.calibrations.zero_pose import adjoint, recorded_to_raw, rezeroed_covariance
from casadi_calib.engine import Result
from casadi_calib.errors import (
    CalibError,
    CalibWarning,
    DataError,
    FitQualityWarning,
    silenced,
    warn,
)
from casadi_calib.io import ArmSamples, JointTopic, PoseTopic, arm_samples
from casadi_calib.io.bags import Recording
from casadi_calib.io.markers import read_marker_set, read_points
from casadi_calib.io.requests import TfLookup
from casadi_calib.io.sampling import (
    message_samples,
    motion_samples,
    noise_scale,
    turning,
    turning_grid,
)
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.timing import Segment, offset_change, segment_offsets, time_offset
from casadi_calib.kinds import common
from casadi_calib.kinds.arm_limits import check_joint_limits
from casadi_calib.kinds.arm_settings import ArmSpec
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.kinds.kind import Uses, exports_of
from casadi_calib.problem_file.declarations import (
    SE3_COMPONENTS,
)
from casadi_calib.records.exports import exports_as
from casadi_calib.records.recording import CorrelationRecord, OffsetSegment, SamplingRecord
from casadi_calib.robot.kinematics import evaluate_pose, forward_kinematics
from casadi_calib.robot.model import coordinate_names


def base_poses(
    samples: ArmSamples, uses: Uses
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``T_wb`` of the samples, the base's Vicon poses through the used base's zero pose, and
    the covariance of each (carried through the same re-zeroing)."""
    T_wb, cov_T_wb = samples.T_wb, samples.cov_T_wb
    if T_wb is not None and "base" in uses:
        base = exports_as(exports_of(uses["base"]), BaseExports, "base")
        # recorded under the same vicon_bridge zero pose Z_0 as the base's recordings
        active = np.eye(4) if base.active_zero_pose is None else base.active_zero_pose
        zero = used_zero_pose(base)
        T_wb = apply_zero_pose(recorded_to_raw(T_wb, active), zero)
        if cov_T_wb is not None:
            cov_T_wb = rezeroed_covariance(cov_T_wb, zero, active)
    return T_wb, cov_T_wb


def used_zero_pose(base: BaseExports) -> ZeroPose:
    """The zero pose of the base problem an arm problem uses (one that has none cannot fill
    the role ``base``: the registry's roles make it so)."""
    if base.zero_pose is None:
        raise CalibError("internal error (please report): [uses] base: the base problem "
                         "exports no zero pose")
    return base.zero_pose


@dataclass
class ReadRecord:
    """What reading an arm recording says for result.json: its sampling record (set by
    :func:`read_samples`) and the notes of what was dropped or changed."""

    sampling: SamplingRecord | None = None
    notes: list[str] = field(default_factory=list)

    def done(self) -> SamplingRecord:
        """The sampling record, once the recording was read."""
        if self.sampling is None:
            raise CalibError("internal error (please report): the arm's samples were not read")
        return self.sampling


def pose_noise_dof(samples: ArmSamples, with_base: bool) -> float:
    """The degrees of freedom of the pose noise weighting the arm's samples: the tool's
    estimate's, or the smaller of the tool's and the base's when the base poses are weighted
    too (:meth:`~casadi_calib.calibrations.arm.ArmCalibrator.solve`); ``inf`` for samples
    whose noise was not estimated from static windows."""
    dofs = [e.dof for name, e in samples.noise.items()
            if name == "tool" or name.startswith("marker ")]
    if with_base and "base" in samples.noise:
        dofs.append(samples.noise["base"].dof)
    return float(min(dofs)) if dofs else math.inf


SEPARATE = ("give a separate recording, or leave validation_bags out (the held-out folds "
            "validate the training samples)")


def separate_files(spec: ArmSpec) -> None:
    """Refuse ``[data] validation_bags`` naming a file of ``bags``, or whose bags' receive
    times overlap theirs (a copy of the training bag): checked on the files' indexes, before
    any message is read."""
    others = spec.bags.get("validation_bags", ())
    if not others:
        return
    fitted = {p.resolve() for p in spec.bags.get("bags", ())}
    for path in others:
        if path.resolve() in fitted:
            raise DataError(
                f"{spec.path}: data.validation_bags: {path} is also in data.bags: a recording "
                f"cannot validate its own calibration; {SEPARATE}")
    spans = []
    for key in ("bags", "validation_bags"):
        with Recording(spec.bags[key]) as rec:
            spans.append((int(rec.reader.start_time), int(rec.reader.end_time)))
    (a, b), (c, d) = spans
    if c <= b and a <= d:
        raise DataError(
            f"{spec.path}: data.validation_bags: recorded {c / 1e9:.3f}-{d / 1e9:.3f} s, "
            f"overlapping data.bags' {a / 1e9:.3f}-{b / 1e9:.3f} s (receive times): the same "
            f"recording or session, already fitted; {SEPARATE}")


def separate_recording(spec: ArmSpec, training: ArmSamples, other: ArmSamples) -> None:
    """Refuse ``[data] validation_bags`` that are not a separate recording: a file also in
    ``bags`` (:func:`separate_files`), or samples whose stamps overlap the training samples'
    span (the same session: a copy of the training bag, or a part of it), which the
    calibration has fitted already."""
    separate_files(spec)
    if not (len(training.windows) and len(other.windows)):
        return
    a, b = int(training.windows.min()), int(training.windows.max())
    c, d = int(other.windows.min()), int(other.windows.max())
    if c <= b and a <= d:
        raise DataError(
            f"{spec.path}: data.validation_bags: its samples span {c / 1e9:.3f}-{d / 1e9:.3f} s, "
            f"overlapping the training samples' {a / 1e9:.3f}-{b / 1e9:.3f} s (stamps): the "
            f"same recording or session, already fitted; {SEPARATE}")


def nominal_fk(model: Any, spec: ArmSpec) -> Callable[[np.ndarray], np.ndarray]:
    """``T_ae(q)`` (N, 4, 4) of the model as the URDF gives it, for coordinates ``q`` (N, nv):
    CasADi's virtual machine over the rows (:func:`evaluate_pose`), nothing compiled."""
    T_ae = forward_kinematics(model, spec.robot.ee, base=spec.robot.arm_base)
    return lambda q: evaluate_pose(T_ae, np.asarray(q, dtype=float).reshape(-1, int(model.nv)))


def read_samples(spec: ArmSpec, model: Any, record: ReadRecord | None = None,
                 fk: Callable[[np.ndarray], np.ndarray] | None = None,
                 key: str = "bags") -> ArmSamples:
    """The file's samples (``[data] sampling``) of recording ``key``, the model's full
    coordinates in ``q_a``; ``record`` gets what result.json says of them. A recorded joint
    beyond its URDF position limit is a warning (:mod:`~casadi_calib.kinds.arm_limits`).

    ``fk`` (``T_ae`` (N, 4, 4) of coordinates (N, nv)) aligns the clocks by the turning speed
    (:func:`~casadi_calib.io.sampling.rotation_offset`); without it, the model's nominal forward
    kinematics does (:func:`nominal_fk`), so that every caller (a solve, ``check``, a script's
    ``Kind.samples``) cuts the same samples and sees the same clock-jump check."""
    if not spec.bags:
        raise DataError(f"{spec.path}: data: missing: nothing is recorded yet (a plan: "
                        f"casadi-calib plan {spec.path.name} --out DIR)")
    separate_files(spec)
    coordinates = coordinate_names(model)
    fixed = spec.robot.fixed_joints
    names = list(spec.robot.joints) or [c for c in coordinates if c not in fixed]
    requests: dict[str, Any] = {"q": JointTopic(spec.topics["joints_topic"], names)}
    point = spec.options.measurement == "point"
    poses = (("base", spec.data.base_tf),) if point else (
        ("tool", spec.data.tool_tf), ("base", spec.data.base_tf))
    for name, tf in poses:
        if tf is not None:
            requests[name] = TfLookup(tf[0], tf[1], tf[2])
        elif f"{name}_topic" in spec.topics:
            requests[name] = PoseTopic(spec.topics[f"{name}_topic"])
    notes: list[str] = []
    s = common.read(spec, key, requests, notes)
    if not point and spec.data.tool_pose == "inverse":
        s["tool"] = s["tool"].inverted()  # the target in the camera: the camera in the target
    markers: list[PoseStream] = []
    if point:
        marker_notes: list[str] = []
        markers = marker_streams(spec, key, marker_notes)
        s["tool"] = markers[0]
        for note in marker_notes:
            warn(note, CalibWarning, stacklevel=2)
        notes += marker_notes
    joints = s["q"]
    for note in check_joint_limits(joints, model):  # the URDF, the joint names, the units
        warn(note, CalibWarning, stacklevel=2)
        notes.append(note)
    if fk is None and not point:
        fk = nominal_fk(model, spec)
    if fixed:
        # the held coordinates join the read ones, in the model's order, standing still
        free = [c for c in coordinates if c not in fixed]
        read = [free.index(c) if c in free else -1 for c in coordinates]
        q = np.array([fixed.get(c, 0.0) for c in coordinates]) * np.ones((len(joints), 1))
        v = None if joints.velocity is None else np.zeros_like(q)
        for j, i in enumerate(read):
            if i >= 0:
                q[:, j] = joints.position[:, i]
                if v is not None and joints.velocity is not None:
                    v[:, j] = joints.velocity[:, i]
        joints = replace(joints, names=tuple(coordinates), position=q, velocity=v)
    base, T_base = s.get("base"), None
    if base is not None and len(base) == 1:
        # a static TF path (/tf_static): the one pose holds for the whole recording
        T_base, base = base.matrices()[0], None
    config = common.static_config(spec)
    mode = spec.data.sampling
    offset, std = spec.time_offset, None
    if offset == "estimate" and fk is not None and not point:
        # the turning speed of T_ae(q) against the tool's: the same signal, whatever T_ba and
        # T_et (a joint speed against the tool's speed differ in shape along each move, which
        # moved the bundled arm's offset by 2.6 ms, 2.7 of its reported sigma)
        fk_ae = PoseStream(joints.t_ns, np.zeros((len(joints), 3)), np.asarray(
            lie.rotation_to_quat_xyzw(fk(joints.position)[:, :3, :3])).reshape(-1, 4),
            topic=joints.topic, source=joints.source)
        # rotation_offset's two turning streams and their speeds on its grid once: the
        # segments below are cut from that grid, not interpolated again per segment
        # (tests/kinds/test_arm_samples.py: within 0.1 of their sigma of their own grid's)
        fk_turning, tool_turning = turning(fk_ae), turning(s["tool"], base)
        grid = turning_grid(fk_turning, tool_turning)
        offset, std = grid.offset()

        def estimate(lo: int, hi: int) -> tuple[int, float | None]:
            return grid.part(fk_turning.between(lo, hi), tool_turning.between(lo, hi))
    elif offset == "estimate":
        offset, std = time_offset(joints, s["tool"])

        def estimate(lo: int, hi: int) -> tuple[int, float | None]:
            return time_offset(joints.between(lo, hi), s["tool"].between(lo, hi),
                               leverage=True)
    segments: list[Segment] = []
    if spec.time_offset == "estimate":
        # the offset of each part too: a clock that jumps mid-recording is named, not averaged
        origin = int(joints.t_ns[0])
        segments = segment_offsets(estimate, joints, max(origin, int(s["tool"].t_ns[0])),
                                   min(int(joints.t_ns[-1]), int(s["tool"].t_ns[-1])))
        change = offset_change(segments, origin)
        if change:
            note = f"{joints.source}: topics {joints.topic} and {s['tool'].topic}: {change}"
            warn(note, CalibWarning, stacklevel=2)
            notes.append(note)

    def sampled(tool: PoseStream) -> ArmSamples:
        if mode == "motion":
            return motion_samples(joints, tool, base, int(offset), config)
        if mode == "messages":
            return message_samples(joints, tool, base, int(offset), config)
        return arm_samples(joints, tool, base, config=config, time_offset_ns=offset)

    if len(markers) > 1:
        samples = stacked_markers([sampled(m) for m in markers], marker_names(spec))
    else:
        samples = sampled(s["tool"])
    samples = checked_samples(spec, samples, s, T_base, require_noise=not point)
    if record is not None:
        record.notes = notes
        sources = {"joints": len(s["q"]), "tool": len(s["tool"])}
        if "base" in s:
            sources["base"] = len(s["base"])
        explicit = spec.time_offset != "estimate"
        record.sampling = SamplingRecord(
            mode=mode,
            samples=len(samples.q_a),
            messages_per_source=sources,
            time_offset_s=samples.time_offset_ns / 1e9,
            time_offset_std_s=std,
            time_offset_source="problem file" if explicit else "estimated",
            time_offset_segments=[
                OffsetSegment((g.start_ns - int(joints.t_ns[0])) / 1e9,
                              (g.stop_ns - int(joints.t_ns[0])) / 1e9,
                              None if g.offset_ns is None else g.offset_ns / 1e9, g.std_s)
                for g in segments],
            summary=samples.summary,
        )
    return samples


def marker_names(spec: ArmSpec) -> tuple[str, ...]:
    """The markers of a point measurement: ``[data] tool_markers``, the topics of
    ``tool_topics``, else the one marker (``tool_marker``, or ``"marker"``)."""
    names = spec.data.tool_markers or spec.data.tool_topics
    if names:
        return tuple(names)
    return (spec.data.tool_marker or "marker",)


def marker_streams(spec: ArmSpec, key: str, notes: list[str]) -> list[PoseStream]:
    """The point measurement's streams of recording ``key``, one per marker
    (:func:`marker_names`): the named markers of ``tool_topic`` (Markers), each topic of
    ``tool_topics`` (PointStamped or Markers' one unlabelled marker), or ``tool_topic``'s one
    marker."""
    stamp, stamps = spec.topics["stamp"], spec.data.stamps
    with Recording(spec.bags[key]) as rec:
        if spec.data.tool_markers:
            return read_marker_set(rec, spec.topics["tool_topic"],
                                   list(spec.data.tool_markers), stamp=stamp,
                                   stamps=stamps, notes=notes)
        if spec.data.tool_topics:
            streams = []
            for topic in spec.data.tool_topics:
                try:
                    streams.append(read_points(rec, topic, None, stamp=stamp, stamps=stamps,
                                               notes=notes))
                except DataError as err:
                    raise DataError(f"data.tool_topics: {err}") from err
            return streams
        return [read_points(rec, spec.topics["tool_topic"], spec.data.tool_marker,
                            stamp=stamp, stamps=stamps, notes=notes)]


def stacked_markers(parts: list[ArmSamples], names: tuple[str, ...]) -> ArmSamples:
    """Several markers' samples as one set, grouped by marker in ``names``' order, ``marker``
    each sample's index; ``noise["tool"]`` is the first marker's, ``noise["marker <name>"]``
    each marker's (:func:`pose_noise_dof` takes the smallest)."""
    first = parts[0]

    def stack(name: str) -> Any:
        values = [getattr(p, name) for p in parts]
        return None if values[0] is None else np.concatenate(values)

    noise = {**first.noise, **{f"marker {n}": p.noise["tool"]
                               for n, p in zip(names, parts, strict=True)}}
    return replace(
        first, windows=stack("windows"), q_a=stack("q_a"), q_std=stack("q_std"),
        T_wt=stack("T_wt"), cov_wt=stack("cov_wt"), T_wb=stack("T_wb"), cov_wb=stack("cov_wb"),
        n_joints=stack("n_joints"), n_tool=stack("n_tool"),
        rejected=tuple(r for p in parts for r in p.rejected),
        summary="; ".join(f"marker {n}: {p.summary}" for n, p in zip(names, parts, strict=True)),
        cov_T_wt=stack("cov_T_wt"), cov_T_wb=stack("cov_T_wb"), cov_q=stack("cov_q"),
        noise=noise, q_rate=stack("q_rate"),
        marker=np.concatenate([np.full(len(p.q_a), k, np.int64) for k, p in enumerate(parts)]))


def hand_tool_covariance(spec: ArmSpec, samples: ArmSamples) -> np.ndarray | None:
    """With ``[data] tool_pose = "inverse"``, the ``[noise]`` sigmas are those of the reported
    pose ``M = T_wt^-1`` (a camera's view of the target, right perturbation ``M exp(xi)``):
    the inverted sample ``T_wt exp(-Ad(M) xi)`` has the covariance ``Ad(M) diag(sigma^2)
    Ad(M)^T`` (N, 6, 6; m^2, m rad, rad^2), the rotation noise times the target's distance
    added to the position's. ``None`` otherwise: the calibrator's sigmas weight the samples."""
    if spec.data.tool_pose != "inverse":
        return None
    sp, sr = common.pose_sigmas(spec)
    S = np.diag([sp**2] * 3 + [sr**2] * 3)
    M = np.asarray(lie.se3_inverse(samples.T_wt)).reshape(-1, 4, 4)
    return np.array([adjoint(m) @ S @ adjoint(m).T for m in M]).reshape(-1, 6, 6)


def calibrate(
    calibrator: Any, samples: ArmSamples, T_wb: np.ndarray | None, cov_T_wb: np.ndarray | None,
    *, gate: Any = "two-sided", initial: Any = "closed_form", hand: bool = False,
    motion: bool = False, noise_dof: float = math.inf, hand_cov: np.ndarray | None = None,
    model_error: Any = None, max_model_error: Any = None,
) -> tuple[Any, np.ndarray | None, np.ndarray | None, CorrelationRecord | None]:
    """Solve the arm (an ArmCalibrator, or a PointCalibrator for ``measurement = "point"``) on
    its samples: ``(calibration, cov_T_wt, cov_T_wb, correlation record)``, the covariances as
    weighted (None: the calibrator's sigmas, ``hand``).

    ``motion`` (``sampling = "motion"``): the samples are consecutive mocap messages, whose
    noise may be correlated in time. They are solved with their stamps, so the engine estimates
    the residuals' autocorrelation ``rho`` and the covariance allows for it
    (:mod:`casadi_calib.engine.correlation`); with the noise from the data, a first solve finds
    ``rho``, the per-message covariances of tool and base (one Vicon system) are multiplied by
    :func:`~casadi_calib.io.sampling.noise_scale` (the white formula's shortfall), and the
    second solve is the result. Residuals correlated beyond the engine's window are a model
    error, not noise: the sigmas then keep the white scale and a warning says so. The record
    (for result.json's ``sampling``) holds ``g``, ``kappa``, the lag window and the scale.
    ``model_error``, ``max_model_error``: the unmodelled error per sample and its plausible
    limit (:meth:`~casadi_calib.calibrations.arm.ArmCalibrator.solve`).
    ``noise_dof``: the noise estimate's degrees of freedom, for the gate
    (:func:`pose_noise_dof`). ``hand_cov``: the tool's covariances from the given sigmas
    (:func:`hand_tool_covariance`), used with ``hand``."""
    cov_wt = hand_cov if hand else samples.cov_T_wt
    cov_wb = None if hand or T_wb is None else cov_T_wb
    point = isinstance(calibrator, PointCalibrator)

    def solve(cov_wt: Any, cov_wb: Any, gate: Any, stamps: Any) -> Any:
        if point:
            return calibrator.solve(samples.q_a, samples.T_wt[:, :3, 3], T_wb=T_wb,
                                    cov_m=None if cov_wt is None else cov_wt[:, :3, :3],
                                    cov_T_wb=cov_wb, gate=gate, stamps=stamps,
                                    noise_dof=noise_dof, model_error=model_error,
                                    max_model_error=max_model_error, marker=samples.marker)
        return calibrator.solve(samples.q_a, samples.T_wt, T_wb=T_wb, initial=initial,
                                gate=gate, cov_T_wt=cov_wt, cov_T_wb=cov_wb, stamps=stamps,
                                noise_dof=noise_dof, model_error=model_error,
                                max_model_error=max_model_error)

    if not motion:
        return solve(cov_wt, cov_wb, gate, None), cov_wt, cov_wb, None
    stamps = (samples.windows[:, 0] - samples.windows[0, 0]) / 1e9
    scale = 1.0
    if not hand:
        with silenced():
            first = solve(cov_wt, cov_wb, "off", stamps)
        found = next(iter(first.result.correlation.values()))
        if not found.saturated:
            scale = noise_scale(found.rho)
            cov_wt = None if cov_wt is None else cov_wt * scale
            cov_wb = None if cov_wb is None else cov_wb * scale
    cal = solve(cov_wt, cov_wb, gate, stamps)
    correlation = next(iter(cal.result.correlation.values()))
    record = CorrelationRecord(correlation, round(scale, 4),
                               "residuals at the solution, in time order")
    if correlation.saturated:
        warn(
            f"the residuals stay correlated to the end of the {correlation.window_s:g} s lag "
            "window: a model error along the motion, not Vicon noise (check the joints, the "
            "clock offset, the kinematics); the 1-sigma allow for the correlation but the "
            "noise scale is the messages' own", CalibWarning, stacklevel=2)
    return cal, cov_wt, cov_wb, record


def refine_clock(
    calibrator: Any, samples: ArmSamples, T_wb: np.ndarray | None, cov_T_wb: np.ndarray | None,
    record: SamplingRecord, *, hand: bool = False, hand_cov: np.ndarray | None = None,
) -> tuple[ArmSamples, ClockFit | None]:
    """Motion samples of an :class:`~casadi_calib.calibrations.arm.ArmCalibrator` (pose
    measurements) whose clock offset was estimated from the speeds' correlation: the
    offset the arm's fit prefers (:mod:`casadi_calib.calibrations.clock`), solved at the
    white weights of :func:`calibrate`'s first solve (the offset does not depend on the noise's
    scale; its variance does: :func:`with_clock_uncertainty`). Returns the samples at that
    offset (``q - q' delta``) and the fit; unchanged samples and ``None`` for other samples
    (static windows, snapshots, an offset given in the file or not determined). ``record``
    (result.json's ``sampling``) gets the fit's offset and keeps the correlation's beside it."""
    speeds_std = record.time_offset_std_s
    if samples.q_rate is None or record.time_offset_source != "estimated" or speeds_std is None:
        return samples, None
    cov_wt = hand_cov if hand else samples.cov_T_wt
    cov_wb = None if hand or T_wb is None else cov_T_wb

    def solve(q: np.ndarray, previous: Any) -> Any:
        initial = ("closed_form" if previous is None
                   else {"T_ba": previous.T_ba, "T_et": previous.T_et})
        return calibrator.solve(q, samples.T_wt, T_wb=T_wb, gate="off", initial=initial,
                                cov_T_wt=cov_wt, cov_T_wb=cov_wb)

    with silenced():
        clock = refine_arm(calibrator, samples.q_a, samples.q_rate, speeds_std, solve)
    record.time_offset_from_speeds_s = record.time_offset_s
    record.time_offset_from_speeds_std_s = speeds_std
    if clock.std_s is None:
        record.time_offset_method = ("speeds' correlation (the fit's cost does not curve "
                                     "with the offset: too little motion)")
        return samples, None
    offset_ns = samples.time_offset_ns + round(clock.delta_s * 1e9)
    record.time_offset_s = offset_ns / 1e9
    record.time_offset_std_s = clock.std_s
    record.time_offset_method = (f"fit: the arm's cost profiled over the offset "
                                 f"({clock.solves} solves), started from the speeds' "
                                 "correlation")
    return replace(samples, q_a=samples.q_a - samples.q_rate * clock.delta_s,
                   time_offset_ns=offset_ns), clock


def with_clock_uncertainty(cal: Any, clock: ClockFit | None,
                           correlation: CorrelationRecord | None,
                           record: SamplingRecord) -> Any:
    """The calibration with the refined clock offset's uncertainty in its covariance
    (``s s^T Var(dtau)``, ``s = dx/dtau``: :meth:`~casadi_calib.engine.result.Result.
    with_response`): ``Var = f g / cost''``, ``cost''`` at the white weights of the profile's
    solves times the noise scale ``f`` and the inefficiency ``g`` that :func:`calibrate` found
    (the engine's sandwich does the same to the other parameters); ``record`` gets the
    offset's sigma."""
    if clock is None or clock.std_s is None:
        return cal
    found = next(iter(cal.result.correlation.values()), None)
    inflation = (1.0 if correlation is None or found is None
                 else correlation.noise_scale * max(found.inefficiency, 1.0))
    variance = clock.std_s**2 * inflation
    record.time_offset_std_s = float(np.sqrt(variance))
    s = np.array([clock.sensitivity.get(label, 0.0) for label in cal.result.labels])
    return replace(cal, result=cal.result.with_response(s[:, None], np.array([[variance]])))


def still_base_poses(
    spec: ArmSpec, samples: ArmSamples, T_wb: np.ndarray | None, cov_T_wb: np.ndarray | None,
) -> tuple[np.ndarray | None, np.ndarray | None, StillBase | None]:
    """``[options] base = "still"``: every window's base pose replaced by the windows' weighted
    mean (:mod:`casadi_calib.calibrations.still_base`; its error, common to every window, is
    added by :func:`with_still_base_error`), with no noise of its own per window; the poses as
    given (and a FitQualityWarning) when the windows' chi2 about that mean says the base moved,
    or when the base's noise is not known per window (no base topic, a static TF, hand
    sigmas)."""
    if (spec.options.base != "still" or T_wb is None or cov_T_wb is None
            or not np.any(cov_T_wb) or common.hand_noise(spec)):
        return T_wb, cov_T_wb, None
    found = samples.noise.get("base")
    return still_poses(T_wb, cov_T_wb, math.inf if found is None else float(found.dof),
                       f"{spec.path}: ")


def still_poses(T_wb: np.ndarray, cov_T_wb: np.ndarray, noise_dof: float = math.inf,
                where: str = "") -> tuple[np.ndarray, np.ndarray, StillBase | None]:
    """The base poses (N, 4, 4) of a still base, each the windows' weighted mean, with zero
    covariances (N, 6, 6), and its :class:`StillBase`; ``T_wb``, ``cov_T_wb`` as given, None
    and a FitQualityWarning (``where`` its prefix) when the base moved."""
    still = still_base(T_wb, cov_T_wb, noise_dof)
    if not still.still:
        warn(f"{where}the base moved while the arm was recorded: {still.describe()}; "
             "solved with each window's own base pose (fix the base, or set [options] base = "
             '"per_window")', FitQualityWarning, stacklevel=3)
        return T_wb, cov_T_wb, None
    n = len(T_wb)
    return np.broadcast_to(still.T_wv, (n, 4, 4)).copy(), np.zeros((n, 6, 6)), still


def with_still_base_error(result: Result, still: StillBase, T_ba: np.ndarray) -> Result:
    """The arm's result with the still base's mean error added to its covariance: every
    ``T_wb = T_wb,true exp(e)``, ``Cov(e)`` the mean's (:class:`StillBase`), which the
    residuals see as ``T_ba`` moved by ``exp(Ad(T_ba^-1) e)`` on its right
    (:meth:`~casadi_calib.engine.result.Result.with_systematic`, as
    :func:`with_zero_pose_error`). With every component of ``T_ba`` free (the kind's check)
    the fit moves ``T_ba`` by all of it, and the estimate is the one NLP's with the base's pose
    an unknown measured by the windows (the tool's windows tell only ``T_wb T_ba``)."""
    return _with_T_ba_error(result, adjoint(lie.se3_inverse(np.asarray(T_ba))),
                            still.covariance)


def _with_T_ba_error(result: Result, J: np.ndarray, S: np.ndarray) -> Result:
    """``result`` with an error ``d`` (covariance ``S``, 6x6) common to every base pose, which
    the residuals see as ``T_ba`` moved by ``exp(J d)`` on its right (``J`` 6x6):
    :meth:`~casadi_calib.engine.result.Result.with_systematic` with ``J``'s rows at T_ba's
    free components."""
    return result.with_systematic(_T_ba_rows(result, J), S)


def _T_ba_rows(result: Result, J: np.ndarray) -> np.ndarray:
    """``E`` (len(labels) x 6) of :func:`_with_T_ba_error`: ``J``'s rows at T_ba's free
    components, zero elsewhere."""
    E = np.zeros((len(result.labels), 6))
    for row, component in enumerate(SE3_COMPONENTS):
        label = f"T_ba.{component}"
        if label in result.labels:
            E[result.labels.index(label)] = J[row]
    return E


def zero_pose_variances(result: Result, uses: Uses, T_ba: np.ndarray) -> dict[str, float]:
    """Per component of ``result`` (its labels, ``"T_ba.x"``), the variance that the used
    base's zero-pose error adds to it (:func:`with_zero_pose_error`): the diagonal of
    ``K S K^T``, ``K = P H E`` (:meth:`~casadi_calib.engine.result.Result.systematic_gain`),
    ``E`` the zero pose's ``Ad(T_ba^-1 Z)`` at T_ba's components, ``S`` its covariance.
    Two arm results that used one solve of the same base recordings carry this error in
    common (``casadi-calib verify`` leaves it out of their difference's sigma); empty
    without a used base or a zero-pose covariance."""
    error = _zero_pose_error(uses, T_ba)
    if error is None or result.information is None:
        return {}
    J, S = error
    K = result.systematic_gain(_T_ba_rows(result, J))
    variance = np.einsum("ij,jk,ik->i", K, S, K)
    return {label: float(v) for label, v in zip(result.labels, variance, strict=True)}


def with_zero_pose_error(result: Result, uses: Uses, T_ba: np.ndarray) -> Result:
    """The arm's result with the used base's zero-pose error added to its covariance. Every
    base pose ``T_wb = T_recorded Z_0 Z^-1`` carries the same error of ``Z``: with
    ``Z = Z_hat exp(d)``, ``T_wb = T_wb_hat exp(-Ad(Z) d)``, which the residuals see as
    ``T_ba`` moved by ``exp(Ad(T_ba^-1 Z) d)`` on its right; the fit's answer to it (all of it
    into ``T_ba`` when ``T_ba`` is free, less along a constrained component) is added
    (:meth:`~casadi_calib.engine.result.Result.with_systematic`). Unchanged without a used
    base or when the zero pose's covariance is unknown."""
    error = _zero_pose_error(uses, T_ba)
    return result if error is None else _with_T_ba_error(result, *error)


def _zero_pose_error(uses: Uses, T_ba: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The used base's zero-pose error as ``T_ba`` sees it (:func:`with_zero_pose_error`):
    ``J = Ad(T_ba^-1 Z)`` and the zero pose's covariance ``S`` (6x6 each); None without a
    used base or when the covariance is unknown (not finite) or zero."""
    if "base" not in uses:
        return None
    zero = used_zero_pose(exports_as(exports_of(uses["base"]), BaseExports, "base"))
    S = np.asarray(zero.covariance, dtype=float)
    if not np.all(np.isfinite(S)) or not np.any(S):
        return None
    return adjoint(lie.se3_inverse(np.asarray(T_ba)) @ zero.T), S


def checked_samples(spec: ArmSpec, samples: ArmSamples, streams: Mapping[str, Any],
                    T_base: np.ndarray | None, *, require_noise: bool = True) -> ArmSamples:
    """The tracker's windows checked for a noise estimate (constant windows name the
    ``[noise]`` keys: :func:`~casadi_calib.kinds.common.require_noise`), and a base given by
    one message (a static TF) as that pose for every sample, known exactly."""
    for name, tf in (("tool", spec.data.tool_tf), ("base", spec.data.base_tf)):
        if require_noise and name in samples.noise and name in streams:
            key = f"data.{name}_tf" if tf is not None else f"data.{name}_topic"
            common.require_noise(spec, samples.noise[name], key, streams[name])
    if T_base is None:
        return samples
    count = len(samples.q_a)
    return replace(samples, T_wb=np.broadcast_to(T_base, (count, 4, 4)).copy(),
                   cov_T_wb=np.zeros((count, 6, 6)))

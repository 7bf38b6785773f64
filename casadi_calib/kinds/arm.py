"""``kind = "arm"``: the arm's mount ``T_ba`` and tool ``T_et`` (note sec. 4, eqs. 1, 4, 5),
optionally with joint-angle offsets, from static windows of the arm at several configurations
tracked by Vicon; with ``[uses] base`` the base's zero pose turns its Vicon poses into ``T_wb``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import ArmCalibrator
from casadi_calib.calibrations.arm import (
    MAX_MODEL_POSITION,
    MAX_MODEL_ROTATION,
    kept_calibrator,
)
from casadi_calib.calibrations.arm_kinematics import (
    COMPLIANCE,
    KINEMATICS,
    JointFreedom,
    KinematicLimits,
    moving_joints,
    placement_block,
)
from casadi_calib.calibrations.arm_point import PointCalibrator, offset_block
from casadi_calib.calibrations.validation import HeldOut, validate_arm, validate_point
from casadi_calib.engine import Constraint, Prior, Problem, SE3Block
from casadi_calib.errors import CalibError, CalibWarning, DataError, silenced, warn
from casadi_calib.io.markers import POINT_TYPES
from casadi_calib.io.requests import POSE_TYPES
from casadi_calib.kinds import arm_flange, arm_settings, common
from casadi_calib.kinds import arm_plan as plan_keys
from casadi_calib.kinds.arm_records import ArmArrays, ArmEstimates
from casadi_calib.kinds.arm_samples import (
    ReadRecord,
    base_poses,
    calibrate,
    hand_tool_covariance,
    marker_names,
    pose_noise_dof,
    read_samples,
    refine_clock,
    separate_recording,
    still_base_poses,
    with_clock_uncertainty,
    with_still_base_error,
    with_zero_pose_error,
    zero_pose_variances,
)
from casadi_calib.kinds.arm_settings import ArmSpec
from casadi_calib.kinds.arm_verify import evaluate as evaluate_arm
from casadi_calib.kinds.base_yaw import example_data
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses
from casadi_calib.outputs import urdf as urdf_output
from casadi_calib.outputs.calibration_files import write_calibration_yaml
from casadi_calib.outputs.launch import write_static_transforms
from casadi_calib.outputs.urdf import DEFAULT_ROOT, write_arm_urdfs
from casadi_calib.problem_file.declarations import (
    ANGLE,
    SE3_COMPONENTS,
    ConstraintSpec,
    ErrorAt,
    ErrorSizes,
    Flag,
    Key,
    ModelPath,
    Number,
    NumberTable,
    PayloadMass,
    Range,
    Strings,
    Text,
    TfSource,
    TimeOffset,
    Use,
)
from casadi_calib.records.estimates import (
    NamesEstimate,
    PlacementsEstimate,
    ReductionEstimate,
    TransformEstimate,
    VectorEstimate,
)
from casadi_calib.records.frames import FramePair
from casadi_calib.robot.gravity import Payload
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import coordinate_names, frame_names, frames_like, load_urdf

ROBOT_KEYS = (
    Key("urdf", ModelPath(), None,
        "the robot model (`bundled:mobile_ur10`, `bundled:ur10`); not with `[data] ee_topic` "
        "or `ee_tf`", doc_default="required (or `[data] ee_topic`, `ee_tf`)"),
    Key("arm_base", Text(), "arm_base", "frame {a}"),
    Key("ee", Text(), "ee", "frame {e}"),
    Key("base_frame", Text(), "base_link",
        "frame {b}: the nominal `T_ba` is {a} in it, when the URDF has it; when {a} is the "
        "URDF's root, the calibrated URDF's new root above it (`calibration_base` when "
        "`base_frame` is {a}'s own name)"),
    Key("tool_frame", Text(), "tool",
        "frame {t}: the nominal `T_et` is {t} in {e}, when the URDF has it; a frame it lacks "
        "is added under {e} (`<ee>_to_<tool_frame>`) when the start needs no nominal (the "
        "closed form, `T_et` estimated without prior, bounds or fixed components)"),
    Key("joints", Strings(), (), "names on the joints topic, in the model's coordinate order "
        "(those of `fixed_joints` left out)", doc_default="the model's coordinates"),
    Key("fixed_joints", NumberTable(ANGLE), {},
        "model coordinates held at a value, not read from the messages (e.g. "
        "`{ panda_finger_joint1 = 0.04 }`); a coordinate missing from the messages is an "
        "error otherwise", "rad (m)", doc_default="none"),
    Key("payload", PayloadMass(), None,
        "what {e} carries (tool, gripper, load) as a point mass: `{ mass_kg = 5.0, com_m = "
        "[0, 0, 0.1] }`, its centre in {e}; with `[options] compliance`, its gravity torque "
        "(and that of the URDF's link masses) deflects the joints", "kg, m",
        doc_default="none"),
)
MODEL_ERROR = Key(
    "model_error", ErrorSizes(("estimate", "none")), "estimate",
    "an unmodelled error per sample (the robot's own: repeatability, compliance, geometry "
    "beyond the parameters), isotropic in position and in rotation and added to every sample's "
    "covariance, so every 1-sigma and the held-out prediction include it: estimated with the "
    "fit (REML), given, or none (the sensors' noise alone)", "mm, deg",
    doc_default='`"estimate"`')
MAX_MODEL_ERROR = Key(
    "max_model_error", ErrorSizes(), (MAX_MODEL_POSITION, MAX_MODEL_ROTATION),
    "an estimated unmodelled error above this is not a robot's own: the fit is suspect "
    "(defaults: about three times what real arms show per posture, 0.3-3.6 mm; "
    "`calibrations/arm.py`)", "mm, deg", doc_default="`{ position_mm = 10, rotation_deg = 1 }`")
ARM_NOISE = (*common.POSE_NOISE, MODEL_ERROR, MAX_MODEL_ERROR)


def model_error_of(spec: ArmSpec) -> Any:
    """``[noise] model_error`` as :meth:`ArmCalibrator.solve` takes it: "estimate", None, or
    (m, rad) sigmas (a component not given: 0)."""
    value = spec.noise.model_error
    if value == "none":
        return None
    if isinstance(value, str):
        return value
    return tuple(0.0 if v is None else float(v) for v in value)


def max_model_error_of(spec: ArmSpec) -> tuple[float | None, float | None]:
    """``[noise] max_model_error`` (m, rad): a component not given keeps its default."""
    given, default = spec.noise.max_model_error, MAX_MODEL_ERROR.default
    return (default[0] if given[0] is None else given[0],
            default[1] if given[1] is None else given[1])


SAMPLING = ("static", "motion", "messages")
TF_TEXT = ("the pose of `frame` in `reference` composed along `/tf` and `/tf_static` (static "
           "edges hold for the whole recording; `topics = [...]` for others)")


def _block(spec: ArmSpec, name: str, nominal: np.ndarray) -> SE3Block:
    p = spec.parameters.get(name)
    if p is None:
        return SE3Block(name, nominal)
    if p.xyz is not None or p.rpy is not None:
        C = nominal[:3, :3] if p.rpy is None else lie.rpy_to_rotation(np.asarray(p.rpy))
        r = nominal[:3, 3] if p.xyz is None else np.asarray(p.xyz)
        nominal = np.asarray(lie.transform(C, r))
    prior = None
    if p.prior_sigma:
        prior = Prior(sigma=[p.prior_sigma.get(c, np.inf) for c in SE3_COMPONENTS],
                      intended=p.prior_intended,
                      mark=f"set [parameters.{name}] prior_intended = true")
    return SE3Block(
        name, nominal, fixed=p.fixed, lower=p.lower or None, upper=p.upper or None, prior=prior
    )


def _constraint(c: ConstraintSpec) -> Constraint:
    if c.lower == c.upper:
        return Constraint.named(c.target, equals=c.lower)
    return Constraint.named(
        c.target,
        lower=c.lower if np.isfinite(c.lower) else None,
        upper=c.upper if np.isfinite(c.upper) else None,
    )


def _needs_tool_nominal(spec: ArmSpec) -> bool:
    """Whether the solve needs the URDF's ``T_et`` (tool_frame in ee): not when the file gives
    it (``[parameters.T_et]`` xyz/rpy), nor when the closed-form start replaces a nominal that
    carries no information (no prior, bound or fixed component) of an estimated ``T_et``."""
    p = spec.parameters.get("T_et")
    if p is not None and (p.xyz is not None or p.rpy is not None):
        return False
    informative = p is not None and bool(p.fixed or p.lower or p.upper or p.prior_sigma)
    return (informative or spec.options.start != "closed_form"
            or spec.options.mode == "T_ba" or spec.options.measurement != "pose")


def kinematic_limits_of(spec: ArmSpec) -> KinematicLimits:
    """``[options] hold_sigma_position``, ``hold_sigma_rotation``, ``hold_sigma_offset``."""
    return KinematicLimits(float(spec.options.hold_sigma_position),
                           float(spec.options.hold_sigma_rotation),
                           float(spec.options.hold_sigma_offset))


def kinematics_of(spec: ArmSpec) -> str:
    """``[options] kinematics``, with ``joint_offsets = true`` its old spelling of "offsets"."""
    if spec.options.joint_offsets and "options.kinematics" not in spec.given:
        return "offsets"
    return str(spec.options.kinematics)


def frame_blocks(spec: ArmSpec, model: Any) -> tuple[SE3Block, SE3Block]:
    """The blocks ``T_ba``, ``T_et`` of a file: nominal values from the robot ``model`` (the
    URDF's, at zero joints; identity without a model or where it lacks the frames) or the
    file's ``[parameters.<block>]`` xyz/rpy, with their fixed components, bounds and priors."""
    robot = spec.robot
    q0 = np.zeros(0 if model is None else model.nv)
    frame_names = (set() if model is None
                   else {model.frames[i].name for i in range(len(model.frames))})

    def nominal(frame: str, base: str) -> np.ndarray:
        if frame in frame_names and base in frame_names:
            return np.asarray(pinocchio_pose(model, frame, q0, base=base))
        return np.eye(4)

    return (_block(spec, "T_ba", nominal(robot.arm_base, robot.base_frame)),
            _block(spec, "T_et", nominal(robot.tool_frame, robot.ee)))


def frame_constraints(spec: ArmSpec) -> list[Constraint]:
    """The file's ``[[constraints]]`` as engine constraints."""
    return [_constraint(c) for c in spec.constraints]


def arm_calibrator(spec: ArmSpec, constraints: Sequence[Constraint] = (),
                   kinematics: str | None = None, model: Any = None,
                   with_model_error: bool = False) -> ArmCalibrator:
    """The arm problem of a file (robot, frames, parameters, constraints, noise), unsolved;
    ``kinematics`` overrides the file's (e.g. "none" for the frames-only comparison),
    ``model`` is the file's robot when already loaded. ``with_model_error``: the sigmas
    include a given ``[noise] model_error`` (``sqrt(sigma^2 + m^2)`` per component: a plan's
    prediction, which has no samples to weight); an estimated one is not known before the
    recording and is left out."""
    model, options = _calibrator_arguments(spec, constraints, kinematics, model,
                                           with_model_error)
    return ArmCalibrator(model, **options)


@contextmanager
def kept_arm_calibrator(spec: ArmSpec, constraints: Sequence[Constraint] = (),
                        model: Any = None) -> Iterator[ArmCalibrator]:
    """:func:`arm_calibrator`'s for the block, kept for the next solve of a file of equal
    content in this process (``calibrations.arm.kept_calibrator``): a verify after another
    builds the symbolic problem and loads its compiled functions once (0.05-0.1 s)."""
    model, options = _calibrator_arguments(spec, constraints, None, model, False)
    with kept_calibrator(model, **options) as calibrator:
        yield calibrator


def _calibrator_arguments(spec: ArmSpec, constraints: Sequence[Constraint],
                          kinematics: str | None, model: Any,
                          with_model_error: bool) -> tuple[Any, dict[str, Any]]:
    """The model and the options of :func:`arm_calibrator`'s ``ArmCalibrator``."""
    flange = arm_flange.uses_flange(spec)
    if spec.urdf is None and not flange:
        raise DataError(f"{spec.path}: robot.urdf: missing")
    if not flange and model is None:
        assert spec.urdf is not None
        model = load_urdf(spec.urdf)
    robot = spec.robot
    chosen = "none" if flange else kinematics_of(spec) if kinematics is None else kinematics
    T_ba, T_et = frame_blocks(spec, None if flange else model)
    given = model_error_of(spec)
    extra = given if with_model_error and isinstance(given, tuple) else (0.0, 0.0)
    return None if flange else model, dict(
        arm_base=robot.arm_base,
        ee=robot.ee,
        mode=spec.options.mode,
        T_ba=T_ba,
        T_et=T_et,
        kinematics=chosen,
        compliance=spec.options.compliance == "estimate" and not flange,
        payload=None if spec.robot.payload is None else Payload(*spec.robot.payload),
        joints={name: JointFreedom(p.fixed, p.prior_sigma) for name, p in spec.joints.items()}
        if (kinematics or kinematics_of(spec)) != "none" and not flange else None,
        hold_gauge=spec.options.hold_gauge,
        weak=(spec.options.weak_position, spec.options.weak_rotation),
        limits=kinematic_limits_of(spec),
        constraints=[*frame_constraints(spec), *constraints],
        sigma_position=float(np.hypot(common.pose_sigmas(spec)[0], extra[0])),
        sigma_rotation=float(np.hypot(common.pose_sigmas(spec)[1], extra[1])),
        loss=common.loss(spec),
    )


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    z = float(np.asarray(truth["T_ba"])[2, 3])
    lines = [
        'kind = "arm"', 'description = "simulated arm calibration (casadi-calib)"', "",
        *example_data(bags, ["bags"]),
        f'base_topic = "{common.EXAMPLE_BASE_TOPIC}"',
        f'joints_topic = "{common.EXAMPLE_JOINTS_TOPIC}"',
        f'tool_topic = "{common.EXAMPLE_TOOL_TOPIC}"', 'time_offset = "estimate"',
        "", "[uses]", 'base = "base.toml"',
        "",
        "[robot]",
        f'urdf = "{urdf}"',
        'arm_base = "arm_base"',
        'ee = "ee"',
        "",
        "[parameters.T_et]",
        "prior_sigma = { x = 0.05, y = 0.05, z = 0.05 }",
        "",
        "# the arm's mount height, measured: a known base height",
        "[[constraints]]",
        'target = "T_ba.z"',
        f"equals = {round(z, 9)!r}",
        "", "[noise]", common.EXAMPLE_NOISE_NOTE, "", "[outputs]",
    ]
    return "\n".join(lines) + "\n"


class ArmKind(Kind):
    name = "arm"
    summary = "arm mount `T_ba` and tool `T_et` (sec. 4, eqs. 1, 4, 5)"
    bags = common.BAGS_WITH_VALIDATION
    keys = {
        "data": (
            common.topic("tool_topic", POSE_TYPES + POINT_TYPES, False,
                         "the tool's Vicon pose (or point: `[options] measurement`)",
                         "required (or `tool_tf`)"),
            common.topic("joints_topic", common.JOINT_TYPES, False,
                         "`sensor_msgs/JointState`; joints must be still in static windows",
                         "required (or `ee_topic`, `ee_tf`)"),
            common.base_topic(False, "none (required with `[uses] base`)"),
            Key("time_offset", TimeOffset(), "estimate",
                "mocap stamps minus joint stamps (vicon_bridge latency)", "s"),
            Key("tool_tf", TfSource(), None, f"instead of `tool_topic`: {TF_TEXT}",
                doc_default="none"),
            Key("base_tf", TfSource(), None, "instead of `base_topic`: as `tool_tf`",
                doc_default="none"),
            Key("sampling", Text(SAMPLING), "static",
                "samples: one per static window, one per mocap message while the arm moves "
                "(joints interpolated at its stamp), or one per joint-state message (snapshot "
                "bags; the mocap averaged over `dwell_s` about it)"),
            common.STAMPS,
            Key("tool_pose", Text(("tool", "inverse")), "tool",
                "what `tool_topic` (or `tool_tf`) gives: the tool's pose in the world, or its "
                "inverse, the world's pose in the tool (a camera on the tool reporting a fixed "
                "target: `tool_tf = { frame = \"target\", reference = \"camera\" }`); each "
                "message is inverted, the world is then the target's frame, and given `[noise]` "
                "sigmas are the reported pose's, carried through the inversion by the adjoint"),
            Key("tool_marker", Text(), None,
                "`[options] measurement = \"point\"` with `vicon_bridge/msg/Markers`: the "
                "marker's `marker_name` (or `subject/marker`)",
                doc_default="the only unlabelled, unoccluded marker"),
            Key("tool_markers", Strings(), (),
                "several markers on the tool (a rigid cluster), by name on the "
                "`vicon_bridge/msg/Markers` `tool_topic` (`marker_name` or `subject/marker`): "
                "one `T_ba`, one offset `r_e_<name>` in {e} per marker; a message where one is "
                "occluded is skipped for it, one that does not list it is an error",
                doc_default="none (one marker)"),
            Key("tool_topics", Strings(), (),
                "instead of `tool_topic`: several markers, one `geometry_msgs/PointStamped` "
                "topic each (m), offsets `r_e_<topic>` (`/` and other non-word characters as "
                "`_`, leading ones dropped: `r_e_probe_a`)", doc_default="none (one marker)"),
            *arm_flange.DATA_KEYS,
        ),
        "robot": ROBOT_KEYS,
        "options": (
            Key("mode", Text(("both", "T_et", "T_ba")), "both",
                "which transforms are estimated (the other is known: its nominal)"),
            Key("measurement", Text(("pose", "point")), "pose",
                "what the tool topic measures: a pose (`T_ba`, `T_et`), or a point "
                "(`geometry_msgs/PointStamped` in m, `vicon_bridge/msg/Markers` in mm: `T_ba` "
                "and the marker `r_e_me` in {e})"),
            Key("kinematics", Text(KINEMATICS), "none",
                "the arm's own geometry estimated too: joint-angle offsets `dq`, or offsets and "
                "every moving joint's URDF origin (`P_<joint>`, right perturbation), reduced to "
                "the parameters the data can determine (the others held at nominal, named in "
                "`estimates.reduction`); `[parameters.joints.<joint>]` holds or gives priors "
                "to components"),
            Key("joint_offsets", Flag(), False, 'the old spelling of `kinematics = "offsets"`'),
            Key("compliance", Text(("none", "estimate")), "none",
                "`\"estimate\"`: a compliance `c` per joint between {a} and {e} (block `c`, "
                "rad/(N m)): the joint deflects by `c tau(q)` under the gravity torque `tau` of "
                "`[robot] payload` and the URDF's link masses at each sample's recorded joints "
                "(Pinocchio's generalized gravity, gravity along -z of the URDF's root), "
                "`q + dq + c tau`; with any `kinematics`. A joint whose torque the recording "
                "does not vary (the base joint about a vertical axis, the last one with the "
                "payload on its axis) is held at 0 and named in `estimates.reduction`"),
            Key("base", Text(("per_window", "still")), "per_window",
                "how the arm's windows see a measured base (`base_topic`): `\"per_window\"`, "
                "each window's mean pose, its noise carried into that window's residual; "
                "`\"still\"`, the base stood still: one pose for every window, their weighted "
                "mean, whose error is one error of every window (into `T_ba`'s covariance); "
                "a base that moved more than its noise (the windows' chi2 about their mean "
                "above its 99.9 % range) is solved per window, warned; needs every component "
                "of `T_ba` free (`mode = \"both\"`, no constraint, bound, prior or fixed "
                "component on it: else an error names it)"),
            Key("start", Text(("closed_form", "nominal")), "closed_form",
                "where the solve starts: the closed-form solution (Shah 2013; needs samples that "
                "rotate about two axes), or the nominal values (`[parameters]` xyz/rpy, else "
                "the URDF's)"),
            Key("hold_gauge", Flag(), True,
                "hold at nominal what the frames and the other parameters absorb exactly (the "
                "base-parameter reduction: a pivoted QR of the whitened Jacobian at random "
                "configurations; named in `estimates.reduction` and `estimates.dq_held`)"),
            Key("hold_sigma_position", Number(positive=True, within=Range(1e-7, 1.0)),
                KinematicLimits.origin_position,
                "with `kinematics`: a retained joint-origin translation (or a prismatic "
                "joint's offset) whose 1-sigma exceeds this is held at the URDF's value and the "
                "problem solved again without it (named in `estimates.reduction.held_uncertain`); "
                "one with a prior is kept and makes the status `weak`", "m",
                doc_default="`0.001` (1 mm)"),
            Key("hold_sigma_rotation", Number(positive=True, within=Range(1e-7, 3.2)),
                KinematicLimits.origin_rotation,
                "as `hold_sigma_position`, for a joint origin's rotation", "rad",
                doc_default="`0.001745` (0.1 deg)"),
            Key("hold_sigma_offset", Number(positive=True, within=Range(1e-7, 3.2)),
                KinematicLimits.offset,
                "as `hold_sigma_position`, for a revolute joint's offset `dq`", "rad",
                doc_default="`0.001745` (0.1 deg)"),
            Key("weak_position", Number(positive=True, within=Range(1e-6, 10.0)), 0.01,
                "a T_ba/T_et translation 1-sigma above this is a warning", "m"),
            Key("weak_rotation", Number(positive=True, within=Range(1e-6, 3.2)), math.radians(1.0),
                "a T_ba/T_et rotation 1-sigma above this is a warning", "rad",
                doc_default="`0.01745` (1 deg)"),
        ),
        "noise": ARM_NOISE + arm_flange.NOISE_KEYS,
        "outputs": (common.output_names(("T_ba", "T_et")),),
        "plan": plan_keys.KEYS,
    }
    provides = ("arm",)
    uses = (Use("base", ("base", "base_centre"),
                "the base zero pose that turns the base's Vicon poses into `T_wb`",
                " (with [uses] yaw)"),)
    settings = arm_settings.SETTINGS
    outputs = ("calibration.yaml", "urdf_origins.xml", "robot_calibrated.urdf",
               "static_transforms.launch", "static_transforms.launch.py")
    verified = ("T_ba", "T_et", "r_e_me")
    blocks = ("T_ba", "T_et")
    joint_parameters = True
    example = Example({"bags": "arm"}, ("base",), _example)

    def validate(self, spec: ArmSpec, error: ErrorAt) -> None:
        data = spec.data
        if spec.options.base == "still":
            self._validate_still_base(spec, error)
        if spec.bags:
            for name, tf in (("tool", data.tool_tf), ("base", data.base_tf)):
                topic = spec.topics.get(f"{name}_topic")
                if topic is not None and tf is not None:
                    raise error("data", f"{name}_tf", f"give {name}_topic or {name}_tf, not both")
                if topic is not None and topic.strip("/") in ("tf", "tf_static"):
                    raise error("data", f"{name}_topic", f"{topic} is the TF tree, not a pose "
                                f'topic: use {name}_tf = {{ frame = "...", reference = '
                                '"world" }')
            point = spec.options.measurement == "point"
            if point and data.tool_tf is not None:
                raise error("data", "tool_tf", 'measurement = "point" reads a point topic: '
                            "give tool_topic")
            if point and data.tool_pose != "tool":
                raise error("data", "tool_pose", 'measurement = "point" reads a point, not a '
                            "pose to invert")
            if not point and data.tool_marker is not None:
                raise error("data", "tool_marker", 'needs [options] measurement = "point"')
            if point and spec.options.mode != "both":
                raise error("options", "mode", 'not with measurement = "point" (it estimates '
                            "T_ba and the marker position)")
            if point and ("T_et" in spec.parameters
                          or any(c.target.startswith("T_et.") for c in spec.constraints)):
                raise error("parameters", "T_et", 'measurement = "point" has no T_et (the '
                            "marker is a point r_e_me in {e})")
            self._validate_markers(spec, error, point)
            if ("tool_topic" not in spec.topics and data.tool_tf is None
                    and not data.tool_topics):
                raise error("data", "tool_topic", "missing: the tool's Vicon pose topic (or "
                            "tool_tf, its TF frame)")
            if ("base" in spec.uses and "base_topic" not in spec.topics
                    and data.base_tf is None):
                raise error("data", "base_topic",
                            "missing: [uses] base needs the base's Vicon topic")
        if arm_flange.uses_flange(spec):
            arm_flange.validate(spec, error, kinematics_of(spec))
            if spec.plan is not None:
                raise error("plan", plan_keys.KEYS[0].name, "a plan needs the robot model: not "
                            "with the flange poses (ee_topic or ee_tf)")
            return
        if spec.urdf is None:
            raise error("robot", "urdf", "missing: the robot's URDF (relative path, or "
                        "bundled:NAME), or the flange poses: [data] ee_topic or ee_tf")
        if spec.bags and "joints_topic" not in spec.topics:
            raise error("data", "joints_topic", "missing: the joint states "
                        "(sensor_msgs/JointState), or the flange poses: ee_topic or ee_tf")
        try:
            model = load_urdf(spec.urdf)
        except CalibError as err:
            raise error("robot", "urdf", str(err)) from err
        names = frame_names(model)
        robot = spec.robot
        for key, frame in (("arm_base", robot.arm_base), ("ee", robot.ee)):
            if frame not in names:
                raise error("robot", key, f"frame {frame!r} is not in {spec.urdf.name} "
                            f"(its frames, nearest first: {frames_like(model, frame)})")
        for key, frame, block in (("base_frame", robot.base_frame, "T_ba"),
                                  ("tool_frame", robot.tool_frame, "T_et")):
            # a frame named on purpose gives the nominal; absent, the default name may be
            # missing from the URDF and the nominal is then the identity (or [parameters]);
            # a tool frame the URDF lacks is added to the calibrated URDF under {e}
            # (<ee>_to_<tool_frame>) when the start does not need its nominal
            if key == "tool_frame" and not _needs_tool_nominal(spec):
                continue
            if f"robot.{key}" in spec.given and frame not in names:
                raise error("robot", key, f"frame {frame!r} is not in "
                            f"{spec.urdf.name}: it would give {block} an identity nominal "
                            f"(leave {key} out, or set [parameters.{block}] xyz/rpy; its "
                            f"frames, nearest first: {frames_like(model, frame)})")
        self._validate_chain(spec, model, names, error)
        coordinates = coordinate_names(model)
        fixed = spec.robot.fixed_joints
        unknown = [name for name in fixed if name not in coordinates]
        if unknown:
            raise error("robot", "fixed_joints", f"{unknown[0]!r} is not a coordinate of "
                        f"{spec.urdf.name} ({', '.join(coordinates)})")
        free = [c for c in coordinates if c not in fixed]
        joints = spec.robot.joints
        if joints and len(joints) != len(free):
            held = " besides fixed_joints" if fixed else ""
            rest = free[len(joints):]
            hint = (f"; hold the others at a value with fixed_joints = {{ {rest[0]} = ... }}"
                    if rest else "")
            raise error("robot", "joints", f"expected {len(free)} names, one per "
                        f"coordinate of {spec.urdf.name}{held} ({', '.join(free)}), got "
                        f"{len(joints)}{hint}")
        self._validate_kinematics(spec, model, error)
        if spec.plan is not None:
            plan_keys.validate_plan(spec.plan, model, list(joints) or coordinates, error)

    def _validate_markers(self, spec: ArmSpec, error: ErrorAt, point: bool) -> None:
        """``tool_markers`` and ``tool_topics``: with a point measurement only, not together,
        names distinct (as offset blocks too)."""
        data = spec.data
        for key in ("tool_markers", "tool_topics"):
            names = list(getattr(data, key))
            if not names:
                continue
            if not point:
                raise error("data", key, 'needs [options] measurement = "point"')
            if key == "tool_markers" and data.tool_marker is not None:
                raise error("data", key, "give tool_marker (one) or tool_markers, not both")
            if key == "tool_topics" and "tool_topic" in spec.topics:
                raise error("data", key, "give tool_topic or tool_topics, not both")
            if key == "tool_markers" and "tool_topic" not in spec.topics:
                raise error("data", key, "needs tool_topic, the vicon_bridge/msg/Markers "
                            "topic that lists them")
            blocks = [offset_block(n) for n in names]
            for i, name in enumerate(names):
                if blocks.index(blocks[i]) != i:
                    other = names[blocks.index(blocks[i])]
                    raise error("data", key, f"{name!r} and {other!r} give the same offset "
                                f"{blocks[i]}: name each marker once")

    def _validate_chain(self, spec: ArmSpec, model: Any, names: list[str],
                        error: ErrorAt) -> None:
        """Joints move {e} relative to {a}; none moves between base_frame and arm_base, or
        between ee and tool_frame (T_ba and T_et are written into fixed origins): else the
        solve fails late, naming the URDF, or fits a chain that does not move."""
        assert spec.urdf is not None
        robot, urdf = spec.robot, spec.urdf.name
        if not moving_joints(model, robot.arm_base, robot.ee):
            raise error("robot", "ee", f"no joint of {urdf} moves {robot.ee!r} relative to "
                        f"arm_base {robot.arm_base!r}: ee is the link at the end of the arm "
                        "(its flange)")
        pairs = [("arm_base", robot.arm_base, "base_frame", robot.base_frame, "T_ba")]
        if spec.options.measurement != "point":  # a point measurement has no T_et
            pairs.append(("ee", robot.ee, "tool_frame", robot.tool_frame, "T_et"))
        for key, frame, other, other_frame, block in pairs:
            if other_frame not in names:
                continue  # the identity nominal (validate)
            between = moving_joints(model, frame, other_frame)
            if between:
                raise error("robot", key, f"joint {between[0]!r} of {urdf} moves between "
                            f"{key} {frame!r} and {other} {other_frame!r}: {block} is a "
                            f"fixed transform (name the link {other_frame!r} is fixed to)")

    def _validate_kinematics(self, spec: ArmSpec, model: Any, error: ErrorAt) -> None:
        """``kinematics`` against ``joint_offsets``, and ``[parameters.joints.<joint>]``
        against the robot: moving joints between {a} and {e}, origins only with placements."""
        kinematics = kinematics_of(spec)
        if spec.options.compliance == "estimate":
            if spec.options.measurement == "point":
                raise error("options", "compliance", 'not with measurement = "point" (a pose '
                            "measurement only)")
            if spec.robot.payload is None and not sum(i.mass for i in model.inertias) > 0:
                raise error("robot", "payload", "missing: compliance needs a gravity torque, "
                            f"and the links of {spec.urdf.name if spec.urdf else 'the URDF'} "
                            "have no mass: give what {e} carries, payload = { mass_kg = .., "
                            "com_m = [..] }")
        if (spec.options.joint_offsets and "options.kinematics" in spec.given
                and kinematics != "offsets"):
            raise error("options", "joint_offsets", 'is the old spelling of kinematics = '
                        f'"offsets"; with kinematics = "{kinematics}" leave it out')
        if not spec.joints:
            return
        if kinematics == "none":
            name = next(iter(spec.joints))
            raise error(f"parameters.joints.{name}", "fixed" if spec.joints[name].fixed
                        else "prior_sigma", 'needs [options] kinematics = "offsets" or '
                        '"placements"')
        chain = moving_joints(model, spec.robot.arm_base, spec.robot.ee)
        for name, p in spec.joints.items():
            key = "fixed" if p.fixed else "prior_sigma"
            if name not in chain:
                raise error(f"parameters.joints.{name}", key,
                            f"{name!r} is not a moving joint between {spec.robot.arm_base} "
                            f"and {spec.robot.ee} in {spec.urdf.name if spec.urdf else ''} "
                            f"({', '.join(chain)})")
            origin = [c for c in (*p.fixed, *p.prior_sigma) if c != "dq"]
            if origin and kinematics != "placements":
                raise error(f"parameters.joints.{name}", key, f"{origin[0]}: a component of "
                            'the joint\'s origin, estimated with kinematics = "placements" '
                            "only")

    def samples(self, spec: ArmSpec) -> dict[str, Any]:
        if arm_flange.uses_flange(spec):
            flange = {"arm": arm_flange.read_samples(spec)}
            if spec.bags.get("validation_bags"):
                flange["validation"] = arm_flange.read_samples(spec, key="validation_bags")
                separate_recording(spec, flange["arm"], flange["validation"])
            return flange
        assert spec.urdf is not None
        model = load_urdf(spec.urdf)
        samples = {"arm": read_samples(spec, model)}
        if spec.bags.get("validation_bags"):
            samples["validation"] = read_samples(spec, model, key="validation_bags")
            separate_recording(spec, samples["arm"], samples["validation"])
        return samples

    @staticmethod
    def _validate_still_base(spec: ArmSpec, error: ErrorAt) -> None:
        """``base = "still"`` takes the still base's mean error as absorbed by ``T_ba`` alone
        (exact when every component of ``T_ba`` is free); a known part of ``T_ba`` would make
        the fit spread it over the others, which only one NLP with the base's pose as an
        unknown answers (whole_robot)."""
        why = None
        p = spec.parameters.get("T_ba")
        if spec.options.mode != "both":
            why = f'mode = "{spec.options.mode}" (T_ba not estimated)'
        elif spec.options.measurement != "pose":
            why = 'measurement = "point"'
        elif any(c.target.startswith("T_ba.") for c in spec.constraints):
            why = "a constraint on T_ba"
        elif p is not None and (p.fixed or p.lower or p.upper or p.prior_sigma):
            why = "a fixed, bounded or prior component of T_ba"
        if why is not None:
            raise error("options", "base", f'"still" needs every component of T_ba free; this '
                        f'file has {why}: use base = "per_window", or solve base and arm '
                        'together (kind = "whole_robot", whose base is still by default)')

    def solve(self, spec: ArmSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        if spec.options.measurement == "point":
            return self._solve_point(spec, uses, constraints, validate)
        flange = arm_flange.uses_flange(spec)
        model = None if flange or spec.urdf is None else load_urdf(spec.urdf)
        with kept_arm_calibrator(spec, constraints, model=model) as calibrator:
            return self._solve_frames(spec, uses, constraints, validate, calibrator, model)

    def _solve_frames(self, spec: ArmSpec, uses: Uses, constraints: Sequence[Constraint],
                      validate: bool, calibrator: ArmCalibrator, model: Any) -> Solved:
        flange = arm_flange.uses_flange(spec)
        record = ReadRecord()
        other = None
        held_out = validate and bool(spec.bags.get("validation_bags"))
        if flange:
            samples = arm_flange.read_samples(spec, record)
            if held_out:
                other = arm_flange.read_samples(spec, key="validation_bags")
        else:
            samples = read_samples(spec, calibrator.model, record, calibrator.fk_poses)
            if held_out:
                other = read_samples(spec, calibrator.model, fk=calibrator.fk_poses,
                                     key="validation_bags")
        if other is not None:  # refused before the solve if not separate
            separate_recording(spec, samples, other)
        T_wb, cov_T_wb = base_poses(samples, uses)
        T_wb, cov_T_wb, still = still_base_poses(spec, samples, T_wb, cov_T_wb)
        # the noise of every window's mean (tool and base, carried through the chain), unless
        # the file gives sigmas by hand
        hand = common.hand_noise(spec)
        sampling = record.done()
        motion = sampling.mode == "motion"
        noise_dof = pose_noise_dof(samples, T_wb is not None)
        given = hand_tool_covariance(spec, samples) if hand else None
        samples, clock = refine_clock(calibrator, samples, T_wb, cov_T_wb, sampling,
                                      hand=hand, hand_cov=given)
        if flange:
            cal, cov_wt, cov_wb, correlation = arm_flange.calibrate(
                spec, calibrator, samples, T_wb, cov_T_wb, hand=hand, noise_dof=noise_dof,
                model_error=model_error_of(spec), max_model_error=max_model_error_of(spec))
        else:
            cal, cov_wt, cov_wb, correlation = calibrate(
                calibrator, samples, T_wb, cov_T_wb, gate=spec.noise.gate,
                initial=spec.options.start, hand=hand, motion=motion, noise_dof=noise_dof,
                hand_cov=given, model_error=model_error_of(spec),
                max_model_error=max_model_error_of(spec))
        if correlation is not None:
            sampling.correlation = correlation
        cal = with_clock_uncertainty(cal, clock, correlation, sampling)
        if T_wb is not None:  # the base's zero pose is one error in every T_wb: into T_ba
            cal = dataclasses.replace(cal, result=with_zero_pose_error(cal.result, uses, cal.T_ba))
        if still is not None:  # the still base's mean: one error in every T_wb, into T_ba
            cal = dataclasses.replace(cal, result=with_still_base_error(cal.result, still,
                                                                        cal.T_ba))
        solved = Solved(spec, {"arm": cal.result}, samples={"arm": common.samples_info(samples)})
        solved.arrays["arm"] = ArmArrays(samples, T_wb, cov_wt, cov_wb, noise_dof, model)
        solved.sampling["arm"] = sampling
        solved.noise["arm"] = common.noise_record(spec, samples.noise_summary())
        common.record_time_offset(solved, "arm", samples)
        solved.estimates = _estimates(cal, calibrator.kinematics != "none"
                                      or calibrator.compliant)
        blocks = {"T_ba": cal.result["T_ba"], "T_et": cal.result["T_et"]}
        names = spec.output_options.names
        offsets = None
        if cal.joint_offsets is not None:
            dq = cal.result["dq"]
            offsets = {c: (float(v), float(s) if np.isfinite(s) else None)
                       for c, v, s in zip(dq.components, np.ravel(dq.value), dq.std, strict=True)}
            offsets.update({c: (0.0, 0.0) for c in cal.held_offsets})
        origins = {joint: cal.result[placement_block(joint)] for joint in cal.placements}
        solved.writers.append(("calibration.yaml", lambda p: write_calibration_yaml(
            p, blocks, names=names, joint_offsets=offsets, joint_origins=origins)))
        self._frame_writers(spec, solved, cal)
        if not validate:
            solved.validation = {"arm": common.not_asked()}
            return solved
        sigma = common.pose_sigmas(spec)
        extra = None
        if other is not None:
            extra = (other.q_a, other.T_wt, base_poses(other, uses)[0])
            solved.samples["validation"] = common.samples_info(other)
        weights = {"cov_T_wt": cov_wt, "cov_T_wb": cov_wb}
        start = spec.options.start
        doc = validate_arm(calibrator, samples.q_a, samples.T_wt, T_wb, cal, sigma, extra,
                           **weights, initial=start)
        if calibrator.kinematics != "none":
            # what the arm's geometry bought: the frames alone on the same samples and folds
            frames = arm_calibrator(spec, constraints, kinematics="none", model=model)
            with silenced():
                frames_cal = frames.solve(
                    samples.q_a, samples.T_wt, T_wb=T_wb, gate="off",
                    initial=spec.options.start,
                    cov_T_wt=cov_wt, cov_T_wb=cov_wb, model_error=model_error_of(spec))
                frames_only = validate_arm(frames, samples.q_a, samples.T_wt, T_wb,
                                           frames_cal, sigma, extra, **weights, initial=start)
            frames_only.warnings = []  # a comparison, not this calibration's check
            doc.frames_only = frames_only
        solved.validation = {"arm": doc}
        return solved

    def _solve_point(self, spec: ArmSpec, uses: Uses, constraints: Sequence[Constraint],
                     validate: bool = True) -> Solved:
        calibrator = point_calibrator(spec, constraints)
        record = ReadRecord()
        samples = read_samples(spec, calibrator.model, record)
        sampling = record.done()
        other = None
        if validate and spec.bags.get("validation_bags"):  # refused if not separate
            other = read_samples(spec, calibrator.model, key="validation_bags")
            separate_recording(spec, samples, other)
        T_wb, cov_T_wb = base_poses(samples, uses)
        # the clock offset stays the speeds' correlation's: refine_clock is not used here (the
        # one recording of a marker on a moving arm, the markers layout, does not converge at
        # the correlation's offset, -4.6 +- 5.0 ms against 0: its translations leave T_ba and
        # the marker's offset to the prior; nothing to test a refinement on)
        hand = common.hand_noise(spec)
        cal, cov_wt, cov_wb, correlation = calibrate(
            calibrator, samples, T_wb, cov_T_wb, gate=spec.noise.gate,
            hand=hand, motion=sampling.mode == "motion",
            noise_dof=pose_noise_dof(samples, T_wb is not None),
            model_error=model_error_of(spec), max_model_error=max_model_error_of(spec))
        if correlation is not None:
            sampling.correlation = correlation
        solved = Solved(spec, {"arm": cal.result}, samples={"arm": common.samples_info(samples)})
        solved.sampling["arm"] = sampling
        solved.noise["arm"] = common.noise_record(spec, samples.noise_summary())
        geometry = (_geometry(cal, True, perturbation=False)
                    if calibrator.kinematics != "none" else (None, None, None, None))
        solved.estimates = ArmEstimates(
            TransformEstimate.of(cal.result["T_ba"].value, cal.result["T_ba"].std), None,
            {name: VectorEstimate.of(value, cal.result[name].std, "m", ("x", "y", "z"))
             for name, value in zip(calibrator.offsets, cal.offsets, strict=True)},
            *geometry)
        common.record_time_offset(solved, "arm", samples)
        offsets, origins = _point_kinematics(calibrator, cal)
        blocks = {"T_ba": cal.result["T_ba"]}
        solved.writers.append(("calibration.yaml", lambda p: write_calibration_yaml(
            p, blocks, joint_offsets=offsets, joint_origins=origins)))
        self._frame_writers(spec, solved, cal)
        if not validate:
            solved.validation = {"arm": common.not_asked()}
            return solved
        extra = None
        if other is not None:
            solved.samples["validation"] = common.samples_info(other)
            extra = (other.q_a, other.T_wt[:, :3, 3], base_poses(other, uses)[0],
                     None if hand else other.cov_T_wt[:, :3, :3])
        cov_m = None if cov_wt is None else cov_wt[:, :3, :3]

        def validated(point: PointCalibrator, fitted: Any) -> HeldOut:
            return validate_point(
                point, samples.q_a, samples.T_wt[:, :3, 3], T_wb, fitted,
                common.pose_sigmas(spec)[0], extra, cov_m=cov_m, cov_T_wb=cov_wb,
                marker=samples.marker, extra_marker=None if other is None else other.marker)

        doc = validated(calibrator, cal)
        if calibrator.kinematics != "none":
            # what the arm's geometry bought: the frames alone on the same samples and folds
            frames = point_calibrator(spec, constraints, kinematics="none")
            with silenced():
                frames_cal = frames.solve(
                    samples.q_a, samples.T_wt[:, :3, 3], T_wb=T_wb, cov_m=cov_m,
                    cov_T_wb=cov_wb, gate="off", model_error=model_error_of(spec),
                    marker=samples.marker)
                frames_only = validated(frames, frames_cal)
            frames_only.warnings = []  # a comparison, not this calibration's check
            doc.frames_only = frames_only
        solved.validation = {"arm": doc}
        return solved

    def _frame_writers(self, spec: ArmSpec, solved: Solved, cal: Any) -> None:
        """The calibrated URDF, its joints' origins and the static transform launch files
        (without a URDF, the flange poses' problems, the launch files only, said once)."""
        urdf, robot = spec.urdf, spec.robot
        transforms = {"T_ba": (robot.base_frame, robot.arm_base, cal.T_ba)}
        if getattr(cal, "T_et", None) is not None:  # a point measurement has no T_et
            transforms["T_et"] = (robot.ee, robot.tool_frame, cal.T_et)
        offsets = None
        if getattr(cal, "joint_offsets", None) is not None:
            names = cal.result["dq"].components
            offsets = {n: float(v) for n, v in zip(names, cal.joint_offsets, strict=True)
                       if v != 0.0}
        placements = getattr(cal, "placements", None) or None
        solved.frames = {k: FramePair(p, c) for k, (p, c, _) in transforms.items()}
        if urdf is None:
            warn(arm_flange.NO_URDF_NOTE, CalibWarning, stacklevel=2)
        else:
            solved.writers.append(("robot_calibrated.urdf", lambda p: write_arm_urdfs(
                urdf, p, None, transforms, offsets, placements)))
            solved.writers.append(("urdf_origins.xml", lambda p: write_arm_urdfs(
                urdf, None, p, transforms, offsets, placements)))
        # a frame cannot be its own parent: {b} named as {a} is the URDF's new root's name
        statics = [(k, DEFAULT_ROOT if p == c else p, c, T) for k, (p, c, T) in transforms.items()]
        for name in ("static_transforms.launch", "static_transforms.launch.py"):
            solved.writers.append((name, lambda p: write_static_transforms(p, statics)))

    def unwritable_outputs(self, spec: ArmSpec) -> dict[str, str]:
        """The calibrated URDF and its origins, when the URDF cannot place {a} or {t} (the
        same :func:`~casadi_calib.outputs.urdf.calibrated_urdf` at identity transforms: what
        fails does so for any value)."""
        names = [n for n in ("robot_calibrated.urdf", "urdf_origins.xml") if n in spec.outputs]
        if not names or spec.urdf is None:
            return {}
        robot = spec.robot
        transforms = {"T_ba": (robot.base_frame, robot.arm_base, np.eye(4))}
        if spec.options.measurement != "point":
            transforms["T_et"] = (robot.ee, robot.tool_frame, np.eye(4))
        try:
            urdf_output.calibrated_urdf(spec.urdf.read_text(encoding="utf-8"), transforms,
                                        source=str(spec.urdf))
        except (CalibError, OSError) as err:
            return dict.fromkeys(names, " ".join(str(err).split()))
        return {}

    def engine_problem(self, spec: ArmSpec) -> Problem:
        if spec.options.measurement == "point":
            return point_calibrator(spec).problem
        return arm_calibrator(spec).problem

    def evaluate(self, solved: Solved, old: Mapping[str, Any]) -> Mapping[str, Any] | None:
        return evaluate_arm(solved, old)

    def shared_variances(self, solved: Solved, uses: Uses) -> dict[str, dict[str, float]]:
        """The used base's zero-pose error in the estimates (:func:`~casadi_calib.kinds.
        arm_samples.zero_pose_variances`), when the solve turned the base's Vicon poses into
        ``T_wb`` through it (the error every base pose carries, added to T_ba's covariance)."""
        arrays = solved.arrays.get("arm")
        if not isinstance(arrays, ArmArrays) or arrays.T_wb is None or "arm" not in solved.results:
            return {}
        result = solved.results["arm"]
        variances = zero_pose_variances(result, uses, result["T_ba"].value)
        return {"base": variances} if variances else {}

    def verified_in(self, old: Mapping[str, Any], new: Mapping[str, Any]) -> tuple[str, ...]:
        """:attr:`verified`, and each marker's offset of a cluster, ``r_e_<name>``
        (:func:`~casadi_calib.calibrations.arm_point.offset_block`: ``[data] tool_markers``
        or ``tool_topics``), of either result, in the order result.json lists them."""
        markers = [n for n in (*old, *new) if n.startswith("r_e_") and n not in self.verified]
        return (*self.verified, *dict.fromkeys(markers))


def _estimates(cal: Any, kinematic: bool) -> ArmEstimates:
    """The arm's estimates from its calibration (an ``ArmCalibration``): the frames, and the
    joint offsets, base-parameter reduction and joint origins (with their perturbation from
    the URDF's) it estimated."""
    result = cal.result
    compliance = None
    if getattr(cal, "compliance", None) is not None:
        c = result[COMPLIANCE]
        compliance = VectorEstimate.of(cal.compliance, c.std, "rad/(N m)", tuple(c.components))
    return ArmEstimates(
        TransformEstimate.of(result["T_ba"].value, result["T_ba"].std),
        TransformEstimate.of(result["T_et"].value, result["T_et"].std), {},
        *_geometry(cal, kinematic, perturbation=True), compliance=compliance)


def _geometry(cal: Any, kinematic: bool, perturbation: bool
              ) -> tuple[VectorEstimate | None, NamesEstimate | None, ReductionEstimate | None,
                         PlacementsEstimate | None]:
    """The arm geometry a calibration estimated (pose or point): the joint offsets ``dq``
    (rad) and those held at zero, the base-parameter reduction (with ``kinematic``) and the
    joints' origins (``perturbation``: each with its right perturbation from the URDF's, as
    the poses' result.json prints it; a point measurement's does not); None: not estimated."""
    result = cal.result
    dq = held = reduction = placements = None
    if cal.joint_offsets is not None:
        dq = VectorEstimate.of(cal.joint_offsets, result["dq"].std, "rad",
                               tuple(result["dq"].components))
        held = NamesEstimate(tuple(cal.held_offsets))
    if kinematic:
        reduction = _reduction_estimate(cal.reduction)
    if cal.placements:
        placements = PlacementsEstimate({
            joint: TransformEstimate.of(
                T, result[placement_block(joint)].std, urdf_origin=True,
                perturbation=result[placement_block(joint)].perturbation() if perturbation
                else None)
            for joint, T in cal.placements.items()})
    return dq, held, reduction, placements


def _point_kinematics(calibrator: PointCalibrator, cal: Any
                      ) -> tuple[dict[str, tuple[float, float | None]] | None, dict[str, Any]]:
    """A point measurement's joint offsets (value, sigma) and origins calibration.yaml writes
    (None, {} without ``kinematics``); its estimates are :func:`_geometry`'s."""
    if calibrator.kinematics == "none":
        return None, {}
    dq = cal.result["dq"]
    offsets = {c: (float(v), float(s) if np.isfinite(s) else None)
               for c, v, s in zip(dq.components, np.ravel(dq.value), dq.std, strict=True)}
    offsets.update({c: (0.0, 0.0) for c in cal.held_offsets})
    return offsets, {joint: cal.result[placement_block(joint)] for joint in cal.placements}


def _reduction_estimate(reduction: Any) -> ReductionEstimate:
    """result.json's ``estimates.reduction`` of an ``identifiable`` reduction: what is
    estimated, what is held at nominal because the others absorb it exactly, what the recorded
    configurations leave undetermined, what was held because its 1-sigma exceeded its limit
    (label -> that 1-sigma, m or rad), and which combination each retained parameter stands
    for (``beta_i = theta_i + sum_h c_ih theta_h`` over the held h)."""
    return ReductionEstimate(
        tuple(reduction.retained), tuple(reduction.held), tuple(reduction.poor),
        tuple(reduction.held_by_data),
        {k: {h: float(c) for h, c in v.items()} for k, v in reduction.combinations.items()},
        held_uncertain={k: float(v) for k, v in reduction.held_uncertain.items()})


def point_calibrator(spec: ArmSpec, constraints: Sequence[Constraint] = (),
                     kinematics: str | None = None) -> PointCalibrator:
    """The point problem of a file (``[options] measurement = "point"``), unsolved;
    ``kinematics`` overrides the file's ("none": the frames-only comparison)."""
    if spec.urdf is None:
        raise DataError(f"{spec.path}: robot.urdf: missing")
    model = load_urdf(spec.urdf)
    robot = spec.robot
    names = {model.frames[i].name for i in range(len(model.frames))}
    nominal = np.eye(4)
    if robot.arm_base in names and robot.base_frame in names:
        nominal = np.asarray(pinocchio_pose(model, robot.arm_base, np.zeros(model.nv),
                                            base=robot.base_frame))
    return PointCalibrator(
        model, arm_base=robot.arm_base, ee=robot.ee, T_ba=_block(spec, "T_ba", nominal),
        constraints=[*(_constraint(c) for c in spec.constraints), *constraints],
        sigma=common.pose_sigmas(spec)[0], loss=common.loss(spec),
        markers=marker_names(spec) if len(marker_names(spec)) > 1 else (),
        kinematics=kinematics or kinematics_of(spec),  # type: ignore[arg-type]
        joints=None if kinematics == "none" else {
            name: JointFreedom(p.fixed, p.prior_sigma) for name, p in spec.joints.items()},
        hold_gauge=spec.options.hold_gauge,
    )


KIND = ArmKind()

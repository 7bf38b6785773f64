"""``kind = "arm"``: the arm's mount ``T_ba`` and tool ``T_et`` (note sec. 4, eqs. 1, 4, 5),
optionally with joint-angle offsets, from static windows of the arm at several configurations
tracked by Vicon; with ``[uses] base`` the base's zero pose turns its Vicon poses into ``T_wb``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import ArmCalibrator, apply_zero_pose
from casadi_calib.calibrations.zero_pose import recorded_to_raw, rezeroed_covariance
from casadi_calib.engine import Constraint, Prior, Problem, SE3Block
from casadi_calib.errors import CalibError, DataError
from casadi_calib.io import ArmSamples, JointTopic, PoseTopic, arm_samples
from casadi_calib.io.declarations import (
    SE3_COMPONENTS,
    Bags,
    ConstraintSpec,
    ErrorAt,
    Flag,
    Key,
    ModelPath,
    Number,
    ProblemSpec,
    Range,
    Strings,
    Text,
    TimeOffset,
    Use,
)
from casadi_calib.io.requests import POSE_TYPES
from casadi_calib.kinds import common
from casadi_calib.kinds.base_yaw import example_data
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses, exports_of
from casadi_calib.launch_output import write_static_transforms
from casadi_calib.outputs import write_calibration_yaml
from casadi_calib.plan import keys as plan_keys
from casadi_calib.urdf_output import write_arm_urdfs
from casadi_calib.validation import validate_arm

ROBOT_KEYS = (
    Key("urdf", ModelPath(), common.REQUIRED,
        "the robot model (`bundled:mobile_ur10`, `bundled:ur10`)",
        missing="the robot's URDF (relative path, or bundled:NAME)"),
    Key("arm_base", Text(), "arm_base", "frame {a}"),
    Key("ee", Text(), "ee", "frame {e}"),
    Key("base_frame", Text(), "base_link",
        "frame {b}: the nominal `T_ba` is {a} in it, when the URDF has it"),
    Key("tool_frame", Text(), "tool",
        "frame {t}: the nominal `T_et` is {t} in {e}, when the URDF has it"),
    Key("joints", Strings(), (), "names on the joints topic, in the model's coordinate order",
        doc_default="the model's coordinates"),
)


def _block(spec: ProblemSpec, name: str, nominal: np.ndarray) -> SE3Block:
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
                      intended=p.prior_intended)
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


def arm_calibrator(spec: ProblemSpec, constraints: Sequence[Constraint] = ()) -> ArmCalibrator:
    """The arm problem of a file (robot, frames, parameters, constraints, noise), unsolved."""
    from casadi_calib.kinematics import pinocchio_pose
    from casadi_calib.robot import load_urdf

    if spec.urdf is None:
        raise DataError(f"{spec.path}: robot.urdf: missing")
    model = load_urdf(spec.urdf)
    robot = spec.robot
    q0 = np.zeros(model.nv)
    frame_names = {model.frames[i].name for i in range(len(model.frames))}

    def nominal(frame: str, base: str) -> np.ndarray:
        if frame in frame_names and base in frame_names:
            return np.asarray(pinocchio_pose(model, frame, q0, base=base))
        return np.eye(4)

    return ArmCalibrator(
        model,
        arm_base=robot["arm_base"],
        ee=robot["ee"],
        mode=spec.options["mode"],
        T_ba=_block(spec, "T_ba", nominal(robot["arm_base"], robot["base_frame"])),
        T_et=_block(spec, "T_et", nominal(robot["tool_frame"], robot["ee"])),
        joint_offsets=spec.options["joint_offsets"],
        hold_gauge=spec.options["hold_gauge"],
        weak=(spec.options["weak_position"], spec.options["weak_rotation"]),
        constraints=[*(_constraint(c) for c in spec.constraints), *constraints],
        sigma_position=common.pose_sigmas(spec)[0],
        sigma_rotation=common.pose_sigmas(spec)[1],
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


def _base_poses(
    samples: ArmSamples, uses: Uses
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``T_wb`` of the samples, the base's Vicon poses through the used base's zero pose, and
    the covariance of each (carried through the same re-zeroing)."""
    T_wb, cov_T_wb = samples.T_wb, samples.cov_T_wb
    if T_wb is not None and "base" in uses:
        base = exports_of(uses["base"])
        # recorded under the same vicon_bridge zero pose Z_0 as the base's recordings
        active = np.asarray(base.get("active_zero_pose", np.eye(4)))
        zero = common.zero_pose_from(base["zero_pose"])
        T_wb = apply_zero_pose(recorded_to_raw(T_wb, active), zero)
        if cov_T_wb is not None:
            cov_T_wb = rezeroed_covariance(cov_T_wb, zero, active)
    return T_wb, cov_T_wb


class ArmKind(Kind):
    name = "arm"
    summary = "arm mount `T_ba` and tool `T_et` (sec. 4, eqs. 1, 4, 5)"
    bags = (Key("bags", Bags(), common.REQUIRED, "the recording's bag files",
                missing="the recording's bag files (relative to this file)"),
            Key("validation_bags", Bags(), None,
                "a separate recording (same topics) predicted by the calibration, not fitted",
                doc_default="none"))
    keys = {
        "data": (
            common.topic("tool_topic", POSE_TYPES, True, "the tool's Vicon pose"),
            common.joints_topic(True),
            common.base_topic(False, "none (required with `[uses] base`)"),
            Key("time_offset", TimeOffset(), "estimate",
                "mocap stamps minus joint stamps (vicon_bridge latency)", "s"),
        ),
        "robot": ROBOT_KEYS,
        "options": (
            Key("mode", Text(("both", "T_et", "T_ba")), "both",
                "which transforms are estimated (the other is known: its nominal)"),
            Key("joint_offsets", Flag(), False, "also estimate joint-angle offsets `dq`"),
            Key("start", Text(("closed_form", "nominal")), "closed_form",
                "where the solve starts: the closed-form solution (Shah 2013; needs samples that "
                "rotate about two axes), or the nominal values (`[parameters]` xyz/rpy, else "
                "the URDF's)"),
            Key("hold_gauge", Flag(), True,
                "hold at 0 the joint offsets a frame absorbs (found from the Jacobian's null "
                "space; named in a warning and in `estimates.dq_held`)"),
            Key("weak_position", Number(positive=True, within=Range(1e-6, 10.0)), 0.01,
                "a T_ba/T_et translation 1-sigma above this is a warning", "m"),
            Key("weak_rotation", Number(positive=True, within=Range(1e-6, 3.2)), math.radians(1.0),
                "a T_ba/T_et rotation 1-sigma above this is a warning", "rad",
                doc_default="`0.01745` (1 deg)"),
        ),
        "noise": common.POSE_NOISE,
        "outputs": (common.output_names(("T_ba", "T_et")),),
        "plan": plan_keys.KEYS,
    }
    uses = (Use("base", ("base", "base_centre"),
                "the base zero pose that turns the base's Vicon poses into `T_wb`",
                " (with [uses] yaw)"),)
    outputs = ("calibration.yaml", "urdf_origins.xml", "robot_calibrated.urdf",
               "static_transforms.launch", "static_transforms.launch.py")
    blocks = ("T_ba", "T_et")
    example = Example({"bags": "arm"}, ("base",), _example)

    def validate(self, spec: ProblemSpec, error: ErrorAt) -> None:
        from casadi_calib.robot import coordinate_names, load_urdf

        if "base" in spec.uses and spec.bags and "base_topic" not in spec.topics:
            raise error("data", "base_topic", "missing: [uses] base needs the base's Vicon topic")
        assert spec.urdf is not None
        try:
            model = load_urdf(spec.urdf)
        except CalibError as err:
            raise error("robot", "urdf", str(err)) from err
        names = [model.frames[i].name for i in range(len(model.frames))]
        for key in ("arm_base", "ee"):
            if spec.robot[key] not in names:
                raise error("robot", key, f"frame {spec.robot[key]!r} is not in {spec.urdf.name}")
        for key, block in (("base_frame", "T_ba"), ("tool_frame", "T_et")):
            # a frame named on purpose gives the nominal; absent, the default name may be
            # missing from the URDF and the nominal is then the identity (or [parameters])
            if f"robot.{key}" in spec.given and spec.robot[key] not in names:
                raise error("robot", key, f"frame {spec.robot[key]!r} is not in "
                            f"{spec.urdf.name}: it would give {block} an identity nominal "
                            f"(leave {key} out, or set [parameters.{block}] xyz/rpy)")
        coordinates = coordinate_names(model)
        joints = spec.robot["joints"]
        if joints and len(joints) != len(coordinates):
            raise error("robot", "joints", f"expected {len(coordinates)} names, one per "
                        f"coordinate of {spec.urdf.name} ({', '.join(coordinates)}), got "
                        f"{len(joints)}")
        if spec.plan:
            plan_keys.validate_plan(spec.plan, model, list(joints) or coordinates, error)

    def samples(self, spec: ProblemSpec) -> dict[str, Any]:
        from casadi_calib.robot import load_urdf

        assert spec.urdf is not None
        return {"arm": self._samples(spec, load_urdf(spec.urdf))}

    def _samples(self, spec: ProblemSpec, model: Any, key: str = "bags") -> ArmSamples:
        from casadi_calib.robot import coordinate_names

        if not spec.bags:
            raise DataError(f"{spec.path}: data: missing: nothing is recorded yet (a plan: "
                            f"casadi-calib plan {spec.path.name} --out DIR)")
        names = list(spec.robot["joints"]) or coordinate_names(model)
        requests: dict[str, Any] = {
            "q": JointTopic(spec.topics["joints_topic"], names),
            "tool": PoseTopic(spec.topics["tool_topic"]),
        }
        if "base_topic" in spec.topics:
            requests["base"] = PoseTopic(spec.topics["base_topic"])
        s = common.read(spec, key, requests)
        return arm_samples(
            s["q"], s["tool"], s.get("base"), config=common.static_config(spec),
            time_offset_ns=spec.time_offset,
        )

    def solve(self, spec: ProblemSpec, uses: Uses, constraints: Sequence[Constraint]) -> Solved:
        calibrator = arm_calibrator(spec, constraints)
        samples = self._samples(spec, calibrator.model)
        T_wb, cov_T_wb = _base_poses(samples, uses)
        # the noise of every window's mean (tool and base, carried through the chain), unless
        # the file gives sigmas by hand
        hand = common.hand_noise(spec)
        cal = calibrator.solve(
            samples.q_a, samples.T_wt, T_wb=T_wb, gate=spec.noise["gate"],
            initial=spec.options["start"],
            cov_T_wt=None if hand else samples.cov_T_wt,
            cov_T_wb=None if hand or T_wb is None else cov_T_wb,
        )
        solved = Solved(spec, {"arm": cal.result}, samples={"arm": common.samples_info(samples)})
        solved.noise["arm"] = common.noise_record(spec, samples.noise_summary())
        common.record_time_offset(solved, "arm", samples)
        for name in ("T_ba", "T_et"):
            solved.estimates[name] = common.transform(cal.result[name].value,
                                                      cal.result[name].std)
        if cal.joint_offsets is not None:
            solved.estimates["dq"] = common.vector(
                cal.joint_offsets, cal.result["dq"].std, "rad", tuple(cal.result["dq"].components)
            )
            solved.estimates["dq_held"] = list(cal.held_offsets)
        blocks = {"T_ba": cal.result["T_ba"], "T_et": cal.result["T_et"]}
        names = spec.output_options["names"]
        offsets = None
        if cal.joint_offsets is not None:
            dq = cal.result["dq"]
            offsets = {c: (float(v), float(s) if np.isfinite(s) else None)
                       for c, v, s in zip(dq.components, np.ravel(dq.value), dq.std, strict=True)}
            offsets.update({c: (0.0, 0.0) for c in cal.held_offsets})
        solved.writers.append(("calibration.yaml", lambda p: write_calibration_yaml(
            p, blocks, names=names, joint_offsets=offsets)))
        self._frame_writers(spec, solved, cal)
        sigma = common.pose_sigmas(spec)
        extra = None
        if spec.bags.get("validation_bags"):
            other = self._samples(spec, calibrator.model, "validation_bags")
            extra = (other.q_a, other.T_wt, _base_poses(other, uses)[0])
            solved.samples["validation"] = common.samples_info(other)
        solved.validation = {"arm": validate_arm(
            calibrator, samples.q_a, samples.T_wt, T_wb, cal, sigma, extra,
            cov_T_wt=None if hand else samples.cov_T_wt, cov_T_wb=None if hand else cov_T_wb,
        )}
        return solved

    def _frame_writers(self, spec: ProblemSpec, solved: Solved, cal: Any) -> None:
        """The calibrated URDF, its joints' origins and the static transform launch files."""
        assert spec.urdf is not None
        urdf, robot = spec.urdf, spec.robot
        transforms = {
            "T_ba": (robot["base_frame"], robot["arm_base"], cal.T_ba),
            "T_et": (robot["ee"], robot["tool_frame"], cal.T_et),
        }
        offsets = None
        if cal.joint_offsets is not None:
            names = cal.result["dq"].components
            offsets = {n: float(v) for n, v in zip(names, cal.joint_offsets, strict=True)
                       if v != 0.0}
        solved.frames = {k: {"parent": p, "child": c} for k, (p, c, _) in transforms.items()}
        solved.writers.append(("robot_calibrated.urdf",
                               lambda p: write_arm_urdfs(urdf, p, None, transforms, offsets)))
        solved.writers.append(("urdf_origins.xml",
                               lambda p: write_arm_urdfs(urdf, None, p, transforms, offsets)))
        statics = [(k, p, c, T) for k, (p, c, T) in transforms.items()]
        for name in ("static_transforms.launch", "static_transforms.launch.py"):
            solved.writers.append((name, lambda p: write_static_transforms(p, statics)))

    def engine_problem(self, spec: ProblemSpec) -> Problem:
        return arm_calibrator(spec).problem

    def headline(self, estimates: Mapping[str, Any]) -> str:
        parts = []
        for name in ("T_ba", "T_et"):
            xyz = ", ".join(f"{1e3 * v:+.1f}" for v in estimates[name]["xyz"])
            parts.append(f"{name} xyz [{xyz}] mm")
        return "; ".join(parts)


KIND = ArmKind()

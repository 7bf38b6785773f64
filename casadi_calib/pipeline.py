"""One problem file solved: recordings -> samples -> calibration -> output files.

:func:`solve_problem` takes a validated :class:`~casadi_calib.io.spec.ProblemSpec` and the
results of the problems it uses, reads its recordings, runs its calibration and returns a
:class:`Solved`: the engine's results, the estimates as plain data, what later problems take
from it (``exports``), and :meth:`Solved.write` puts its output files into a folder.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import (
    ArmCalibrator,
    BaseCentre,
    BaseYaw,
    ForceCalibration,
    ZeroPose,
    apply_zero_pose,
    base_zero_pose,
    calibrate_base_centre,
    calibrate_base_yaw,
    calibrate_force_orientation,
    calibrate_force_tilt,
)
from casadi_calib.calibrations.zero_pose import recorded_to_raw, zero_pose
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Loss
from casadi_calib.engine.result import Result
from casadi_calib.errors import DataError, ProblemError, SpecError
from casadi_calib.io import (
    JointTopic,
    PoseTopic,
    Recording,
    StaticConfig,
    WrenchTopic,
    arm_samples,
    base_drive_samples,
    base_rotation_samples,
    force_samples,
)
from casadi_calib.io.spec import SE3_COMPONENTS, ProblemSpec
from casadi_calib.outputs import (
    write_calibration_yaml,
    write_force_yaml,
    write_urdf_origins,
    write_vicon_zero_pose,
)


@dataclass
class Solved:
    """A solved problem. ``results`` are the engine's, by solve (``"yaw"``, ``"centre"``,
    ``"arm"``, ``"force"``); ``estimates`` the quantities a user copies, as JSON-ready data;
    ``exports`` what dependent problems use (plain data); ``samples`` per recording the
    number of samples found and why candidates were dropped."""

    spec: ProblemSpec
    results: dict[str, Result]
    estimates: dict[str, Any]
    exports: dict[str, Any]
    samples: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    time_s: float = 0.0
    writers: list[Any] = field(default_factory=list, repr=False)

    def write(self, folder: Path) -> list[str]:
        """Write the output files the problem asks for into ``folder``; their names."""
        names = []
        for name, writer in self.writers:
            if name in self.spec.outputs:
                writer(folder / name)
                names.append(name)
        return names


def _read(spec: ProblemSpec, key: str, requests: dict[str, Any]) -> dict[str, Any]:
    """The requested streams of one of the problem's recordings (untyped: by request)."""
    stamp = cast(Any, spec.topics["stamp"])
    with Recording(spec.bags[key]) as rec:
        return dict(rec.read(requests, stamp=stamp))


def _static(spec: ProblemSpec) -> StaticConfig:
    values: dict[str, Any] = dict(spec.static)
    if "min_messages" in values:
        values["min_messages"] = int(values["min_messages"])
    return StaticConfig(**values)


def _loss(spec: ProblemSpec) -> Loss:
    return Loss(spec.noise["loss"], spec.noise["loss_scale"])


def _samples_info(samples: Any) -> dict[str, Any]:
    return {
        "count": len(samples.windows),
        "summary": samples.summary,
        "rejected": [r.reason for r in samples.rejected],
    }


def _vector(value: np.ndarray, std: np.ndarray, unit: str, names: tuple[str, ...]) -> dict:
    return {
        "value": dict(zip(names, np.asarray(value, float).ravel().tolist(), strict=True)),
        "std": dict(zip(names, [_finite(s) for s in np.asarray(std).ravel()], strict=True)),
        "unit": unit,
    }


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _transform(T: np.ndarray, std: np.ndarray) -> dict[str, Any]:
    return {
        "xyz": T[:3, 3].tolist(),
        "rpy": lie.rotation_to_rpy(T[:3, :3]).tolist(),
        "quat_xyzw": lie.rotation_to_quat_xyzw(T[:3, :3]).tolist(),
        "matrix": T.tolist(),
        "std": dict(zip(SE3_COMPONENTS, [_finite(s) for s in std], strict=True)),
    }


def _zero_pose_data(zero: ZeroPose) -> dict[str, Any]:
    return {"T": zero.T.tolist(), "covariance": zero.covariance.tolist()}


def _zero_pose_from(data: Mapping[str, Any]) -> ZeroPose:
    return ZeroPose(np.asarray(data["T"], float), np.asarray(data["covariance"], float))


def _yaw(spec: ProblemSpec) -> tuple[BaseYaw, dict[str, Any]]:
    requests = {
        "base": PoseTopic(spec.topics["base_topic"]),
        "q": JointTopic(spec.topics["joints_topic"]),
    }
    s = _read(spec, "drive_bags", requests)
    samples = base_drive_samples(
        s["base"], s["q"], config=_static(spec), time_offset_ns=spec.time_offset
    )
    yaw = calibrate_base_yaw(
        list(samples.drives),
        frame=spec.options["frame"],
        command_direction=spec.options["command_direction"],
        sigma_position=spec.noise["sigma_position"],
        sigma_rotation=spec.noise["sigma_rotation"],
        loss=_loss(spec),
    )
    return yaw, _samples_info(samples)


def _centre(spec: ProblemSpec) -> tuple[BaseCentre, dict[str, Any]]:
    requests: dict[str, Any] = {"base": PoseTopic(spec.topics["base_topic"])}
    if "joints_topic" in spec.topics:
        requests["q"] = JointTopic(spec.topics["joints_topic"])
    s = _read(spec, "rotation_bags", requests)
    samples = base_rotation_samples(
        s["base"], s.get("q"), config=_static(spec), time_offset_ns=spec.time_offset
    )
    centre = calibrate_base_centre(
        samples.T_wv,
        planar=spec.options["planar"],
        height=spec.options["height"],
        sigma_position=spec.noise["sigma_position"],
        sigma_rotation=spec.noise["sigma_rotation"],
        loss=_loss(spec),
    )
    return centre, _samples_info(samples)


def _yaw_estimate(yaw: BaseYaw) -> dict[str, Any]:
    return {"value": yaw.theta_vb, "std": _finite(yaw.std), "unit": "rad"}


def _yaw_from(data: Mapping[str, Any]) -> BaseYaw:
    """The yaw a base_yaw problem found, as :func:`base_zero_pose` takes it."""
    theta, std = float(data["theta_vb"]), float(data["std"])
    return BaseYaw(cast(Result, None), theta, std, theta, ())


def _zero_pose_outputs(solved: Solved, zero: ZeroPose, std_known: bool = True) -> None:
    """vicon_bridge's zero pose files, the estimate and the export of a zero pose."""
    subject, segment = solved.spec.vicon["subject"], solved.spec.vicon["segment"]
    for name in ("zero_pose.yaml", "zero_pose.launch"):
        solved.writers.append((name, lambda p: write_vicon_zero_pose(p, zero, subject, segment)))
    std = [_finite(s) if std_known else None for s in zero.std]
    solved.estimates["zero_pose"] = {
        "position": zero.position.tolist(),
        "orientation_xyzw": zero.orientation_xyzw.tolist(),
        "std": dict(zip(SE3_COMPONENTS, std, strict=True)),
    }
    solved.exports["zero_pose"] = _zero_pose_data(zero)


def _base_outputs(solved: Solved, zero: ZeroPose | None, transforms: dict[str, Any]) -> None:
    solved.writers.append(("calibration.yaml", lambda p: write_calibration_yaml(p, transforms)))
    if zero is not None:
        _zero_pose_outputs(solved, zero)


def _solve_zero_pose(spec: ProblemSpec, uses: Mapping[str, Solved | Mapping[str, Any]]) -> Solved:
    """Note sec. 2: ``T_wv^0 = T_vr^-1`` (composed with the zero pose active while recording),
    from a given ``T_vr`` or from the base problem this one uses."""
    solved = Solved(spec, {}, {}, {}, {})
    if "base" in uses:
        _zero_pose_outputs(solved, _zero_pose_from(_exports(uses["base"])["zero_pose"]))
        return solved
    xyz, quat = spec.options["T_vr"]
    T_vr = lie.transform(lie.quat_xyzw_to_rotation(np.asarray(quat)), np.asarray(xyz))
    zero = zero_pose(T_vr, active_zero_pose=_active_zero_pose(spec))
    # A T_vr given as numbers carries no uncertainty: its sigma is unknown, not zero.
    unknown = ZeroPose(zero.T, np.full((6, 6), np.nan))
    _zero_pose_outputs(solved, unknown, std_known=False)
    return solved


def _solve_base(spec: ProblemSpec, uses: Mapping[str, Solved | Mapping[str, Any]]) -> Solved:
    solved = Solved(spec, {}, {}, {}, {})
    yaw: BaseYaw | None = None
    if spec.kind in ("base_yaw", "base"):
        yaw, solved.samples["drive"] = _yaw(spec)
        solved.results["yaw"] = yaw.result
        solved.estimates["theta_vb"] = _yaw_estimate(yaw)
        solved.exports["yaw"] = {"theta_vb": yaw.theta_vb, "std": yaw.std}
    if "yaw" in uses:
        yaw = _yaw_from(_exports(uses["yaw"])["yaw"])
    zero = None
    transforms: dict[str, Any] = {}
    if spec.kind in ("base_centre", "base"):
        centre, solved.samples["rotation"] = _centre(spec)
        solved.results["centre"] = centre.result
        solved.estimates["r_v_bv"] = _vector(
            centre.r_v_bv, np.sqrt(np.diag(centre.covariance)), "m", ("x", "y", "z")
        )
        planar_names = ("x", "y", "z")[: len(centre.r_w_bw)]
        solved.estimates["r_w_bw"] = _vector(
            centre.r_w_bw, centre.result["r_w_bw"].std, "m", planar_names
        )
        if yaw is not None:
            active = _active_zero_pose(spec)
            zero = base_zero_pose(centre, yaw, active_zero_pose=active)
            solved.exports["active_zero_pose"] = active.tolist()
            # {b} in the recorded model frame; the zero pose is its inverse times Z_0
            transforms["T_vb"] = lie.transform(yaw.C_vb, centre.r_v_bv)
        else:
            # Without the yaw only the centre is known: written with an identity rotation.
            transforms["r_v_bv"] = lie.transform(np.eye(3), centre.r_v_bv)
    if yaw is not None and not transforms:
        transforms["C_vb"] = lie.transform(yaw.C_vb, np.zeros(3))
    _base_outputs(solved, zero, transforms)
    return solved


def _active_zero_pose(spec: ProblemSpec) -> np.ndarray:
    """The zero pose vicon_bridge applied while the base was recorded (identity: raw poses)."""
    pose = spec.options.get("active_zero_pose")
    if pose is None:
        return np.eye(4)
    xyz, quat_xyzw = pose
    C = lie.quat_xyzw_to_rotation(np.asarray(quat_xyzw))
    return np.asarray(lie.transform(C, np.asarray(xyz)))


def _exports(dep: Solved | Mapping[str, Any]) -> Mapping[str, Any]:
    return dep.exports if isinstance(dep, Solved) else dep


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
        prior = Prior(sigma=[p.prior_sigma.get(c, np.inf) for c in SE3_COMPONENTS])
    return SE3Block(
        name, nominal, fixed=p.fixed, lower=p.lower or None, upper=p.upper or None, prior=prior
    )


def _constraint(c: Any) -> Constraint:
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
    frames = spec.frames
    q0 = np.zeros(model.nv)
    frame_names = {model.frames[i].name for i in range(len(model.frames))}

    def nominal(frame: str, base: str) -> np.ndarray:
        if frame in frame_names and base in frame_names:
            return np.asarray(pinocchio_pose(model, frame, q0, base=base))
        return np.eye(4)

    return ArmCalibrator(
        model,
        arm_base=frames["arm_base"],
        ee=frames["ee"],
        mode=spec.options["mode"],
        T_ba=_block(spec, "T_ba", nominal(frames["arm_base"], frames["base"])),
        T_et=_block(spec, "T_et", nominal(frames["tool"], frames["ee"])),
        joint_offsets=spec.options["joint_offsets"],
        constraints=[*(_constraint(c) for c in spec.constraints), *constraints],
        sigma_position=spec.noise["sigma_position"],
        sigma_rotation=spec.noise["sigma_rotation"],
        loss=_loss(spec),
    )


def _solve_arm(
    spec: ProblemSpec,
    uses: Mapping[str, Solved | Mapping[str, Any]],
    constraints: Sequence[Constraint],
) -> Solved:
    from casadi_calib.robot import coordinate_names

    calibrator = arm_calibrator(spec, constraints)
    model = calibrator.model
    names = list(spec.joints) or coordinate_names(model)
    requests: dict[str, Any] = {
        "q": JointTopic(spec.topics["joints_topic"], names),
        "tool": PoseTopic(spec.topics["tool_topic"]),
    }
    if "base_topic" in spec.topics:
        requests["base"] = PoseTopic(spec.topics["base_topic"])
    s = _read(spec, "bags", requests)
    samples = arm_samples(
        s["q"], s["tool"], s.get("base"), config=_static(spec), time_offset_ns=spec.time_offset
    )
    T_wb = samples.T_wb
    if T_wb is not None and "base" in uses:
        base = _exports(uses["base"])
        # recorded under the same vicon_bridge zero pose Z_0 as the base's recordings
        raw = recorded_to_raw(T_wb, np.asarray(base.get("active_zero_pose", np.eye(4))))
        T_wb = apply_zero_pose(raw, _zero_pose_from(base["zero_pose"]))
    cal = calibrator.solve(samples.q_a, samples.T_wt, T_wb=T_wb)
    solved = Solved(spec, {"arm": cal.result}, {}, {}, {"arm": _samples_info(samples)})
    for name in ("T_ba", "T_et"):
        solved.estimates[name] = _transform(cal.result[name].value, cal.result[name].std)
    if cal.joint_offsets is not None:
        solved.estimates["dq"] = _vector(
            cal.joint_offsets, cal.result["dq"].std, "rad", tuple(cal.result["dq"].components)
        )
    blocks = {"T_ba": cal.result["T_ba"], "T_et": cal.result["T_et"]}
    solved.writers.append(("calibration.yaml", lambda p: write_calibration_yaml(p, blocks)))
    solved.writers.append(("urdf_origins.xml", lambda p: write_urdf_origins(p, blocks)))
    return solved


def _solve_force(spec: ProblemSpec) -> Solved:
    requests: dict[str, Any] = {"f": WrenchTopic(spec.topics["wrench_topic"])}
    if "joints_topic" in spec.topics:
        requests["q"] = JointTopic(spec.topics["joints_topic"])
    s = _read(spec, "bags", requests)
    o = spec.options
    samples = force_samples(
        s["f"], o["mass_kg"], s.get("q"), config=_static(spec), gravity=o["gravity"]
    )
    C_nom = np.asarray(lie.rpy_to_rotation(np.asarray(o["sensor_rpy"])))
    g = (0.0, 0.0, -o["gravity"])
    common = {"gravity": g, "sigma": spec.noise["sigma_force"], "loss": _loss(spec)}
    cal: ForceCalibration
    if o["mode"] == "tilt":
        cal = calibrate_force_tilt(samples.f_f, C_nom, o["mass_kg"], **common)
    else:
        cal = calibrate_force_orientation(
            samples.f_f, C_nom, o["mass_kg"], bias=o["bias"], scale=o["scale"], **common
        )
    solved = Solved(spec, {"force": cal.result}, {}, {}, {"force": _samples_info(samples)})
    solved.estimates["tilt"] = {"value": cal.tilt, "std": _finite(cal.tilt_std), "unit": "rad"}
    solved.estimates["C_bf_quat_xyzw"] = cal.C_bf_quat_xyzw.tolist()
    solved.estimates["delta_C_quat_xyzw"] = cal.delta_quat_xyzw.tolist()
    solved.estimates["magnitude_mismatch"] = cal.magnitude_mismatch
    solved.writers.append(("force.yaml", lambda p: write_force_yaml(p, cal)))
    return solved


def solve_problem(
    spec: ProblemSpec,
    uses: Mapping[str, Solved | Mapping[str, Any]] | None = None,
    *,
    constraints: Sequence[Constraint] = (),
) -> Solved:
    """Solve one problem. ``uses`` maps each role of ``spec.uses`` to that problem's
    :class:`Solved` (or its ``exports``); without it, the problems used are solved first.
    ``constraints`` are added to the file's (arm problems: any CasADi expression of the blocks
    ``T_ba``, ``T_et``, e.g. ``Constraint("reach", lambda v: v["T_et"][2, 3], upper=0.2)``)."""
    if constraints and spec.kind != "arm":
        raise ProblemError(f"{spec.path}: a {spec.kind} problem takes no constraints")
    uses = dict(uses or {})
    for role, path in spec.uses.items():
        if role not in uses:
            from casadi_calib.io.spec import load_problem

            uses[role] = solve_problem(load_problem(path))
    started = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if spec.kind == "arm":
            solved = _solve_arm(spec, uses, constraints)
        elif spec.kind == "force":
            solved = _solve_force(spec)
        elif spec.kind == "zero_pose":
            solved = _solve_zero_pose(spec, uses)
        else:
            solved = _solve_base(spec, uses)
    solved.warnings = list(dict.fromkeys(str(w.message) for w in caught))
    solved.time_s = time.perf_counter() - started
    return solved


def solve(problem: Any, data: Mapping[str, Any] | None = None, **options: Any) -> Any:
    """``casadi_calib.solve``: a loaded problem file (:class:`ProblemSpec`, from
    ``load_problem``) is solved with :func:`solve_problem` (``options``: its keywords) and gives
    a :class:`Solved` (``.results``: the engine's :class:`Result` per estimate); an engine
    :class:`~casadi_calib.engine.problem.Problem` is solved on ``data`` by
    :func:`casadi_calib.engine.solve.solve` and gives its :class:`Result`."""
    if isinstance(problem, ProblemSpec):
        if data is not None:
            raise ProblemError(f"{problem.path}: a problem file brings its own data")
        return solve_problem(problem, **options)
    from casadi_calib.engine.solve import solve as solve_engine

    if data is None:
        raise ProblemError("solving an engine Problem needs its data (per residual term)")
    return solve_engine(problem, data, **options)


def engine_problem(spec: ProblemSpec) -> Problem:
    """The engine problem a file solves, unsolved: what ``casadi-calib export`` generates.

    Arm and force problems only: the base calibrations' problems depend on their recordings
    (the number of drives) and are small enough not to need compiling."""
    from casadi_calib.calibrations.force import orientation_problem, tilt_problem

    if spec.kind == "arm":
        return arm_calibrator(spec).problem
    if spec.kind == "force":
        o = spec.options
        g = (0.0, 0.0, -float(o["gravity"]))
        sigma = float(spec.noise["sigma_force"])
        if o["mode"] == "tilt":
            return tilt_problem(float(o["mass_kg"]), g, sigma, _loss(spec))
        return orientation_problem(
            float(o["mass_kg"]), g, sigma, bool(o["bias"]), bool(o["scale"]), _loss(spec)
        )
    raise SpecError(
        f"{spec.path}: export covers arm and force problems, not {spec.kind} (its problem "
        "depends on the recordings and is solved quickly without compiled code)"
    )


def export_problem(spec: ProblemSpec, out_dir: Path) -> dict[str, Path]:
    """C code, header, compiled library and description of a file's residuals (one sample, and
    mapped over a chunk of samples as the solver calls them) in ``out_dir``."""
    from casadi_calib.engine.problem import CHUNK

    problem = engine_problem(spec)
    return problem.export(out_dir, counts=(CHUNK,), name=spec.path.stem.replace("-", "_"))

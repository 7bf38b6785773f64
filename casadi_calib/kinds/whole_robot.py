"""``kind = "whole_robot"``: a base problem and an arm problem solved as one NLP
(:mod:`casadi_calib.calibrations.robot`): the base's forward direction, centre of rotation
(its zero pose) and the arm's ``T_ba``, ``T_et`` estimated once from all their recordings.

The file names the two problems in ``[uses]`` (``base``, ``arm``; the arm must use that same
base problem): their recordings, topics, noise, robot, parameters and constraints are theirs.
They are solved first as they stand (the start, and what the report compares with); the joint
solve then refits every term together, each recording weighted as in its own solve (the arm's
unmodelled error at its own solve's estimate), and writes the union of their files under the
same names, from the joint estimates.

``[options] base`` says how the arm's recording sees the base: ``"still"`` (the default: the
base stands still while the arm moves, one unknown pose measured by every window's base mean,
:mod:`casadi_calib.calibrations.still_base`; a base that moved by more than its noise is
detected by its windows' chi2 and solved per window, with a warning), or ``"per_window"``
(each window's measured base pose, its noise carried into that window's arm residual, as the
arm's own solve does).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from casadi_calib.calibrations.arm import POSE_PATTERNS
from casadi_calib.calibrations.chain import residual_covariance
from casadi_calib.calibrations.robot import RobotCalibration, calibrate_robot
from casadi_calib.calibrations.still_base import still_base
from casadi_calib.calibrations.validation import validate_arm
from casadi_calib.calibrations.zero_pose import (
    apply_zero_pose,
    recorded_to_raw,
    rezeroed_covariance,
)
from casadi_calib.engine import Constraint, variance
from casadi_calib.engine.quality import gate_range
from casadi_calib.engine.result import Result
from casadi_calib.errors import FitQualityWarning, ProblemError, silenced, warn
from casadi_calib.kinds import arm, base, common
from casadi_calib.kinds.arm_flange import uses_flange
from casadi_calib.kinds.arm_records import ArmArrays
from casadi_calib.kinds.base import BaseArrays
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses
from casadi_calib.outputs.calibration_files import write_calibration_yaml
from casadi_calib.problem_file import spec as parser
from casadi_calib.problem_file.declarations import (
    SE3_COMPONENTS,
    AnySpec,
    ErrorAt,
    Key,
    Text,
    Use,
)
from casadi_calib.records.estimates import (
    Estimates,
    ScalarEstimate,
    TransformEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.json_types import Json, JsonObject
from casadi_calib.robot.kinematics import forward_kinematics


@dataclass(frozen=True)
class CrossCovariance:
    """``Cov(xi_rows, xi_columns)`` of two estimates' right perturbations (6x6: rows the first's
    ``x, y, z, rx, ry, rz``, columns the second's; m^2, m rad, rad^2)."""

    rows: str
    columns: str
    matrix: tuple[tuple[float, ...], ...]

    @classmethod
    def of(cls, rows: str, columns: str, matrix: np.ndarray) -> CrossCovariance:
        return cls(rows, columns, tuple(tuple(float(v) for v in row) for row in matrix))

    def to_json(self) -> JsonObject:
        return {"rows": self.rows, "columns": self.columns,
                "components": list(SE3_COMPONENTS), "matrix": [list(r) for r in self.matrix]}

    def units(self) -> Json:
        return "m^2, m rad, rad^2 (translation rows/columns in m, rotation in rad)"


@dataclass(frozen=True)
class JointCovariance:
    """The joint solve's covariance of every free component (``labels``: ``block.component``;
    m, rad, and the products), cross-covariances between the base's and the arm's included."""

    labels: tuple[str, ...]
    matrix: tuple[tuple[float | None, ...], ...]

    @classmethod
    def of(cls, labels: Sequence[str], matrix: np.ndarray) -> JointCovariance:
        return cls(tuple(labels), tuple(tuple(float(v) if np.isfinite(v) else None for v in row)
                                        for row in matrix))

    def to_json(self) -> JsonObject:
        return {"labels": list(self.labels), "matrix": [list(r) for r in self.matrix]}

    def units(self) -> Json:
        return "products of the labels' units (m, rad); null: undetermined"


@dataclass(frozen=True)
class RecordingFit:
    """The fit-quality gate of one recording's terms at the joint solution: ``chi2`` (their
    squared whitened residuals, included samples), against the two-sided 99.9 % range of its
    own solve's distribution (``dof`` and the noise's ``noise_dof``, ``correlation`` of that
    solve: the joint fit moves the recording's parameters by a fraction of a sigma, so its
    redundancy is that solve's to first order); ``status`` "suspect" outside."""

    recording: str
    terms: tuple[str, ...]
    chi2: float
    dof: int
    chi2_range: tuple[float, float] | None
    status: str

    def to_json(self) -> JsonObject:
        return {"recording": self.recording, "terms": list(self.terms), "chi2": self.chi2,
                "dof": self.dof, "chi2_range": None if self.chi2_range is None
                else list(self.chi2_range), "status": self.status}

    def units(self) -> Json:
        return "1 (chi2 of whitened residuals)"


@dataclass(frozen=True)
class RecordingFits:
    """Per recording its :class:`RecordingFit`."""

    fits: tuple[RecordingFit, ...]

    def to_json(self) -> Json:
        return [f.to_json() for f in self.fits]

    def units(self) -> Json:
        return "1 (chi2 of whitened residuals)"


RECORDINGS = (("drive", ("drive", "stop"), "base", "yaw"),
              ("rotation", ("centre",), "base", "centre"),
              ("arm", ("tool",), "arm", "arm"))
"""Per recording: its terms in the joint problem, and the problem and solve it comes from
(the still base's term, ``still_base``, is gated on its own: :func:`still_base_fit`)."""


def still_base_fit(result: Result, cal: RobotCalibration, gate: Any) -> RecordingFit | None:
    """The still base's term at the joint solution against the two-sided 99.9 % range of its
    windows' chi2 about their mean (6 (W - 1) degrees of freedom, :mod:`.still_base`: the
    joint fit moves the one base pose by a fraction of its sigma); None: solved per window."""
    if cal.still_base is None or "still_base" not in result.residuals:
        return None
    r = result.residuals["still_base"]
    chi2 = float(np.sum(np.square(r.whitened_after[r.mask])))
    test = cal.still_base
    status = "ok"
    if gate != "off" and chi2 > test.chi2_range[1]:
        status = "suspect"
        warn(f"the arm's base poses at the joint solution: chi2 {chi2:.1f} above its 99.9 % "
             f"range {test.chi2_range[0]:.1f}-{test.chi2_range[1]:.1f} (dof {test.dof}): the "
             'base moved; solve with [options] base = "per_window"', FitQualityWarning,
             stacklevel=2)
    return RecordingFit("arm base", ("still_base",), chi2, test.dof,
                        None if gate == "off" else test.chi2_range, status)


def recording_fits(result: Result, own: Mapping[str, Result], gate: Any,
                   cal: RobotCalibration | None = None) -> tuple[Result, RecordingFits]:
    """The gate per recording (:class:`RecordingFit`; ``own``: each recording's own solve by
    :data:`RECORDINGS`' names) and ``result`` made suspect, with a FitQualityWarning naming
    the recording, when one of them is outside its range."""
    fits = []
    for recording, terms, _, solve in RECORDINGS:
        present = tuple(t for t in terms if t in result.residuals)
        chi2 = float(sum(np.sum(np.square(r.whitened_after[r.mask]))
                         for r in (result.residuals[t] for t in present)))
        base = own[solve]
        dof = int(base.degrees_of_freedom)
        span = None
        status = "ok"
        if gate != "off" and dof > 0:
            span = gate_range(dof, noise_dof=base.gate_noise_dof,
                              correlation=base.gate_correlation)
            high = chi2 > span[1]
            if high or (gate == "two-sided" and chi2 < span[0]):
                status = "suspect" if high else "ok"
                warn(f"the {recording} recording's residuals at the joint solution: chi2 "
                     f"{chi2:.1f} outside its 99.9 % range {span[0]:.1f}-{span[1]:.1f} "
                     f"(dof {dof}): " + ("the joint fit does not fit it; solve its problem on "
                                         "its own and compare" if high else
                                         "below the range: its noise is overstated"),
                     FitQualityWarning, stacklevel=2)
        fits.append(RecordingFit(recording, present, chi2, dof, span, status))
    still = None if cal is None else still_base_fit(result, cal, gate)
    if still is not None:
        fits.append(still)
    if any(f.status == "suspect" for f in fits):
        result = dataclasses.replace(result, status="suspect")
    return result, RecordingFits(tuple(fits))


@dataclass(frozen=True)
class RobotEstimates(Estimates):
    """What a robot problem estimates: the base's forward direction ``theta_vb`` (rad) and
    centre ``r_v_bv`` (m) in its Vicon model, vicon_bridge's zero pose, ``T_ba`` and ``T_et``,
    the zero pose's cross-covariances with ``T_ba`` and ``T_et`` and the joint covariance of
    every free component."""

    theta_vb: ScalarEstimate
    r_v_bv: VectorEstimate
    zero_pose: ZeroPoseEstimate
    T_ba: TransformEstimate
    T_et: TransformEstimate
    zero_pose_T_ba: CrossCovariance
    zero_pose_T_et: CrossCovariance
    covariance: JointCovariance
    recordings: RecordingFits

    def headline(self) -> str:
        return "; ".join(common.headline_yaw(self.theta_vb)
                         + common.headline_centre(self.r_v_bv)
                         + [f"T_ba xyz {_mm(self.T_ba.xyz)} mm",
                            f"T_et xyz {_mm(self.T_et.xyz)} mm"])


def _mm(xyz: Any) -> str:
    return "(" + ", ".join(f"{1e3 * v:.2f}" for v in xyz) + ")"


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    return "\n".join([
        'kind = "whole_robot"',
        'description = "base and arm solved together: one problem over base.toml\'s and '
        'arm.toml\'s recordings (casadi-calib)"',
        "",
        "[uses]",
        'base = "base.toml"',
        'arm = "arm.toml"',
    ]) + "\n"


@dataclass(frozen=True)
class RobotOptions:
    """``[options]`` of a whole_robot problem."""

    base: Literal["still", "per_window"]
    """How the arm's recording sees the base (module docstring)."""


class RobotKind(Kind):
    name = "whole_robot"
    summary = ("the base (yaw, centre, zero pose) and the arm (`T_ba`, `T_et`) as one problem "
               "over a base and an arm problem's recordings")
    uses = (
        Use("base", ("base",), "the base problem (its rotation and drive recordings) solved "
            "with the arm"),
        Use("arm", ("arm",), "the arm problem (its recording, robot, parameters and "
            "constraints; it must use the same base problem) solved with the base"),
    )
    keys = {"options": (
        Key("base", Text(("still", "per_window")), "still",
            "how the arm's recording sees the base: `\"still\"`, one unknown pose for all its "
            "windows, each window's base mean a measurement of it (a base that moved more "
            "than its noise is detected by their chi2 and solved per window, warned); "
            "`\"per_window\"`, each window's measured pose, its noise carried into that "
            "window's arm residual (as the arm's own solve)"),
    )}
    settings = {"options": RobotOptions}
    outputs = ("calibration.yaml", "zero_pose.yaml", "zero_pose.launch",
               "robot_calibrated.urdf", "urdf_origins.xml", "static_transforms.launch",
               "static_transforms.launch.py")
    outputs_note = ("the base's and the arm's files under their names, from the joint "
                    "estimates: `calibration.yaml` (`T_vb`, `T_ba`, `T_et`), `zero_pose.yaml`, "
                    "`zero_pose.launch`, the calibrated URDF, launch files")

    example = Example({"rotation": "base_rotation", "drive": "base_drive", "arm": "arm"},
                      ("base", "arm"), _example)
    """The bundled example: the base's and the arm's (their recordings; the truth of all)."""
    validated_uses = ("base",)
    """The base's held-out fits are this problem's validation of its recordings (the arm's
    are computed at the joint solution: :func:`_validation`)."""

    def validate(self, spec: AnySpec, error: ErrorAt) -> None:
        for key in ("loss", "loss_scale"):
            if f"noise.{key}" in spec.given:
                raise error("noise", key, "each recording keeps its own problem's robust loss: "
                            "set it in the base's or the arm's file")
        for role in ("base", "arm"):
            if role not in spec.uses:
                raise error("uses", role, f"a whole_robot problem names its {role} problem: "
                            f'[uses] {role} = "{role}.toml"')

    def solve(self, spec: AnySpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        arm_spec = _used_spec(spec, uses, "arm")
        if arm_spec.uses.get("base") != spec.uses["base"]:
            raise ProblemError(
                f"{spec.path}: uses: the arm problem {spec.uses['arm'].name} must use the base "
                f"problem {spec.uses['base'].name} ([uses] base in the arm's file)")
        _check_arm(spec, arm_spec)
        base_solved = _used(spec, uses, "base", {}, validate)
        arm_solved = _used(spec, uses, "arm", {"base": base_solved}, validate)
        sampling = arm_solved.sampling.get("arm")
        if sampling is not None and sampling.mode != "static":
            raise _unfit(spec, arm_spec, f'sampling = "{sampling.mode}"')
        fits = base_solved.arrays.get("base")
        arrays = arm_solved.arrays.get("arm")
        if not isinstance(fits, BaseArrays) or not isinstance(arrays, ArmArrays):
            raise ProblemError(f"{spec.path}: the base or arm problem kept no samples to solve")
        cal = _joint(arm_spec, base_solved, arm_solved, fits, arrays, constraints,
                     spec.noise.gate, spec.options.base)
        solved = _solved(spec, base_solved, arm_solved, cal)
        solved.validation = (
            _validation(arm_spec, base_solved, arm_solved, cal, constraints) if validate
            else {**base_solved.validation, "arm": common.not_asked()})
        return solved


_KINDS = {"base": base.KIND, "arm": arm.KIND}
"""The kinds a whole_robot problem uses, for reading their files again."""


def _used_spec(spec: AnySpec, uses: Uses, role: str) -> AnySpec:
    given = uses.get(role)
    if isinstance(given, Solved):
        return given.spec
    return parser.load_problem(spec.uses[role], _KINDS)


def _used(spec: AnySpec, uses: Uses, role: str, inner: Mapping[str, Solved],
          validate: bool) -> Solved:
    """The used problem solved here (its samples are needed, not only its exports): as given
    when it was solved in this process, else solved again, quietly (its own result says its
    warnings), its held-out fits only with ``validate`` (the base's are this problem's)."""
    given = uses.get(role)
    if isinstance(given, Solved) and given.arrays:
        return given
    used = _used_spec(spec, uses, role)
    with silenced():
        return _KINDS[used.kind].solve(used, dict(inner), (), validate=validate)


def _unfit(spec: AnySpec, arm_spec: AnySpec, why: str) -> ProblemError:
    return ProblemError(
        f"{spec.path}: uses.arm: the joint problem takes an arm's frames from static poses "
        f"with joints and a URDF; {arm_spec.path.name} has {why}: solve it on its own")


def _check_arm(spec: AnySpec, arm_spec: AnySpec) -> None:
    """What the joint problem takes of an arm: poses (not a point), joints and a URDF (not
    flange poses), its frames only (no kinematics), both frames estimated."""
    options = arm_spec.options
    why = None
    if options.measurement != "pose":
        why = 'measurement = "point"'
    elif uses_flange(arm_spec) or arm_spec.urdf is None:
        why = "flange poses instead of joints and a URDF"
    elif arm.kinematics_of(arm_spec) != "none":
        why = f'kinematics = "{arm.kinematics_of(arm_spec)}"'
    elif options.mode != "both":
        why = f'mode = "{options.mode}"'
    if why is not None:
        raise _unfit(spec, arm_spec, why)


def _joint(arm_spec: AnySpec, base_solved: Solved, arm_solved: Solved, fits: BaseArrays,
           arrays: ArmArrays, constraints: Sequence[Constraint], gate: Any,
           base_model: Literal["still", "per_window"]) -> RobotCalibration:
    samples, model = arrays.samples, arrays.model
    if samples.T_wb is None or arrays.T_wb is None:
        raise ProblemError(f"{arm_spec.path}: the joint problem needs the base's poses in the "
                           "arm's recording (data.base_topic)")
    robot = arm_spec.robot
    n = len(samples.q_a)
    fk = forward_kinematics(model, robot.ee, base=robot.arm_base).map(n)
    T_ae = np.asarray(fk(np.asarray(samples.q_a, dtype=float).T)).reshape(4, n, 4)
    T_ae = T_ae.transpose(1, 0, 2)
    sigma = common.pose_sigmas(arm_spec)
    fixed = np.diag([sigma[0] ** 2] * 3 + [sigma[1] ** 2] * 3)
    cov_T_wv = samples.cov_T_wb
    if arrays.cov_T_wt is None:
        sensors: np.ndarray = np.broadcast_to(fixed, (n, 6, 6))
        cov_T_wv = None if base_model == "per_window" else np.broadcast_to(fixed, (n, 6, 6))
    elif cov_T_wv is None:
        sensors = residual_covariance(arrays.T_wb, samples.T_wt, arrays.cov_T_wt,
                                      arrays.cov_T_wb)
    else:
        sensors = np.asarray(arrays.cov_T_wt, dtype=float)  # the base's: calibrate_robot's
    result = arm_solved.results["arm"]
    found = result.model_error.get("tool")
    if base_model == "still" and cov_T_wv is not None:
        found = _still_model_error(arm_spec, arrays, constraints, result, found)
    cov = np.array(sensors)
    if found is not None and found.source != "none":
        cov = cov + variance.added(np.asarray(found.sigma, dtype=float) ** 2, POSE_PATTERNS)
    T_ba, T_et = arm.frame_blocks(arm_spec, model)
    yaw, centre = base_solved.results["yaw"], base_solved.results["centre"]
    start = {"theta": yaw["theta"].value, "heading": yaw["heading"].value
             if "heading" in yaw.blocks else None,
             "offset": yaw["offset"].value, "r_v_bv": centre["r_v_bv"].value,
             "r_w_bw": centre["r_w_bw"].value, "T_ba": result["T_ba"].value,
             "T_et": result["T_et"].value}
    exports = base_solved.exports
    active = getattr(exports, "active_zero_pose", None)
    cal = calibrate_robot(
        fits.yaw, fits.centre, samples.T_wb, samples.T_wt, T_ae, T_ba=T_ba, T_et=T_et,
        start={k: v for k, v in start.items() if v is not None}, cov_tool=cov,
        sigma=[sigma[0]] * 3 + [sigma[1]] * 3, noise_dof=arrays.noise_dof,
        constraints=[*arm.frame_constraints(arm_spec), *constraints],
        active_zero_pose=active, gate=gate, loss=common.loss(arm_spec), cov_T_wv=cov_T_wv,
        base=base_model, base_noise_dof=_base_noise_dof(samples))
    return dataclasses.replace(cal, model_error=found if found is not None
                               and found.source != "none" else None)


def _still_model_error(arm_spec: AnySpec, arrays: ArmArrays, constraints: Sequence[Constraint],
                       result: Result, found: Any) -> Any:
    """The arm's unmodelled error estimated again (REML, the arm's own) on the still base:
    each window's tool pose about one base pose, the windows' weighted mean, weighted by the
    tool's noise alone (:func:`.arm_samples.still_poses`). The arm's own estimate is made on
    residuals whose noise is mostly the base's orientation noise times the lever arm, which a
    still base averages away; carried into the still model's far smaller tool noise, its
    spread (about that noise's size) would weigh and widen the joint fit. Unchanged when it
    was not estimated, or the base moved (the joint solve is then per window)."""
    if (found is None or found.source != "estimated" or arrays.T_wb is None
            or arrays.cov_T_wb is None or arrays.cov_T_wt is None):
        return found
    test = still_base(arrays.T_wb, arrays.cov_T_wb, _base_noise_dof(arrays.samples))
    if not test.still:
        return found
    n = len(arrays.T_wb)
    calibrator = arm.arm_calibrator(arm_spec, constraints, model=arrays.model)
    with silenced():
        again = calibrator.solve(
            arrays.samples.q_a, arrays.samples.T_wt,
            T_wb=np.broadcast_to(test.T_wv, (n, 4, 4)), cov_T_wt=arrays.cov_T_wt,
            cov_T_wb=np.zeros((n, 6, 6)), noise_dof=arrays.noise_dof, gate="off",
            initial={"T_ba": result["T_ba"].value, "T_et": result["T_et"].value},
            model_error="estimate")
    return again.result.model_error.get("tool", found)


def _base_noise_dof(samples: Any) -> float:
    """The degrees of freedom of the base's per-message noise estimate (inf: not estimated)."""
    found = samples.noise.get("base")
    return float("inf") if found is None else float(found.dof)


def _validation(arm_spec: AnySpec, base_solved: Solved, arm_solved: Solved,
                cal: RobotCalibration, constraints: Sequence[Constraint]) -> dict[str, Any]:
    """Per recording as their own problems validate them: the base's two recordings by the
    folds of the base's own solves (the base problem's documents), the arm's by folds of the
    arm's solve on base poses through the JOINT zero pose, predicting the held-out samples
    from ``T_ba``, ``T_et`` fitted to the others."""
    arrays = arm_solved.arrays["arm"]
    assert isinstance(arrays, ArmArrays)
    samples = arrays.samples
    active = getattr(base_solved.exports, "active_zero_pose", None)
    Z0 = np.eye(4) if active is None else np.asarray(active, dtype=float)
    T_wb = apply_zero_pose(recorded_to_raw(samples.T_wb, Z0), cal.zero_pose)
    cov_wb = (None if arrays.cov_T_wb is None or samples.cov_T_wb is None
              else rezeroed_covariance(samples.cov_T_wb, cal.zero_pose, Z0))
    calibrator = arm.arm_calibrator(arm_spec, constraints, model=arrays.model)
    doc = validate_arm(calibrator, samples.q_a, samples.T_wt, T_wb, cal,
                       common.pose_sigmas(arm_spec), None, cov_T_wt=arrays.cov_T_wt,
                       cov_T_wb=cov_wb, initial=arm_spec.options.start)
    out: dict[str, Any] = {k: v for k, v in base_solved.validation.items()}
    out["arm"] = doc
    return out


def _solved(spec: AnySpec, base_solved: Solved, arm_solved: Solved,
            cal: RobotCalibration) -> Solved:
    result, fits = recording_fits(cal.result, {**base_solved.results, **arm_solved.results},
                                  spec.noise.gate, cal)
    cal = dataclasses.replace(cal, result=result)
    solved = Solved(spec, {"robot": cal.result})
    for part in (base_solved, arm_solved):
        solved.samples.update(part.samples)
        solved.noise.update(part.noise)
        solved.sampling.update(part.sampling)
        solved.time_offsets.update(part.time_offsets)
    result = cal.result
    theta = result["theta"]
    r = result["r_v_bv"]
    # vicon_bridge's files, named as the base problem names them
    named = Solved(base_solved.spec)
    zero = common.add_zero_pose(named, cal.zero_pose)
    solved.writers.extend(named.writers)
    solved.frames.update(named.frames)
    arm_spec = arm_solved.spec
    arm.KIND._frame_writers(arm_spec, solved, cal)
    names = {**base_solved.spec.output_options.names, **arm_spec.output_options.names}
    transforms = {"T_vb": cal.T_vb, "T_ba": result["T_ba"], "T_et": result["T_et"]}
    solved.writers.append(("calibration.yaml",
                           lambda p: write_calibration_yaml(p, transforms, names=names)))
    solved.frames.update({k: v for k, v in base_solved.frames.items() if k == "T_vb"})
    solved.estimates = RobotEstimates(
        ScalarEstimate(float(np.ravel(theta.value)[0]), _std(theta.std[0]), "rad"),
        VectorEstimate.of(r.value, r.std, "m", ("x", "y", "z")),
        zero,
        TransformEstimate.of(result["T_ba"].value, result["T_ba"].std),
        TransformEstimate.of(result["T_et"].value, result["T_et"].std),
        CrossCovariance.of("zero_pose", "T_ba", cal.cross_T_ba),
        CrossCovariance.of("zero_pose", "T_et", cal.cross_T_et),
        JointCovariance.of(result.labels, result.covariance),
        fits,
    )
    return solved


def _std(s: float) -> float | None:
    return float(s) if np.isfinite(s) else None


KIND = RobotKind()


__all__ = ["KIND", "RobotEstimates"]

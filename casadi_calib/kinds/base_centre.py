"""``kind = "base_centre"``: the base's centre of rotation ``r_v_bv`` in its Vicon model {v}
(note sec. 3.1, eq. 2) from poses at several headings; with ``[uses] yaw`` also the base's
Vicon zero pose (sec. 2)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import BaseCentre, BaseYaw, ZeroPose, base_zero_pose
from casadi_calib.calibrations import calibrate_base_centre as calibrate
from casadi_calib.calibrations.validation import HeldOut, chi2_per_dof, validate_samples
from casadi_calib.engine import Constraint
from casadi_calib.errors import silenced
from casadi_calib.io import BaseRotationSamples, base_rotation_samples
from casadi_calib.kinds import common
from casadi_calib.kinds.base_yaw import (
    TIME_OFFSET,
    YawExport,
    YawExports,
    example_data,
    example_noise_and_outputs,
)
from casadi_calib.kinds.base_yaw import yaw_from as _yaw_from
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses, exports_of
from casadi_calib.outputs.calibration_files import write_calibration_yaml
from casadi_calib.problem_file.declarations import (
    DISTANCE,
    REQUIRED,
    AnySpec,
    Bags,
    Flag,
    Key,
    Number,
    ProblemSpec,
    Use,
)
from casadi_calib.records.estimates import (
    Estimates,
    FloatArray,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.exports import Exports, exports_as
from casadi_calib.records.frames import FramePair, Picture
from casadi_calib.records.solved import SolveArrays

ROTATION_BAGS = Key("rotation_bags", Bags(), REQUIRED,
                    "the rotation recording's bag files (the base turned in place)",
                    missing="the recording's bag files (relative to this file)")
CENTRE_OPTIONS = (
    Key("planar", Flag(), True, "estimate x, y of `r_v_bv` with z = `height`"),
    Key("height", Number(within=DISTANCE), 0.0,
        "`r_v_bv.z`: height of the base frame's origin in {v} (a rotation about the vertical "
        "cannot determine it)", "m"),
    common.ACTIVE_ZERO_POSE,
)
ZERO_POSE_FILES = ("zero_pose.yaml", "zero_pose.launch")
ONE_AXIS = "set [options] planar = true with the known height"
"""The advice of the centre's warning on rotations all about one axis, in keys."""


@dataclass(frozen=True)
class CentreOptions(common.ActiveZeroPose):
    """``[options]`` of the centre (:data:`CENTRE_OPTIONS`)."""

    planar: bool
    """Estimate x, y of ``r_v_bv``, its z held at ``height``."""
    height: float
    """``r_v_bv.z`` (m), which a rotation about the vertical cannot determine."""


CentreSpec = ProblemSpec[common.RecordingData, object, CentreOptions, common.PoseNoise,
                         common.ZeroPoseOutputs, object]
"""A problem solving the centre: a base_centre or a base problem."""


def rotation_samples(spec: CentreSpec) -> BaseRotationSamples:
    """The base's still headings in the problem's rotation recording."""
    s = common.read_base(spec, "rotation_bags")
    samples = base_rotation_samples(
        s["base"], s.get("q"), config=common.static_config(spec),
        time_offset_ns=spec.time_offset,
    )
    common.require_noise(spec, samples.noise, "data.base_topic", s["base"])
    return samples


def held_out_centre(spec: CentreSpec, T_wv: np.ndarray, centre: BaseCentre,
                    covariance: np.ndarray | None = None) -> HeldOut:
    """Held-out centre residuals (mm): ``C_wv r_v_bv + r_w_vw - r_w_bw`` of each left-out
    heading with the centre fitted to the others, against the sample's noise: each pose's
    covariance ``S_i`` carried by ``J = [C, -C [r]x]`` (eq. 2), or with the file's sigmas
    ``sigma_p^2 I + sigma_r^2 C [r]x [r]x^T C^T``; the fits weighted as the full one."""
    sp, sr = common.pose_sigmas(spec)
    m = len(centre.r_w_bw)

    def fit(held_in: np.ndarray) -> BaseCentre:
        with silenced():
            return calibrate(T_wv[held_in], planar=spec.options.planar,
                             height=spec.options.height, sigma_position=sp,
                             sigma_rotation=sr, loss=common.loss(spec), gate="off",
                             covariance=None if covariance is None else covariance[held_in],
                             one_axis=ONE_AXIS)

    def residual(c: BaseCentre, out: np.ndarray) -> np.ndarray:
        T = T_wv[out]
        return np.asarray((T[:, :3, :3] @ c.r_v_bv + T[:, :3, 3])[:, :m] - c.r_w_bw)

    def sigma2(out: np.ndarray) -> np.ndarray:
        C = T_wv[out, :3, :3]
        lever = lie.so3_hat(centre.r_v_bv)
        if covariance is None:
            cov = sp**2 * np.eye(3) + sr**2 * C @ lever @ lever.T @ C.transpose(0, 2, 1)
        else:
            J = np.concatenate([C, -C @ lever], axis=2)
            cov = J @ covariance[out] @ J.transpose(0, 2, 1)
        return np.asarray(np.diagonal(cov, axis1=1, axis2=2)[:, :m])

    return validate_samples(len(T_wv), fit, residual, sigma2, len(centre.result.labels),
                            ("x", "y", "z")[:m], "position", 1e3, "mm",
                            chi2_per_dof(centre.result))


def solve_centre(spec: CentreSpec, solved: Solved, samples: BaseRotationSamples,
                 validate: bool = True) -> BaseCentre:
    """The centre from the problem's still headings, into ``solved`` (its held-out validation
    only with ``validate``; else :func:`common.not_asked`)."""
    sigma_p, sigma_r = common.pose_sigmas(spec)
    centre = calibrate(
        samples.T_wv,
        planar=spec.options.planar,
        height=spec.options.height,
        sigma_position=sigma_p,
        sigma_rotation=sigma_r,
        loss=common.loss(spec),
        gate=spec.noise.gate,
        covariance=None if common.hand_noise(spec) else samples.cov_T_wv,
        noise_dof=samples.noise.dof,
        one_axis=ONE_AXIS,
    )
    solved.noise["rotation"] = common.noise_record(spec, {"base": samples.noise.summary()})
    solved.samples["rotation"] = common.samples_info(samples)
    solved.results["centre"] = centre.result
    solved.arrays["centre"] = CentreArrays(np.asarray(samples.T_wv, dtype=float))
    solved.validation["centre"] = held_out_centre(
        spec, samples.T_wv, centre, None if common.hand_noise(spec) else samples.cov_T_wv
    ) if validate else common.not_asked()
    return centre


@dataclass
class CentreArrays(SolveArrays):
    """The still base poses the centre was solved on: ``T_wv`` (W, 4, 4; m), {v} in {w}."""

    T_wv: FloatArray


def centre_picture(r_v_bv: VectorEstimate, r_w_bw: VectorEstimate,
                   arrays: Mapping[str, object], theta_vb: float | None = None
                   ) -> Picture | None:
    """The base turning in place, from above, in {w}: the model frame {v} at the first
    still heading (and, with the yaw ``theta_vb``, {b} = T_wv,0 T_vb there,
    ``T_vb = (C_z(theta_vb), r_v_bv)``), the model's origin at every still heading and the
    circle it turns on: centre ``r_w_bw``, radius ``|r_v_bv|`` in x-y (m)."""
    centre = arrays.get("centre")
    if not isinstance(centre, CentreArrays) or not len(centre.T_wv):
        return None
    T_wv = centre.T_wv
    origins = T_wv[:, :3, 3]
    xy = [r_w_bw.component(c)[0] for c in ("x", "y")]
    z = r_w_bw.component("z")[0] if "z" in r_w_bw.names else float(origins[:, 2].mean())
    (vx, _), (vy, _) = r_v_bv.component("x"), r_v_bv.component("y")
    frames: list[tuple[str, FloatArray]] = [("{v}", T_wv[0])]
    if theta_vb is not None:
        C_vb = np.asarray(lie.rpy_to_rotation(np.array([0.0, 0.0, theta_vb])), dtype=float)
        T_vb = np.asarray(lie.transform(C_vb, np.asarray(r_v_bv.value, dtype=float)))
        frames.append(("{b}", T_wv[0] @ T_vb))
    return Picture(
        "{w}", tuple(frames), (("{v} origins", origins),),
        "From above, in {w}: the base's Vicon model {v} at its first still heading"
        + (" and the base {b} (the calibrated T_vb)" if theta_vb is not None else "")
        + "; dots: {v}'s origin at every still heading; dashed: the circle it turns on, "
        "centred on the fitted r_w_bw with radius |r_v_bv| (x, y).",
        (("rotation circle", np.array([*xy, z]), float(np.hypot(vx, vy))),), ("xy",))


def centre_estimates(centre: BaseCentre) -> tuple[VectorEstimate, VectorEstimate]:
    """``r_v_bv``, the centre in the base's Vicon model {v}, and ``r_w_bw``, where the base
    turned in the world (x, y; z too unless planar), with their 1-sigma (m)."""
    r_v_bv = VectorEstimate.of(centre.r_v_bv, np.sqrt(np.diag(centre.covariance)), "m",
                               ("x", "y", "z"))
    planar_names = ("x", "y", "z")[: len(centre.r_w_bw)]
    r_w_bw = VectorEstimate.of(centre.r_w_bw, centre.result["r_w_bw"].std, "m", planar_names)
    return r_v_bv, r_w_bw


@dataclass
class BaseExports(Exports):
    """What a base problem gives those that use it (role ``base``): vicon_bridge's zero pose
    (its ``T``, 4x4, and covariance, 6x6 of the right perturbation; m, rad) and the zero pose
    active while recording (4x4; identity: raw poses); its yaw when it estimated one."""

    zero_pose: ZeroPose | None = None
    active_zero_pose: FloatArray | None = None
    yaw: YawExport | None = None


@dataclass(frozen=True)
class BaseCentreEstimates(Estimates):
    """What a base_centre problem estimates: the centre of rotation ``r_v_bv`` in the base's
    Vicon model {v}, where the base turned in the world (``r_w_bw``; m), and with a used yaw
    vicon_bridge's zero pose."""

    r_v_bv: VectorEstimate
    r_w_bw: VectorEstimate
    zero_pose: ZeroPoseEstimate | None = None

    def headline(self) -> str:
        return "; ".join(common.headline_centre(self.r_v_bv))

    def picture(self, arrays: Mapping[str, object]) -> Picture | None:
        return centre_picture(self.r_v_bv, self.r_w_bw, arrays)


def finish_base(
    spec: CentreSpec, solved: Solved, centre: BaseCentre, yaw: BaseYaw | None
) -> tuple[ZeroPoseEstimate | None, BaseExports]:
    """The base's outputs from its centre and (when known) its yaw: calibration.yaml with
    ``T_vb`` (or ``r_v_bv`` alone), and the zero pose when both are known (its estimate, and
    the exports)."""
    transforms: dict[str, Any] = {}
    zero: ZeroPose | None = None
    exports = BaseExports()
    if yaw is not None:
        active = common.active_zero_pose(spec)
        zero = base_zero_pose(centre, yaw, active_zero_pose=active)
        exports.active_zero_pose = np.asarray(active, dtype=float)
        # {b} in the recorded model frame; the zero pose is its inverse times Z_0
        transforms["T_vb"] = lie.transform(yaw.C_vb, centre.r_v_bv)
    else:
        # Without the yaw only the centre is known: written with an identity rotation.
        transforms["r_v_bv"] = lie.transform(np.eye(3), centre.r_v_bv)
    names = spec.output_options.names
    solved.writers.append(("calibration.yaml",
                           lambda p: write_calibration_yaml(p, transforms, names=names)))
    for name in transforms:
        solved.frames[name] = FramePair("Vicon model {v} of the base", "base {b}")
    if zero is None:
        return None, exports
    exports.zero_pose = zero
    return common.add_zero_pose(solved, zero), exports


def example_options(truth: Mapping[str, Any]) -> list[str]:
    T_vb = lie.se3_inverse(np.asarray(truth["T_bv"]))
    return [
        "",
        "[options]",
        "# height of the base frame's origin in the Vicon model frame {v} (m, measured)",
        f"height = {float(T_vb[2, 3])!r}",
    ]


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    lines = [
        'kind = "base_centre"', 'description = "simulated base_centre calibration (casadi-calib)"',
        "", *example_data(bags, ["rotation_bags"]),
        f'base_topic = "{common.EXAMPLE_BASE_TOPIC}"',
        f'joints_topic = "{common.EXAMPLE_JOINTS_TOPIC}"',
        "", "[uses]", 'yaw = "base_yaw.toml"',
        *example_options(truth), *example_noise_and_outputs(True),
    ]
    return "\n".join(lines) + "\n"


class BaseCentreKind(Kind):
    name = "base_centre"
    summary = ("the centre of rotation `r_v_bv` (3.1, eq. 2); with `[uses] yaw` also the Vicon "
               "zero pose")
    bags = (ROTATION_BAGS,)
    keys = {
        "data": (
            common.base_topic(True),
            common.joints_topic(False, "`sensor_msgs/JointState`: windows also need still "
                                "joints"),
            TIME_OFFSET,
            common.STAMPS,
        ),
        "options": CENTRE_OPTIONS,
        "noise": common.POSE_NOISE,
        "outputs": (common.output_names(("T_vb", "r_v_bv")), *common.VICON_NAMES),
    }
    settings = {"data": common.RecordingData, "options": CentreOptions,
                "noise": common.PoseNoise, "outputs": common.ZeroPoseOutputs}
    uses = (Use("yaw", ("base_yaw",), "the yaw, which gives the zero pose's rotation"),)
    provides = ("base",)
    outputs = ("calibration.yaml", *ZERO_POSE_FILES)
    verified = ("r_v_bv",)
    example = Example({"rotation_bags": "base_rotation"}, ("base_yaw",), _example)

    def can_provide(self, spec: AnySpec, role: str) -> bool:
        # a zero pose needs the yaw as well as the centre
        return role in self.provides and "yaw" in spec.uses

    def possible_outputs(self, uses: Mapping[str, Path]) -> tuple[tuple[str, ...], str]:
        if "yaw" not in uses:
            return ("calibration.yaml",), " (the zero pose needs [uses] yaw)"
        return self.outputs, ""

    def samples(self, spec: CentreSpec) -> dict[str, Any]:
        return {"rotation": rotation_samples(spec)}

    def solve(self, spec: CentreSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        solved = Solved(spec)
        yaw = None
        if "yaw" in uses:
            export = exports_as(exports_of(uses["yaw"]), YawExports, "yaw").yaw
            yaw = None if export is None else _yaw_from(export)
        centre = solve_centre(spec, solved, rotation_samples(spec), validate)
        zero, solved.exports = finish_base(spec, solved, centre, yaw)
        solved.estimates = BaseCentreEstimates(*centre_estimates(centre), zero_pose=zero)
        return solved


KIND = BaseCentreKind()

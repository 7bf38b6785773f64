"""``kind = "force"``: the tilt of a force sensor from a hanging known mass (note sec. 5), or
its full mounting rotation with an optional bias and scale (several arm configurations)."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations import (
    ForceCalibration,
    calibrate_force_orientation,
    calibrate_force_tilt,
)
from casadi_calib.calibrations.force import orientation_problem, tilt_problem
from casadi_calib.calibrations.validation import (
    HeldOut,
    chi2_per_dof,
    generic_groups,
    leverage_covariance,
    summary,
    validate_samples,
)
from casadi_calib.engine import Constraint, Problem
from casadi_calib.errors import silenced
from casadi_calib.io import JointTopic, WrenchTopic, force_samples
from casadi_calib.kinds import common
from casadi_calib.kinds.base_yaw import example_data
from casadi_calib.kinds.kind import Example, Kind, Solved, Uses
from casadi_calib.outputs.calibration_files import write_force_yaml
from casadi_calib.problem_file.declarations import (
    ANGLE,
    REQUIRED,
    Empty,
    ErrorAt,
    Flag,
    Key,
    Noise,
    Number,
    ProblemSpec,
    Range,
    Text,
    Vector,
)
from casadi_calib.records.estimates import (
    Estimates,
    NumberEstimate,
    QuaternionEstimate,
    ScalarEstimate,
    finite,
)
from casadi_calib.records.frames import FramePair


def _example(bags: Mapping[str, list[str]], truth: Mapping[str, Any], urdf: str) -> str:
    lines = [
        'kind = "force"', 'description = "simulated force calibration (casadi-calib)"', "",
        *example_data(bags, ["bags"]),
        f'joints_topic = "{common.EXAMPLE_JOINTS_TOPIC}"',
        f'wrench_topic = "{common.EXAMPLE_WRENCH_TOPIC}"',
        "", "[options]", 'mode = "tilt"', f"mass_kg = {truth['mass_kg']!r}",
        "", "[noise]", "# each window's noise is estimated from its messages; sigma_force "
        "overrides", "", "[outputs]",
    ]
    return "\n".join(lines) + "\n"


FALLBACK_FORCE = 0.1
"""N: the force sigma of an exported problem (and the scale of checks) when none is given."""
ONE_ORIENTATION = 'set [options] mode = "tilt" (the tilt alone)'
"""The advice of the orientation mode's warning on samples of one orientation, in keys."""


def held_out(f: np.ndarray, C_nom: np.ndarray, fit: Any, mass: float, g: Any,
             sigma: float, cal: ForceCalibration, other: np.ndarray | None = None,
             covariance: np.ndarray | None = None) -> HeldOut:
    """Held-out force residuals (N): the weight predicted by the calibration of the other
    windows, ``dC Cbar f - m g`` (tilt) or ``Cbar dC (f - b) - s m g``, less the measured;
    ``other``: the forces of a separate recording, predicted by ``cal``. ``covariance``
    (N, 3, 3) N^2 in {f}: each window's, which the held-in fits are weighted with and the
    predictions use (else ``sigma`` per component)."""
    weight = mass * np.asarray(g)

    def residual(c: ForceCalibration, out: np.ndarray) -> np.ndarray:
        return held_out_residual(c, f, C_nom, weight, out)

    def quiet_fit(held_in: np.ndarray) -> Any:
        with silenced():
            cov = None if covariance is None else covariance[held_in]
            return fit(f[held_in], C_nom, covariance=cov, gate="off")

    if covariance is None:
        s2 = np.full((len(f), 3), sigma**2)
    else:  # the variances in {b}, where the residual is
        s2 = np.einsum("ij,njk,ik->ni", C_nom, covariance, C_nom)
    components = ("fx", "fy", "fz")
    doc = validate_samples(len(f), quiet_fit, residual, lambda out: s2[out],
                           len(cal.result.labels), components, "force", 1.0, "N",
                           chi2_per_dof(cal.result))
    if other is not None:
        everything = np.arange(len(other))
        e = held_out_residual(cal, other, C_nom, weight, everything)
        per = np.full((len(other), 3), float(np.mean(s2)) if covariance is not None else sigma**2)
        c = leverage_covariance(per, len(cal.result.labels), len(f))
        doc.separate_recording = summary("separate recording", e, c, 0,
                                            generic_groups(components, 1.0, "N", "force"),
                                            components)
    return doc


def held_out_residual(c: ForceCalibration, f: np.ndarray, C_nom: np.ndarray,
                      weight: np.ndarray, out: np.ndarray) -> np.ndarray:
    """The weight predicted from the forces ``f[out]`` (N, {b}) less the known weight."""
    if c.mode == "tilt":
        return np.asarray((c.delta_C @ C_nom @ f[out].T).T - weight)
    b = c.result["bias"].value.ravel() if "bias" in c.result.blocks else np.zeros(3)
    s = float(c.result["scale"].value.ravel()[0]) if "scale" in c.result.blocks else 1.0
    return np.asarray((C_nom @ c.delta_C @ (f[out] - b).T).T - s * weight)


@dataclass(frozen=True)
class ForceOptions:
    """``[options]`` of a force problem."""

    mode: Literal["tilt", "orientation"]
    """The note's tilt, or the full mounting rotation (several arm configurations)."""
    mass_kg: float
    """The hanging mass (kg)."""
    gravity: float
    """Gravitational acceleration (m/s^2)."""
    sensor_rpy: tuple[float, float, float]
    """The sensor's nominal orientation in the gravity-aligned base frame (rad, URDF rpy)."""
    bias: bool
    """Also a force bias (``mode = "orientation"``)."""
    scale: bool
    """Also a scale of the weight (``mode = "orientation"``)."""
    max_correction: float
    """A correction of ``sensor_rpy`` larger than this is a warning (rad)."""


@dataclass(frozen=True)
class ForceNoise(Noise):
    """``[noise]`` of a force problem."""

    sigma_force: float | None
    """Given: the force noise of one sample, a window mean, per axis (N); ``None``: each
    window's covariance from its messages."""


ForceSpec = ProblemSpec[common.RecordingData, Empty, ForceOptions, ForceNoise, Empty, None]


class ForceKind(Kind):
    name = "force"
    summary = ("force-sensor tilt (sec. 5), or its full orientation with bias and scale")
    bags = common.BAGS_WITH_VALIDATION
    keys = {
        "data": (
            common.topic("wrench_topic", common.WRENCH_TYPES, True,
                         "`geometry_msgs/WrenchStamped`"),
            common.joints_topic(False, "`sensor_msgs/JointState`: windows also need still "
                                "joints"),
            common.STAMPS,
        ),
        "options": (
            Key("mode", Text(("tilt", "orientation")), "tilt",
                "the note's tilt, or the full mounting rotation (several arm configurations)"),
            Key("mass_kg", Number(positive=True, within=Range(0.0, 1e4, open_low=True)),
                REQUIRED, "the hanging mass", "kg", missing="the hanging mass in kg"),
            Key("gravity", Number(positive=True, within=Range(1.0, 30.0)), 9.81,
                "gravitational acceleration", "m/s^2"),
            Key("sensor_rpy", Vector(3, ANGLE), (0.0, 0.0, 0.0),
                "nominal orientation of the sensor in the gravity-aligned base frame", "rad"),
            Key("bias", Flag(), False, "also a force bias (`mode = \"orientation\"`)"),
            Key("scale", Flag(), False, "also a scale of the weight (`mode = \"orientation\"`)"),
            Key("max_correction", Number(positive=True, within=Range(1e-3, 3.2)),
                0.5235987755982988, "a correction of the nominal `sensor_rpy` larger than this is "
                "a warning (is `sensor_rpy` right?)", "rad", doc_default="`0.5236` (30 deg)"),
        ),
        "noise": (
            Key("sigma_force", Number(positive=True, within=Range(1e-6, 1e4)), None,
                "given: the force noise of one sample (window mean), per axis, instead of each "
                "window's covariance estimated from its messages", "N",
                doc_default=common.FROM_DATA),
        ),
    }
    settings = {"data": common.RecordingData, "options": ForceOptions, "noise": ForceNoise}
    outputs = ("force.yaml",)
    verified = ("tilt",)
    refused = {("data", "time_offset"): "a force problem reads one sensor: no time offset"}
    example = Example({"bags": "force"}, (), _example)

    def validate(self, spec: ForceSpec, error: ErrorAt) -> None:
        o = spec.options
        if o.mode == "tilt" and (o.bias or o.scale):
            raise error("options", "bias", 'bias and scale need mode = "orientation"')

    def samples(self, spec: ForceSpec) -> dict[str, Any]:
        return {name: self._read(spec, key) for name, key in (
            ("force", "bags"), ("validation", "validation_bags")) if key in spec.bags}

    def _read(self, spec: ForceSpec, key: str) -> Any:
        requests: dict[str, Any] = {"f": WrenchTopic(spec.topics["wrench_topic"])}
        if "joints_topic" in spec.topics:
            requests["q"] = JointTopic(spec.topics["joints_topic"])
        s = common.read(spec, key, requests)
        o = spec.options
        return force_samples(
            s["f"], o.mass_kg, s.get("q"), config=common.static_config(spec),
            gravity=o.gravity,
        )

    def solve(self, spec: ForceSpec, uses: Uses, constraints: Sequence[Constraint], *,
              validate: bool = True) -> Solved:
        samples = self._read(spec, "bags")
        o = spec.options
        C_nom = np.asarray(lie.rpy_to_rotation(np.asarray(o.sensor_rpy)))
        g = (0.0, 0.0, -o.gravity)
        given = spec.noise.sigma_force
        hand = given is not None
        sigma = FALLBACK_FORCE if given is None else given
        options = {"gravity": g, "sigma": sigma, "loss": common.loss(spec),
                   "gate": spec.noise.gate, "max_correction": o.max_correction,
                   "covariance": None if hand else samples.cov_f,
                   "noise_dof": samples.noise.dof}
        cal: ForceCalibration
        if o.mode == "tilt":
            cal = calibrate_force_tilt(samples.f_f, C_nom, o.mass_kg, **options)
        else:
            cal = calibrate_force_orientation(
                samples.f_f, C_nom, o.mass_kg, bias=o.bias, scale=o.scale,
                one_orientation=ONE_ORIENTATION, **options
            )
        solved = Solved(spec, {"force": cal.result}, samples={
            "force": common.samples_info(samples)})
        solved.noise["force"] = common.noise_record(spec, {"force": samples.noise.summary()})
        solved.estimates = ForceEstimates(
            ScalarEstimate(float(cal.tilt), finite(cal.tilt_std), "rad"),
            QuaternionEstimate(_quaternion(cal.C_bf_quat_xyzw)),
            QuaternionEstimate(_quaternion(cal.delta_quat_xyzw)),
            NumberEstimate(float(cal.magnitude_mismatch)))
        solved.writers.append(("force.yaml", lambda p: write_force_yaml(p, cal)))
        solved.frames["C_bf"] = FramePair("gravity-aligned base {b}", "sensor {f}")
        if not validate:
            solved.validation = {"force": common.not_asked()}
            return solved
        folds = {k: v for k, v in options.items() if k not in ("covariance", "gate", "noise_dof")}
        fit = functools.partial(
            calibrate_force_tilt, mass=o.mass_kg, **folds) if o.mode == "tilt" else \
            functools.partial(calibrate_force_orientation, mass=o.mass_kg, bias=o.bias,
                              scale=o.scale, one_orientation=ONE_ORIENTATION, **folds)
        other = None
        if "validation_bags" in spec.bags:
            extra = self._read(spec, "validation_bags")
            solved.samples["validation"] = common.samples_info(extra)
            other = extra.f_f
        solved.validation = {"force": held_out(samples.f_f, C_nom, fit, o.mass_kg, g,
                                                sigma, cal, other,
                                                None if hand else samples.cov_f)}
        return solved

    def engine_problem(self, spec: ForceSpec) -> Problem:
        o = spec.options
        g = (0.0, 0.0, -float(o.gravity))
        given = spec.noise.sigma_force
        sigma = float(FALLBACK_FORCE if given is None else given)
        if o.mode == "tilt":
            return tilt_problem(float(o.mass_kg), g, sigma, common.loss(spec))
        return orientation_problem(
            float(o.mass_kg), g, sigma, bool(o.bias), bool(o.scale), common.loss(spec)
        )



@dataclass(frozen=True)
class ForceEstimates(Estimates):
    """What a force problem estimates: the sensor's tilt from the gravity-aligned base (rad),
    its orientation ``C_bf`` and the correction ``delta_C`` of the nominal (quaternions
    ``(x, y, z, w)``), and the measured weight's magnitude over the expected one, less 1."""

    tilt: ScalarEstimate
    C_bf_quat_xyzw: QuaternionEstimate
    delta_C_quat_xyzw: QuaternionEstimate
    magnitude_mismatch: NumberEstimate

    def headline(self) -> str:
        return f"tilt {common.deg(self.tilt.value)} ± {common.deg(self.tilt.std)} deg"


def _quaternion(q: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=float).ravel())
    return x, y, z, w


KIND = ForceKind()

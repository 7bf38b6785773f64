"""What a simulated recording looks like: sensors, ground truth, motion, seed.

Every field is plain data (numbers, tuples, strings) so that a configuration can be written to
and read from the ground-truth JSON beside the bag, and later from a problem file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from casadi_calib.simulate.motion import MotionProfile

Vector3 = tuple[float, float, float]
Vector6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class SensorModel:
    """Rates (Hz), white noise (1 sigma, per axis), clocks and occlusions of the lab's sensors.

    Vicon noise: position ``r + n_p`` with ``n_p ~ N(0, sigma_p^2 I)`` in {w} (m), rotation
    ``C exp(n_r^)`` with ``n_r ~ N(0, sigma_r^2 I)`` (rad), on every tracked model (base and
    tool), ``position_noise_m`` and ``rotation_noise_rad`` unless ``object_noise`` names the
    model. With a correlation time ``vicon_correlation_s`` (``force_correlation_s`` for the
    force and torque) the noise is AR(1) with the same per-message sigma, correlated
    ``rho = exp(-dt / tau)`` between messages ``dt`` apart (0: white).

    Clocks: joint states are stamped at the instant measured; vicon_bridge stamps arrive
    ``vicon_latency_s`` late, so the mocap header stamps are that much later than the joint
    stamps of the same instant (the constant offset
    :func:`casadi_calib.io.timing.estimate_time_offset` recovers). Every message reaches the
    bag ``transport_s`` plus an exponential delay (mean ``jitter_s``) after its stamp."""

    vicon_hz: float = 200.0
    joint_hz: float = 125.0
    wrench_hz: float = 250.0
    position_noise_m: float = 3e-4
    rotation_noise_rad: float = 1e-3
    joint_noise_rad: float = 1e-5
    force_noise_n: float = 0.1
    torque_noise_nm: float = 0.005
    vicon_latency_s: float = 0.012
    transport_s: float = 0.002
    jitter_s: float = 2e-4
    occlusions_per_minute: float = 1.0
    occlusion_s: tuple[float, float] = (0.1, 0.5)
    extra_occlusions: tuple[tuple[str, float, float], ...] = ()
    """Forced gaps ``(vicon object, start s, end s)``, times from the recording's start."""
    hold_still: bool = False
    """Vicon messages repeat the last published pose while the model has moved less than
    1 um and 1 urad since it (a logged table of poses replayed, a driver repeating its last
    value): every message of a static window the same."""
    object_noise: tuple[tuple[str, float, float], ...] = ()
    """Per Vicon object ``(name, position sigma m, rotation sigma rad)``."""
    vicon_correlation_s: float = 0.0
    """Correlation time (s) of the Vicon noise; 0: white."""
    force_correlation_s: float = 0.0
    """Correlation time (s) of the force and torque noise; 0: white."""


@dataclass(frozen=True)
class RobotTruth:
    """Ground-truth constants of the simulated robot (m, rad, kg, m/s^2).

    ``T_bv``: pose of the base's Vicon model frame {v} in the base frame {b}, so that Vicon
    reports ``T_wv = T_wb T_bv`` (the zero-pose error the base calibration finds). ``T_ba`` and
    ``T_et`` are the robot model's nominal mount and tool poses right-perturbed by
    ``exp(xi)``, ``xi = [v; w]``. ``C_bf``: force sensor orientation in the gravity-aligned base
    frame; the sensor then reads ``f_f = C_bf^T m g`` with ``g = [0, 0, -gravity]``. The arm's
    joint geometry is the model's unless ``joint_placement_xi`` or ``joint_offsets`` say
    otherwise (:func:`~casadi_calib.simulate.joint_errors.random_joint_errors` draws both)."""

    base_xy_yaw: Vector3 = (1.5, -0.8, 0.4)
    T_bv_xyz: Vector3 = (0.04, -0.025, 0.32)
    T_bv_rpy: Vector3 = (0.0, 0.0, 0.035)
    T_ba_xi: Vector6 = (0.008, -0.006, 0.004, 0.004, -0.003, 0.012)
    T_et_xi: Vector6 = (0.003, 0.002, -0.005, 0.01, -0.008, 0.02)
    tool_nominal_xyz: Vector3 = (0.0, 0.0, 0.1)
    """Nominal T_et translation when the model has no ``tool`` frame."""
    C_bf_rpy: Vector3 = (0.02, -0.015, 0.0)
    mass_kg: float = 2.0
    gravity: float = 9.81
    lever_f: Vector3 = (0.0, 0.0, 0.06)
    """Where the mass hangs, in the sensor frame (m): torque ``r x f``."""
    joint_placement_xi: tuple[tuple[str, Vector6], ...] = ()
    """Per moving arm joint ``(name, xi)``: its true placement (URDF origin) is the model's
    ``P_j exp(xi)``, ``xi = [v; w]`` (m, rad) (:mod:`~casadi_calib.simulate.joint_errors`)."""
    joint_offsets: tuple[tuple[str, float], ...] = ()
    """Per moving arm joint ``(name, dq)`` (rad, or m): its encoder reads ``q_true - dq``."""
    posture_error: tuple[float, float] = (0.0, 0.0)
    """An error of the robot the model does not have (repeatability, unmodelled geometry):
    at each posture (static pose of the plan) the tool is truly at ``T_wt exp(xi)``, ``xi =
    [v; w]`` drawn once per posture with these 1-sigma per axis (m, rad)."""
    compliance_rad_per_nm: float = 0.0
    """Joint compliance: each arm joint deflects by this times the gravity torque of
    ``payload_kg`` at the flange, ``dq = c J_p(q)^T m g`` (``J_p`` the flange position's
    Jacobian in {a}, taken upright); the encoders do not see it."""
    payload_kg: float = 5.0


@dataclass(frozen=True)
class SimConfig:
    """A whole simulated recording; deterministic given ``seed``.

    ``poses``: number of static poses (yaws for base rotation, stops for the forward drive, arm
    configurations, loaded windows for the force procedure)."""

    seed: int = 0
    poses: int = 8
    motion: MotionProfile = field(default_factory=MotionProfile)
    sensors: SensorModel = field(default_factory=SensorModel)
    truth: RobotTruth = field(default_factory=RobotTruth)
    start_stamp_ns: int = 1_700_000_000_000_000_000
    base_rotation_speed: float = 0.6
    """rad/s, peak yaw rate of the base rotation."""
    drive_leg_m: float = 0.5
    drive_speed: float = 0.3
    """m/s, peak speed of the forward drive."""
    arm_speed: float = 0.6
    """rad/s, peak joint speed between arm configurations."""
    arm_range_rad: float = 1.2
    """Arm configurations are drawn uniformly within this of the home pose (and the limits)."""
    arm_home: tuple[float, ...] = ()
    """Home configuration of the arm joints (empty: midway between the limits, or 0)."""

"""Recordings in, calibration samples out: bags -> streams -> static windows -> samples."""

from casadi_calib.io.averaging import ForceMeans, JointMeans, PoseMeans, se3_mean
from casadi_calib.io.bags import JointTopic, PoseTopic, Recording, TfLookup, WrenchTopic
from casadi_calib.io.drives import BaseDriveSamples, base_drive_samples, drive_covariances
from casadi_calib.io.noise import NoiseEstimate, estimate_noise
from casadi_calib.io.samples import (
    ArmSamples,
    BaseRotationSamples,
    ForceSamples,
    arm_samples,
    base_rotation_samples,
    force_samples,
)
from casadi_calib.io.streams import JointStream, PoseStream, WrenchStream
from casadi_calib.io.timing import estimate_time_offset, interpolate_joints, interpolate_poses
from casadi_calib.io.windows import (
    Rejected,
    StaticConfig,
    Window,
    WindowSearch,
    find_static_windows,
)

__all__ = [
    "ArmSamples",
    "BaseDriveSamples",
    "BaseRotationSamples",
    "ForceMeans",
    "ForceSamples",
    "JointMeans",
    "JointStream",
    "JointTopic",
    "NoiseEstimate",
    "PoseMeans",
    "PoseStream",
    "PoseTopic",
    "Recording",
    "Rejected",
    "StaticConfig",
    "TfLookup",
    "Window",
    "WindowSearch",
    "WrenchStream",
    "WrenchTopic",
    "arm_samples",
    "base_drive_samples",
    "base_rotation_samples",
    "drive_covariances",
    "estimate_noise",
    "estimate_time_offset",
    "find_static_windows",
    "force_samples",
    "interpolate_joints",
    "interpolate_poses",
    "se3_mean",
]

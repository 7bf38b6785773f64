"""The calibrations of the note, each a parameter set and a one-sample residual on the engine."""

from casadi_calib.calibrations.arm import ArmCalibration, ArmCalibrator, calibrate_arm
from casadi_calib.calibrations.arm_kinematics import JointFreedom
from casadi_calib.calibrations.base import base_zero_pose
from casadi_calib.calibrations.base_centre import BaseCentre, calibrate_base_centre
from casadi_calib.calibrations.base_yaw import BaseYaw, calibrate_base_yaw
from casadi_calib.calibrations.force import (
    ForceCalibration,
    ForceMagnitudeWarning,
    calibrate_force_orientation,
    calibrate_force_tilt,
)
from casadi_calib.calibrations.zero_pose import ZeroPose, apply_zero_pose, zero_pose

__all__ = [
    "ArmCalibration",
    "ArmCalibrator",
    "BaseCentre",
    "BaseYaw",
    "ForceCalibration",
    "ForceMagnitudeWarning",
    "JointFreedom",
    "ZeroPose",
    "apply_zero_pose",
    "base_zero_pose",
    "calibrate_arm",
    "calibrate_base_centre",
    "calibrate_base_yaw",
    "calibrate_force_orientation",
    "calibrate_force_tilt",
    "zero_pose",
]

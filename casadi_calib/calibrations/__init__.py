"""The calibrations of the note, each a parameter set and a one-sample residual on the engine."""

from casadi_calib.calibrations.force import (
    ForceCalibration,
    ForceMagnitudeWarning,
    calibrate_force_orientation,
    calibrate_force_tilt,
)

__all__ = [
    "ForceCalibration",
    "ForceMagnitudeWarning",
    "calibrate_force_orientation",
    "calibrate_force_tilt",
]

"""casadi_calib: calibrate mobile manipulators tracked by motion capture."""

from casadi_calib.errors import CalibError

__version__ = "0.1.0"

__all__ = ["CalibError", "__version__"]

"""The package's exceptions: one root, subclasses that say what kind of input was wrong.

Every error a user can cause derives from :class:`CalibError`; the command-line tool catches
exactly that root, prints one line and exits non-zero. Third-party errors are translated at the
boundary with ``raise ... from err``.
"""

from __future__ import annotations

from typing import Any


class CalibError(Exception):
    """Root of every error raised by casadi_calib on bad input or a failed calibration."""


class InputError(CalibError, ValueError):
    """An argument has the wrong shape, type or value (a non-unit quaternion, sigma <= 0, ...)."""


class ModelError(CalibError):
    """A robot model cannot be loaded or used (unparsable URDF, unknown frame or joint type)."""


class DataError(CalibError):
    """A recording cannot be turned into samples (missing topic, bad message, too few samples)."""


class ProblemError(CalibError):
    """A calibration problem is ill-posed (bad prior, constraint on a fixed component, ...)."""


class IdentifiabilityError(ProblemError):
    """The data cannot determine some parameters (raised only when asked to be strict)."""

    def __init__(self, message: str, report: Any = None) -> None:
        super().__init__(message)
        self.report = report


class SolveFailed(CalibError):
    """The solver did not converge; ``stats`` holds the solver's own statistics."""

    def __init__(self, message: str, stats: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.stats = stats or {}


class IdentifiabilityWarning(UserWarning):
    """The data cannot determine some parameter directions; the result names them."""


class SpecError(InputError):
    """A problem file is invalid; ``path``, ``key`` (dotted) and ``line`` say where."""

    def __init__(
        self, message: str, *, path: Any = None, key: str | None = None, line: int | None = None
    ) -> None:
        super().__init__(message)
        self.path = path
        self.key = key
        self.line = line

"""The package's exceptions and warnings: one root each, subclasses that say what was wrong.

Every error a user can cause derives from :class:`CalibError`; the command-line tool catches
exactly that root, prints one line and exits non-zero. Third-party errors are translated at the
boundary with ``raise ... from err``.

The package's warnings go through :func:`warn`: inside :func:`collecting` (a solve of a problem
file collects its warnings for its result) they are appended to the innermost collector of the
running context (a :class:`contextvars.ContextVar`: per thread and per asyncio task), and never
touch the process's warnings filters, so another thread's warnings during a solve still reach
the host and none of them lands in the calibration's; outside it they are ordinary
:func:`warnings.warn` calls, which the host's filters govern.
"""

from __future__ import annotations

import contextlib
import contextvars
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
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


class CalibWarning(UserWarning):
    """Root of casadi_calib's warnings: a result was computed but a number may not be trusted."""


class IdentifiabilityWarning(CalibWarning):
    """The data cannot determine some parameter directions; the result names them."""


class FitQualityWarning(CalibWarning):
    """The weighted cost (chi-square) lies outside its 99.9 % range: the model, the frames,
    the constraints or the noise do not agree with the data (the result's status "suspect")."""


class WeakParameterWarning(CalibWarning):
    """A component's standard deviation exceeds the scale at which it is useful."""


class PlausibilityWarning(CalibWarning):
    """An estimate is far from what a correct set-up gives (a tilt of 170 degrees, ...)."""


class GaugeWarning(CalibWarning):
    """Parameters that other parameters fully absorb were held at their nominal values."""


class SpecError(InputError):
    """A problem file is invalid; ``path``, ``key`` (dotted) and ``line`` say where."""

    def __init__(
        self, message: str, *, path: Any = None, key: str | None = None, line: int | None = None
    ) -> None:
        super().__init__(message)
        self.path = path
        self.key = key
        self.line = line


@dataclass(frozen=True)
class Notice:
    """One warning collected by :func:`collecting`: its category and message."""

    category: type[Warning]
    message: str

    def __str__(self) -> str:
        return self.message


_COLLECTOR: contextvars.ContextVar[list[Notice] | None] = contextvars.ContextVar(
    "casadi_calib_collector", default=None
)


def warn(message: str, category: type[Warning] = CalibWarning, stacklevel: int = 1) -> None:
    """Issue one of the package's warnings: appended to the running context's collector
    (:func:`collecting`) if there is one, else :func:`warnings.warn` with ``stacklevel``
    counted from the caller, as if it had called :func:`warnings.warn` itself."""
    sink = _COLLECTOR.get()
    if sink is None:
        warnings.warn(message, category, stacklevel=stacklevel + 1)
    else:
        sink.append(Notice(category, str(message)))


@contextlib.contextmanager
def collecting() -> Iterator[list[Notice]]:
    """The package's warnings issued in this context inside the ``with`` block, in order,
    instead of issued to the host (other threads' and third-party warnings are untouched)."""
    sink: list[Notice] = []
    token = _COLLECTOR.set(sink)
    try:
        yield sink
    finally:
        _COLLECTOR.reset(token)


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """The package's warnings issued in this context inside the ``with`` block dropped (a
    comparison fit's, a fold's: not the result's)."""
    with collecting():
        yield

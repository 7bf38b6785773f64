"""The one switch between the native path and CasADi's own evaluation.

Native (``"compiled"``): each term's one-sample functions are mapped over a chunk of samples by
the engine's own C loop (:mod:`.maploop`, two samples a register where :mod:`.simd` can rewrite
the code), compiled and cached (:mod:`.codegen`), and a pass runs each thread's chunks in one
call. CasADi's (``"vm"``): the same functions mapped by ``Function.map(..., "serial", ...)`` and
evaluated by CasADi's virtual machine, chunk by chunk through ``FunctionBuffer``: no compiler,
no cache, no generated C. Both give the same estimates and covariances to the rounding of a
different summation order (``tests/engine/native/test_switch.py``).

The switch is ``Problem(..., backend=...)`` (and every calibration's ``backend`` argument, which
is handed to its problem): ``"compiled"`` or ``"vm"`` is obeyed as given; ``"auto"``, the
default, reads the environment variable :data:`ENVIRONMENT` here and nowhere else:
``CASADI_CALIB_NATIVE=0`` is CasADi's evaluation, ``1`` or unset the native path when a C
compiler is found (else CasADi's, with a one-line notice). An explicit argument wins over the
environment, so a program that asks for one path gets it; the environment turns the native
path off for everything that leaves the choice to the engine (the command, the calibrations).
``"auto"`` is resolved when a :class:`~casadi_calib.engine.problem.Problem` is built, and the
problem keeps that path; the calibrations' kept problems are keyed by the path resolved at each
call (``resolve_backend("auto")``), so a calibration called after the variable changed solves
on the path it names.
"""

from __future__ import annotations

import os
from typing import Literal

from casadi_calib.engine.native.codegen import find_compiler, no_compiler_reason
from casadi_calib.errors import InputError, warn

Backend = Literal["compiled", "vm"]

ENVIRONMENT = "CASADI_CALIB_NATIVE"
"""``0``: CasADi's own map and evaluation; ``1`` (or unset): the native path where a C compiler
is found. Read only when the backend is ``"auto"`` (module docstring)."""

BACKENDS = ("auto", "compiled", "vm")

_notified_vm = False


def resolve_backend(backend: str) -> Backend:
    """``"compiled"`` or ``"vm"`` for the argument ``backend`` (module docstring: the argument
    wins; ``"auto"`` follows :data:`ENVIRONMENT`, then whether a C compiler is found)."""
    global _notified_vm
    if backend not in BACKENDS:
        raise InputError(f"backend must be 'auto', 'compiled' or 'vm', got {backend!r}")
    if backend == "compiled":
        return "compiled"
    if backend == "vm":
        return "vm"
    native = os.environ.get(ENVIRONMENT, "1").strip()
    if native not in ("0", "1", ""):
        raise InputError(
            f"the environment variable {ENVIRONMENT}={native!r}: set it to 0 (CasADi's own "
            "evaluation) or 1 (the compiled native path), or unset it"
        )
    if native == "0":
        return "vm"
    if find_compiler() is not None:
        return "compiled"
    if not _notified_vm:
        warn(
            f"{no_compiler_reason()}: using CasADi's virtual machine, which is slower",
            RuntimeWarning,
            stacklevel=3,
        )
        _notified_vm = True
    return "vm"

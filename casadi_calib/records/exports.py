"""What a solved problem gives the problems that use it (``[uses]``): typed, and picklable
(a batch solves in worker processes and passes the exports between them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

from casadi_calib.errors import CalibError


@dataclass
class Exports:
    """The base of each kind's exports: the fit's status (``ok``, ``weak``, ``suspect``), set
    when the solve is done, so a problem using a suspect one is suspect too."""

    status: str = ""


ExportsT = TypeVar("ExportsT", bound=Exports)


def exports_as(exports: Exports, cls: type[ExportsT], role: str) -> ExportsT:
    """``exports`` as the kind's class ``cls`` that fills ``role``: the registry's roles make it
    so; anything else is a bug, said in one line."""
    if not isinstance(exports, cls):
        raise CalibError(f"internal error (please report): [uses] {role}: got the exports "
                         f"{type(exports).__name__}, expected {cls.__name__}")
    return exports

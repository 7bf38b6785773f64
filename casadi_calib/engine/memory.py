"""Freed memory kept for the next solve instead of handed back to the system and faulted in again.

A solve's arrays of 0.1-3 MB (the samples, their prepared rows, each pass's residual report)
live on glibc's heap. When more than ``M_TRIM_THRESHOLD`` is free at its top, glibc gives it
back to the kernel, and the next solve's arrays fault every page in anew, zeroed: at N = 10,000
the arm's default solve faulted in 1,046 pages (4.2 MB) each time, 3-4 ms of system time in a
22 ms solve, on every repeat (a batch, a Monte Carlo, the clock refinement's 9-12 solves of one
motion problem).

:func:`keep_freed_memory` sets glibc's two thresholds to the values its own dynamic rule reaches
in a process that has freed a 32 MiB block (``M_MMAP_THRESHOLD`` 32 MiB, its ceiling on 64-bit
systems, and ``M_TRIM_THRESHOLD`` twice that): blocks below 32 MiB come from the heap and up to
64 MiB of free heap is kept. Larger blocks (a million samples) are mapped and unmapped as
before. The allocator is the whole process's, so tuning it is the application's choice: the
library never calls it by itself; the ``casadi-calib`` command does, at its start, and a program
that solves many problems may (``casadi_calib.engine.keep_freed_memory()``). Nothing on other C
libraries, and nothing when the environment sets either threshold itself
(``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``) or ``CASADI_CALIB_KEEP_MEMORY=0``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading

MMAP_THRESHOLD = 32 * 1024 * 1024
"""Blocks of at least this many bytes are mapped on their own (glibc's dynamic ceiling)."""
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
"""Free heap above this many bytes is given back to the system."""

_M_TRIM_THRESHOLD = -1  # glibc's malloc.h
_M_MMAP_THRESHOLD = -3
_ENVIRONMENT = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")
_lock = threading.Lock()
_state: dict[str, bool] = {}


def keep_freed_memory() -> bool:
    """Set glibc's thresholds (module docstring) for the whole process, once; True if they are
    set (now or before). An application's choice: nothing in the package calls it but the CLI."""
    with _lock:
        if "set" not in _state:
            _state["set"] = _set_thresholds()
        return _state["set"]


def _set_thresholds() -> bool:
    if os.environ.get("CASADI_CALIB_KEEP_MEMORY", "1") == "0" or any(
        name in os.environ for name in _ENVIRONMENT
    ):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        # glibc only: other C libraries' mallopt differ or lack it
        if not hasattr(libc, "gnu_get_libc_version"):
            return False
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )

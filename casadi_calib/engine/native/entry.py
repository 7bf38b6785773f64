"""A compiled map's ``<name>_chunks`` entry (:data:`.maploop.CHUNKS_SIGNATURE`) called from
Python: found in the library :mod:`.codegen` loaded, given one thread's arrays
(:class:`NativeWork`), and run over that thread's share of a pass's chunks in one call
(:func:`run_chunks`; ``ctypes`` releases the GIL while it runs), instead of one
``FunctionBuffer`` call of about 25 us of Python a chunk
(:class:`~casadi_calib.engine.evaluation.Chunked`)."""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.native.codegen import LIBRARY_ATTRIBUTE


def chunks_entry(function: ca.Function) -> Any:
    """The ``<name>_chunks`` entry of a map :mod:`.codegen` compiled and loaded, as a ``ctypes``
    function, or None (not compiled there, or its code is CasADi's map's). The library stays
    loaded while the entry is held."""
    path = getattr(function, LIBRARY_ATTRIBUTE, None)
    if path is None:
        return None
    try:
        entry = getattr(ctypes.CDLL(path), f"{function.name()}_chunks")
    except (OSError, AttributeError):
        return None
    entry.restype = ctypes.c_int
    entry.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_void_p, ctypes.c_longlong]
    return entry


class NativeWork:
    """One thread's arrays for a ``_chunks`` call: the map's argument and result pointers (its
    work parts included), integer and real work, the steps, and scratch for outputs not
    kept."""

    def __init__(self, function: ca.Function) -> None:
        self.arg = (ctypes.c_void_p * function.sz_arg())()
        self.res = (ctypes.c_void_p * function.sz_res())()
        self.iw = np.zeros(max(1, function.sz_iw()), dtype=np.int64)
        self.w = np.zeros(max(1, function.sz_w()))
        self.arg_step = (ctypes.c_longlong * max(1, function.n_in()))()
        self.res_step = (ctypes.c_longlong * max(1, function.n_out()))()
        self._scratch: dict[int, np.ndarray] = {}

    def scratch(self, j: int, size: int) -> int:
        if j not in self._scratch:
            self._scratch[j] = np.empty(size)
        return int(self._scratch[j].ctypes.data)


def run_chunks(
    entry: Any,
    work: NativeWork,
    arrays: Sequence[np.ndarray],
    steps_in: Sequence[int],
    outputs: Sequence[np.ndarray | None],
    sizes_out: Sequence[int],
    counter: np.ndarray,
    chunks: int,
) -> bool:
    """Chunks claimed from ``counter`` (an int64 the compiled code increments atomically)
    while below ``chunks``, in one call of ``entry``: input i at ``arrays[i]``'s chunk 0,
    stepped ``steps_in[i]`` numbers a chunk (0: given whole to every chunk); output j into
    ``outputs[j]``, stepped ``sizes_out[j]`` (None: not kept, this thread's scratch written
    over by every chunk). True if a chunk's evaluation failed."""
    for i, (a, step) in enumerate(zip(arrays, steps_in, strict=True)):
        work.arg[i] = a.ctypes.data
        work.arg_step[i] = step
    for j, (o, size) in enumerate(zip(outputs, sizes_out, strict=True)):
        if o is None:
            work.res[j] = work.scratch(j, size)
            work.res_step[j] = 0
        else:
            work.res[j] = o.ctypes.data
            work.res_step[j] = size
    return bool(entry(work.arg, work.res, work.iw.ctypes.data, work.w.ctypes.data,
                      work.arg_step, work.res_step, counter.ctypes.data, chunks))

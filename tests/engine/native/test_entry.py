"""The ctypes entry of a compiled map's ``_chunks`` call (engine/native/entry.py): a chunk's
failure reported as the call's return code reaches the caller, and an output that is not kept
is written over one chunk's scratch, never past it."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.evaluation import Chunked
from casadi_calib.engine.native import codegen, entry
from casadi_calib.engine.native.codegen import LIBRARY_ATTRIBUTE, compile_functions

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def test_a_chunk_that_fails_in_the_compiled_call_raises(tmp_path: Path) -> None:
    """``<name>_chunks`` returns 1 when a chunk's evaluation failed (maploop.CHUNKS_SIGNATURE).
    Generated SX code cannot fail, so the library here is a stand-in whose entry reports a
    failure for every call; the function carrying it must raise, not return the unwritten
    outputs as numbers."""
    compiler = codegen.find_compiler()
    assert compiler is not None
    source = tmp_path / "failing.c"
    source.write_text(
        "int failing_4_chunks(const double** arg, double** res, long long* iw, double* w,\n"
        "    const long long* arg_step, const long long* res_step, long long* next,\n"
        "    long long chunks) { return 1; }\n"
    )
    library = tmp_path / "failing.so"
    subprocess.run([compiler, "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    x = ca.SX.sym("x", 2)
    mapped = ca.Function("failing", [x], [2 * x]).map("failing_4", "serial", 4, [], [])
    setattr(mapped, LIBRARY_ATTRIBUTE, str(library))
    run = Chunked(mapped, 4, [True], [False])
    assert run._native is not None  # the stand-in's entry is the one called
    with pytest.raises(RuntimeError, match="failing_4: evaluation failed"):
        run(np.ones((8, 2)))


def test_an_output_not_kept_is_written_within_one_chunks_scratch(tmp_path: Path) -> None:
    """``run_chunks`` with an output given as None: every chunk writes the same ``size``
    numbers of this thread's scratch. The scratch is claimed first with a guard of NaN
    after those numbers (``NativeWork.scratch`` keeps the first buffer asked for); after five
    chunks the guard is untouched, and the summed output is the sum of the rows (exact: small
    integers)."""
    z = ca.SX.sym("z", 2)
    one = ca.Function("entry_probe", [z], [ca.sum1(z), 3 * z])
    spec = codegen.MapSpec(one, "entry_probe_4", 4, (), (0,))
    (loaded,) = compile_functions([spec], directory=tmp_path, flags=("-O0",))  # fast to build
    function = entry.chunks_entry(loaded)
    assert function is not None
    chunks, k = 5, 4
    size = loaded.nnz_out(1)  # one chunk's per-sample output: 4 samples of 2 numbers
    guard = 2 * chunks
    work = entry.NativeWork(loaded)
    address = work.scratch(1, size + guard)
    scratch = np.ctypeslib.as_array((ctypes.c_double * (size + guard)).from_address(address))
    scratch[:] = np.nan
    rows = np.arange(chunks * k * 2, dtype=float).reshape(chunks * k, 2)
    sums = np.zeros((chunks, 1))
    failed = entry.run_chunks(function, work, [rows], [loaded.nnz_in(0)], [sums, None],
                              [1, size], np.zeros(1, dtype=np.int64), chunks)
    assert failed is False
    assert np.all(np.isnan(scratch[size:]))  # nothing written past the scratch
    assert not np.any(np.isnan(scratch[:size]))  # and the scratch itself written
    assert sums.sum() == rows.sum()

"""The problem's sums over samples, evaluated from numpy arrays that stay where they are.

A solve's samples are held in C-ordered numpy arrays, (N, size) per input: row i is sample i,
which is exactly CasADi's column-major (size, N) matrix of a mapped function's input. Each term's
one-sample functions are mapped over a chunk of k samples (the loop is in the function, or its
compiled C); :class:`Chunked` runs such a function chunk by chunk with ``casadi.FunctionBuffer``
pointing into the arrays, so neither the samples nor the per-sample outputs are copied or
converted to ``casadi.DM`` (the Python bindings convert about 100 ns a number, more than the
residual and its Jacobian cost to evaluate).

:class:`Evaluator` gives the solver what Gauss-Newton needs at the free perturbations x and the
nominal values:

    cost = 1/2 sum_ki m_ki rho_k(|e_ki|^2) + 1/2 |r_p|^2,     e_ki = W_ki r_k(V(x), d_ki)
    grad = M^T sum_ki m_ki rho'_ki J_ki^T e_ki + J_p^T r_p
    H    = M^T (sum_ki m_ki rho'_ki J_ki^T J_ki) M,           H_prior = J_p^T J_p

with ``J_ki = de_ki / d delta`` at the current values V(x) and ``M = d delta / dx`` the blocks'
tangent map (:meth:`casadi_calib.engine.problem.Problem._build_tangent_map`). The last evaluation is
kept: IPOPT asks for the objective, its gradient and the Hessian at the same point in separate
calls, and they cost one pass over the samples. The same pass gives each sample's raw and
whitened residual and robust weight, so the residual report of the start and of the estimate
(the solver's first and last points) cost no pass of their own.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.native.entry import NativeWork, chunks_entry, run_chunks


def _floats(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def _key(x: Any, nominal: Any) -> tuple[bytes, bytes]:
    return (_floats(np.ravel(x)).tobytes(), _floats(np.ravel(nominal)).tobytes())


def _view(a: np.ndarray) -> Any:
    """The numbers of a C-contiguous float array, for ``FunctionBuffer.set_arg/set_res``."""
    return memoryview(a.reshape(-1))  # type: ignore[arg-type]


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


# One pool per thread count, kept for the next solve (starting threads costs more than a small
# solve); idle between solves, joined by Python at exit.
_POOLS: dict[int, ThreadPoolExecutor] = {}
if hasattr(os, "register_at_fork"):  # a forked child has none of the parent's threads
    os.register_at_fork(after_in_child=_POOLS.clear)


def _pool(threads: int) -> ThreadPoolExecutor:
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="casadi_calib")
    return _POOLS[threads]


class Chunked:
    """A function mapped over ``chunk`` samples, run over ``n = P * chunk`` samples.

    ``per_sample[i]``: input i is an (n, size) array (one row per sample), otherwise one flat
    array given whole to every chunk. ``reduced[j]``: output j is summed over the samples in the
    map, and here over the chunks (in chunk order, so the sums do not depend on the threads);
    otherwise it is returned as an (n, size) array (or, called with ``sums_only=True``, written
    to one chunk's scratch per thread and returned as None). ``threads``: chunks are shared out
    between this many threads, each with its own buffer (CasADi releases the GIL while
    evaluating).

    The buffers are made once and kept (making one costs about 1 ms for a large function), so a
    problem keeps its Chunked functions across solves (:meth:`.problem.Problem.evaluator`); a
    call made while another is running on the same object gets buffers of its own."""

    def __init__(
        self,
        function: ca.Function,
        chunk: int,
        per_sample: Sequence[bool],
        reduced: Sequence[bool],
        threads: int = 1,
    ) -> None:
        self.function = function
        self.chunk = chunk
        self.per_sample = tuple(per_sample)
        self.reduced = tuple(reduced)
        self.threads = max(1, int(threads))
        # A map compiled by codegen runs a thread's chunks in one call (maploop's _chunks).
        self._native = chunks_entry(function)
        self._busy = threading.Lock()
        self._in = [function.nnz_in(i) for i in range(function.n_in())]
        self._out = [function.nnz_out(j) for j in range(function.n_out())]
        self._buffers = [self._work() for _ in range(self.threads)]

    def _work(self) -> Any:
        """One thread's buffers: a ``FunctionBuffer`` or, natively, a
        :class:`~.native.entry.NativeWork`."""
        if self._native is None:
            return self.function.buffer()
        return NativeWork(self.function)

    def __call__(
        self,
        *inputs: np.ndarray,
        out: Sequence[np.ndarray | None] | None = None,
        sums_only: bool = False,
    ) -> list[Any]:
        """The outputs, summed or per sample; ``out``: C-contiguous (n, size) arrays to write
        the per-sample outputs into, returned (None in the places of the summed outputs);
        ``sums_only``: the per-sample outputs are not kept (None)."""
        k = self.chunk
        arrays = [_floats(a) for a in inputs]
        rows = {a.shape[0] for a, s in zip(arrays, self.per_sample, strict=True) if s}
        if len(rows) != 1 or next(iter(rows)) % k:
            raise ValueError(f"{self.function.name()}: per-sample inputs of {rows} rows")
        n = rows.pop()
        chunks = n // k
        for i, (a, s) in enumerate(zip(arrays, self.per_sample, strict=True)):
            expected = self._in[i] // k if s else self._in[i]
            if (a[0].size if s else a.size) != expected:
                raise ValueError(f"{self.function.name()}: input {i} has {a.shape}")
        if out is not None and (
            len(out) != len(self._out)
            or any(
                (o is not None) if red else (
                    o is None or o.shape != (n, size // k) or not o.flags.c_contiguous
                    or o.dtype != float)
                for o, size, red in zip(out, self._out, self.reduced, strict=True)
            )
        ):
            raise ValueError(
                f"{self.function.name()}: out must be {len(self._out)} (n, size) arrays, None "
                "for the summed outputs"
            )
        outputs: list[Any] = [
            np.empty((chunks, size)) if red
            else out[j] if out is not None
            else None if sums_only
            else np.empty((n, size // k))
            for j, (size, red) in enumerate(zip(self._out, self.reduced, strict=True))
        ]
        # At least two chunks a thread: handing out fewer costs more than it saves.
        threads = max(1, min(self.threads, chunks // 2))
        # Chunks are claimed one at a time from a shared counter (itertools.count's next is
        # atomic under the GIL), so a thread whose core is taken by another process does fewer
        # of them instead of holding the pass up; each chunk's sums go to its own row, summed
        # in chunk order below, so the numbers do not depend on who ran which chunk.
        # Natively the counter is a number the compiled code takes atomically.
        native = self._native is not None
        counter: Any = np.zeros(1, dtype=np.int64) if native else itertools.count()
        run = self._run_native if native else self._run_chunks
        with self._own_buffers() as buffers:
            if threads == 1:
                run(buffers[0], counter, chunks, arrays, outputs)
            else:
                # The calling thread works too rather than waiting idle for the pool.
                futures = [
                    _pool(self.threads).submit(run, buffers[t], counter, chunks, arrays, outputs)
                    for t in range(1, threads)
                ]
                try:
                    run(buffers[0], counter, chunks, arrays, outputs)
                finally:
                    for future in futures:
                        future.result()
        return [
            o.sum(axis=0) if red else o for o, red in zip(outputs, self.reduced, strict=True)
        ]

    @contextmanager
    def _own_buffers(self) -> Iterator[list[Any]]:
        if not self._busy.acquire(blocking=False):
            yield [self._work() for _ in range(self.threads)]
            return
        try:
            yield self._buffers
        finally:
            self._busy.release()

    def _run_native(
        self, work: NativeWork, counter: np.ndarray, chunks: int, arrays: list[np.ndarray],
        outputs: list[Any],
    ) -> None:
        """This thread's chunks in one call of the compiled ``_chunks`` entry (the GIL
        released, :func:`.native.entry.run_chunks`)."""
        steps = [size if s else 0 for size, s in zip(self._in, self.per_sample, strict=True)]
        if run_chunks(self._native, work, arrays, steps, outputs, self._out, counter, chunks):
            raise RuntimeError(f"{self.function.name()}: evaluation failed")

    def _run_chunks(
        self, buffers: Any, counter: Iterator[int], chunks: int, arrays: list[np.ndarray],
        outputs: list[Any],
    ) -> None:
        buffer, run = buffers
        group = _claimed(counter, chunks)
        k = self.chunk
        for i, (a, s) in enumerate(zip(arrays, self.per_sample, strict=True)):
            if not s:
                buffer.set_arg(i, _view(a))
        # Outputs not kept: every chunk of this thread writes the same scratch (cache-warm).
        scratch = [np.empty(size) for size, o in zip(self._out, outputs, strict=True) if o is None]
        for j, view in zip((j for j, o in enumerate(outputs) if o is None), scratch, strict=True):
            buffer.set_res(j, _view(view))
        for c in group:
            rows_c = slice(c * k, (c + 1) * k)
            for i, (a, s) in enumerate(zip(arrays, self.per_sample, strict=True)):
                if s:
                    buffer.set_arg(i, _view(a[rows_c]))
            for j, (o, red) in enumerate(zip(outputs, self.reduced, strict=True)):
                if o is not None:
                    buffer.set_res(j, _view(o[c] if red else o[rows_c]))
            run()
            if buffer.ret():
                raise RuntimeError(f"{self.function.name()}: evaluation failed")


def _claimed(counter: Iterator[int], chunks: int) -> Iterator[int]:
    """The chunk indices below ``chunks`` this thread claims from the shared ``counter``."""
    for c in counter:
        if c >= chunks:
            return
        yield c


def _symmetric(values: np.ndarray, upper: ca.Sparsity) -> np.ndarray:
    """The symmetric matrix whose upper triangle (sparsity ``upper``) has the non-zeros
    ``values`` (column-major), mirrored; a dense ``upper`` is the whole matrix."""
    if upper.is_dense():
        return values.reshape(upper.shape, order="F")
    rows, cols = _triplet(upper)
    out = np.zeros(upper.shape)
    out[rows, cols] = values
    out[cols, rows] = values
    return out


def _triplet(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = sp.get_triplet()
    return np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)


class Dense:
    """A function of a few numbers, with dense outputs, called through a ``FunctionBuffer``
    (about 1 us, against 50-80 us for a call with numpy arguments); outputs as 2-D arrays."""

    def __init__(self, function: ca.Function) -> None:
        if not all(function.sparsity_out(j).is_dense() for j in range(function.n_out())):
            raise ValueError(f"{function.name()}: outputs must be dense")
        self.function = function
        self._buffer, self._run = function.buffer()
        self._busy = threading.Lock()
        self._shapes = [self.function.size_out(j) for j in range(self.function.n_out())]
        self._sizes = [self.function.nnz_in(i) for i in range(self.function.n_in())]

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        arrays = [_floats(np.ravel(a)) for a in inputs]
        for i, (a, size) in enumerate(zip(arrays, self._sizes, strict=True)):
            if a.size != size:
                raise ValueError(f"{self.function.name()}: input {i} has {a.size} numbers")
        outputs = [np.empty(rows * cols) for rows, cols in self._shapes]
        # Kept across calls (and solves); a concurrent call gets a buffer of its own.
        own = self._busy.acquire(blocking=False)
        buffer, run = (self._buffer, self._run) if own else self.function.buffer()
        try:
            for i, a in enumerate(arrays):
                buffer.set_arg(i, _view(a))  # type: ignore[call-arg]
            for j, out in enumerate(outputs):
                buffer.set_res(j, _view(out))  # type: ignore[call-arg]
            run()
            failed = buffer.ret()
        finally:
            if own:
                self._busy.release()
        if failed:
            raise RuntimeError(f"{self.function.name()}: evaluation failed")
        return [
            out.reshape(cols, rows).T
            for out, (rows, cols) in zip(outputs, self._shapes, strict=True)
        ]


@dataclass(frozen=True)
class TermArrays:
    """One term's samples, padded to a whole number of chunks (padding has mask 0).

    ``data`` (n, size) is the prepared sample (:attr:`Residual.prepare`); ``whitening`` has a
    row per sample, or one row when all samples share it, each a column-major W (m * m numbers)
    or, for diagonal matrices, W's diagonal (m); ``mask`` (n,); ``count`` the number of real
    samples; ``summary`` the sums of :attr:`Residual.summary` over the real samples (None
    without one)."""

    data: np.ndarray
    whitening: np.ndarray
    mask: np.ndarray
    count: int
    summary: np.ndarray | None = None


@dataclass(frozen=True)
class TermFunctions:
    """One term's mapped functions for one chunk size (compiled or not)."""

    # (V, d, W, mask) -> (cost, gradient, J^T J's upper triangle) summed, (r, e, robust
    # weight) per sample
    gauss_newton: Chunked
    ideal: Chunked | None  # (V, d) -> noise-free d per sample
    sandwich: Chunked | None = None  # robust losses: (V, d, W, mask) -> g g^T, curvature, J^T J


Report = dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
"""Per term: raw residuals (N, m), whitened (N, m), robust weights (N,)."""


class Evaluator:
    """Gauss-Newton pieces of a problem on the samples of one solve (module docstring).

    ``tangent_map``: (x, nominal) -> (V, M); ``prior``: (x, nominal) -> (r_p, J_p), both
    :class:`Dense`; ``terms``: each term's functions and samples."""

    def __init__(
        self,
        tangent_map: Dense,
        prior: Dense,
        terms: dict[str, tuple[TermFunctions, TermArrays]],
    ) -> None:
        self.tangent_map = tangent_map
        self.prior = prior
        self.terms = terms
        self._key: tuple[bytes, bytes] | None = None
        self._last: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._delta: tuple[float, np.ndarray, np.ndarray] | None = None
        # The residual reports of the first pass and of the latest, by the values V (bytes).
        self._reports: dict[bytes, Report] = {}
        self.passes = 0  # passes over the samples, for tests and benchmarks

    def _values(self, x: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        V, M = self.tangent_map(x, nominal)
        return V.ravel(), M

    def values(self, x: Any, nominal: Any) -> np.ndarray:
        """The blocks' values V(x, nominal), flat as the nominal vector: the point at which the
        sample functions are evaluated (each block's ``Block.retract(nominal, xi)``)."""
        return self._values(_floats(np.ravel(x)), _floats(np.ravel(nominal)))[0]

    def gauss_newton(
        self, x: Any, nominal: Any
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(cost, gradient, J^T J of the data, J^T J of the priors) in x."""
        key = _key(x, nominal)
        if key == self._key and self._last is not None:
            return self._last
        x, nominal = _floats(np.ravel(x)), _floats(np.ravel(nominal))
        V, M = self._values(x, nominal)
        cost, g_t, H_t = self._sums(V, M.shape[0], ideal=False)
        self._key, self._delta = key, (cost, g_t, H_t)
        self._last = self._in_x(cost, g_t, H_t, M, x, nominal)
        return self._last

    def _sums(self, V: np.ndarray, nt: int, ideal: bool) -> tuple[float, np.ndarray, np.ndarray]:
        """One pass: the data's cost, gradient and J^T J in the tangent perturbations at the
        values V; ``ideal``: on the noise-free samples of terms that have them. A pass on the
        samples themselves keeps its residual report (:meth:`report`), replacing the latest
        unless that is the first pass's."""
        cost, g_t, H_t = 0.0, np.zeros(nt), np.zeros((nt, nt))
        if not ideal:
            while len(self._reports) > 1:  # dropped first: a report is N * (2 m + 1) numbers
                self._reports.popitem()
        report: Report = {}
        for name, (fns, arr) in self.terms.items():
            data = fns.ideal(V, arr.data)[0] if ideal and fns.ideal is not None else arr.data
            c, g, H, r, e, w = fns.gauss_newton(V, data, arr.whitening, arr.mask, sums_only=ideal)
            cost += float(c[0])
            g_t += g
            H_t += _symmetric(H, fns.gauss_newton.function.sparsity_out(2))
            if not ideal:
                report[name] = (r[: arr.count], e[: arr.count], w[: arr.count, 0])
        if not ideal:
            self._reports[V.tobytes()] = report
        self.passes += 1
        return cost, g_t, H_t

    def _in_x(
        self,
        cost: float,
        g_t: np.ndarray,
        H_t: np.ndarray,
        M: np.ndarray,
        x: np.ndarray,
        nominal: np.ndarray,
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The data's sums in the tangent perturbations, mapped to x, with the priors."""
        r_p, J_p = self.prior(x, nominal)
        r_p = r_p.ravel()
        return (
            cost + 0.5 * float(r_p @ r_p),
            M.T @ g_t + J_p.T @ r_p,
            M.T @ H_t @ M,
            J_p.T @ J_p,
        )

    def recentred(
        self, x: Any, nominal: Any, centred: Any
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``gauss_newton(0, centred)`` where ``centred`` are the values V(x) from ``nominal``.

        The sample functions are evaluated at the values and differentiated in the tangent
        perturbations there, so the last pass, when it was at (x, nominal), holds the same sums:
        only the tangent map and the priors are evaluated anew."""
        zero = np.zeros(np.size(x))
        centred = _floats(np.ravel(centred))
        if _key(x, nominal) != self._key or self._delta is None:
            return self.gauss_newton(zero, centred)
        _, M = self._values(zero, centred)
        return self._in_x(*self._delta, M, zero, centred)

    def objective(self, x: Any, nominal: Any) -> tuple[float, np.ndarray, np.ndarray]:
        """(cost, gradient, J^T J of data and priors), for the solver."""
        cost, grad, H, H_prior = self.gauss_newton(x, nominal)
        return cost, grad, H + H_prior

    def cost(self, x: Any, nominal: Any) -> float:
        return self.gauss_newton(x, nominal)[0]

    def report(self, x: Any, nominal: Any) -> Report:
        """Per term: raw residuals (N, m), whitened (N, m), robust weights (N,), at the values
        V(x, nominal): kept from the first or the latest pass at the same values (the same
        numbers, to the bit), otherwise from a pass made here."""
        x, nominal = _floats(np.ravel(x)), _floats(np.ravel(nominal))
        V, _ = self._values(x, nominal)
        if V.tobytes() not in self._reports:
            # A pass at (x, nominal) kept by gauss_newton is the latest, whose report is kept.
            self.gauss_newton(x, nominal)
        return dict(self._reports[V.tobytes()])

    def sandwich(
        self, x: Any, nominal: Any, inflation: dict[str, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The pieces of the sandwich covariance ``A^-1 B A^-1`` in x: the correction
        ``sum 2 rho'' (J^T e)(J^T e)^T`` that turns the data's robust-weighted ``J^T J`` into
        the loss's Hessian A (robust losses), and ``B - J^T J``, B being the sum of the samples'
        gradient outer products ``g g^T`` for robust terms and ``J^T J`` for squared ones (their
        expectation under the noise model). ``inflation``: per term, each sample's ``g_i`` (N,)
        of noise correlated in time (:mod:`.correlation`), which counts the sample ``g_i``
        times in B (``sum g_i J^T J``; robust: ``sum g_i g g^T``). None when every term's loss
        is squared and none is inflated."""
        inflation = inflation or {}
        robust = [(name, fns.sandwich, arr) for name, (fns, arr) in self.terms.items()
                  if fns.sandwich is not None]
        if not robust and not inflation:
            return None
        V, M = self._values(np.asarray(x, dtype=float), np.asarray(nominal, dtype=float))
        nt = M.shape[0]
        curvature, outer = np.zeros((nt, nt)), np.zeros((nt, nt))
        for name, function, arr in robust:
            G, C, H = (a.reshape(nt, nt, order="F")
                       for a in function(V, arr.data, arr.whitening, arr.mask))
            if name in inflation:
                # g g^T carries the mask squared: sqrt(g_i) weighs it by g_i
                G = function(V, arr.data, arr.whitening, arr.mask * _padded_root(
                    inflation[name], arr))[0].reshape(nt, nt, order="F")
            curvature += C
            outer += G - H
        for name, g in inflation.items():
            fns, arr = self.terms[name]
            if fns.sandwich is not None:
                continue
            # sum (g_i - 1) J^T J in one pass: the mask weighs each sample's J^T J
            weights = arr.mask * _padded(np.asarray(g, dtype=float) - 1.0, arr)
            H = fns.gauss_newton(V, arr.data, arr.whitening, weights)[2]
            outer += _symmetric(H, fns.gauss_newton.function.sparsity_out(2))
        return M.T @ curvature @ M, M.T @ outer @ M

    def ideal_gauss_newton(self, x: Any, nominal: Any) -> np.ndarray | None:
        """J^T J of the data (in x) with each term's samples replaced by their noise-free
        versions where the term has ``Residual.ideal``; None when no term has."""
        if all(fns.ideal is None for fns, _ in self.terms.values()):
            return None
        V, M = self._values(np.asarray(x, dtype=float), np.asarray(nominal, dtype=float))
        H_t = self._sums(V, M.shape[0], ideal=True)[2]
        return np.asarray(M.T @ H_t @ M)


def _padded(values: np.ndarray, arr: TermArrays) -> np.ndarray:
    """Per-sample ``values`` (count,) padded with zeros to the term's padded rows."""
    out = np.zeros(arr.mask.size)
    out[: arr.count] = values
    return out


def _padded_root(values: np.ndarray, arr: TermArrays) -> np.ndarray:
    return np.sqrt(np.clip(_padded(np.asarray(values, dtype=float), arr), 0.0, None))


class SolverCallback(ca.Callback):
    """One of IPOPT's functions of (x, nominal), answered by the bound :class:`Evaluator`:
    ``"cost"`` -> cost; ``"gradient"`` -> (cost, gradient); ``"hessian"`` -> the Gauss-Newton
    matrix of data and priors (nx x nx)."""

    def __init__(self, name: str, what: str, nx: int, n_nominal: int) -> None:
        ca.Callback.__init__(self)
        self.what = what
        self.nx = nx
        self.n_nominal = n_nominal
        self.evaluator: Evaluator | None = None
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 2 if self.what == "gradient" else 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nx if i == 0 else self.n_nominal, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        if self.what == "hessian":
            return ca.Sparsity.dense(self.nx, self.nx)
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(self.nx, 1)

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        if self.evaluator is None:
            raise RuntimeError(f"{self.name()}: no samples bound to the solver")
        x = np.asarray(arg[0], dtype=float).ravel()
        nominal = np.asarray(arg[1], dtype=float).ravel()
        cost, grad, H = self.evaluator.objective(x, nominal)
        if self.what == "cost":
            return [cost]
        if self.what == "gradient":
            return [cost, grad]
        return [H]

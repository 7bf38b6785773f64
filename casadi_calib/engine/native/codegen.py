"""C code for CasADi functions: generate, compile, cache, load; and export for reuse elsewhere.

Each function is generated to C with ``casadi.CodeGenerator`` (a mapped function is a plain C loop
over its samples around the one-sample function's code, :mod:`.maploop`), compiled with the system
compiler into a shared library, and loaded with ``casadi.external``. Libraries are cached in
``$XDG_CACHE_HOME/casadi_calib`` (default ``~/.cache/casadi_calib``) under a SHA-256 of the
generated code, the compiler's identity (its resolved path, size and modification time), the flags
and the CasADi version: a second run of the same problem compiles nothing. A function to be mapped
over samples can be given as a :class:`MapSpec` (the one-sample function and the map's arguments):
its key is then taken from the one-sample function's serialization, which fixes the generated code
for one CasADi version, and its C is generated only when the entry must be compiled (a warm load
neither maps nor generates code: mapping and code generation were most of a warm load's time). A
library is compiled to a temporary file in the cache folder and renamed into place, so processes
building the same entry concurrently never see a half-written file. Its size and content hash
(BLAKE2b) are recorded beside it (``<entry>.so.sum``) and checked before it is loaded: a truncated
library or one with flipped bytes would crash the process in the dynamic loader, so it is rebuilt
instead, like an entry that fails to load or whose signature does not match. Functions are compiled
in parallel, one process each, in ``build-*`` folders locked while in use; those of killed builds
are removed by the next build. An entry is built by one process at a time (a ``flock`` on
``.<entry>.lock`` beside it, removed once the library is in place): parallel solves of one
problem compile each function once, the others waiting and loading it. A cache folder that
cannot be written (a file, no permission) is replaced by a private temporary one for the process,
with a one-line notice.

A loaded external has no derivatives: the engine only ever asks it for values, and supplies
IPOPT's gradient and Hessian from separately compiled functions.
"""

from __future__ import annotations

import atexit
import fcntl
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import casadi as ca

from casadi_calib.engine.native import maploop
from casadi_calib.errors import CalibError, InputError, warn

DEFAULT_FLAGS = ("-O3",)
LARGE_FLAGS = ("-O1", "-ftree-vectorize")
LARGE_SOURCE = 32_000
"""Generated code longer than this (characters) is compiled with :data:`LARGE_FLAGS`: gcc's
-O2/-O3 passes (partial redundancy elimination, scheduling) grow faster than the straight-line
code CasADi writes, and on these functions -O1 with vectorisation ran as fast (the arm's
Gauss-Newton pass with joint offsets: 1.9 s of compiler time instead of 2.7 s, evaluation
within noise, same numbers to the bit)."""


ISA_FLAGS = ("-mavx2", "-mfma")
"""Added to :data:`DEFAULT_FLAGS` on an x86-64 CPU that has AVX2 and FMA (:func:`isa_flags`):
fused multiply-adds and AVX2 vectorisation made the arm's Gauss-Newton pass 17 % faster and its
prepare pass 10 % (one thread, interleaved runs), and a whole default solve at N = 10,000 15 %
(alternating processes). The numbers change in their last bits, as the C library's sin, cos and
atan2 and OpenBLAS's kernels, chosen by the CPU too, already make them. Not with
:data:`LARGE_FLAGS`: at -O1 they made the joint-offset pass 30 % slower."""


@cache
def isa_flags() -> tuple[str, ...]:
    """:data:`ISA_FLAGS` when this machine's CPU has AVX2 and FMA (``/proc/cpuinfo``), else
    none (other CPUs and systems): they are part of the cache's key, so a library built with
    them is never loaded on a CPU without them."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return ()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.partition(":")[2].split())
                    return ISA_FLAGS if {"avx2", "fma"} <= have else ()
    except OSError:
        pass
    return ()


def flags_for(source: str) -> tuple[str, ...]:
    """The default compiler flags of one function's C code (:data:`LARGE_SOURCE`,
    :func:`isa_flags`)."""
    return LARGE_FLAGS if len(source) > LARGE_SOURCE else DEFAULT_FLAGS + isa_flags()


class CompileError(CalibError):
    """The C compiler failed; the message carries the compiler's own output."""


@dataclass
class BuildReport:
    """What the last :func:`compile_functions` call did, for tests and progress output."""

    compiled: list[str] = field(default_factory=list)
    loaded_from_cache: list[str] = field(default_factory=list)
    libraries: dict[str, Path] = field(default_factory=dict)


LAST_BUILD = BuildReport()


def no_compiler_reason() -> str:
    """Why :func:`find_compiler` found none, and what to do, in a few words."""
    env = os.environ.get("CC")
    if env:
        return (f"CC={env!r} is not a program on the PATH (set CC to an installed C compiler, "
                "or unset it to use cc, gcc or clang)")
    return "no C compiler found (install cc, gcc or clang, or set CC)"


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set, else the first of cc, gcc, clang on the PATH."""
    env = os.environ.get("CC")
    if env:
        found = shutil.which(env.split()[0])
        return found
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


@cache
def _compiler_identity(compiler: str) -> str:
    """The compiler's resolved path, size and modification time (ns): another compiler, or the
    same one upgraded, is another identity (a wrapper script is identified by itself: clear the
    cache when what it calls changes). A ``stat`` rather than running ``--version``, which cost a
    process start (3-10 ms) on every warm load."""
    path = os.path.realpath(compiler)
    try:
        st = os.stat(path)
    except OSError as err:
        raise CompileError(f"the C compiler {compiler} cannot be run: {err}") from err
    return f"{path}\n{st.st_size}\n{st.st_mtime_ns}"


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/casadi_calib`` or ``~/.cache/casadi_calib``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "casadi_calib"


def generate_c(function: ca.Function, with_header: bool = False) -> tuple[str, str]:
    """The C source (and header, if asked) of one function, as text.

    Without a header the code is taken from memory (``CodeGenerator.dump``, with the C++
    guards ``generate`` adds): no files, which the cache's key and every warm load need."""
    gen = ca.CodeGenerator(f"{function.name()}.c", {"with_header": with_header})
    gen.add(function)
    if not with_header:
        return _guarded(gen.dump()), ""
    with tempfile.TemporaryDirectory() as tmp:
        gen.generate(tmp + os.sep)
        source = Path(tmp, f"{function.name()}.c").read_text()
        header = Path(tmp, f"{function.name()}.h").read_text()
    return source, header


def _guarded(code: str) -> str:
    """``code`` with the C++ guards ``CodeGenerator.generate`` adds."""
    guard = "#ifdef __cplusplus\n"
    return f'{guard}extern "C" {{\n#endif\n\n{code}\n{guard}}}\n#endif\n'


@dataclass(frozen=True)
class MapSpec:
    """``function.map(name, "serial", n, same, reduced)``, built only when compiled: ``same``
    the inputs given whole to every sample, ``reduced`` the outputs summed over the samples."""

    function: ca.Function
    name: str
    n: int
    same: tuple[int, ...] = ()
    reduced: tuple[int, ...] = ()

    def build(self) -> ca.Function:
        return self.function.map(self.name, "serial", self.n, list(self.same), list(self.reduced))

    def source(self) -> str:
        """The C compiled for the map: the one-sample function's code and a plain loop over
        the samples (:mod:`~casadi_calib.engine.native.maploop`: the same numbers as :meth:`build`'s
        map without its copies), or, should CasADi's code not have the expected shape, the
        map's own code."""
        gen = ca.CodeGenerator(f"{self.name}.c")
        gen.add(self.function)
        looped = maploop.loop_source(
            gen.dump(), self.function, self.name, self.n, self.same, self.reduced,
            self.signature(),
        )
        return generate_c(self.build())[0] if looped is None else _guarded(looped)

    def identity(self) -> str:
        """What fixes the generated code (with the CasADi version, in the cache key): the
        one-sample function's serialization and the map's arguments."""
        return (
            f"{self.function.serialize()}\nmap {self.name} serial {self.n} "
            f"{list(self.same)} {list(self.reduced)} {maploop.VERSION}"
        )

    def signature(self) -> Signature:
        """The mapped function's input and output sparsities, without building it."""
        f, n = self.function, self.n
        ins = [
            f.sparsity_in(i) if i in self.same else _side_by_side(f.sparsity_in(i), n)
            for i in range(f.n_in())
        ]
        outs = [
            f.sparsity_out(j) if j in self.reduced else _side_by_side(f.sparsity_out(j), n)
            for j in range(f.n_out())
        ]
        return ins, outs


def _side_by_side(sp: ca.Sparsity, n: int) -> ca.Sparsity:
    """``n`` copies of ``sp`` side by side (``repmat(sp, 1, n)``, slower for dense ones)."""
    if sp.is_dense():
        return ca.Sparsity.dense(sp.size1(), sp.size2() * n)
    return ca.repmat(sp, 1, n)


Signature = tuple[list[ca.Sparsity], list[ca.Sparsity]]


def _signature(function: ca.Function | MapSpec) -> Signature:
    if isinstance(function, MapSpec):
        return function.signature()
    return (
        [function.sparsity_in(i) for i in range(function.n_in())],
        [function.sparsity_out(j) for j in range(function.n_out())],
    )


def _key(source: str, compiler: str, flags: Sequence[str]) -> str:
    digest = hashlib.sha256()
    for part in (source, _compiler_identity(compiler), " ".join(flags), ca.CasadiMeta.version()):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:24]


def _matches(loaded: ca.Function, expected: Signature) -> bool:
    ins, outs = expected
    if loaded.n_in() != len(ins) or loaded.n_out() != len(outs):
        return False
    return all(loaded.sparsity_in(i) == sp for i, sp in enumerate(ins)) and all(
        loaded.sparsity_out(j) == sp for j, sp in enumerate(outs)
    )


def _digest(data: bytes) -> str:
    return hashlib.blake2b(data, digest_size=16).hexdigest()


def _seal(library: Path, sealed: Path) -> None:
    """Record ``library``'s size and content hash in ``sealed`` (``<entry>.so.sum``), written
    to a temporary file and renamed, before the library itself is renamed into place."""
    data = library.read_bytes()
    tmp = library.with_name(library.name + ".sum")
    tmp.write_text(f"{len(data)} {_digest(data)}\n")
    os.replace(tmp, sealed)


def _verified(path: Path) -> bool:
    """True when ``path`` has the size and content hash recorded when it was built: a
    truncated library or one with flipped bytes would crash the process when loaded (SIGBUS,
    SIGSEGV), so it is never handed to the dynamic loader."""
    try:
        size, digest = path.with_name(path.name + ".sum").read_text().split()
        with path.open("rb") as fh:
            data = fh.read(int(size) + 1)
    except (OSError, ValueError):
        return False
    return len(data) == int(size) and _digest(data) == digest


LIBRARY_ATTRIBUTE = "_casadi_calib_library"
"""Set on a function this module loaded: its library's path, where :mod:`.entry` finds the
``<name>_chunks`` entry."""


def _try_load(name: str, path: Path, expected: Signature) -> ca.Function | None:
    if not _verified(path):
        return None
    try:
        loaded = ca.external(name, str(path))
    except RuntimeError:
        return None
    if not _matches(loaded, expected):
        return None
    setattr(loaded, LIBRARY_ATTRIBUTE, str(path))
    return loaded


_BUILD_AGE_S = 10.0
"""A build folder left unlocked this long is a killed build's (its compiler has finished)."""


def _clean_killed_builds(folder: Path) -> None:
    """Remove ``build-*`` folders of killed builds: unlocked (a live build holds a ``flock``
    on its folder) and older than :data:`_BUILD_AGE_S`."""
    now = time.time()
    for path in folder.glob("build-*"):
        try:
            if now - path.stat().st_mtime < _BUILD_AGE_S:
                continue
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            shutil.rmtree(path, ignore_errors=True)
        except OSError:
            pass  # a live build's
        finally:
            os.close(fd)


_fallback_cache: Path | None = None


def _writable_cache(folder: Path) -> Path:
    """``folder`` if a build can be written there, else this process's private temporary cache,
    with a one-line notice naming the cache's problem (once per process)."""
    global _fallback_cache
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = Path(tempfile.mkdtemp(prefix="build-", dir=folder))
        probe.rmdir()
        return folder
    except OSError as err:
        return _use_fallback(folder, err.strerror or str(err))


def _use_fallback(folder: Path, reason: str) -> Path:
    """This process's private temporary cache, made at its first use with a one-line notice
    naming ``folder``'s problem (``reason``). It is removed at exit (an ``atexit`` handler,
    registered only then: the process's own temporary files, which nothing else removes)."""
    global _fallback_cache
    if _fallback_cache is None:
        _fallback_cache = Path(tempfile.mkdtemp(prefix="casadi_calib-cache-"))
        atexit.register(shutil.rmtree, _fallback_cache, ignore_errors=True)
        warn(
            f"the compile cache {folder} cannot be written ({reason}): compiling into "
            f"{_fallback_cache} for this process only (set XDG_CACHE_HOME to a writable folder)",
            RuntimeWarning,
            stacklevel=5,
        )
    return _fallback_cache


AUTO_FLAGS = "auto"
"""The flags of a :class:`MapSpec`'s key when they are chosen by code size (:func:`flags_for`):
the code, and so the choice, follows from its identity (with :func:`isa_flags`, which do not)."""


def _name(function: ca.Function | MapSpec) -> str:
    return function.name if isinstance(function, MapSpec) else function.name()


def compile_functions(
    functions: Sequence[ca.Function | MapSpec],
    *,
    compiler: str | None = None,
    flags: Sequence[str] | None = None,
    directory: Path | None = None,
) -> list[ca.Function]:
    """Compiled (or cached) externals of ``functions`` (functions, or maps to build only when
    compiled), in the same order; ``flags``: the compiler's optimisation flags for all
    (default: by code size, :func:`flags_for`)."""
    compiler = compiler or find_compiler()
    if compiler is None:
        raise CompileError(no_compiler_reason())
    folder = directory or cache_dir()
    build: Path | None = None  # where to compile, once something must be
    report = BuildReport()
    jobs: list[_Job] = []
    waiting: list[int] = []  # the indices another process was building
    locks: dict[int, int] = {}  # index -> its entry lock's descriptor, until released
    results: list[ca.Function | None] = [None] * len(functions)
    failures: list[str] = []
    try:
        for i, fn in enumerate(functions):
            name, expected = _name(fn), _signature(fn)
            source: str | None = None
            if isinstance(fn, MapSpec):
                key = _key(fn.identity(), compiler,
                           (AUTO_FLAGS, *isa_flags()) if flags is None else flags)
            else:
                source, _ = generate_c(fn)
                key = _key(source, compiler, flags_for(source) if flags is None else flags)
            entry = f"{name}-{key}.so"
            lib = folder / entry
            loaded = _try_load(name, lib, expected)
            if loaded is None and _fallback_cache is not None:
                lib = _fallback_cache / entry
                loaded = _try_load(name, lib, expected)
            report.libraries[name] = lib
            if loaded is not None:
                results[i] = loaded
                report.loaded_from_cache.append(name)
                continue
            if build is None:
                build = _writable_cache(folder)
                _clean_killed_builds(build)
            report.libraries[name] = build / entry
            locks[i] = _entry_lock(build / entry)
            if not _try_flock(locks[i]):
                waiting.append(i)  # another process compiles it now: waited for below
                continue
            loaded = _try_load(name, build / entry, expected)  # built since the first look
            if loaded is not None:
                results[i] = loaded
                report.loaded_from_cache.append(name)
                _release_entry(build / entry, locks.pop(i), in_place=True)
                continue
            if (build / entry).is_dir() and not (build / entry).is_symlink():
                shutil.rmtree(build / entry, ignore_errors=True)  # not a library: rebuilt
            if source is None:
                source = fn.source()  # type: ignore[union-attr]
            fn_flags = flags_for(source) if flags is None else tuple(flags)
            jobs.append(_Job.start(i, source, compiler, fn_flags, build / entry))
        _finish(jobs, functions, results, report, failures, locks)
        # only now, holding no entry's lock (two processes waiting on each other's would
        # never finish), wait for the others' builds, and build what they could not
        for i in waiting:
            fn, lib = functions[i], report.libraries[_name(functions[i])]
            fcntl.flock(locks[i], fcntl.LOCK_EX)
            loaded = _try_load(_name(fn), lib, _signature(fn))
            if loaded is not None:
                results[i] = loaded
                report.loaded_from_cache.append(_name(fn))
                _release_entry(lib, locks.pop(i), in_place=True)
                continue
            source = fn.source() if isinstance(fn, MapSpec) else generate_c(fn)[0]
            fn_flags = flags_for(source) if flags is None else tuple(flags)
            jobs.append(_Job.start(i, source, compiler, fn_flags, lib))
            _finish(jobs, functions, results, report, failures, locks)
    except OSError as err:  # the cache's problem (a full disk, ...), not the caller's
        if build is None or build == _fallback_cache:
            raise CompileError(
                f"the compile cache {build or folder}: cannot build: {err.strerror or err}"
            ) from err
        retry_in: Path | None = _use_fallback(build, err.strerror or str(err))
    else:
        retry_in = None
    finally:
        for job in jobs:
            job.close()
        for lock in locks.values():  # builds that failed or were interrupted
            os.close(lock)
    if retry_in is not None:
        return compile_functions(functions, compiler=compiler, flags=flags, directory=retry_in)
    LAST_BUILD.compiled, LAST_BUILD.loaded_from_cache = report.compiled, report.loaded_from_cache
    LAST_BUILD.libraries = report.libraries
    if failures:
        raise CompileError("C compilation failed: " + "; ".join(failures))
    return [r for r in results if r is not None]


def _finish(jobs: list[_Job], functions: Sequence[ca.Function | MapSpec],
            results: list[ca.Function | None], report: BuildReport, failures: list[str],
            locks: dict[int, int]) -> None:
    """Wait for each of ``jobs`` not yet waited for (a compiler that does not take
    :data:`ISA_FLAGS` run again without them), seal, rename into place and load what they
    built, and release each entry's lock (``locks``) once its library is in place; the jobs
    stay in ``jobs`` (closed by the caller)."""
    for job in jobs:
        if job.done:
            continue
        job.done = True
        output, _ = job.proc.communicate()
        name = _name(functions[job.index])
        if job.proc.returncode == 0:
            _seal(job.tmp_lib, job.lib.with_name(job.lib.name + ".sum"))
            os.replace(job.tmp_lib, job.lib)
            loaded = _try_load(name, job.lib, _signature(functions[job.index]))
            if loaded is None:
                failures.append(f"{name}: compiled library does not load")
            results[job.index] = loaded
            report.compiled.append(name)
        elif job.retry is not None:  # a compiler that does not take ISA_FLAGS
            jobs.append(_Job.start(job.index, job.retry[0], job.compiler, job.retry[1], job.lib))
            continue
        else:
            failures.append(f"{name}: {output.strip()[-2000:]}")
        lock = locks.pop(job.index, None)
        if lock is not None:
            _release_entry(job.lib, lock, in_place=results[job.index] is not None)


def _entry_lock(lib: Path) -> int:
    """A descriptor of ``.<entry>.lock`` beside ``lib``, the lock of its build: one process at
    a time compiles an entry, the others wait and load it (two parallel solves of one problem
    compile each of its functions once)."""
    return os.open(lib.with_name(f".{lib.name}.lock"), os.O_RDWR | os.O_CREAT, 0o644)


def _try_flock(fd: int) -> bool:
    """Whether an exclusive ``flock`` on ``fd`` was taken without waiting."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _release_entry(lib: Path, lock: int, *, in_place: bool) -> None:
    """Release an entry's build lock; once its library is in place the lock file is removed
    (a process that opened it before waits on it and then loads the library; one that comes
    later finds the library)."""
    if in_place:
        with suppress(OSError):
            os.unlink(lib.with_name(f".{lib.name}.lock"))
    os.close(lock)


@dataclass
class _Job:
    """One compiler process, building ``lib`` in its own locked ``build-*`` folder."""

    index: int
    proc: subprocess.Popen[str]
    folder: Path
    lock: int
    tmp_lib: Path
    lib: Path
    compiler: str
    retry: tuple[str, tuple[str, ...]] | None = None  # (source, flags) without ISA_FLAGS
    done: bool = False  # waited for (:func:`_finish`)

    @classmethod
    def start(cls, index: int, source: str, compiler: str, flags: Sequence[str], lib: Path) -> _Job:
        folder = Path(tempfile.mkdtemp(prefix="build-", dir=lib.parent))
        lock = _lock(folder)
        try:
            c_file = folder / f"{lib.stem}.c"
            c_file.write_text(source)
            tmp_lib = folder / lib.name
            cmd = [compiler, *flags, "-shared", "-fPIC", "-o", str(tmp_lib), str(c_file), "-lm"]
            try:
                proc = subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
                )
            except OSError as err:
                raise CompileError(f"cannot run the C compiler {compiler}: {err}") from err
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            os.close(lock)
            raise
        isa = tuple(flags[-len(ISA_FLAGS):]) == ISA_FLAGS
        retry = (source, tuple(flags[: -len(ISA_FLAGS)])) if isa else None
        return cls(index, proc, folder, lock, tmp_lib, lib, compiler, retry)

    def close(self) -> None:
        """Stop the compiler if it still runs, remove the folder, release the lock."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        shutil.rmtree(self.folder, ignore_errors=True)
        os.close(self.lock)


def _lock(path: Path) -> int:
    """A descriptor holding an exclusive ``flock`` on the folder ``path`` (released when closed,
    or by the system when the process dies)."""
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def describe(function: ca.Function) -> str:
    """Plain-text signature: each input and output with its name and shape, in calling order."""
    lines = [f"{function.name()}: {function.n_in()} inputs, {function.n_out()} outputs"]
    for i in range(function.n_in()):
        lines.append(
            f"  in  {i}: {function.name_in(i)} {function.size1_in(i)}x"
            f"{function.size2_in(i)} (dense, column-major)"
        )
    for i in range(function.n_out()):
        sp = function.sparsity_out(i)
        kind = "dense" if sp.is_dense() else f"sparse, {sp.nnz()} non-zeros"
        lines.append(
            f"  out {i}: {function.name_out(i)} {function.size1_out(i)}x"
            f"{function.size2_out(i)} ({kind}, column-major)"
        )
    return "\n".join(lines)


def export(
    functions: Sequence[ca.Function],
    out_dir: Path,
    *,
    name: str = "residuals",
    notes: dict[str, str] | None = None,
    compiler: str | None = None,
    flags: Sequence[str] = DEFAULT_FLAGS,
) -> dict[str, Path]:
    """Write ``<name>.c``, ``<name>.h``, ``lib<name>.so`` and ``<name>.txt`` into ``out_dir``.

    The text describes every function's inputs and outputs (order, shapes) and, from ``notes``,
    their meaning; the library loads with ``casadi.external(fname, path)`` or from C through the
    header. Files are written to a temporary folder and moved into ``out_dir`` together."""
    compiler = compiler or find_compiler()
    if compiler is None:  # before anything is written: the library is what is asked for
        raise CompileError(f"cannot export lib{name}.so: {no_compiler_reason()}")
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for fn in functions:
        gen.add(fn)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # a file of that name, or a parent that is one
        what = "it is a file, not a folder" if isinstance(err, FileExistsError) else (
            err.strerror or str(err))
        raise InputError(f"cannot write into {out_dir}: {what}") from err
    staging = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=out_dir))
    try:
        gen.generate(str(staging) + os.sep)
        text = [
            describe(fn) + ("\n  " + notes[fn.name()] if notes and fn.name() in notes else "")
            for fn in functions
        ]
        (staging / f"{name}.txt").write_text(
            "Functions generated by casadi_calib (CasADi " + ca.CasadiMeta.version() + ").\n"
            "Call from Python: casadi.external(name, 'lib"
            + name
            + ".so'); from C: include "
            + name
            + ".h and link lib"
            + name
            + ".so.\n\n"
            + "\n\n".join(text)
            + "\n"
        )
        cmd = [
            compiler,
            *flags,
            "-shared",
            "-fPIC",
            "-o",
            str(staging / f"lib{name}.so"),
            str(staging / f"{name}.c"),
            "-lm",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CompileError(f"C compilation failed: {proc.stdout}{proc.stderr}"[-2000:])
        written = {}
        for path in sorted(staging.iterdir()):
            target = out_dir / path.name
            os.replace(path, target)
            written[path.suffix.lstrip(".") or path.name] = target
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)

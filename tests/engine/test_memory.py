"""engine/memory: a solve's freed arrays are kept for the next solve (glibc), not faulted in
again at every solve."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import subprocess
import sys

import pytest

SOLVES = r"""
import ctypes, ctypes.util, resource
# glibc's thresholds at a process's start (128 KiB each), before its dynamic rule raises them
# by what the process happens to free: the state in which a solve's arrays are faulted in anew.
libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
assert libc.mallopt(-3, 128 * 1024) == 1 and libc.mallopt(-1, 128 * 1024) == 1
import numpy as np
from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.engine.memory import keep_freed_memory
from casadi_calib.robot.model import bundled_urdf, load_urdf

import os
if os.environ.get("KEEP") == "1":
    keep_freed_memory()  # as the command does; the library leaves the allocator alone
model = load_urdf(bundled_urdf("mobile_ur10"))
cal = ArmCalibrator(model)
rng = np.random.default_rng(3)
n = 10000
q = rng.uniform(-np.pi, np.pi, (n, model.nv))
q_b = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
T_ba = lie.se3_exp(np.r_[0.25, -0.05, 0.65, 0.02, -0.03, 1.2])
T_et = lie.se3_exp(np.r_[0.01, 0.02, 0.15, 0.1, -0.2, 0.3])
noise = lie.se3_exp(1e-3 * rng.normal(size=(n, 6)))
T_wt = planar_base(q_b) @ T_ba @ cal.fk_poses(q) @ T_et @ noise
for _ in range(2):
    cal.solve(q, T_wt, q_b=q_b)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):
    cal.solve(q, T_wt, q_b=q_b)
print(keep_freed_memory(), (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 3)
"""


def _glibc() -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    return hasattr(libc, "gnu_get_libc_version")


def _run(code: str, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    environ.pop("CASADI_CALIB_KEEP_MEMORY", None)
    environ.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True,
                         text=True, timeout=300, check=True)
    return out.stdout.split("\n")[-2]


@pytest.mark.skipif(not _glibc(), reason="glibc's malloc only")
def test_repeated_solves_fault_in_no_new_pages() -> None:
    """The arm's default solve at N = 10,000, repeated, from glibc's starting thresholds: its
    arrays are mapped and faulted in anew at every solve (bench_arm's process, in which glibc
    had raised its thresholds, faulted in 1,046 pages, 4.2 MB, a solve), unless the package
    sets them (``keep_freed_memory``, which the command calls); then they reuse the heap: a
    few pages at most."""
    kept, faults = _run(SOLVES, KEEP="1").split()
    assert kept == "True"
    assert float(faults) < 50, faults
    kept, faults = _run(SOLVES, KEEP="1", CASADI_CALIB_KEEP_MEMORY="0").split()
    assert kept == "False"
    assert float(faults) > 500, faults


@pytest.mark.skipif(not _glibc(), reason="glibc's malloc only")
def test_the_environment_or_the_opt_out_leaves_malloc_alone() -> None:
    code = "from casadi_calib.engine.memory import keep_freed_memory as k; print(k(), k())"
    assert _run(code) == "True True"
    assert _run(code, CASADI_CALIB_KEEP_MEMORY="0") == "False False"
    assert _run(code, MALLOC_TRIM_THRESHOLD_="1000000") == "False False"


MAPPED = r"""
import ctypes, ctypes.util, sys
libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
# glibc's starting thresholds, pinned (a mallopt call ends its dynamic rule): 4 MiB is mapped
assert libc.mallopt(-3, 128 * 1024) == 1 and libc.mallopt(-1, 128 * 1024) == 1


libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]


def mapped(size=4 << 20, count=8):
    # whether blocks of size bytes are mapped on their own (size above M_MMAP_THRESHOLD):
    # glibc's chunk header, the size word before a block, has its IS_MMAPPED bit (2) set. A
    # request above the threshold is still served from the heap when a free chunk there is
    # large enough (the threshold only decides how the heap grows), so `count` blocks are held
    # at once: under the pinned 128 KiB all eight coming from free heap chunks would take 32 MiB
    # of them; under keep_freed_memory's 32 MiB none is mapped. (One 1 MiB block, counted by
    # mallinfo2's hblks, was seen unmapped after a solve in two loaded CI runs.)
    blocks = [libc.malloc(size) for _ in range(count)]
    word = ctypes.sizeof(ctypes.c_size_t)
    flags = [ctypes.c_size_t.from_address(b - word).value for b in blocks]
    for b in blocks:
        libc.free(b)
    return any(f & 2 for f in flags)


import numpy as np
import casadi_calib
from casadi_calib.engine import keep_freed_memory
fit = casadi_calib.Residual("x", ("x",), data_size=1, size=1, function=lambda v, d: v["x"] - d,
                            noise=casadi_calib.Noise(sigma=[0.1]))
problem = casadi_calib.Problem([casadi_calib.VectorBlock("x", [0.0])], [fit], backend="vm")
problem.solve({"x": np.random.default_rng(0).normal(1.0, 0.1, (20, 1))})
print(mapped(), end=" ")
if sys.argv[1:] == ["cli"]:
    from casadi_calib.cli import main
    main(["check", "/nonexistent/problem.toml"])  # any command: it tunes malloc first
else:
    keep_freed_memory()
print(mapped())
"""


def _has_mallinfo2() -> bool:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    return hasattr(libc, "mallinfo2")


@pytest.mark.skipif(not _glibc() or not _has_mallinfo2(), reason="glibc >= 2.33's malloc only")
def test_a_library_solve_leaves_the_allocator_alone() -> None:
    """A Problem built and solved leaves glibc's thresholds as the host set them (4 MiB blocks
    still mapped on their own); ``keep_freed_memory``, the application's call (the command
    makes it at its start), raises them (the blocks then come from the heap)."""
    environ = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    environ.pop("CASADI_CALIB_KEEP_MEMORY", None)
    for how in ("call", "cli"):
        out = subprocess.run([sys.executable, "-c", MAPPED, how], env=environ,
                             capture_output=True, text=True, timeout=300, check=True)
        assert out.stdout.split()[0] == "True", out.stdout
        assert out.stdout.split()[-1] == "False", out.stdout


class _FakeLibc:
    """A C library whose ``mallopt`` records its calls and answers ``result`` (glibc's 1 for
    done, 0 for refused): the thresholds' arguments checked without touching this process's
    allocator."""

    def __init__(self, result: int = 1, glibc: bool = True) -> None:
        self.calls: list[tuple[int, int]] = []
        self.mallopt = _Mallopt(self.calls, result)
        if glibc:
            self.gnu_get_libc_version = object()


class _Mallopt:
    """A ctypes function's stand-in: ``argtypes`` and ``restype`` may be set on it."""

    def __init__(self, calls: list[tuple[int, int]], result: int) -> None:
        self.calls, self.result = calls, result

    def __call__(self, option: int, value: int) -> int:
        self.calls.append((option, value))
        return self.result


def _fresh(monkeypatch: pytest.MonkeyPatch, libc: object, **env: str) -> object:
    """The module with no threshold set yet, the C library replaced and the environment
    cleared of the switches it reads (then ``env`` set)."""
    from casadi_calib.engine import memory

    for name in ("CASADI_CALIB_KEEP_MEMORY", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(memory, "_state", {})
    opened: list[str] = []

    def cdll(name: str) -> object:
        opened.append(name)
        if isinstance(libc, Exception):
            raise libc
        return libc

    monkeypatch.setattr(memory.ctypes, "CDLL", cdll)
    # a name that is not glibc's usual one, so that the library opened is the one found
    monkeypatch.setattr(memory.ctypes.util, "find_library",
                        lambda name: "libc-found.so.6" if name == "c" else None)
    memory.opened = opened  # type: ignore[attr-defined]
    return memory


def test_the_thresholds_are_glibcs_32_and_64_mib_set_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """``mallopt(M_MMAP_THRESHOLD = -3, 32 MiB)`` then ``mallopt(M_TRIM_THRESHOLD = -1,
    64 MiB)`` (glibc's malloc.h), once per process: a second call answers from the first."""
    libc = _FakeLibc()
    memory = _fresh(monkeypatch, libc)
    assert memory.keep_freed_memory() is True  # type: ignore[attr-defined]
    assert libc.calls == [(-3, 32 * 1024 * 1024), (-1, 64 * 1024 * 1024)]
    assert libc.mallopt.argtypes == [ctypes.c_int, ctypes.c_int]  # type: ignore[attr-defined]
    assert libc.mallopt.restype is ctypes.c_int  # type: ignore[attr-defined]
    assert memory.keep_freed_memory() is True  # type: ignore[attr-defined]
    assert len(libc.calls) == 2
    assert memory.opened == ["libc-found.so.6"]  # type: ignore[attr-defined]


def test_without_a_found_c_library_glibcs_soname_is_opened(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    memory = _fresh(monkeypatch, _FakeLibc())
    monkeypatch.setattr(memory.ctypes.util, "find_library", lambda name: None)  # type: ignore[attr-defined]
    assert memory.keep_freed_memory() is True  # type: ignore[attr-defined]
    assert memory.opened == ["libc.so.6"]  # type: ignore[attr-defined]


@pytest.mark.parametrize("env", [
    {"CASADI_CALIB_KEEP_MEMORY": "0"},
    {"MALLOC_MMAP_THRESHOLD_": "131072"},
    {"MALLOC_TRIM_THRESHOLD_": "131072"},
])
def test_the_environment_keeps_the_allocator_as_it_is(monkeypatch: pytest.MonkeyPatch,
                                                      env: dict[str, str]) -> None:
    libc = _FakeLibc()
    memory = _fresh(monkeypatch, libc, **env)
    assert memory.keep_freed_memory() is False  # type: ignore[attr-defined]
    assert libc.calls == []


def test_keep_memory_other_than_0_sets_them(monkeypatch: pytest.MonkeyPatch) -> None:
    libc = _FakeLibc()
    memory = _fresh(monkeypatch, libc, CASADI_CALIB_KEEP_MEMORY="1")
    assert memory.keep_freed_memory() is True  # type: ignore[attr-defined]
    assert len(libc.calls) == 2


@pytest.mark.parametrize(("libc", "calls"), [
    (_FakeLibc(glibc=False), 0),          # another C library: its mallopt is not glibc's
    (OSError("no libc"), 0),              # none loadable
    (_FakeLibc(result=0), 1),             # glibc refuses the first: the second is not tried
])
def test_no_glibc_or_a_refusal_is_false(monkeypatch: pytest.MonkeyPatch, libc: object,
                                        calls: int) -> None:
    memory = _fresh(monkeypatch, libc)
    assert memory.keep_freed_memory() is False  # type: ignore[attr-defined]
    if isinstance(libc, _FakeLibc):
        assert len(libc.calls) == calls

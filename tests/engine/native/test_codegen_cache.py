"""engine/native/codegen.py's cache as a user's processes meet it: where it is, that a warm load
only reads it, one build of an entry at a time (another process's build waited for and loaded,
or built here when it failed), a compiler's failure said with its own words, and an export into
a folder that does not exist yet. Small one-function libraries (a tenth of a second of C each);
"another process" is this test holding the entry's lock, or putting its library in place."""

from __future__ import annotations

import fcntl
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.native import codegen
from casadi_calib.engine.native.codegen import LAST_BUILD, CompileError, compile_functions

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def _probe(name: str) -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [ca.sin(x).T @ ca.exp(x)])


def _value(x: list[float]) -> float:
    """The probe's ``sin(x) . exp(x)`` by numpy."""
    v = np.asarray(x)
    return float(np.sin(v) @ np.exp(v))


def _logging_compiler(folder: Path, fail: bool = False) -> tuple[Path, Path]:
    """A compiler that appends its arguments to a log, one line a call, then runs the system's
    (or, with ``fail``, says so on its standard error and exits 1)."""
    real = codegen.find_compiler()
    assert real is not None
    folder.mkdir(parents=True, exist_ok=True)
    log, script = folder / "calls.log", folder / "logcc"
    then = 'echo "logcc: cannot compile, no such flag" >&2; exit 1' if fail else f'exec {real} "$@"'
    script.write_text(f'#!/bin/sh\necho "$@" >> {log}\n{then}\n')
    script.chmod(0o755)
    return script, log


def _calls(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def test_the_cache_is_xdg_cache_home_or_the_home_folder_s_cache(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``$XDG_CACHE_HOME/casadi_calib``, else ``~/.cache/casadi_calib`` (the module's doc)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert codegen.cache_dir() == tmp_path / "xdg" / "casadi_calib"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert codegen.cache_dir() == tmp_path / "home" / ".cache" / "casadi_calib"


def test_a_warm_load_only_reads_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A library in the cache is loaded without a build folder or an entry lock (a cache a
    process may read but not write serves it)."""
    fn = _probe("warm_read_probe")
    compile_functions([fn], directory=tmp_path)

    def writes(*_: Any) -> Any:
        raise AssertionError("a warm load wrote into the cache")

    monkeypatch.setattr(codegen, "_writable_cache", writes)
    monkeypatch.setattr(codegen, "_entry_lock", writes)
    (loaded,) = compile_functions([fn], directory=tmp_path)
    assert LAST_BUILD.loaded_from_cache == [fn.name()] and LAST_BUILD.compiled == []
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(_value([0.1, 0.2, 0.3]), rel=1e-12)


def test_a_library_put_in_place_since_the_first_look_is_loaded(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another process renames the entry's library into place between this one's first look
    and its taking the entry's lock: this one loads it instead of compiling it again."""
    fn = _probe("late_probe")
    compile_functions([fn], directory=tmp_path / "elsewhere")
    built = LAST_BUILD.libraries[fn.name()]
    cache = tmp_path / "cache"
    real_lock = codegen._entry_lock

    def other_finished_first(lib: Path) -> int:
        shutil.copy(built.with_name(built.name + ".sum"), lib.with_name(lib.name + ".sum"))
        shutil.copy(built, lib)
        return real_lock(lib)

    monkeypatch.setattr(codegen, "_entry_lock", other_finished_first)
    (loaded,) = compile_functions([fn], directory=cache)
    assert LAST_BUILD.compiled == [] and LAST_BUILD.loaded_from_cache == [fn.name()]
    assert float(loaded([0.3, 0.2, 0.1])) == pytest.approx(_value([0.3, 0.2, 0.1]), rel=1e-12)
    assert sorted(p.suffix for p in cache.iterdir()) == [".so", ".sum"]  # the lock file gone


@pytest.mark.parametrize("other", ["builds it", "fails"])
def test_an_entry_another_process_builds_is_waited_for(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, other: str) -> None:
    """This test holds the entry's lock, as a process building it would; the solve's
    ``compile_functions`` (a thread) waits. When the other puts the library in place, it is
    loaded, nothing compiled; when the other fails (the lock released, no library), the entry
    is built here, with the flags asked for (``-O0``, the compiler's log says). No lock file
    is left either way."""
    compiler, log = _logging_compiler(tmp_path / "bin")
    fn, flags = _probe("waited_probe"), ("-O0",)
    compile_functions([fn], directory=tmp_path / "elsewhere", compiler=str(compiler), flags=flags)
    built = LAST_BUILD.libraries[fn.name()]
    cache = tmp_path / "cache"
    cache.mkdir()
    lock = os.open(cache / f".{built.name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(lock, fcntl.LOCK_EX)
    refused = threading.Event()
    real_try = codegen._try_flock

    def seen(fd: int) -> bool:
        taken = real_try(fd)
        if not taken:
            refused.set()
        return taken

    monkeypatch.setattr(codegen, "_try_flock", seen)
    outcome: dict[str, Any] = {}

    def solve() -> None:
        try:
            outcome["loaded"] = compile_functions([fn], directory=cache, compiler=str(compiler),
                                                  flags=flags)
            outcome["report"] = (list(LAST_BUILD.compiled), list(LAST_BUILD.loaded_from_cache))
        except BaseException as err:  # the thread's, said by the test
            outcome["error"] = err

    before = len(_calls(log))
    thread = threading.Thread(target=solve)
    thread.start()
    assert refused.wait(60), "the lock held here was never met"
    time.sleep(0.2)  # past the refusal, to the wait on the lock
    if other == "builds it":
        shutil.copy(built.with_name(built.name + ".sum"), cache / (built.name + ".sum"))
        shutil.copy(built, cache / built.name)
    fcntl.flock(lock, fcntl.LOCK_UN)
    os.close(lock)
    thread.join(120)
    assert "error" not in outcome, outcome.get("error")
    (loaded,) = outcome["loaded"]
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(_value([0.1, 0.2, 0.3]), rel=1e-12)
    calls = _calls(log)[before:]
    if other == "builds it":
        assert outcome["report"] == ([], [fn.name()]) and calls == []
    else:
        assert outcome["report"] == ([fn.name()], []) and len(calls) == 1
        assert calls[0].split()[0] == "-O0", calls
    assert not list(cache.glob(".*.lock"))


def test_a_compiler_that_fails_is_run_once_and_its_own_words_are_the_error(
        tmp_path: Path) -> None:
    """Flags given by the caller (no ISA flags to retry without): one run of the compiler, and
    the CompileError carries what it printed on its standard error."""
    compiler, log = _logging_compiler(tmp_path / "bin", fail=True)
    with pytest.raises(CompileError, match="logcc: cannot compile, no such flag"):
        compile_functions([_probe("failing_probe")], directory=tmp_path / "cache",
                          compiler=str(compiler), flags=("-O2",))
    assert len(_calls(log)) == 1


def test_a_cache_that_cannot_be_written_falls_back_to_a_folder_named_for_the_package(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The private temporary cache the notice names is ``casadi_calib-cache-*`` (in the
    system's temporary folder: a user finds whose it is)."""
    monkeypatch.setattr(codegen, "_fallback_cache", None)
    blocked = tmp_path / "cache"
    blocked.write_text("not a folder")
    with pytest.warns(RuntimeWarning, match="cannot be written") as caught:
        compile_functions([_probe("named_fallback_probe")], directory=blocked)
    fallback = codegen._fallback_cache
    assert fallback is not None and str(fallback) in str(caught[0].message)
    assert fallback.name.startswith("casadi_calib-cache-")


def test_an_export_makes_the_folders_it_is_given(tmp_path: Path) -> None:
    """``export`` into ``a/b/c`` that does not exist yet: made, with its four files (the
    compiler stood in: it writes the library it is asked for, a real one is test_codegen's)."""
    stand_in = tmp_path / "bin" / "stubcc"
    stand_in.parent.mkdir()
    stand_in.write_text('#!/bin/sh\nwhile [ "$1" != -o ]; do shift; done\necho lib > "$2"\n')
    stand_in.chmod(0o755)
    out = tmp_path / "a" / "b" / "c"
    written = codegen.export([_probe("nested_probe")], out, name="nested",
                             compiler=str(stand_in))
    assert sorted(p.name for p in out.iterdir()) == [
        "libnested.so", "nested.c", "nested.h", "nested.txt"]
    assert written["so"] == out / "libnested.so"

"""Suite-wide fixtures: compiled residuals go to a cache of this test run (shared by its xdist
workers), not the user's; the bundled problems solved once per run, by one worker, for every
test that only reads their outputs."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """This test run's temporary folder, one for all its xdist workers (each worker's own
    basetemp is ``<run>/popen-gwN``), so that they share what any of them builds."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextlib.contextmanager
def _run_lock(folder: Path, name: str) -> Iterator[None]:
    """An exclusive ``flock`` on ``folder/name.lock``: one worker at a time builds ``name``."""
    with open(folder / f"{name}.lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@pytest.fixture(autouse=True, scope="session")
def _session_compile_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Compiled residual libraries in this run's cache, shared by its workers (the cache's
    builds are safe in parallel: each library is renamed into place), not in the user's."""
    previous = os.environ.get("XDG_CACHE_HOME")
    cache = _run_folder(tmp_path_factory) / "xdg-cache"
    cache.mkdir(exist_ok=True)
    os.environ["XDG_CACHE_HOME"] = str(cache)
    yield
    if previous is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = previous


@pytest.fixture(scope="session")
def bundled_solved(
    tmp_path_factory: pytest.TempPathFactory, _session_compile_cache: None
) -> tuple[Path, dict[str, Any]]:
    """``casadi-calib solve problems/*.toml --out DIR --json`` as a user runs it, once per test
    run: the result folder and the printed JSON. Tests read it and never write into it."""
    run = _run_folder(tmp_path_factory)
    out, printed = run / "bundled-results", run / "bundled-results.json"
    with _run_lock(run, "bundled-results"):  # the first worker solves, the others read
        if not printed.is_file():
            proc = subprocess.run(
                [sys.executable, "-m", "casadi_calib.cli", "solve",
                 *map(str, sorted((ROOT / "problems").glob("*.toml"))), "--out", str(out),
                 "--json"],
                capture_output=True, text=True, timeout=300, check=False, cwd=ROOT,
                env={**os.environ, "PYTHONWARNINGS": "ignore"},
            )
            assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
            assert proc.returncode == 0, proc.stdout + proc.stderr
            printed.write_text(proc.stdout)
    return out, json.loads(printed.read_text())

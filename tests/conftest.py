"""Suite-wide fixtures: compiled residuals go to a cache of this test run (shared by its xdist
workers), not the user's; the bundled problems solved once per run, by one worker, for every
test that only reads their outputs."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests reading the bundled problems' results (:func:`bundled_solved`) run on one
    xdist worker (one ``xdist_group``): its first one solves them in a subprocess of one core
    while the other worker goes on with other tests, instead of waiting on the lock. The same
    for the simulated layouts (:func:`simulated_layouts`)."""
    for item in items:
        for fixture in ("bundled_solved", "simulated_layouts"):
            if fixture in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.xdist_group(GROUPS[fixture]))


GROUPS = {"bundled_solved": "bundled_solved", "simulated_layouts": "layouts"}
"""The ``xdist_group`` of the tests that use each run-wide fixture (tests/simulate/
test_layouts.py is in "layouts" as a whole: its module fixtures too run once)."""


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


@pytest.fixture(scope="session")
def simulated_layouts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every layout of ``simulate/layouts.py`` (``write_layout``: ``NAME.toml``, its bags and
    ``NAME.truth.json``) written once per test run, by one worker, into one folder. Tests read
    the files and may add their own beside them under names of their own.

    Each layout is the run's :func:`_layout_part` (what ``write_layout(NAME, empty_folder)``
    writes, also what :func:`copy_simulated_layout` copies), copied into the shared folder in
    the order of ``LAYOUTS``, as writing them there one after the other did (the files they
    share, such as ``panda.urdf``, are the same bytes: the writers are seeded and write no
    path)."""
    from casadi_calib.simulate.layouts import LAYOUTS

    run = _run_folder(tmp_path_factory)
    out = run / "layouts"
    with _run_lock(run, "layouts"):
        if not (out / "written").is_file():
            out.mkdir(exist_ok=True)
            for name in LAYOUTS:
                _copy_folder(_layout_part(run, name)[0], out)
            (out / "written").touch()
    return out


def _layout_part(run: Path, name: str) -> tuple[Path, str]:
    """``write_layout(name, run/layout-parts/name)``, once per test run (the first worker to
    ask writes it, under a lock of its own): the folder and the problem file's name."""
    from casadi_calib.simulate.layouts import write_layout

    folder, done = run / "layout-parts" / name, run / "layout-parts" / f"{name}.written"
    with _run_lock(run, f"layout-{name}"):
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)
            problem = write_layout(name, folder)
            done.write_text(problem.name)
    return folder, done.read_text()


def _copy_folder(src: Path, dst: Path) -> None:
    """Every file and folder in ``src`` into ``dst`` (a ROS 2 bag is a folder), replacing
    what is there of the same name."""
    for entry in sorted(src.iterdir()):
        if entry.is_dir():
            shutil.copytree(entry, dst / entry.name, dirs_exist_ok=True)
        else:
            shutil.copy2(entry, dst / entry.name)


@pytest.fixture(scope="session")
def copy_simulated_layout(tmp_path_factory: pytest.TempPathFactory
                          ) -> Callable[[str, Path], Path]:
    """``copy_simulated_layout(name, out)`` in place of ``write_layout(name, out)``: the same
    files (a copy of what the layout's writer wrote into an empty folder, once per run: the
    run's :func:`_layout_part`, shared with :func:`simulated_layouts`), into ``out``; the
    problem file, as ``write_layout`` returns it. Only the layout asked for is simulated."""
    run = _run_folder(tmp_path_factory)

    def copy(name: str, out: Path) -> Path:
        folder, problem = _layout_part(run, name)
        out.mkdir(parents=True, exist_ok=True)
        _copy_folder(folder, out)
        return out / problem

    return copy

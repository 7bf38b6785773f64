"""Suite-wide fixtures: compiled residuals go to a cache of this test session, not the user's;
the bundled problems solved once per run for every test that only reads their outputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True, scope="session")
def _session_compile_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    previous = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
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
    out = tmp_path_factory.mktemp("bundled-results")
    proc = subprocess.run(
        [sys.executable, "-m", "casadi_calib.cli", "solve",
         *map(str, sorted((ROOT / "problems").glob("*.toml"))), "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=300, check=False, cwd=ROOT,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, json.loads(proc.stdout)

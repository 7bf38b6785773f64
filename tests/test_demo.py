"""``casadi-calib demo`` as a user runs it."""

from __future__ import annotations

import subprocess
import sys


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "casadi_calib.cli", *args], capture_output=True,
                          text=True, timeout=120, check=False)


def test_demo_checks_the_bundled_robot_against_pinocchio() -> None:
    result = run_cli("demo", "--samples", "20", "--seed", "3")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 3
    assert "base joint 'planar'" in lines[0] and "base joint 'xy_yaw'" in lines[1]
    assert all("T_universe_tool built in" in line for line in lines[:2])
    assert lines[2].startswith("OK: max deviation")


def test_demo_rejects_zero_samples_in_one_line() -> None:
    result = run_cli("demo", "--samples", "0")
    assert result.returncode == 1
    assert result.stderr.strip() == "casadi-calib: error: --samples must be at least 1, got 0"

"""``casadi-calib demo`` as a user runs it."""

from __future__ import annotations

import re
import subprocess
import sys
from unittest import mock

import pytest

from casadi_calib import demo
from casadi_calib.errors import InputError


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


def test_the_demo_in_process_prints_both_bases_and_fails_past_its_tolerance(
        capsys: pytest.CaptureFixture[str]) -> None:
    """``run_demo``: each base joint's line (the model's 9 coordinates, the samples, the
    deviation from Pinocchio), the worst of both in the verdict, exit 0; a forward kinematics
    off by 2e-12 (mocked) fails with 1 and says by how much; fewer than 1 sample is refused."""
    assert demo.run_demo(4, 3) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(" (")[0] for line in lines[:2]] == [
        "mobile_ur10, base joint 'planar'", "mobile_ur10, base joint 'xy_yaw'"]
    errors = []
    for line in lines[:2]:
        found = re.search(r"\((\d+) coordinates\): T_universe_tool built in [\d.]+ ms; max "
                          r"\|T - T_pinocchio\| over 4 random configurations = (\S+)$", line)
        assert found, line
        assert found.group(1) == "9"
        errors.append(float(found.group(2)))
    assert max(errors) <= demo.TOLERANCE
    assert lines[2] == f"OK: max deviation {max(errors):.1e} <= tolerance 1e-12"
    exact = demo.evaluate_pose
    with mock.patch.object(demo, "evaluate_pose", lambda fk, Q: exact(fk, Q) + 2e-12):
        assert demo.run_demo(2, 3) == 1
    verdict = capsys.readouterr().out.splitlines()[-1]
    assert re.fullmatch(r"FAILED: max deviation 2\.0e-12 > tolerance 1e-12", verdict), verdict
    assert demo.run_demo(1, 3) == 0  # one configuration is enough
    with pytest.raises(InputError, match=r"^--samples must be at least 1, got 0$"):
        demo.run_demo(0, 3)

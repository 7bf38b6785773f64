"""The arm kind keeps its file's calibrator (``kinds/arm.py``'s ``kept_arm_calibrator``): a
solve of a file of equal content again in this process (a verify after another) reuses the one
built before, a solve while another holds it builds its own, and the solve holds it while it
runs and releases it after. Whether a kept calibrator gives the same numbers as a new one is
``tests/calibrations/test_arm_reuse.py``'s (``calibrate_arm`` twice)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from casadi_calib.calibrations import arm as calibrations_arm
from casadi_calib.kinds import arm
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


def test_a_file_solved_again_reuses_its_calibrator(monkeypatch: pytest.MonkeyPatch) -> None:
    kept = type(calibrations_arm._KEPT)()
    monkeypatch.setattr(calibrations_arm, "_KEPT", kept)
    spec: Any = load_problem(PROBLEMS / "arm.toml")
    held: list[tuple[Any, bool]] = []

    def solve_frames(self: Any, spec: Any, uses: Any, constraints: Any, validate: bool,
                     calibrator: Any, model: Any) -> Any:
        held.append((calibrator, next(iter(kept.values()))[1].locked()))
        return None

    monkeypatch.setattr(arm.ArmKind, "_solve_frames", solve_frames)
    arm.KIND.solve(spec, {}, ())
    with arm.kept_arm_calibrator(load_problem(PROBLEMS / "arm.toml")) as first:
        with arm.kept_arm_calibrator(spec) as busy:
            assert busy is not first  # held: one of its own, not kept
        arm.KIND.solve(spec, {}, ())
    arm.KIND.solve(spec, {}, ())
    assert len(kept) == 1 and not next(iter(kept.values()))[1].locked()
    assert held[0] == (first, True) and held[2] == (first, True)
    assert held[1][0] is not first and held[1][1]  # while the block held it

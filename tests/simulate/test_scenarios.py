"""simulate/scenarios.py's write_examples: per-procedure stops and motion (the others the
defaults), read back from the truth it writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from casadi_calib.simulate import MotionProfile
from casadi_calib.simulate.scenarios import MOTION, write_examples


def test_per_procedure_poses_and_motion_the_others_the_defaults(tmp_path: Path) -> None:
    """force with 2 hangs (2 K + 1 holds: before, each hang, each removal) and the default
    motion, as the mapping names only the arm's: each inner hold lasts MOTION's hold_s."""
    quick = MotionProfile(hold_s=2.0, move_s=0.5)
    written = write_examples(["force"], tmp_path, poses={"force": 2}, motion={"arm": quick})
    assert written == [tmp_path / "force.toml"]
    truth = json.loads((tmp_path / "recordings" / "force.truth.json").read_text())
    holds = truth["static_poses"]
    assert len(holds) == 2 * 2 + 1
    for hold in holds[1:-1]:
        assert (hold["stop_ns"] - hold["start_ns"]) / 1e9 == pytest.approx(MOTION.hold_s,
                                                                           abs=2e-9)

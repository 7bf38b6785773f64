"""``[options] compliance = "estimate"`` from a problem file: a simulated arm whose joints
deflect under the gravity torque of a 5 kg payload (the simulator's ``c J_p^T m g``), solved
as a user runs it; the problem file's mistakes are one line each."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from casadi_calib.errors import SpecError
from casadi_calib.pipeline import load_problem
from casadi_calib.simulate import RobotTruth, SimConfig, simulate
from casadi_calib.simulate.scenarios import MOTION, SMALL
from tests.kinds.arm_problem import write_arm_problem

C_TRUE = 2e-5  # rad/(N m): up to ~1.2 mrad at the shoulder with 5 kg at the flange

@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("compliance")
    config = SimConfig(seed=7, poses=24, motion=MOTION, sensors=SMALL,
                       truth=RobotTruth(compliance_rad_per_nm=C_TRUE, payload_kg=5.0))
    return simulate("arm", out / "recordings", config=config).bag


def _problem(tmp_path: Path, bag: Path, robot: str) -> Path:
    return write_arm_problem(tmp_path, bag, robot=robot, options='compliance = "estimate"')


@pytest.mark.slow  # a 24-posture recording solved end to end with its held-out folds: ~15 s
def test_the_compliance_from_a_problem_file(recording: Path, tmp_path: Path) -> None:
    from casadi_calib.batch import run_batch

    path = _problem(tmp_path, recording, "payload = { mass_kg = 5.0 }")
    outcomes = run_batch([path], tmp_path / "results")
    assert [o.status for o in outcomes] == ["ok"], [o.error for o in outcomes]
    doc = json.loads((tmp_path / "results" / "arm" / "result.json").read_text())
    c = doc["estimates"]["compliance"]
    held = [n for n in doc["estimates"]["reduction"]["held"] if n.startswith("c.")]
    # the base joint's axis is along gravity, the payload sits on wrist 3's axis: no torque
    assert held == ["c.shoulder_pan_joint", "c.wrist_3_joint"]
    values, sigmas = c["value"], c["std"]
    assert c["unit"] == "rad/(N m)"
    for name in ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint"):
        # each within 4 sigma of the truth (4 joints: a false failure below 3e-4)
        assert abs(values[name] - C_TRUE) < 4 * sigmas[name], (name, values[name], sigmas[name])
    assert sigmas["shoulder_lift_joint"] < 0.25 * C_TRUE  # determined, not a prior's
    assert values["shoulder_pan_joint"] == 0.0 and values["wrist_3_joint"] == 0.0
    v = doc["validation"]
    assert v["position_ratio"] < 2.0 and v["rotation_ratio"] < 2.0, v


@pytest.mark.parametrize(("robot", "key", "words"), [
    ("", "robot.payload", "compliance needs a gravity torque"),
    ("payload = { com_m = [0, 0, 0.1] }", "mass_kg", "missing"),
    ("payload = { mass_kg = -2 }", "mass_kg", "expected a positive number"),
    ("payload = { mass_kg = 2, com = [0, 0, 0] }", "com", "unknown key"),
])
def test_payload_mistakes_are_one_line(recording: Path, tmp_path: Path, robot: str, key: str,
                                       words: str) -> None:
    path = _problem(tmp_path, recording, robot)
    with pytest.raises(SpecError) as err:
        load_problem(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and key in message and words in message


def test_without_compliance_the_payload_changes_nothing(recording: Path, tmp_path: Path
                                                       ) -> None:
    path = _problem(tmp_path, recording, "payload = { mass_kg = 5.0 }")
    path.write_text(path.read_text().replace('compliance = "estimate"', ""))
    spec = load_problem(path)
    assert spec.options.compliance == "none"
    assert spec.robot.payload == (5.0, (0.0, 0.0, 0.0))
    assert np.isfinite(spec.robot.payload[0])

"""``[data] validation_bags`` of an arm problem: a second recording, read as the first (its own
clock offset from the forward kinematics' turning speed), predicted by the calibration of the
first. Both recordings are simulated from the same robot, so the separate recording's errors
must be those the noise model predicts (ratio well below the validation's warning at 2), and a
recording of another robot (the tool moved by 5 mm) must be flagged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from casadi_calib.batch import run_batch
from casadi_calib.simulate import RobotTruth, SimConfig, simulate
from casadi_calib.simulate.scenarios import MOTION, SMALL

PROBLEM = """kind = "arm"
[data]
bags = ["{bag}"]
validation_bags = ["{other}"]
joints_topic = "/joint_states"
tool_topic = "/vicon/tool/tool"
time_offset = "estimate"
[robot]
urdf = "bundled:mobile_ur10"
[outputs]
files = ["calibration.yaml"]
"""


def _recording(out: Path, seed: int, truth: RobotTruth) -> Path:
    """One session of the robot: seeds an hour apart (a recording overlapping another in time
    is the same session, which validation refuses)."""
    config = SimConfig(seed=seed, poses=10, motion=MOTION, sensors=SMALL, truth=truth,
                       start_stamp_ns=1_700_000_000_000_000_000 + seed * 3_600_000_000_000)
    return simulate("arm", out, config=config, name=f"arm{seed}").bag


@pytest.mark.parametrize("tool_shift, flagged", [(0.0, False), (0.005, True)])
def test_a_separate_recording_is_predicted(tmp_path: Path, tool_shift: float,
                                           flagged: bool) -> None:
    truth = RobotTruth()
    moved = RobotTruth(T_et_xi=(truth.T_et_xi[0] + tool_shift, *truth.T_et_xi[1:]))
    bag = _recording(tmp_path / "rec", 1, truth)
    other = _recording(tmp_path / "rec", 2, moved)
    path = tmp_path / "arm.toml"
    path.write_text(PROBLEM.format(bag=bag, other=other))
    outcomes = run_batch([path], tmp_path / "results")
    assert [o.status for o in outcomes] == ["ok"], [o.error for o in outcomes]
    doc = json.loads((tmp_path / "results" / "arm" / "result.json").read_text())
    separate = doc["validation"]["separate_recording"]
    assert separate["samples"] == 10
    if flagged:   # 5 mm against a predicted RMS well below 1 mm
        assert separate["position_ratio"] > 2.0 and separate["warnings"], separate
    else:
        assert separate["position_ratio"] < 2.0 and not separate["warnings"], separate


@pytest.fixture(scope="module")
def training_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _recording(tmp_path_factory.mktemp("rec"), 1, RobotTruth())


def _replayed(bag: Path, out: Path) -> Path:
    """``bag`` played back and recorded again an hour later: new receive times, the messages
    (their header stamps) as they were."""
    from rosbags.rosbag1 import Reader, Writer

    out.parent.mkdir(parents=True, exist_ok=True)
    with Reader(bag) as reader, Writer(out) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                             md5sum=c.digest) for c in reader.connections}
        for c, t_ns, raw in reader.messages():
            writer.write(conns[c.id], t_ns + 3_600_000_000_000, raw)
    return out


# replayed: both recordings read to compare their header stamps, ~8 s on a loaded machine
@pytest.mark.parametrize("copy", ["same", "copy", pytest.param("replayed", marks=pytest.mark.slow)])
def test_the_training_recording_is_refused_as_validation(tmp_path: Path, copy: str,
                                                         training_bag: Path) -> None:
    """Issue 27: the training bag given as validation_bags was reported as a separate
    recording (held-out/predicted 0.21 and 0.08), without a warning. The same file, a copy of
    it (the same receive times), or it played back and recorded again (later receive times,
    the same header stamps) is refused by check and by solve, before the solve."""
    import re
    import shutil

    from casadi_calib.check import check_data
    from casadi_calib.errors import DataError
    from casadi_calib.pipeline import load_problem

    bag = training_bag
    other = bag
    if copy == "copy":
        other = tmp_path / "copy" / bag.name
        other.parent.mkdir()
        shutil.copy(bag, other)
    if copy == "replayed":
        other = _replayed(bag, tmp_path / "replayed" / bag.name)
    path = tmp_path / "arm.toml"
    path.write_text(PROBLEM.format(bag=bag, other=other))
    expected = {
        "same": r"data.validation_bags: .*also in data.bags: a recording cannot validate its "
                r"own calibration",
        "copy": r"data.validation_bags: recorded [\d.]+-[\d.]+ s, overlapping data.bags' "
                r"[\d.]+-[\d.]+ s \(receive times\): the same recording or session",
        "replayed": r"data.validation_bags: its samples span [\d.]+-[\d.]+ s, overlapping the "
                    r"training samples' [\d.]+-[\d.]+ s \(stamps\): the same recording",
    }[copy]
    with pytest.raises(DataError, match=expected):
        check_data(load_problem(path))
    outcomes = run_batch([path], tmp_path / "results")
    assert [o.status for o in outcomes] == ["failed"]
    assert re.search(expected, outcomes[0].error), outcomes[0].error

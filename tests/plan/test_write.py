"""plan/write.py on a hand-made plan (no design): poses.yaml read back with PyYAML (sigmas in
mm and deg by hand), poses.csv, both bags read back with rosbags, the folder written all or
nothing and its refusals."""

from __future__ import annotations

import math
import os
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from casadi_calib.errors import InputError
from casadi_calib.plan import write
from casadi_calib.plan.arm import Plan
from casadi_calib.plan.write import FILES, plan_csv, plan_yaml, write_plan

PLAN = Plan(joints=("j1", "j2"), home=np.array([0.0, -1.5]),
            q=np.array([[0.1, -1.4], [0.25, -1.2], [-0.3, 0.7]]),
            labels=("T_ba.x", "T_ba.rz", "T_et.y", "dq.j1"), units=("m", "rad", "m", "rad"),
            std=np.array([1e-4, 2e-3, 3e-4, 1e-3]),
            curve={1: np.array([1e-3, 1e-2, 3e-3, 4e-3]), 3: np.array([1e-4, 2e-3, 3e-4, 1e-3])},
            criterion="A", candidates=200, path_length=1.9, time_s=12.0)


def test_poses_yaml_holds_the_plan_in_mm_and_deg() -> None:
    text = plan_yaml(PLAN, "arm.toml")
    assert text.startswith(
        "# casadi-calib plan of arm.toml\n"
        "# path_length: rad (m), the largest joint move, summed; home and poses: rad (m),\n"
        "# the poses in the order to visit them; predicted_std: 1-sigma after the poses,\n"
        "# mm (positions), deg (angles); predicted_std_vs_poses: the best set of each\n"
        "# size (larger: plan + more)\n")
    doc = yaml.safe_load(text)
    assert doc["criterion"] == "A" and doc["candidates"] == 200 and doc["path_length"] == 1.9
    assert doc["joints"] == ["j1", "j2"] and doc["home"] == [0.0, -1.5]
    assert doc["poses"] == [[0.1, -1.4], [0.25, -1.2], [-0.3, 0.7]]
    deg = math.degrees(1.0)
    assert doc["predicted_std"] == {
        "T_ba.x": {"value": pytest.approx(0.1), "unit": "mm"},
        "T_ba.rz": {"value": pytest.approx(2e-3 * deg), "unit": "deg"},
        "T_et.y": {"value": pytest.approx(0.3), "unit": "mm"},
        "dq.j1": {"value": pytest.approx(1e-3 * deg), "unit": "deg"}}
    first, last = doc["predicted_std_vs_poses"]
    assert first == {"poses": 1, "T_ba xyz": pytest.approx(1.0),
                     "T_ba rot": pytest.approx(1e-2 * deg), "T_et xyz": pytest.approx(3.0),
                     "dq dq": pytest.approx(4e-3 * deg)}
    assert last["poses"] == 3


def test_poses_csv_one_row_a_pose() -> None:
    assert plan_csv(PLAN) == "pose,j1,j2\n1,0.1,-1.4\n2,0.25,-1.2\n3,-0.3,0.7\n"


def _messages(path: Path) -> list[tuple[str, int, list[str], list[float], int | None]]:
    with AnyReader([path]) as reader:
        out = []
        for connection, t, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert stamp == t
            # no frame, no velocities or efforts: a JointState of positions alone
            assert (msg.header.frame_id, msg.velocity.size, msg.effort.size) == ("", 0, 0)
            out.append((connection.topic, t, list(msg.name), msg.position.tolist(),
                        getattr(msg.header, "seq", None)))
    return out


def test_the_plan_s_files_written_all_or_none(tmp_path: Path) -> None:
    """A new folder: every file, with the umask's mode; the bags one JointState a pose at
    1, 2, 3 s (ROS1 with seq 0, 1, 2); a second plan replaces the files; a failure leaves
    the old plan and no temporary folder."""
    out = tmp_path / "plan"
    with mock.patch.object(write, "process_umask", return_value=0o022):
        paths = write_plan(out, PLAN, "arm.toml", "/arm/joint_states")
    assert paths == [out / f for f in FILES] and all(p.exists() for p in paths)
    assert os.stat(out).st_mode & 0o777 == 0o755
    want = [("/arm/joint_states", (k + 1) * 10**9, ["j1", "j2"], PLAN.q[k].tolist())
            for k in range(3)]
    ros1 = _messages(out / "poses.bag")
    assert [m[:4] for m in ros1] == want and [m[4] for m in ros1] == [0, 1, 2]
    assert [m[:4] for m in _messages(out / "poses_ros2")] == want
    assert (out / "poses.csv").read_text(encoding="utf-8") == plan_csv(PLAN)
    assert (out / "poses.yaml").read_text(encoding="utf-8") == plan_yaml(PLAN, "arm.toml")
    shorter = Plan(**{**PLAN.__dict__, "q": PLAN.q[:1], "criterion": "D"})
    write_plan(out, shorter, "arm.toml", "/joint_states")
    assert (out / "poses.csv").read_text() == "pose,j1,j2\n1,0.1,-1.4\n"
    assert [m[:2] for m in _messages(out / "poses_ros2")] == [("/joint_states", 10**9)]
    assert yaml.safe_load((out / "poses.yaml").read_text())["criterion"] == "D"
    with mock.patch.object(write, "write_joint_bags", side_effect=OSError("disk full")), \
            pytest.raises(OSError, match="disk full"):
        write_plan(out, PLAN, "arm.toml", "/joint_states")
    assert (out / "poses.csv").read_text() == "pose,j1,j2\n1,0.1,-1.4\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan"]


def test_a_plan_is_not_written_over_a_file_or_into_nowhere(tmp_path: Path) -> None:
    file = tmp_path / "plan"
    file.write_text("x")
    with pytest.raises(InputError) as err:
        write_plan(file, PLAN, "arm.toml", "/joint_states")
    assert str(err.value) == f"cannot write into {file}: it is a file"
    under_file = file / "plan"
    with pytest.raises(InputError) as err:
        write_plan(under_file, PLAN, "arm.toml", "/joint_states")
    assert str(err.value).startswith(f"cannot write {under_file}: cannot create the folder "
                                     f"{file}: ")


def test_a_plan_into_a_folder_not_made_yet_makes_it(tmp_path: Path) -> None:
    """``--out a/b/plan`` with neither ``a`` nor ``b`` there: both made, as ``solve``,
    ``simulate`` and ``export`` make theirs, and the plan's files written into it."""
    out = tmp_path / "a" / "b" / "plan"
    written = write_plan(out, PLAN, "arm.toml", "/joint_states")
    assert sorted(p.name for p in written) == ["poses.bag", "poses.csv", "poses.yaml", "poses_ros2"]
    assert all(p.exists() for p in written)
    rows = (out / "poses.csv").read_text().splitlines()
    assert rows[0] == "pose,j1,j2" and len(rows) == 1 + len(PLAN.q)

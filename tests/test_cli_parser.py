"""``casadi-calib``'s own work, in process and in milliseconds: what ``--help`` tells a user,
the usage errors (exit 2, their whole message), and what ``simulate``, ``plan`` and ``verify``
hand to the library and make of its answer (argument passing, printed lines, exit codes 0, 1,
3, 4), with the library's slow calls (a plan's search, a verify's solve, a simulation) replaced
by stand-ins that record their arguments and return small hand-built records.

Expected texts are written out here from what README.md and docs/problem-files.md say each
command and option does (help text is text: compared as text, whitespace collapsed, since
argparse wraps to the terminal). Expected numbers come from the hand derivations in each test;
none is the code under test's output pasted in.
"""

from __future__ import annotations

import json
import math
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import cli
from casadi_calib.batch import RESULT_FORMAT
from casadi_calib.plan.arm import Plan

PLAN_FILE = """kind = "arm"
[robot]
urdf = "bundled:mobile_ur10"
[noise]
sigma_position = 0.0005
sigma_rotation = 0.001
[plan]
poses = 2
home = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
span = 0.5
candidates = 50
"""
"""A plan problem file of K = 2 poses ([verify] tolerance left at its documented default of
0.5 mm and 0.1 deg)."""

LABELS = ("T_ba.x", "T_ba.rz", "T_et.x", "T_et.rz")
UNITS = ("m", "rad", "m", "rad")


def help_lines(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
               *args: str) -> list[str]:
    """``casadi-calib ARGS --help`` as a user reads it: exit 0, each line with its runs of
    whitespace collapsed (a 1000-column terminal, so that argparse wraps no line)."""
    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit) as exit_:
        cli.main([*args, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    return [" ".join(line.split()) for line in out.splitlines() if line.strip()]


def usage_error(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    """``casadi-calib ARGS`` refused as a usage error: exit code 2; its last stderr line."""
    with pytest.raises(SystemExit) as exit_:
        cli.main(list(args))
    assert exit_.value.code == 2
    return capsys.readouterr().err.splitlines()[-1]


def assert_has_lines(lines: list[str], expected: list[str]) -> None:
    missing = [line for line in expected if line not in lines]
    assert not missing, "\n".join(["missing:", *missing, "help was:", *lines])


def test_the_command_s_help_names_every_command(capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """``casadi-calib --help``: the commands README.md lists, each with what it does."""
    assert_has_lines(help_lines(capsys, monkeypatch), [
        "usage: casadi-calib [-h] [--version] COMMAND ...",
        "Calibrate a mobile manipulator tracked by motion capture.",
        "solve solve problem files (dependencies first); one result folder per problem",
        "check validate problem files and open their recordings, without solving",
        "simulate simulate a recording and write the problem file that solves it, with its "
        "truth",
        "export write the C code, header, library and description of a problem's residuals",
        "plan choose the configurations to record for a problem file's [plan]",
        "verify check an earlier calibration against a new recording",
        "demo build forward kinematics of the bundled robot and check it against Pinocchio",
    ])


def test_solve_and_check_help(capsys: pytest.CaptureFixture[str],
                              monkeypatch: pytest.MonkeyPatch) -> None:
    """``solve --help`` and ``check --help``: README's synopsis (FILE..., --out DIR, --jobs N,
    --json, --no-report, --verbose), the exit codes the module doc and README give, and what
    each option does."""
    assert_has_lines(help_lines(capsys, monkeypatch, "solve"), [
        "usage: casadi-calib solve [-h] [--out DIR] [--jobs N] [--no-report] [--verbose] "
        "[--json] FILE [FILE ...]",
        "Solve problem files. Writes DIR/<name>/ per problem: its output files and "
        "result.json. Exit code 0 when every problem solved and passed its fit-quality gate, 1 "
        "when one failed, 5 when all solved but an output file of one could not be written, 3 "
        "when all solved but one is suspect.",
        "FILE problem files (.toml)",
        "--out DIR where the result folders go (default: ./results)",
        "--jobs N problems solved in parallel (default 1)",
        "--no-report skip report.html per problem and the batch's index.html",
        "--verbose also print each result's summary",
        "--json print the outcome of every problem as JSON instead of a table",
    ])
    assert_has_lines(help_lines(capsys, monkeypatch, "check"), [
        "usage: casadi-calib check [-h] FILE [FILE ...]",
        "Validate problem files, open and cut their recordings as solve does, and warn of "
        "output files solve would not be able to write. Exit code 0 when all is well, 1 when a "
        "file or its data are bad, 5 when an output file would not be written.",
        "FILE problem files (.toml)",
    ])


def test_simulate_help(capsys: pytest.CaptureFixture[str],
                       monkeypatch: pytest.MonkeyPatch) -> None:
    """``simulate --help``: the kinds whose example records (zero_pose reads none), the
    layouts of docs/problem-files.md ("From your lab's recording") with what each records, the
    faults of its verify section with their documented defaults (1 mm; vicon_model_recreated
    2 mm; base_yaw_changed 0.2 deg)."""
    assert_has_lines(help_lines(capsys, monkeypatch, "simulate"), [
        "usage: casadi-calib simulate [-h] [--layout NAME] --out DIR [--seed SEED] "
        "[--joint-errors] [--fault NAME] [--fault-mm MM] [--fault-deg DEG] "
        "[--format {ros1,sqlite3,mcap}] [KIND]",
        "KIND base_yaw, base_centre, base, arm, force, whole_robot",
        "--layout NAME instead of a KIND's example: a recording laid out as labs record them "
        "(tf: poses only on /tf and /tf_static; vicon: a continuously moving arm seen by Vicon; "
        "snapshot: one JointState per pose; repair: out-of-order stamps; markers: one "
        "unlabelled Vicon marker; marker_cluster: four labelled markers on the tool; table: "
        "one logged pose replayed per stop; wrist_camera: a camera on the wrist seeing a fixed "
        "target; clock_jump: Vicon stamps 0.3 s later from 18 s on; flange: the controller's "
        "flange poses and Vicon, no joints or URDF), with its problem file",
        "--seed SEED random seed (default 0)",
        "--joint-errors the true arm's joint origins and encoder offsets differ from the URDF "
        "by a few tenths of a mm and mrad (drawn from the seed, written into the truth files; "
        "the problem file written does not estimate them)",
        "--fault NAME the robot after a fault verify is for: tool_remounted, mount_shifted, "
        "vicon_model_recreated, base_yaw_changed (its size --fault-mm / --fault-deg, its "
        "direction drawn from --seed; in the truth files)",
        "--fault-mm MM the fault's translation (mm; default 1, vicon_model_recreated 2)",
        "--fault-deg DEG the fault's rotation (deg; default 0, base_yaw_changed 0.2)",
        "--format {ros1,sqlite3,mcap}",
        "bag format (default ros1)",
    ])


def test_plan_and_verify_help(capsys: pytest.CaptureFixture[str],
                              monkeypatch: pytest.MonkeyPatch) -> None:
    """``plan --help`` and ``verify --help``: the synopses of docs/problem-files.md
    (``plan FILE --out DIR [--verify [--against DIR]]``, ``verify FILE --against DIR``), the
    files each writes and verify's exit codes (0 holds, 4 drifted, 3 suspect, 1 an error)."""
    assert_has_lines(help_lines(capsys, monkeypatch, "plan"), [
        "usage: casadi-calib plan [-h] --out DIR [--verify] [--against DIR] FILE",
        "Choose the poses to record (the file's [plan]; its [data] may be absent) that "
        "determine the file's parameters best, and write DIR/poses.yaml (joints, poses, "
        "predicted 1-sigma, and against the number of poses), poses.csv, and the poses as "
        "sensor_msgs/JointState messages in poses.bag (ROS1) and poses_ros2/ (ROS2).",
        "FILE problem file (.toml) with a [plan] table",
        "--verify plan a verification recording: the fewest poses (up to twice [plan] poses) "
        "whose re-estimate detects the file's [verify] tolerance on T_ba and T_et at 3 "
        "combined sigma",
        "--against DIR with --verify: the old result folder, whose 1-sigma count in the "
        "combined sigma (default: taken equal to the new one's)",
    ])
    assert_has_lines(help_lines(capsys, monkeypatch, "verify"), [
        "usage: casadi-calib verify [-h] --against DIR [--out DIR] [--json] FILE",
        "Solve FILE (a problem file of a new recording), evaluate its recording under the "
        "result in DIR (what casadi-calib solve wrote for the same problem) and compare every "
        "component; writes verify.json and verify.html (into DIR unless --out). Exit code 0 "
        "the old calibration holds, 4 a component drifted (named, with the files to replace), "
        "3 the new recording's own fit is suspect, 1 an error.",
        "FILE problem file (.toml) of the new recording",
        "--against DIR the old result folder (holding its result.json)",
        "--out DIR where verify.json and verify.html go (default: the --against folder, beside "
        "its report; made if missing)",
        "--json print verify.json instead of the table",
    ])


def test_demo_help_and_its_defaults(capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """``demo --help`` states its defaults (100 configurations, seed 0), and ``demo`` alone
    checks that many with that seed (the check itself, a stand-in here, is
    tests/test_demo.py's)."""
    assert_has_lines(help_lines(capsys, monkeypatch, "demo"), [
        "usage: casadi-calib demo [-h] [--samples SAMPLES] [--seed SEED]",
        "--samples SAMPLES random configurations to check (default 100)",
        "--seed SEED random seed (default 0)",
    ])
    calls: list[tuple[int, int]] = []

    def run_demo(samples: int, seed: int) -> int:
        calls.append((samples, seed))
        return 0

    monkeypatch.setattr("casadi_calib.demo.run_demo", run_demo)
    assert cli.main(["demo"]) == 0
    assert cli.main(["demo", "--samples", "7", "--seed", "2"]) == 0
    assert calls == [(100, 0), (7, 2)]


@pytest.mark.parametrize(("args", "message"), [
    (("simulate", "--out", "x"), "simulate: give a KIND or --layout NAME, one of them"),
    (("simulate", "arm", "--layout", "tf", "--out", "x"),
     "simulate: give a KIND or --layout NAME, one of them"),
    (("simulate", "arm", "--out", "x", "--fault-mm", "1"),
     "simulate: --fault-mm / --fault-deg need --fault NAME"),
    (("simulate", "arm", "--out", "x", "--fault-deg", "1"),
     "simulate: --fault-mm / --fault-deg need --fault NAME"),
    (("simulate", "--layout", "tf", "--out", "x", "--fault", "tool_remounted"),
     "simulate: --fault applies to a KIND's example, not to --layout"),
    (("simulate", "--layout", "tf", "--out", "x", "--joint-errors"),
     "simulate: --joint-errors applies to a KIND's example, not to --layout"),
])
def test_simulate_usage_errors_say_what_to_give(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], message: str
) -> None:
    """The combinations of simulate's options that README's two synopses (KIND, or
    ``--layout NAME``) do not allow: exit 2, the command's name and the rule, whole."""
    assert usage_error(capsys, *args) == f"casadi-calib: error: {message}"


def test_plan_and_verify_need_their_folders(capsys: pytest.CaptureFixture[str]) -> None:
    """``plan FILE`` without ``--out DIR`` and ``verify FILE`` without ``--against DIR``
    (both required by the documented synopses): exit 2, argparse's message naming it."""
    assert usage_error(capsys, "plan", "x.toml") == (
        "casadi-calib plan: error: the following arguments are required: --out")
    assert usage_error(capsys, "verify", "x.toml") == (
        "casadi-calib verify: error: the following arguments are required: --against")


def test_simulate_hands_the_fault_seed_and_format_to_the_simulator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``simulate arm --fault tool_remounted --fault-mm 2.5 --fault-deg 0.25 --seed 3 --format
    mcap --joint-errors``: the simulator (a stand-in) gets the kind, the folder, seed 3 (a
    number), the format, the joint errors and the fault in SI units (2.5 mm = 2.5e-3 m,
    0.25 deg = 0.25 pi / 180 rad: straight arithmetic, relative 1e-12) with the same seed; the
    command prints each file written and the solve line for the last (README: "a simulated
    recording + problem")."""
    calls: list[dict[str, Any]] = []

    def write_examples(kinds: list[str], out: Path, **kwargs: Any) -> list[Path]:
        calls.append({"kinds": kinds, "out": out, **kwargs})
        return [out / "base.toml", out / "arm.toml"]

    monkeypatch.setattr("casadi_calib.simulate.scenarios.write_examples", write_examples)
    out = tmp_path / "sim"
    assert cli.main(["simulate", "arm", "--out", str(out), "--fault", "tool_remounted",
                     "--fault-mm", "2.5", "--fault-deg", "0.25", "--seed", "3", "--format",
                     "mcap", "--joint-errors"]) == 0
    (call,) = calls
    fault = call.pop("fault")
    assert call == {"kinds": ["arm"], "out": out, "seed": 3, "fmt": "mcap",
                    "joint_errors": True}
    assert fault.name == "tool_remounted" and fault.seed == 3
    assert fault.position_m == pytest.approx(2.5e-3, rel=1e-12)
    assert fault.rotation_rad == pytest.approx(0.25 * math.pi / 180.0, rel=1e-12)
    assert capsys.readouterr().out.splitlines() == [
        str(out / "base.toml"), str(out / "arm.toml"),
        f"solve with: casadi-calib solve {out / 'arm.toml'}"]


def _std(k: int) -> np.ndarray:
    """The stand-in planner's predicted 1-sigma of ``LABELS`` for k poses: 0.3 mm / k for
    the translations, 0.1 mrad for the rotations."""
    return np.array([3e-4 / k, 1e-4, 3e-4 / k, 1e-4])


def _plan_stand_in(monkeypatch: pytest.MonkeyPatch) -> tuple[list[int], list[tuple[Any, ...]]]:
    """``plan_arm`` and ``write_plan`` replaced: the planner returns K zero poses, the curve
    ``_std(k)`` for k = 1 .. 2K; the writer records its arguments. Returns the K of each
    planner call and the writer's calls."""
    planned: list[int] = []
    writes: list[tuple[Any, ...]] = []

    def plan_arm(spec: Any) -> Plan:
        k = int(spec.plan.poses)
        planned.append(k)
        curve = {n: _std(n) for n in range(1, 2 * k + 1)}
        return Plan(joints=tuple(f"j{i}" for i in range(6)), home=np.zeros(6),
                    q=np.zeros((k, 6)), labels=LABELS, units=UNITS, std=_std(k), curve=curve,
                    criterion="A", candidates=50, path_length=0.0, time_s=0.25)

    def write_plan(out: Path, plan: Plan, source: str, topic: str) -> list[Path]:
        writes.append((out, plan, source, topic))
        return [out / "poses.yaml", out / "poses.csv"]

    monkeypatch.setattr("casadi_calib.plan.arm.plan_arm", plan_arm)
    monkeypatch.setattr("casadi_calib.plan.write.write_plan", write_plan)
    return planned, writes


def _numbers(line: str) -> list[float]:
    return [float(t) for t in line.replace("<-", " ").split() if t[0].isdigit()]


def test_plan_prints_the_planned_poses_and_writes_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``plan FILE --out DIR`` (no --verify): the file's K = 2 planned once and written to DIR
    (the file's name as the source, the documented default topic /joint_states); printed: the
    count line, the predicted sigma per block against the number of poses (RMS per block of a
    single component is that component: 0.3 mm / k and 0.1 mrad = 0.1 * 180 / pi mdeg, to the
    4 digits shown), the row of K marked, and the files. Exit 0."""
    planned, writes = _plan_stand_in(monkeypatch)
    problem = tmp_path / "plan.toml"
    problem.write_text(PLAN_FILE)
    out = tmp_path / "out"
    assert cli.main(["plan", str(problem), "--out", str(out)]) == 0
    assert planned == [2]
    ((where, plan, source, topic),) = writes
    assert (where, len(plan.q), source, topic) == (out, 2, "plan.toml", "/joint_states")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"{problem}: 2 poses from 50 candidates (A-optimal, 0.25 s); predicted "
                        "1-sigma (RMS per block):")
    assert lines[1].split() == ["poses", "T_ba", "xyz", "mm", "T_ba", "rot", "deg", "T_et",
                                "xyz", "mm", "T_et", "rot", "deg"]
    deg = 1e-4 * 180.0 / math.pi
    for k, line in zip(range(1, 5), lines[2:6], strict=True):
        # 4 significant digits printed: relative 5e-4
        assert _numbers(line) == pytest.approx([k, 0.3 / k, deg, 0.3 / k, deg], rel=5e-4)
        assert line.endswith(" <- planned") == (k == 2), line
    assert lines[6:] == [str(out / "poses.yaml"), str(out / "poses.csv")]


def test_plan_verify_replans_for_the_fewest_poses(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``plan FILE --out DIR --verify``, no old result: the old sigma is taken equal to the
    new, so k poses detect a change of 3 sqrt(2) s(k). With the default tolerance 0.5 mm:
    k = 1 (1.27 mm) and k = 2 (0.64 mm) do not, k = 3 (0.42 mm) does (the rotations, 3 sqrt(2)
    0.1 mrad = 0.024 deg, always within 0.1 deg). So the file is planned for K = 2, then again
    for 3 poses, and the 3-pose plan is written; the detectable changes are printed per k,
    with k = 3 marked."""
    planned, writes = _plan_stand_in(monkeypatch)
    problem = tmp_path / "plan.toml"
    problem.write_text(PLAN_FILE)
    assert cli.main(["plan", str(problem), "--out", str(tmp_path / "out"), "--verify"]) == 0
    assert planned == [2, 3]
    ((_, plan, _, _),) = writes
    assert len(plan.q) == 3
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ("poses  3-sigma detectable: translation (mm)  rotation (deg)  limiting "
                        "(tolerance 0.5 mm, 0.1 deg)")
    rot = 3 * math.sqrt(2) * math.degrees(1e-4)
    for k, line in zip(range(1, 5), lines[1:5], strict=True):
        assert _numbers(line) == pytest.approx([k, 3 * math.sqrt(2) * 0.3 / k, rot], rel=5e-4)
        assert line.endswith(" <- fewest that detect the tolerance") == (k == 3), line
    assert lines[5] == (f"{problem}: 3 poses from 50 candidates (A-optimal, 0.25 s); predicted "
                        "1-sigma (RMS per block):")


def _old_result(folder: Path, std_position: float, std_rotation: float) -> Path:
    """An old result folder: a result.json of the arm kind whose T_ba and T_et have the given
    1-sigma per component (m, rad), as docs/problem-files.md describes it."""
    folder.mkdir()
    std = {"x": std_position, "y": std_position, "z": std_position,
           "rx": std_rotation, "ry": std_rotation, "rz": std_rotation}
    (folder / "result.json").write_text(json.dumps({
        "format": RESULT_FORMAT, "kind": "arm",
        "estimates": {"T_ba": {"std": std}, "T_et": {"std": std}}}))
    return folder


def test_plan_verify_against_an_old_result_uses_its_sigmas(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--against DIR`` whose result has 0.05 mm and 0.1 mrad: k poses detect
    3 hypot(0.05 mm, 0.3 mm / k); k = 1: 0.91 mm, over 0.5 mm; k = 2: 0.47 mm, within. So the
    K = 2 plan already detects the tolerance: planned once, 2 poses written, k = 2 marked.
    ``--against`` without ``--verify`` is one line, exit 1 (docs: ``[--verify [--against
    DIR]]``), and nothing planned."""
    planned, writes = _plan_stand_in(monkeypatch)
    problem = tmp_path / "plan.toml"
    problem.write_text(PLAN_FILE)
    old = _old_result(tmp_path / "old", 5e-5, 1e-4)
    assert cli.main(["plan", str(problem), "--out", str(tmp_path / "out"), "--verify",
                     "--against", str(old)]) == 0
    assert planned == [2]
    ((_, plan, _, _),) = writes
    assert len(plan.q) == 2
    lines = capsys.readouterr().out.splitlines()
    rot = 3 * math.hypot(1e-4, 1e-4) * 180.0 / math.pi
    for k, line in zip(range(1, 5), lines[1:5], strict=True):
        assert _numbers(line) == pytest.approx([k, 3 * math.hypot(0.05, 0.3 / k), rot],
                                               rel=5e-4)
        assert line.endswith(" <- fewest that detect the tolerance") == (k == 2), line

    assert cli.main(["plan", str(problem), "--out", str(tmp_path / "out"), "--against",
                     str(old)]) == 1
    assert capsys.readouterr().err == (
        f"casadi-calib: error: {problem}: plan: --against needs --verify\n")
    assert planned == [2]


def _verify_stand_in(monkeypatch: pytest.MonkeyPatch, exit_code: int,
                     fail: Exception | None = None) -> list[tuple[str, Any]]:
    """``verify_problem``, ``write``, ``table`` and ``document`` replaced: the verification
    is a record with ``exit_code``; the writer records its folder (or raises ``fail``); each
    takes a folder as the real ones do (``Path(folder)``: a str and a Path are alike to a
    user). Returns the calls."""
    calls: list[tuple[str, Any]] = []
    v = types.SimpleNamespace(exit_code=exit_code)

    def verify_problem(spec: Any, against: Path) -> Any:
        calls.append(("verify", (spec.path, Path(against))))  # as load_old reads it
        return v

    def write(verification: Any, out: Path) -> list[Path]:
        assert verification is v
        out = Path(out)  # as verify.write reads its folder
        calls.append(("write", out))
        if fail is not None:
            raise fail
        return [out / "verify.json", out / "verify.html"]

    monkeypatch.setattr(cli, "verify_problem", verify_problem)
    monkeypatch.setattr(cli, "write", write)
    monkeypatch.setattr(cli, "table", lambda verification: "the components' table")
    monkeypatch.setattr(cli, "document",
                        lambda verification: {"status": "drifted", "exit_code": exit_code})
    return calls


def test_verify_writes_where_asked_and_exits_with_the_decision(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``verify FILE --against OLD --out NEW``: the verification of FILE against OLD written
    into NEW, the table and the files printed, the decision's exit code (4, drifted); without
    ``--out`` into OLD (its documented default); ``--json`` prints verify.json's document
    instead of the table (3, suspect)."""
    problem = tmp_path / "plan.toml"
    problem.write_text(PLAN_FILE)
    old, new = tmp_path / "old", tmp_path / "new"
    calls = _verify_stand_in(monkeypatch, 4)
    assert cli.main(["verify", str(problem), "--against", str(old), "--out", str(new)]) == 4
    assert calls == [("verify", (problem, old)), ("write", new)]
    assert capsys.readouterr().out.splitlines() == [
        "the components' table", str(new / "verify.json"), str(new / "verify.html")]

    calls = _verify_stand_in(monkeypatch, 0)
    assert cli.main(["verify", str(problem), "--against", str(old)]) == 0
    assert calls == [("verify", (problem, old)), ("write", old)]
    assert capsys.readouterr().out.splitlines()[1:] == [str(old / "verify.json"),
                                                        str(old / "verify.html")]

    _verify_stand_in(monkeypatch, 3)
    assert cli.main(["verify", str(problem), "--against", str(old), "--json"]) == 3
    assert json.loads(capsys.readouterr().out) == {"status": "drifted", "exit_code": 3}


def test_verify_that_cannot_write_is_one_line_and_exit_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """verify.json and verify.html refused by the disk: the table still printed, one line
    naming the folder and the reason (whitespace collapsed), exit 1 (an error) whatever the
    decision."""
    problem = tmp_path / "plan.toml"
    problem.write_text(PLAN_FILE)
    new = tmp_path / "new"
    _verify_stand_in(monkeypatch, 0, OSError("disk\n  full"))
    assert cli.main(["verify", str(problem), "--against", str(tmp_path / "old"), "--out",
                     str(new)]) == 1
    captured = capsys.readouterr()
    assert captured.out == "the components' table\n"
    assert captured.err == (f"casadi-calib: error: verify.json and verify.html not written to "
                            f"{new}: disk full\n")


def test_the_verify_command_imports_no_other_command_s_modules() -> None:
    """A new process importing the command line, as ``casadi-calib verify`` does before it
    runs: none of the other commands' modules (simulate, plan, check, demo, verify.plan) is
    imported (cli.py's note: about 25 ms of every verify)."""
    import subprocess
    import sys

    others = ("casadi_calib.simulate", "casadi_calib.plan", "casadi_calib.check",
              "casadi_calib.demo", "casadi_calib.verify.plan")
    code = ("import sys, casadi_calib.cli\n"
            f"print(sorted(m for m in sys.modules if m.startswith({others!r})))\n"
            "print('casadi_calib.verify.run' in sys.modules)")
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60, cwd=root)
    assert run.stdout.split("\n")[:2] == ["[]", "True"]

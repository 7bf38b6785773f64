"""docs/problem-files.md's examples, read from the markdown and run as written: the full
example is problems/arm.toml (with the kinematics fragment it still validates), the Panda/TF,
marker and flange examples solve the simulated layouts they describe, the snapshot fragment
completes the snapshot layout's file, the plan example plans, the Python block runs, the xacro
block places the calibrated joints, and the `--json` field list is what `--json` prints; no
toml block is left without a test."""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml

from casadi_calib.cli import main
from casadi_calib.errors import collecting
from casadi_calib.kinds import kind_named
from casadi_calib.outputs.calibration_files import write_calibration_yaml
from casadi_calib.pipeline import load_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # the package's own dependency there
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "problem-files.md"


def toml_block(after: str) -> str:
    """The first ```toml block of the doc after the text ``after``, as written."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index(after)
    match = re.compile(r"```toml\n(.*?)```", re.S).search(text, start)
    assert match is not None, after
    return match.group(1)


def solve_as_written(block: str, folder: Path, capsys: pytest.CaptureFixture[str],
                     status: str = "ok") -> dict[str, Any]:
    """``block`` written beside the recordings it names, solved by the CLI: exit 0, the
    ``status`` expected, every default output of the kind written; its result.json."""
    path = folder / "doc_example.toml"
    path.write_text(block)
    code = main(["solve", str(path), "--out", str(folder / "out"), "--no-report"])
    err = capsys.readouterr().err
    assert code == 0, err
    doc: dict[str, Any] = json.loads((folder / "out" / "doc_example" / "result.json")
                                        .read_text())
    assert doc["status"] == status and doc["outputs_not_written"] == {}
    assert sorted(doc["outputs"]) == sorted(kind_named("arm").outputs)
    return doc


def test_the_full_example_is_problems_arm_toml_and_takes_the_kinematics_keys(
        tmp_path: Path) -> None:
    block = toml_block("## A full example")
    assert block == (ROOT / "problems" / "arm.toml").read_text()  # solved by test_cli
    # the kinematics fragment added to it: a valid file beside the same recordings
    fragment = toml_block("## Calibrating the arm's geometry")
    problems = tmp_path / "problems"
    problems.mkdir()
    os.symlink(ROOT / "problems" / "recordings", problems / "recordings")
    os.symlink(ROOT / "problems" / "base.toml", problems / "base.toml")  # no package beside it
    (problems / "arm.toml").write_text(block + "\n" + fragment)
    spec = load_problem(problems / "arm.toml")
    assert spec.options.kinematics == "placements"
    assert spec.joints["elbow_joint"].fixed == ("rz",)
    assert spec.joints["elbow_joint"].prior_sigma == {"x": 0.0005, "dq": 0.002}


def test_the_compliance_fragment_completes_the_full_example(tmp_path: Path) -> None:
    block = toml_block("## A full example")
    fragment = toml_block("## Joints that yield under gravity")
    robot, options = fragment.split("[options]\n")
    problems = tmp_path / "problems"
    problems.mkdir()
    os.symlink(ROOT / "problems" / "recordings", problems / "recordings")
    os.symlink(ROOT / "problems" / "base.toml", problems / "base.toml")
    text = block.replace("[robot]\n", robot, 1) + "\n[options]\n" + options
    (problems / "arm.toml").write_text(text)
    spec = load_problem(problems / "arm.toml")
    assert spec.options.compliance == "estimate"
    assert spec.robot.payload == (5.0, (0.0, 0.0, 0.08))


def test_the_panda_tf_example_runs_as_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    copy_simulated_layout("tf", tmp_path)  # write_layout("tf", tmp_path)
    block = toml_block("A Panda recorded with `rosbag record`")
    assert 'bags = ["tf.bag"]' in block and 'urdf = "panda.urdf"' in block
    doc = solve_as_written(block, tmp_path, capsys)
    assert doc["sampling"]["arm"]["mode"] == "motion"


def test_the_marker_example_runs_as_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    copy_simulated_layout("markers", tmp_path)  # write_layout("markers", tmp_path)
    block = toml_block("An arm with one unlabelled marker on its probe")
    assert 'bags = ["markers.bag"]' in block and 'measurement = "point"' in block
    # weak, as the doc says of it: the marker's recording only translates the tool, so
    # r_e_me and T_ba's translation trade along three directions only a prior determines
    doc = solve_as_written(block, tmp_path, capsys, status="weak")
    assert "r_e_me" in doc["estimates"]
    assert len(doc["weak"]) == 3
    for axis, w in zip("xyz", sorted(doc["weak"], key=lambda w: w.split("T_ba.")[1][0]),
                       strict=True):
        assert "only a prior determines" in w and f"T_ba.{axis}" in w and "r_e_me." in w


def test_the_snapshot_fragment_completes_the_snapshot_layout(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    """The fragment is a [data] table: with the layout's own kind and [robot] (read from the
    problem file the layout writes) it solves."""
    layout = tomllib.loads(copy_simulated_layout("snapshot", tmp_path).read_text())
    block = toml_block("A snapshot bag (one JointState per pose")
    robot = "".join(f"{k} = {json.dumps(v)}\n" for k, v in layout["robot"].items())
    solve_as_written(f'kind = "{layout["kind"]}"\n' + block + "[robot]\n" + robot, tmp_path,
                     capsys)


def test_the_plan_example_plans_as_written(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    block = toml_block("## Planning the recording")
    path = tmp_path / "plan.toml"
    path.write_text(block)
    assert main(["plan", str(path), "--out", str(tmp_path / "plan")]) == 0, \
        capsys.readouterr().err
    poses = yaml.safe_load((tmp_path / "plan" / "poses.yaml").read_text())
    assert len(poses["poses"]) == tomllib.loads(block)["plan"]["poses"] == 6


def test_the_documented_json_fields_are_what_json_prints(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """The doc's `--json` field list (the result folders' section), the top level's keys and a
    problem's, against what `casadi-calib solve problems/*.toml --json` printed."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index("`--json` prints, instead of the table, `")
    shape = text[start:].split("`")[3].replace("\n", " ")  # the code span after the words
    outer, inner = re.fullmatch(r"\{(.*)\[\{(.*)\}\]\}", shape).groups()  # type: ignore[union-attr]
    printed = bundled_solved[1]
    assert re.findall(r'"(\w+)":', outer) == list(printed)
    fields = [f.strip() for f in inner.split(",")]
    for problem in printed["problems"]:
        assert fields == list(problem), problem["name"]


@pytest.mark.slow  # the layout's recording (16k messages) and its two solves: 10-16 s
def test_the_flange_example_runs_as_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    """Robots without a URDF: the example beside the flange layout's recording solves, and
    writes calibration.yaml and the launch files, not the URDF's (as the doc says)."""
    copy_simulated_layout("flange", tmp_path)  # write_layout("flange", tmp_path)
    block = toml_block("## Robots without a URDF at hand")
    assert 'bags = ["flange.bag"]' in block and "urdf" not in block.replace("no urdf", "")
    path = tmp_path / "doc_example.toml"
    path.write_text(block)
    code = main(["solve", str(path), "--out", str(tmp_path / "out"), "--no-report"])
    assert code == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "out" / "doc_example" / "result.json").read_text())
    assert doc["status"] == "ok"
    assert sorted(doc["outputs"]) == sorted(set(kind_named("arm").outputs)
                                            - {"robot_calibrated.urdf", "urdf_origins.xml"})


def test_the_python_example_runs_as_written(monkeypatch: pytest.MonkeyPatch) -> None:
    """The doc's Python block, from the repository's root as its path says: it loads, solves
    (the base first) and gives the arm's result and T_ba."""
    text = DOC.read_text(encoding="utf-8")
    block = re.search(r"## Python\n.*?```python\n(.*?)```", text, re.S)
    assert block is not None
    monkeypatch.chdir(ROOT)
    lines = block.group(1).splitlines()
    *statements, last = lines
    namespace: dict[str, Any] = {}
    with collecting():  # its warnings go into the result, not the test's output
        exec("\n".join(statements), namespace)
        xyz = eval(last.split("#")[0], namespace)
    solved = namespace["solved"]
    assert solved.spec.name == "arm" and "base" in solved.spec.uses
    assert "T_ba" in solved.results["arm"].summary()
    assert len(xyz) == 3 and xyz == solved.estimates.to_json()["T_ba"]["xyz"]
    np.testing.assert_array_equal(xyz, solved.estimates.T_ba.xyz)


def test_every_toml_example_of_the_doc_is_run_by_a_test() -> None:
    """Each ```toml block of docs/problem-files.md is one this file's tests read (by the text
    before it): a new example needs a test."""
    text = DOC.read_text(encoding="utf-8")
    blocks = [m.start() for m in re.finditer(r"```toml\n", text)]
    anchors = re.findall(r'toml_block\("([^"]+)"\)', Path(__file__).read_text(encoding="utf-8"))
    read = {text.index("```toml\n", text.index(a)) for a in anchors}
    missing = [text[:b].count("\n") + 1 for b in blocks if b not in read]
    assert not missing, f"docs/problem-files.md: the toml blocks at lines {missing} are not tested"


def test_the_xacro_example_places_the_calibrated_joints(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The doc's xml block run by the real xacro beside a calibration.yaml written under the
    names it reads: the URDF's joints, through Pinocchio, are the written transforms."""
    import xacro  # the test extra, as tests/outputs/test_files_parsed.py

    text = DOC.read_text(encoding="utf-8")
    block = re.search(r"```xml\n(.*?)```", text, re.S)
    assert block is not None
    rng = np.random.default_rng(30)
    T_ba, T_et = (pin.exp6(pin.Motion(rng.normal(scale=0.5, size=6))).homogeneous
                  for _ in range(2))
    write_calibration_yaml(tmp_path / "calibration.yaml", {"T_ba": T_ba, "T_et": T_et},
                           names={"T_ba": "base_to_arm_transform",
                                  "T_et": "gripped_object_transform"})
    (tmp_path / "robot.urdf.xacro").write_text(block.group(1))
    monkeypatch.chdir(tmp_path)  # its default calibration.yaml, beside it
    urdf = xacro.process_file("robot.urdf.xacro").toprettyxml(indent="  ")
    # a fragment (the arm's own joints left out): its two joints' origins, parsed
    joints = {j.get("name"): j for j in ET.fromstring(urdf).iter("joint")}
    for name, parent, child, T in (("base_to_arm", "base_link", "ur10_base_link", T_ba),
                                   ("tool_joint", "ur10_tool0", "tool", T_et)):
        joint = joints[name]
        assert joint.get("type") == "fixed"
        ends, origin = (joint.find("parent"), joint.find("child")), joint.find("origin")
        assert [e.get("link") for e in ends if e is not None] == [parent, child]
        assert origin is not None
        xyz = [float(v) for v in str(origin.get("xyz")).split()]
        rpy = [float(v) for v in str(origin.get("rpy")).split()]
        np.testing.assert_allclose(xyz, T[:3, 3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy), T[:3, :3], rtol=0, atol=1e-12)


def test_the_marker_cluster_fragment_is_the_cluster_layouts(
        tmp_path: Path, copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    """The cluster's [data] fragment names the topic and markers of the marker_cluster
    layout's recording, and the layout's problem file with those keys reads them as the
    cluster's markers (parsed here; tests/simulate/test_layouts.py solves it)."""
    fragment = tomllib.loads(toml_block("Several markers on the tool (a rigid cluster"))["data"]
    problem = copy_simulated_layout("marker_cluster", tmp_path)
    own = tomllib.loads(problem.read_text())["data"]
    assert {k: own[k] for k in ("tool_topic", "tool_markers")} == fragment
    spec = load_problem(problem)
    assert spec.data.tool_markers == tuple(fragment["tool_markers"])
    assert spec.options.measurement == "point"


def test_the_whole_robot_example_is_the_bundled_file_and_loads_as_written(
        tmp_path: Path) -> None:
    """The doc's whole_robot block, written beside copies of the bundled base and arm files,
    loads (kind, both roles resolved to those files); its tables are those of
    problems/whole_robot.toml (the bundled example, solved by the CLI tests)."""
    block = toml_block("## Base and arm together: `whole_robot`")
    for name in ("base.toml", "arm.toml"):
        shutil.copy(ROOT / "problems" / name, tmp_path / name)
    shutil.copytree(ROOT / "problems" / "recordings", tmp_path / "recordings")
    (tmp_path / "whole_robot.toml").write_text(block)
    spec = load_problem(tmp_path / "whole_robot.toml")
    assert spec.kind == "whole_robot"
    assert spec.uses == {"base": tmp_path / "base.toml", "arm": tmp_path / "arm.toml"}
    bundled = tomllib.loads((ROOT / "problems" / "whole_robot.toml").read_text())
    assert tomllib.loads(block)["uses"] == bundled["uses"]

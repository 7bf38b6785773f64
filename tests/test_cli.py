"""``casadi-calib solve | check | simulate`` as a user runs them (``cli.main`` in this
process; a subprocess where only a process shows it).

Statistical checks: every estimate of a bundled problem is within 4 reported sigma of the
simulator's truth (per component of the perturbation ``xi = log(T_est^-1 T_true)`` for
transforms); the engine's sigmas come from the noise model in the problem file.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from casadi_calib import lie
from casadi_calib.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
BUNDLED = sorted(PROBLEMS.glob("*.toml"))


def run_cli(*args: str, cwd: Path = ROOT, process: bool = False
            ) -> subprocess.CompletedProcess[str]:
    """``casadi-calib ARGS`` run from ``cwd``: in this process (``cli.main`` with stdout and
    stderr captured; argparse's usage exit is its code), or with ``process`` as a subprocess of
    this tree's package, for what only a process shows (the interpreter's own output, the
    environment, the entry point)."""
    if not process:
        out, err = io.StringIO(), io.StringIO()
        here = os.getcwd()
        os.chdir(cwd)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    code = main(list(args))
                except SystemExit as exit_:
                    code = exit_.code if isinstance(exit_.code, int) else 1
        finally:
            os.chdir(here)
        return subprocess.CompletedProcess(["casadi-calib", *args], code, out.getvalue(),
                                           err.getvalue())
    # this tree's package first, also from another cwd (not an installed copy elsewhere)
    path = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "PYTHONPATH": path}
    return subprocess.run(
        [sys.executable, "-m", "casadi_calib.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=cwd,
        env=env,
    )


def no_traceback(result: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in result.stderr + result.stdout, result.stderr


@pytest.fixture
def solved(bundled_solved: tuple[Path, dict[str, Any]]) -> tuple[Path, dict[str, Any]]:
    """The bundled problems solved once per test run (tests/conftest.py)."""
    return bundled_solved


def truth(name: str) -> dict[str, Any]:
    return dict(json.loads((PROBLEMS / f"{name}.truth.json").read_text())["expected"])


def estimates(out: Path, name: str) -> dict[str, Any]:
    doc = json.loads((out / name / "result.json").read_text())
    assert doc["status"] == "ok" and doc["problem"] == name
    return dict(doc["estimates"])


def within(value: float, expected: float, std: float | None, what: str) -> None:
    assert std is not None and std > 0, what
    assert abs(value - expected) < 4 * std, f"{what}: {value} vs {expected} ({std})"


def test_every_bundled_problem_solves(solved: tuple[Path, dict[str, Any]]) -> None:
    out, report = solved
    assert report["ok"] is True
    names = {p["name"] for p in report["problems"]}
    assert names == {p.stem for p in BUNDLED}
    expected_files = {
        "base_yaw": {"calibration.yaml"},
        "base_centre": {"calibration.yaml", "zero_pose.yaml", "zero_pose.launch"},
        "base": {"calibration.yaml", "zero_pose.yaml", "zero_pose.launch"},
        "arm": {"calibration.yaml", "urdf_origins.xml", "robot_calibrated.urdf",
                "static_transforms.launch", "static_transforms.launch.py"},
        "force": {"force.yaml"},
        "zero_pose": {"zero_pose.yaml", "zero_pose.launch"},
    }
    for name, files in expected_files.items():
        present = {p.name for p in (out / name).iterdir()}
        assert present == files | {"result.json", "report.html"}, name
        doc = json.loads((out / name / "result.json").read_text())
        assert set(doc["outputs"]) == files
        assert all(len(i["sha256"]) == 64 for i in doc["inputs"])
        assert doc["inputs"][0]["path"] == str(PROBLEMS / f"{name}.toml")
        for solve in doc["solves"].values():
            assert solve["solver_status"] == "Solve_Succeeded"
            assert solve["identifiability"]["determined"] is True


class _Page(HTMLParser):
    """Counts a report's inline figures and collects what it would fetch from elsewhere."""

    def __init__(self) -> None:
        super().__init__()
        self.figures = 0
        self.titles: list[str] = []
        self.external: list[str] = []
        self._in_title = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.figures += tag == "svg"
        self._in_title = tag == "title"
        for key, value in attrs:
            if key in ("src", "href") and value and not value.endswith("report.html"):
                self.external.append(value)

    def handle_data(self, data: str) -> None:
        if self._in_title:
            self.titles.append(data)
            self._in_title = False


def test_every_report_is_self_contained_with_its_figures(
    solved: tuple[Path, dict[str, Any]]
) -> None:
    """Issue 14: report.html per problem, inline SVG only (no src/href to anywhere), with its
    residual and held-out figures; index.html links the reports."""
    out, report = solved
    for p in report["problems"]:
        page = _Page()
        page.feed((out / p["name"] / "report.html").read_text(encoding="utf-8"))
        assert not page.external, (p["name"], page.external)
        doc = json.loads((out / p["name"] / "result.json").read_text())
        if doc["solves"]:
            residual = [t for t in page.titles if "|residual|" in t]
            held_out = [t for t in page.titles if "held-out" in t]
            assert residual and held_out, (p["name"], page.titles)
            assert page.figures >= len(residual) + len(held_out) + 1
        else:
            assert doc["validation"]["method"] == "none"
    for path in [*out.rglob("*.launch"), *out.rglob("*.xml"), *out.rglob("*.urdf")]:
        root = ET.parse(path).getroot()  # one root: valid XML
        assert root.tag in ("launch", "calibrated_joints", "robot"), path
    launch = ET.parse(out / "base" / "zero_pose.launch").getroot()
    assert launch.find("node") is not None and launch.find("node/param") is not None
    index = _Page()
    index.feed((out / "index.html").read_text(encoding="utf-8"))
    assert not index.external and "report" in (out / "index.html").read_text()


def test_bundled_arm_held_out_error_against_the_noise_model(
    solved: tuple[Path, dict[str, Any]]
) -> None:
    """The held-out position error of the bundled arm problem, against the noise model's
    prediction: with the sigmas of the problem file (one Vicon message each, while a sample
    averages a window of them) it is far below; rescaled by the fit's chi2/dof, within 2x."""
    out, _ = solved
    v = json.loads((out / "arm" / "result.json").read_text())["validation"]
    assert v["method"] == "leave-one-window-out" and len(v["per_sample"]) == 8
    rms = v["position_rms_mm"]
    assert 0.5 < rms / v["position_predicted_rms_mm_fitted_noise"] < 2.0
    assert rms < 2.0 * v["position_predicted_rms_mm"]


def test_zero_pose_problem_inverts_the_given_pose(solved: tuple[Path, dict[str, Any]]) -> None:
    out, _ = solved
    e = estimates(out, "zero_pose")["zero_pose"]
    Z = np.asarray(truth("zero_pose")["zero_pose"])
    np.testing.assert_allclose(e["position"], Z[:3, 3], atol=1e-12)
    np.testing.assert_allclose(
        lie.quat_xyzw_to_rotation(np.asarray(e["orientation_xyzw"])), Z[:3, :3], atol=1e-12
    )
    assert all(v is None for v in e["std"].values())  # given without an uncertainty
    assert "not known" in (out / "zero_pose" / "zero_pose.yaml").read_text()


def test_base_results_agree_with_the_truth(solved: tuple[Path, dict[str, Any]]) -> None:
    out, _ = solved
    for name in ("base", "base_yaw"):
        e, t = estimates(out, name), truth(name)
        within(e["theta_vb"]["value"], t["theta_vb"], e["theta_vb"]["std"], f"{name} theta_vb")
    for name in ("base", "base_centre"):
        e, t = estimates(out, name), truth(name)
        for k, c in enumerate("xy"):
            r = e["r_v_bv"]
            within(r["value"][c], t["r_v_bv"][k], r["std"][c], f"{name} r_v_bv.{c}")
        # the zero pose is T_vb^-1; its translation is what vicon_bridge is given
        zero = np.asarray(e["zero_pose"]["position"])
        expected = lie.se3_inverse(np.asarray(t["T_vb"]))[:3, 3]
        std = np.array([e["zero_pose"]["std"][c] for c in "xy"])
        assert np.all(np.abs(zero[:2] - expected[:2]) < 4 * std)


def test_arm_results_agree_with_the_truth(solved: tuple[Path, dict[str, Any]]) -> None:
    out, _ = solved
    e, t = estimates(out, "arm"), truth("arm")
    for name in ("T_ba", "T_et"):
        xi = np.asarray(
            lie.se3_log(lie.se3_inverse(np.asarray(e[name]["matrix"])) @ np.asarray(t[name]))
        ).ravel()
        std = np.array([e[name]["std"][c] for c in ("x", "y", "z", "rx", "ry", "rz")])
        # T_ba.z is held by the constraint: its std may be ~0, the truth is met to 1e-9 m
        assert np.all(np.abs(xi) < 4 * std + 1e-6), (name, xi / std)


def test_known_base_height_holds_in_the_result(solved: tuple[Path, dict[str, Any]]) -> None:
    out, _ = solved
    text = (PROBLEMS / "arm.toml").read_text()
    (line,) = [ln for ln in text.splitlines() if ln.startswith("equals")]
    height = float(line.split("=")[1])
    assert abs(estimates(out, "arm")["T_ba"]["xyz"][2] - height) < 1e-7
    written = yaml.safe_load((out / "arm" / "calibration.yaml").read_text())
    z_written = float(written["T_ba"]["origin"]["xyz"].split()[2])
    assert z_written == estimates(out, "arm")["T_ba"]["xyz"][2]


def test_force_tilt_agrees_with_the_truth(solved: tuple[Path, dict[str, Any]]) -> None:
    out, _ = solved
    e = estimates(out, "force")
    within(e["tilt"]["value"], truth("force")["tilt"], e["tilt"]["std"], "tilt")


def test_a_broken_file_does_not_stop_the_others(tmp_path: Path) -> None:
    broken = tmp_path / "broken.toml"
    broken.write_text('kind = "force"\n[data]\nbags = ["missing.bag"]\nwrench_topic = "/ft"\n')
    files = [str(PROBLEMS / "base_yaw.toml"), str(broken), str(PROBLEMS / "force.toml")]
    result = run_cli("solve", *files, "--out", str(tmp_path / "out"))
    no_traceback(result)
    assert result.returncode == 1
    errors = [ln for ln in result.stderr.splitlines() if "error:" in ln]
    assert errors == [
        f"casadi-calib: error: {broken}:3: data.bags: 'missing.bag': no such file "
        f"({tmp_path / 'missing.bag'})"
    ]
    rows = [ln.split()[:3] for ln in result.stdout.splitlines()]
    assert ["broken", "?", "failed"] in rows and ["force", "force", "ok"] in rows
    assert (tmp_path / "out" / "base_yaw" / "result.json").exists()
    assert (tmp_path / "out" / "force" / "result.json").exists()
    assert not (tmp_path / "out" / "broken").exists()


def test_solve_says_where_it_wrote_the_results(tmp_path: Path) -> None:
    """Issue 30: the summary ends with the result folder (as given by --out) and index.html,
    paths that exist; --json carries the same as ``results`` and ``index``; --no-report names
    no index; a batch that wrote nothing says so."""
    files = [str(PROBLEMS / "base_yaw.toml"), str(PROBLEMS / "force.toml")]
    result = run_cli("solve", *files, "--out", "here", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-2:] == [
        f"results: here{os.sep} (base_yaw, force)", f"report:  {Path('here', 'index.html')}"]
    assert (tmp_path / "here" / "index.html").is_file()
    assert (tmp_path / "here" / "force" / "result.json").is_file()

    printed = run_cli("solve", *files, "--out", "here", "--json", cwd=tmp_path)
    assert printed.returncode == 0, printed.stderr
    doc = json.loads(printed.stdout)
    assert (doc["results"], doc["index"]) == ("here", str(Path("here", "index.html")))

    bare = run_cli("solve", files[1], "--out", "bare", "--no-report", cwd=tmp_path)
    assert bare.returncode == 0, bare.stderr
    assert bare.stdout.splitlines()[-1] == f"results: bare{os.sep} (force)"
    assert not (tmp_path / "bare" / "index.html").exists()
    assert json.loads(run_cli("solve", files[1], "--out", "bare", "--no-report", "--json",
                              cwd=tmp_path).stdout)["index"] is None

    broken = tmp_path / "broken.toml"
    broken.write_text('kind = "force"\n[data]\nbags = ["missing.bag"]\nwrench_topic = "/ft"\n')
    failed = run_cli("solve", str(broken), "--out", "none", cwd=tmp_path)
    assert failed.returncode == 1
    assert failed.stdout.splitlines()[-1] == "results: none written to none"
    doc = json.loads(run_cli("solve", str(broken), "--out", "none", "--json",
                             cwd=tmp_path).stdout)
    assert (doc["results"], doc["index"]) == (None, None)
    assert not (tmp_path / "none").exists()


def test_a_copied_problems_folder_solves_where_it_is(tmp_path: Path) -> None:
    """Issue 30: the bundled problems name the package's URDF as ``bundled:mobile_ur10``, not
    by a path into the source tree, so problems/ copied anywhere solves as it is."""
    shutil.copytree(PROBLEMS, tmp_path / "copy" / "problems")
    copy = tmp_path / "copy" / "problems"
    assert 'urdf = "bundled:mobile_ur10"' in (copy / "arm.toml").read_text()
    result = run_cli("solve", "arm.toml", "--out", "results", "--no-report", cwd=copy)
    no_traceback(result)
    assert result.returncode == 0, result.stderr
    doc = json.loads((copy / "results" / "arm" / "result.json").read_text())
    assert doc["status"] == "ok" and doc["inputs"][0]["path"] == str(copy / "arm.toml")
    urdf = ROOT / "casadi_calib" / "data" / "mobile_ur10.urdf"
    assert urdf.exists() and doc["inputs"][-1]["path"] == str(urdf)
    assert {p.name for p in (copy / "results").iterdir()} == {"arm", "base"}


def test_bad_data_fails_that_problem_in_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "rec.bag"
    bag.write_bytes(b"#ROSBAG V2.0\nnot really")
    problem = tmp_path / "force.toml"
    problem.write_text(
        'kind = "force"\n[data]\nbags = ["rec.bag"]\nwrench_topic = "/ft"\n'
        "[options]\nmass_kg = 2.0\n"
    )
    for args in (("solve", "--out", str(tmp_path / "o")), ("check",)):
        result = run_cli(args[0], str(problem), *args[1:])
        no_traceback(result)
        assert result.returncode == 1
        text = result.stdout + result.stderr
        assert f"{bag}: cannot read the recording" in text


def test_check_names_a_missing_topic(tmp_path: Path) -> None:
    text = (PROBLEMS / "force.toml").read_text().replace("/ft_sensor/wrench", "/ft/wrench")
    problem = tmp_path / "force.toml"
    problem.write_text(text.replace('"recordings/', f'"{PROBLEMS}/recordings/'))
    result = run_cli("check", str(problem), str(PROBLEMS / "arm.toml"))
    no_traceback(result)
    assert result.returncode == 1
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(
        f"casadi-calib: error: {problem}: data.wrench_topic: topic '/ft/wrench' is not in "
    )
    assert f"{PROBLEMS / 'arm.toml'}: ok (arm;" in result.stdout


def test_usage_errors_exit_2() -> None:
    for args in (("solve",), ("solve", "x.toml", "--jobs", "0"), ("simulate", "robot"), ()):
        result = run_cli(*args)
        no_traceback(result)
        assert result.returncode == 2, args
    # and as the process a user starts (the entry point, the interpreter's own exit code)
    result = run_cli("solve", "x.toml", "--jobs", "0", process=True)
    no_traceback(result)
    assert result.returncode == 2 and "--jobs" in result.stderr


def test_simulate_then_solve(tmp_path: Path) -> None:
    result = run_cli("simulate", "force", "--out", str(tmp_path / "sim"), "--seed", "4")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "sim" / "force.toml").exists()
    assert (tmp_path / "sim" / "force.truth.json").exists()
    again = run_cli("simulate", "force", "--out", str(tmp_path / "sim"))
    assert again.returncode == 1
    assert again.stderr.strip() == (
        f"casadi-calib: error: {tmp_path / 'sim' / 'force.toml'} exists already; not overwriting"
    )
    solved = run_cli(
        "solve", str(tmp_path / "sim" / "force.toml"), "--out", str(tmp_path / "r"), "--json"
    )
    assert solved.returncode == 0, solved.stdout + solved.stderr
    e = estimates(tmp_path / "r", "force")
    t = json.loads((tmp_path / "sim" / "force.truth.json").read_text())["expected"]
    within(e["tilt"]["value"], t["tilt"], e["tilt"]["std"], "tilt")


def test_an_unwritable_out_dir_fails_in_one_line(tmp_path: Path) -> None:
    """Nothing can be saved (exit 1, one line), but the solved estimates are printed under the
    problem's row (issue 27: a solved calibration is never lost)."""
    (tmp_path / "file").write_text("")
    result = run_cli("solve", str(PROBLEMS / "base_yaw.toml"), "--out", str(tmp_path / "file"))
    no_traceback(result)
    assert result.returncode == 1
    (line,) = [ln for ln in result.stderr.splitlines() if "error:" in ln]
    assert line.startswith(
        f"casadi-calib: error: {PROBLEMS / 'base_yaw.toml'}: cannot write the result folder"
    )
    assert line.endswith("(the problem solved: its estimates are in the summary, nothing was "
                         "saved)")
    rows = result.stdout.splitlines()
    (k,) = [i for i, ln in enumerate(rows) if ln.startswith("base_yaw ")]
    assert rows[k].split()[2] == "failed" and rows[k].endswith("(not saved: error on stderr)")
    assert rows[k + 1].strip().startswith("yaw.theta: theta_vb ")
    # the printed value is the solve's (1-sigma 0.0023 deg): within 0.05 deg of the truth
    printed = float(rows[k + 1].split("theta_vb ")[1].split()[0])
    expected = np.degrees(json.loads((PROBLEMS / "base_yaw.truth.json").read_text())
                          ["expected"]["theta_vb"])
    assert abs(printed - expected) < 0.05


def test_simulate_arm_writes_the_base_it_uses_and_solves(tmp_path: Path) -> None:
    result = run_cli(
        "simulate", "arm", "--out", str(tmp_path / "sim"), "--format", "mcap", "--seed", "7"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[:2] == [
        str(tmp_path / "sim" / f) for f in ("base.toml", "arm.toml")
    ]
    assert 'urdf = "bundled:mobile_ur10"' in (tmp_path / "sim" / "arm.toml").read_text()
    solved = run_cli("solve", str(tmp_path / "sim" / "arm.toml"), "--out", str(tmp_path / "r"))
    assert solved.returncode == 0, solved.stdout + solved.stderr
    e = estimates(tmp_path / "r", "arm")
    t = json.loads((tmp_path / "sim" / "arm.truth.json").read_text())["expected"]
    for name in ("T_ba", "T_et"):
        xi = np.asarray(
            lie.se3_log(lie.se3_inverse(np.asarray(e[name]["matrix"])) @ np.asarray(t[name]))
        ).ravel()
        std = np.array([e[name]["std"][c] for c in ("x", "y", "z", "rx", "ry", "rz")])
        assert np.all(np.abs(xi) < 4 * std + 1e-6), (name, xi / std)


def test_export_writes_compiled_residuals_of_a_problem_file(tmp_path: Path) -> None:
    """``casadi-calib export``: code, header, library and description of the arm residuals;
    a base problem (whose problem depends on its recordings) is refused in one line."""
    out = tmp_path / "exported"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "casadi_calib.cli",
            "export",
            str(PROBLEMS / "arm.toml"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["arm.c", "arm.h", "arm.txt", "libarm.so"]
    text = (out / "arm.txt").read_text()
    assert "tool_residual" in text and "T_wb (16, column-major)" in text
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "casadi_calib.cli",
            "export",
            str(PROBLEMS / "base.toml"),
            "--out",
            str(tmp_path / "base"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1
    assert "export covers arm and force problems" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_bundled_outputs_match_their_reference(solved: tuple[Path, dict[str, Any]]) -> None:
    """Every output file's text and numbers against the checked-in reference, each number
    within the tolerance tests/bundled_reference.py derives (it says how to renew it when the
    mathematics changes on purpose); a failure names each number that moved and by how much."""
    from tests.bundled_reference import differences, load, read

    moved = differences(load(), read(solved[0]))
    assert not moved, "bundled outputs changed:\n" + "\n".join(moved[:40])


def test_the_reference_check_names_a_moved_number(tmp_path: Path) -> None:
    """The check itself: a number moved beyond the tolerance is named with its line and
    amount, one moved by 5e-16 (a BLAS kernel's last bits) is not, and changed text is."""
    from tests.bundled_reference import differences, read

    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "a.yaml").write_text("x: 0.25\ny: [1.0, -0.003]\n")
    ref = read(tmp_path)
    (tmp_path / "p" / "a.yaml").write_text("x: 0.25\ny: [1.0000000000000004, -0.0031]\n")
    assert differences(ref, read(tmp_path)) == [
        "p/a.yaml line 2: -0.003 -> -0.0031 (moved by -0.0001)"]
    (tmp_path / "p" / "a.yaml").write_text("x: 0.25\nz: [1.0, -0.003]\n")
    assert differences(ref, read(tmp_path)) == [
        "p/a.yaml: text changed at line 2: 'y: [{}, {}]' -> 'z: [{}, {}]'"]


def test_check_reads_the_messages_as_solve_does(tmp_path: Path) -> None:
    """Issue 16: check passed recordings whose messages solve refuses; now both read the
    requested topics into samples and fail with the same line, naming the file."""
    text = (PROBLEMS / "base_yaw.toml").read_text()
    text = text.replace('"recordings/', f'"{PROBLEMS}/recordings/')
    problem = tmp_path / "yaw.toml"
    # a dwell longer than any still stretch of the recording: no static window survives
    problem.write_text(text.replace("[data]\n", "[data]\nstatic = { dwell_s = 3000 }\n"))
    lines = {}
    for args in (("check",), ("solve", "--out", str(tmp_path / "o"))):
        result = run_cli(args[0], str(problem), *args[1:])
        no_traceback(result)
        assert result.returncode == 1, result.stdout + result.stderr
        (lines[args[0]],) = [ln for ln in result.stderr.splitlines() if "error:" in ln]
    assert lines["check"] == lines["solve"]
    assert lines["check"].startswith(f"casadi-calib: error: {problem}: ")
    ok = run_cli("check", str(PROBLEMS / "base.toml"), process=True)
    assert ok.returncode == 0 and "3 drive samples, 6 rotation samples" in ok.stdout


def _copy(name: str, tmp_path: Path, edit: Any = None) -> Path:
    """A bundled problem file in tmp_path (bags and uses still pointing at the bundled ones)."""
    text = (PROBLEMS / f"{name}.toml").read_text()
    text = text.replace('"recordings/', f'"{PROBLEMS}/recordings/')
    text = text.replace('"base.toml"', f'"{PROBLEMS / "base.toml"}"')
    text = text.replace('"base_yaw.toml"', f'"{PROBLEMS / "base_yaw.toml"}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(edit(text) if edit else text)
    return path


def test_the_noise_comes_from_the_data_unless_the_file_gives_it(
    solved: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    """Issue 12: by default each window is weighted by the covariance of its mean estimated
    from its messages (result.json says so and what it found); [noise] sigmas override."""
    doc = json.loads((solved[0] / "arm" / "result.json").read_text())
    noise = doc["noise"]["arm"]
    assert noise["source"] == "data" and noise["given"] == {}
    # the simulator's tool noise, 0.3 mm and 1 mrad per message, white; ~1,100 messages pooled
    # estimate a sigma to 1/sqrt(2 * 1100) = 2 %: 10 % is 5 of those
    sigma = noise["estimated"]["tool"]["sigma_per_message"]
    assert abs(sigma["x"] / 0.3e-3 - 1) < 0.1 and abs(sigma["rx"] / 1e-3 - 1) < 0.1, sigma
    hand = _copy("arm", tmp_path,
                 lambda t: t.replace("[noise]\n", "[noise]\nsigma_position = 5e-4\n"))
    result = run_cli("solve", str(hand), "--out", str(tmp_path / "o"))
    no_traceback(result)
    doc = json.loads((tmp_path / "o" / "arm" / "result.json").read_text())
    assert doc["noise"]["arm"]["source"] == "problem file"
    assert doc["noise"]["arm"]["given"] == {"sigma_position": 5e-4}


def test_a_constraint_against_the_data_is_suspect_with_exit_code_3(tmp_path: Path) -> None:
    """Issue 12: a known height that is wrong by 2 cm solves, but the fit fails its chi2 gate:
    status suspect in result.json and the table, exit code 3 (not 0, not 1)."""
    path = _copy("arm", tmp_path, lambda t: t.replace("equals = 0.554000083", "equals = 0.574"))
    result = run_cli("solve", str(path), "--out", str(tmp_path / "o"))
    no_traceback(result)
    assert result.returncode == 3, result.stdout + result.stderr
    assert json.loads((tmp_path / "o" / "arm" / "result.json").read_text())["status"] == "suspect"
    (row,) = [ln for ln in result.stdout.splitlines() if ln.startswith("arm ")]
    assert row.split()[2] == "suspect"
    assert "fit quality suspect" in result.stdout and "T_ba.z" in result.stdout


def test_joints_in_the_wrong_order_are_suspect(tmp_path: Path) -> None:
    """Issue 12: joint names listed in the wrong order gave a wrong T_ba/T_et with exit 0; the
    fit-quality gate makes it suspect (exit 3) and names the worst samples."""
    order = ["shoulder_pan_joint", "shoulder_lift_joint", "wrist_1_joint", "elbow_joint",
             "wrist_2_joint", "wrist_3_joint"]  # elbow and wrist_1 swapped
    listed = "joints = [" + ", ".join(f'"{j}"' for j in order) + "]\n"
    path = _copy("arm", tmp_path, lambda t: t.replace('ee = "ee"\n', 'ee = "ee"\n' + listed))
    result = run_cli("solve", str(path), "--out", str(tmp_path / "o"))
    no_traceback(result)
    assert result.returncode == 3, result.stdout + result.stderr
    doc = json.loads((tmp_path / "o" / "arm" / "result.json").read_text())
    assert doc["status"] == "suspect" and doc["solves"]["arm"]["status"] == "suspect"
    # issue 28: the unmodelled error estimated with the fit takes the misfit, chi2 stays in
    # its range; the error, hundreds of mm, is what no robot has: the test says which failed
    error = doc["solves"]["arm"]["model_error"]["tool"]
    assert error["position"]["sigma"] > error["max"]["position"] and not error["plausible"]
    assert "position" in error["test"] and "above" in error["test"]
    assert "implausible" in doc["fit_quality"]["arm"]["test"]


def test_the_yaw_from_a_vicon_only_drive_recording(tmp_path: Path) -> None:
    """Issue 12: base_yaw without a joints topic takes the drives from the mocap alone (the
    steady segments between stops) and finds the same yaw within its sigma."""
    path = _copy("base_yaw", tmp_path,
                 lambda t: t.replace('joints_topic = "/joint_states"\n', ""))
    result = run_cli("solve", str(path), "--out", str(tmp_path / "o"))
    no_traceback(result)
    assert result.returncode == 0, result.stdout + result.stderr
    e = estimates(tmp_path / "o", "base_yaw")["theta_vb"]
    within(e["value"], truth("base_yaw")["theta_vb"], e["std"], "theta_vb")


def test_calibration_yaml_under_the_robot_s_names_with_joint_offsets(tmp_path: Path) -> None:
    """Issues 19 and 12: [outputs] names chooses calibration.yaml's keys, whose xyz/rpy are lists
    of numbers equal to result.json's transforms; with joint offsets the file carries them,
    the offsets a frame absorbs held at 0 with std 0."""
    import yaml

    def edit(text: str) -> str:
        text = text.replace("[outputs]\n", '[outputs]\nnames = { T_ba = "base_to_arm_transform", '
                            'T_et = "gripped_object_transform" }\n')
        return text.replace("[parameters.T_et]", "[options]\njoint_offsets = true\n\n"
                            "[parameters.T_et]")

    path = _copy("arm", tmp_path, edit)
    result = run_cli("solve", str(path), "--out", str(tmp_path / "o"))
    no_traceback(result)
    assert result.returncode in (0, 3), result.stdout + result.stderr
    doc = json.loads((tmp_path / "o" / "arm" / "result.json").read_text())
    written = yaml.safe_load((tmp_path / "o" / "arm" / "calibration.yaml").read_text())
    for block, key in (("T_ba", "base_to_arm_transform"), ("T_et", "gripped_object_transform")):
        np.testing.assert_allclose(written[key]["xyz"], doc["estimates"][block]["xyz"], atol=0)
        np.testing.assert_allclose(written[key]["rpy"], doc["estimates"][block]["rpy"], atol=0)
    offsets = written["joint_offsets"]
    held = doc["estimates"]["dq_held"]
    assert held and all(offsets[j] == {"offset": 0.0, "std": 0.0} for j in held)
    for joint, value in doc["estimates"]["dq"]["value"].items():
        assert offsets[joint]["offset"] == value


def test_a_problem_file_that_is_a_symlink_loop_is_one_line(tmp_path: Path) -> None:
    """``solve`` and ``check`` of a symbolic-link loop: one line naming it, exit 1."""
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    for args in (("solve", "--out", str(tmp_path / "out")), ("check",)):
        result = run_cli(*args, str(tmp_path / "loop.toml"))
        no_traceback(result)
        assert result.returncode == 1
        assert (f"casadi-calib: error: {tmp_path / 'loop.toml'}: cannot read: Too many levels "
                "of symbolic links") in result.stderr
    assert not (tmp_path / "out").exists()


def test_out_naming_a_file_is_one_line_and_a_bad_layout_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``export --out`` and ``simulate --out`` naming an existing file (or a folder under one):
    one line, exit 1, the file untouched; ``simulate --layout nope`` leaves no folder. (In
    process: the command's main, as the script runs it.)"""
    from casadi_calib.cli import main
    from casadi_calib.simulate.layouts import LAYOUTS

    afile = tmp_path / "afile"
    afile.write_text("mine")
    commands = [("export", str(PROBLEMS / "force.toml"), "--out", str(afile)),
                ("export", str(PROBLEMS / "force.toml"), "--out", str(afile / "sub")),
                ("simulate", "force", "--out", str(afile)),
                ("simulate", "--layout", "tf", "--out", str(afile))]
    for args in commands:
        assert main(list(args)) == 1, args
        (line,) = capsys.readouterr().err.splitlines()
        assert line.startswith(f"casadi-calib: error: cannot write into {args[-1]}: "), line
    assert [p.name for p in tmp_path.iterdir()] == ["afile"] and afile.read_text() == "mine"
    assert main(["simulate", "--layout", "nope", "--out", str(tmp_path / "nope")]) == 1
    assert capsys.readouterr().err == ("casadi-calib: error: unknown layout 'nope'; expected one "
                                       f"of {', '.join(LAYOUTS)}\n")
    assert not (tmp_path / "nope").exists()


def test_the_command_prints_a_warning_as_one_line(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A warning reaching the command (a package notice, a third-party warning) is one line
    ``casadi-calib: warning: ...`` without Python's source line; the host's display is back
    afterwards."""
    import warnings

    from casadi_calib import cli

    def warns(_args: object) -> int:
        warnings.warn("no C compiler found\n  (details)", RuntimeWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(cli, "_check", warns)
    before = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli.main(["check", "any.toml"]) == 0
    assert capsys.readouterr().err == "casadi-calib: warning: no C compiler found (details)\n"
    assert warnings.showwarning is before


def test_a_solved_calibration_is_never_lost_to_an_output_it_cannot_write(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    """Issue 27: a URDF that cannot hold the calibrated transforms (the writer refuses it:
    every such case a problem file can name is now refused by the parser, issue 29, so the
    writer's refusal is planted here): robot_calibrated.urdf and urdf_origins.xml are each a
    warning naming the file and why, result.json and the other files are written, exit code 5;
    ``check`` foresees it with the same lines."""
    from casadi_calib import cli
    from casadi_calib.errors import InputError
    from casadi_calib.outputs import urdf as urdf_output

    problem = copy_simulated_layout("tf", tmp_path)  # write_layout("tf", tmp_path)
    assert cli.main(["check", str(problem)]) == 0
    capsys.readouterr()
    why = "link 'panda_link9' cannot carry T_ba (planted)"

    def refuses(*_: object, **__: object) -> str:
        raise InputError(why)

    monkeypatch.setattr(urdf_output, "calibrated_urdf", refuses)
    assert cli.main(["check", str(problem)]) == cli.EXIT_NOT_WRITTEN == 5
    checked = capsys.readouterr().err
    for name in ("robot_calibrated.urdf", "urdf_origins.xml"):
        (line,) = [ln for ln in checked.splitlines() if f"not write {name}:" in ln]
        assert str(problem) in line and why in line
    assert cli.main(["solve", str(problem), "--out", str(tmp_path / "o")]) == 5
    err = capsys.readouterr().err
    folder = tmp_path / "o" / "tf"
    doc = json.loads((folder / "result.json").read_text())
    lost = ("robot_calibrated.urdf", "urdf_origins.xml")
    assert sorted(doc["outputs_not_written"]) == sorted(lost)
    assert doc["outputs"] == ["calibration.yaml", "static_transforms.launch",
                              "static_transforms.launch.py"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [*doc["outputs"], "result.json", "report.html"])
    assert np.abs(np.asarray(doc["estimates"]["T_ba"]["matrix"]) - np.eye(4)).max() < 1e-6
    page = (folder / "report.html").read_text()
    assert "Not written (see the warnings): robot_calibrated.urdf, urdf_origins.xml." in page
    assert page.count("robot_calibrated.urdf not written: ") == 1
    for name in lost:
        (line,) = [ln for ln in err.splitlines() if f"but {name} was not" in ln]
        assert str(problem) in line and why in line


def test_an_output_the_disk_refuses_is_a_warning_and_exit_5(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        copy_simulated_layout: Callable[[str, Path], Path]) -> None:
    """An OSError from one writer (a full disk) costs that file only; --json names it."""
    import errno

    from casadi_calib import cli
    from casadi_calib.kinds import arm

    def full(path: Path, statics: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(arm, "write_static_transforms", full)
    problem = copy_simulated_layout("snapshot", tmp_path)  # as write_layout writes it
    code = cli.main(["solve", str(problem), "--out", str(tmp_path / "o"), "--json",
                     "--no-report"])
    out = capsys.readouterr()
    assert code == cli.EXIT_NOT_WRITTEN == 5, out.err
    printed = json.loads(out.out)
    (outcome,) = printed["problems"]
    assert printed["ok"] is False and outcome["status"] == "ok"
    assert sorted(outcome["not_written"]) == ["static_transforms.launch",
                                              "static_transforms.launch.py"]
    assert "No space left on device" in outcome["not_written"]["static_transforms.launch"]
    folder = tmp_path / "o" / "snapshot"
    assert sorted(p.name for p in folder.iterdir()) == [
        "calibration.yaml", "result.json", "robot_calibrated.urdf", "urdf_origins.xml"]


def test_a_weak_calibration_says_so_and_exits_0(tmp_path: Path) -> None:
    """Issue 28: a component above its weak threshold (here 1 um, which every translation
    exceeds) makes the status weak, not ok, in the table, result.json (its components named)
    and the report's top line; weak exits 0 (the fit is not in doubt)."""
    path = _copy("arm", tmp_path, lambda t: t.replace("[noise]", "[options]\nweak_position = "
                                                           "1e-6\n[noise]", 1))
    result = run_cli("solve", str(path), "--out", str(tmp_path / "o"))
    no_traceback(result)
    assert result.returncode == 0, result.stdout + result.stderr
    (row,) = [ln for ln in result.stdout.splitlines() if ln.startswith("arm ")]
    assert row.split()[2] == "weak"
    doc = json.loads((tmp_path / "o" / "arm" / "result.json").read_text())
    assert doc["status"] == "weak" and "arm: T_ba.x" in doc["weak"], doc["weak"]
    page = (tmp_path / "o" / "arm" / "report.html").read_text()
    assert '<p>Fit: <span class="weak">weak</span>; arm: T_ba.x' in page


def test_version_prints_pyproject_s_version() -> None:
    """``casadi-calib --version``: the command's name and pyproject.toml's version (read from
    the file here, not from the package), exit 0."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    (declared,) = [line.split("=", 1)[1].strip().strip('"') for line in text.splitlines()
                   if line.startswith("version =")]
    result = run_cli("--version")
    assert (result.returncode, result.stdout, result.stderr) == (
        0, f"casadi-calib {declared}\n", "")


def test_solve_writes_to_results_by_default(tmp_path: Path) -> None:
    """Without ``--out``, the result folders go under ``results/`` of the working folder (the
    default --help states), here for the zero-pose problem (no recording: milliseconds)."""
    result = run_cli("solve", str(PROBLEMS / "zero_pose.toml"), "--no-report", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]
    assert (tmp_path / "results" / "zero_pose" / "result.json").is_file()

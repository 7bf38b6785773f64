"""``casadi-calib verify``: an old calibration against a new recording of the same robot, of a
robot with its tool remounted, of a base whose Vicon model was re-created; suspect new fits and
bad old folders. Expected changes come from the simulator's truth and Pinocchio's ``log6`` of
the two result.json's transforms, not from the code under test."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.batch import run_batch
from casadi_calib.cli import main
from casadi_calib.pipeline import load_problem
from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.simulate.faults import Fault
from casadi_calib.simulate.scenarios import write_examples
from casadi_calib.verify.compare import compare

# one worker runs this module (--dist loadgroup): its fixture solves the old calibration once
pytestmark = pytest.mark.xdist_group("test_verify")

TOOL_MM = 3.0
ZERO_MM = 3.0


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The old calibration (seed 0, solved), and three new recordings: the same robot (seed
    1), its tool remounted by 3 mm (seed 2), its base's Vicon model re-created 3 mm off
    (seed 3)."""
    root = tmp_path_factory.mktemp("verify")
    out = {}
    for name, seed, fault in (
        ("old", 0, None), ("same", 1, None),
        ("tool", 2, Fault("tool_remounted", TOOL_MM * 1e-3, 0.0, seed=2)),
        ("zero", 3, Fault("vicon_model_recreated", ZERO_MM * 1e-3, 0.0, seed=3)),
    ):
        write_examples(["arm"], root / name, seed=seed, fault=fault)
        out[name] = root / name
    outcomes = run_batch([root / "old" / "arm.toml"], root / "results", report=False)
    assert [o.status for o in outcomes] == ["ok", "ok"]
    out["results"] = root / "results"
    return out


def _transform(entry: dict[str, Any]) -> pin.SE3:
    x, y, z, w = entry["quat_xyzw"]
    return pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), np.asarray(entry["xyz"]))


def _verify(lab: dict[str, Path], new: str, problem: str, capsys: Any) -> tuple[int, dict]:
    code = main(["verify", str(lab[new] / f"{problem}.toml"), "--against",
                 str(lab["results"] / problem), "--out", str(lab[new])])
    capsys.readouterr()
    return code, json.loads((lab[new] / "verify.json").read_text())


def test_holds_on_the_same_robots_new_recording(lab: dict[str, Path], capsys: Any) -> None:
    code, doc = _verify(lab, "same", "arm", capsys)
    assert (code, doc["status"], doc["moved"]) == (0, "holds", [])
    assert doc["format"] == "casadi_calib.verify/1" and doc["tolerance"] == {
        "position_mm": 0.5, "rotation_deg": 0.1}
    # each change is log6(T_old^-1 T_new) of the two results' transforms (Pinocchio)
    old = json.loads((lab["results"] / "arm" / "result.json").read_text())["estimates"]
    new = doc["new_fit"]["estimates"]
    for name in ("T_ba", "T_et"):
        d = pin.log6(_transform(old[name]).inverse() * _transform(new[name])).vector
        got = [c for c in doc["changes"] if c["estimate"] == name][:6]
        assert [c["component"] for c in got] == ["x", "y", "z", "rx", "ry", "rz"]
        assert np.allclose([c["change"] for c in got], d, rtol=0, atol=1e-12)
        for c, k in zip(got, ("x", "y", "z", "rx", "ry", "rz"), strict=True):
            assert c["sigma"] == pytest.approx(math.hypot(old[name]["std"][k],
                                                          new[name]["std"][k]), rel=1e-12)
    # the same robot: the old calibration explains the new recording
    ev = doc["evaluation"]
    assert ev["available"] and ev["status"] == "inside"
    assert ev["range"][0] < ev["chi2"] < ev["range"][1] and ev["dof"] == 6 * ev["samples"]
    html = (lab["same"] / "verify.html").read_text()
    figures = re.findall(r"<svg.*?</svg>", html, re.S)
    assert len(figures) == 6  # T_ba, T_et: translation, rotation; errors per sample: 2
    for figure in figures:
        ElementTree.fromstring(figure)  # well-formed


def test_the_old_recording_under_its_own_calibration_gives_its_residuals(
        lab: dict[str, Path], capsys: Any) -> None:
    # the old file against its own result: the evaluation's errors (Pinocchio's kinematics,
    # kinds/arm_verify.py) are the solve's residuals (the engine's CasADi residual), sample by
    # sample the same, so their RMS per component is result.json's rms_after
    code, doc = _verify(lab, "old", "arm", capsys)
    assert (code, doc["status"], doc["moved"]) == (0, "holds", [])
    assert doc["shared_inputs"] and "independent" in " ".join(doc["notes"])
    old = json.loads((lab["results"] / "arm" / "result.json").read_text())
    rms = old["solves"]["arm"]["residuals"]["tool"]["rms_after"]
    e = np.asarray(doc["evaluation"]["per_sample"]["error"])
    assert np.allclose(np.sqrt(np.mean(e**2, axis=0)), [rms[c] for c in
                       ("x", "y", "z", "rx", "ry", "rz")], rtol=1e-6, atol=1e-12)
    assert all(abs(c["change"]) < 1e-9 for c in doc["changes"])


def test_a_base_solved_from_the_old_recordings_leaves_its_error_out(
        lab: dict[str, Path], tmp_path: Path, capsys: Any) -> None:
    """The same robot's new arm recording with the old lab's base recordings (``[uses] base``
    the old base.toml): both results carry one zero-pose error, which cancels in T_ba's
    change. Its variance (the change's ``common``) is the base's own zero-pose variance seen
    through T_ba: for rz, the base's zero-pose rz variance from its result.json (the yaw
    turns T_ba's rz one to one; the tilt between the frames, a few mrad, and the known base
    height change it by far less than 1 %), in the old result (its result.json's
    ``uses_variances``) and in the new (the change's ``common``, ``sqrt(c_old c_new)``);
    the combined sigma is ``sqrt(s_old^2 - c_old + s_new^2 - c_new + (sqrt(c_old) -
    sqrt(c_new))^2)``; T_et carries none of it."""
    arm = lab["same"] / "arm_shared_base.toml"
    arm.write_text((lab["same"] / "arm.toml").read_text().replace(
        'base = "base.toml"', f'base = "{lab["old"] / "base.toml"}"'))
    code = main(["verify", str(arm), "--against", str(lab["results"] / "arm"), "--out",
                 str(lab["same"] / "shared")])  # a folder verify makes
    capsys.readouterr()
    doc = json.loads((lab["same"] / "shared" / "verify.json").read_text())
    assert (code, doc["status"], doc["shared_uses"]) == (0, "holds", {"base": True})
    assert any(n.startswith("[uses] base (base.toml) was solved from the same files as the "
                            "old result's: its error") for n in doc["notes"])
    base = json.loads((lab["results"] / "base" / "result.json").read_text())
    recorded = json.loads((lab["results"] / "arm" / "result.json").read_text())
    c_old = recorded["uses_variances"]["base"]
    changes = {c["estimate"] + "." + c["component"]: c for c in doc["changes"]}
    zero_rz = base["estimates"]["zero_pose"]["std"]["rz"] ** 2
    assert c_old["T_ba.rz"] == pytest.approx(zero_rz, rel=0.01)
    assert changes["T_ba.rz"]["common"] == pytest.approx(zero_rz, rel=0.01)
    for label, c in changes.items():
        if c["sigma"] is None or c["component"] not in ("x", "y", "z", "rx", "ry", "rz"):
            continue
        if label.startswith("T_et"):  # none of it: the fit's gain P H E is 0 there
            assert c["common"] <= 1e-12 * c["sigma_new"] ** 2
            assert c_old[label] <= 1e-12 * c["sigma_old"] ** 2
            continue
        co = c_old[label]
        cn = c["common"] ** 2 / co  # the new result's, from their covariance sqrt(co cn)
        expected = math.sqrt(max(c["sigma_old"] ** 2 - co, 0.0)
                             + max(c["sigma_new"] ** 2 - cn, 0.0)
                             + (math.sqrt(co) - math.sqrt(cn)) ** 2)
        assert c["sigma"] == pytest.approx(expected, rel=1e-9)
    # the old result's own record is what is used: 1.21 times it makes each covariance
    # sqrt(c_old c_new) 1.1 times as large, and takes twice the increase off s^2
    edited = tmp_path / "arm"
    shutil.copytree(lab["results"] / "arm", edited)
    recorded["uses_variances"]["base"] = {k: 1.21 * v for k, v in c_old.items()}
    (edited / "result.json").write_text(json.dumps(recorded))
    assert main(["verify", str(arm), "--against", str(edited), "--out",
                 str(tmp_path / "edited")]) == 0
    capsys.readouterr()
    again = {c["estimate"] + "." + c["component"]: c for c in json.loads(
        (tmp_path / "edited" / "verify.json").read_text())["changes"]}
    for label in ("T_ba.x", "T_ba.y", "T_ba.rz"):
        one, two = changes[label], again[label]
        assert two["common"] == pytest.approx(1.1 * one["common"], rel=1e-9)
        assert two["sigma"] ** 2 == pytest.approx(
            one["sigma"] ** 2 - 2 * (two["common"] - one["common"]), rel=1e-9)


def test_a_remounted_tool_drifts_naming_T_et(lab: dict[str, Path], capsys: Any) -> None:
    code, doc = _verify(lab, "tool", "arm", capsys)
    assert (code, doc["status"]) == (4, "drifted")
    assert "T_et.translation" in doc["moved"]
    assert not [m for m in doc["moved"] if m.startswith("T_ba")]
    assert "calibration.yaml" in doc["replace"] and "robot_calibrated.urdf" in doc["replace"]
    moved = {c["estimate"] + "." + c["component"]: c for c in doc["changes"]}
    t = moved["T_et.translation"]
    # the truth moved the tool by 3 mm; the estimate of the move is within 4 combined sigma
    assert abs(t["change"] - TOOL_MM * 1e-3) < 4 * t["sigma"]
    # the new recording under the old tool: far outside the noise's chi2 range
    assert doc["evaluation"]["status"] == "above"
    assert doc["evaluation"]["rms_mm"] > 1.0


def test_a_recreated_vicon_model_drifts_naming_the_zero_pose(lab: dict[str, Path],
                                                             capsys: Any) -> None:
    code, doc = _verify(lab, "zero", "base", capsys)
    assert (code, doc["status"]) == (4, "drifted")
    assert "zero_pose.translation" in doc["moved"]
    z = next(c for c in doc["changes"] if c["estimate"] == "zero_pose"
             and c["component"] == "translation")
    assert abs(z["change"] - ZERO_MM * 1e-3) < 4 * z["sigma"]
    assert "zero_pose.yaml" in doc["replace"]
    # the arm is verified with the new base solve: its frames did not move
    code, doc = _verify(lab, "zero", "arm", capsys)
    assert (code, doc["status"], doc["moved"]) == (0, "holds", [])


def test_suspect_when_the_new_fit_is_doubtful(lab: dict[str, Path], tmp_path: Path,
                                              capsys: Any) -> None:
    # a noise model ten times too small, judged alone (no unmodelled error to absorb it): the
    # new fit fails its own chi2 gate
    text = (lab["same"] / "arm.toml").read_text().replace(
        "[noise]", '[noise]\nsigma_position = 0.00003\nsigma_rotation = 0.0001\n'
        'model_error = "none"')
    problem = lab["same"] / "arm_tight.toml"
    problem.write_text(text.replace('name = "arm"', ""))
    code = main(["verify", str(problem), "--against", str(lab["results"] / "arm"), "--out",
                 str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 3 and "SUSPECT" in out
    assert json.loads((tmp_path / "verify.json").read_text())["status"] == "suspect"


def test_bad_old_folders_are_one_line_errors(lab: dict[str, Path], tmp_path: Path,
                                             capsys: Any) -> None:
    arm = str(lab["same"] / "arm.toml")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "result.json").write_text('{"format": "casadi_calib.result/1", "kind"')
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "result.json").write_text('{"format": "something/2"}')
    cases = [
        (tmp_path / "missing", "no such result folder"),
        (tmp_path, "result.json: missing"),
        (corrupt, "not valid JSON (line 1"),
        (foreign, "format 'something/2'"),
        (lab["results"] / "base", "of kind 'base', but"),
    ]
    for folder, message in cases:
        out = tmp_path / "out"
        out.mkdir(exist_ok=True)
        code = main(["verify", arm, "--against", str(folder), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 1, folder
        assert err.count("\n") == 1 and message in err and "Traceback" not in err
        assert not (out / "verify.json").exists()  # nothing partial on disk


def test_a_bad_tolerance_names_the_key_and_line(tmp_path: Path, lab: dict[str, Path],
                                                capsys: Any) -> None:
    text = (lab["same"] / "arm.toml").read_text() + "\n[verify]\ntolerance = { position = 1 }\n"
    problem = lab["same"] / "arm_badtol.toml"
    problem.write_text(text)
    code = main(["verify", str(problem), "--against", str(lab["results"] / "arm")])
    err = capsys.readouterr().err
    line = len(text.splitlines())
    assert code == 1 and f"arm_badtol.toml:{line}: verify.tolerance.position: unknown" in err
    problem.write_text((lab["same"] / "arm.toml").read_text()
                       + "\n[verify]\ntolerance = { position_mm = 0.2, rotation_deg = 0.05 }\n")
    assert load_problem(problem).verify.tolerance == Tolerance(0.2, 0.05)


def _entry(xyz: list[float], std: float) -> dict[str, Any]:
    return {"xyz": xyz, "quat_xyzw": [0.0, 0.0, 0.0, 1.0], "std": dict.fromkeys(
        ("x", "y", "z", "rx", "ry", "rz"), std)}


def test_thresholds_weak_recordings_and_held_components() -> None:
    tol = Tolerance(0.5, 0.1)
    old = {"T": _entry([0.0, 0.0, 0.0], 1e-4), "v": {"value": {"x": 1.0, "z": 0.3},
                                                    "std": {"x": 1e-3, "z": 0.0}, "unit": "m"}}
    # 0.4 mm along x: within the tolerance though 2.8 combined sigma of 0.141 mm
    new = {"T": _entry([4e-4, 0.0, 0.0], 1e-4), "v": {"value": {"x": 1.0006, "z": 0.3},
                                                     "std": {"x": 1e-3, "z": 0.0}, "unit": "m"}}
    got = {c.label: c for c in compare(["T", "v"], old, new, tol)}
    assert got["T.x"].change == pytest.approx(4e-4, abs=1e-15)
    assert got["T.x"].sigma == pytest.approx(math.sqrt(2) * 1e-4)
    assert not got["T.x"].moved and got["T.x"].threshold == pytest.approx(5e-4)
    assert got["T.translation"].change == pytest.approx(4e-4, abs=1e-15)
    # v.x: 0.6 mm is past the tolerance but not 3 sigma of 1.41 mm: not moved, and too weak
    assert not got["v.x"].moved and got["v.x"].too_weak
    assert got["v.x"].detectable == pytest.approx(3 * math.sqrt(2) * 1e-3)
    assert not got["v.z"].moved and got["v.z"].sigma == 0.0 and not got["v.z"].too_weak
    # 0.6 mm with 0.1 mm sigmas: moved
    new["T"] = _entry([6e-4, 0.0, 0.0], 1e-4)
    assert {c.label for c in compare(["T"], old, new, tol) if c.moved} == {"T.x",
                                                                          "T.translation"}
    # an undetermined component (None in result.json) is not compared
    new["T"]["std"]["y"] = None
    y = next(c for c in compare(["T"], old, new, tol) if c.component == "y")
    assert y.sigma is None and not y.moved


def test_fewest_poses_of_a_verification_recording() -> None:
    from casadi_calib.verify.plan import fewest_poses

    labels, units = ("T_ba.x", "T_et.rx", "dq.j1"), ("m", "rad", "rad")
    curve = {1: np.array([1e-3, 1e-3, 1.0]), 2: np.array([1e-4, 4e-4, 1.0]),
             3: np.array([1e-4, 2e-4, 1.0])}
    tol = Tolerance(0.5, 0.1)  # 5e-4 m, 1.745e-3 rad
    # old as good as new: 3 sqrt(2) s; k = 2: 4.2e-4 m and 1.70e-3 rad, both within
    v = fewest_poses(labels, units, curve, tol)
    assert v.poses == 2 and v.labels == ("T_ba.x", "T_et.rx")  # dq is not verified
    assert v.detectable[2] == pytest.approx([3 * math.sqrt(2) * 1e-4, 3 * math.sqrt(2) * 4e-4])
    assert v.limiting[1] == "T_ba.x"
    # an old T_ba.x of 0.2 mm: 3 hypot(0.2, 0.1) mm = 0.67 mm > 0.5 mm at any k
    v = fewest_poses(labels, units, curve, tol, {"T_ba.x": 2e-4, "T_et.rx": 0.0})
    assert v.poses is None and v.detectable[3][0] == pytest.approx(3 * math.hypot(2e-4, 1e-4))


def test_plan_verify_writes_the_fewest_poses(tmp_path: Path, capsys: Any) -> None:
    yaml = pytest.importorskip("yaml")
    path = tmp_path / "plan.toml"
    path.write_text('kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n[[constraints]]\n'
                    'target = "T_ba.z"\nequals = 0.55\n[noise]\nsigma_position = 0.00005\n'
                    "sigma_rotation = 0.0002\n[verify]\ntolerance = { position_mm = 0.25 }\n"
                    "[plan]\nposes = 6\nhome = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]\n"
                    "span = 0.5\ncandidates = 300\n")
    assert main(["plan", str(path), "--out", str(tmp_path / "out"), "--verify"]) == 0
    text = capsys.readouterr().out
    k = next(int(line.split()[0]) for line in text.splitlines() if "<- fewest" in line)
    doc = yaml.safe_load((tmp_path / "out" / "poses.yaml").read_text())
    assert len(doc["poses"]) == k
    # the written poses' predicted sigmas detect the tolerance (0.25 mm), the old sigma taken
    # equal to the new
    for label, entry in doc["predicted_std"].items():
        if label.startswith(("T_ba", "T_et")):
            limit = 0.25 if entry["unit"] == "mm" else 0.1
            assert 3 * math.sqrt(2) * entry["value"] <= limit + 1e-9, label


def test_plan_verify_folds_in_the_old_result_s_base_error(
        lab: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: Any) -> None:
    """``plan --verify --against``: the planned arm sigmas leave out the base's zero-pose
    error, which the old result recorded (result.json's ``uses_variances``, ``c``). A plan
    that uses the old base's files (the same sha256) cancels it, ``s_old^2 - c``; one that
    uses a base solved from other recordings adds a new one as large, ``s_old^2 + c`` (the
    old result's numbers, by hand)."""
    import casadi_calib.verify.plan as verify_plan

    seen: list[dict[str, Any]] = []
    real = verify_plan.fewest_poses

    def spy(*args: Any) -> Any:
        seen.append(dict(args[4]))
        return real(*args)

    monkeypatch.setattr(verify_plan, "fewest_poses", spy)
    for name, base in (("shared", lab["old"] / "base.toml"), ("apart", lab["same"] / "base.toml")):
        path = tmp_path / f"plan_{name}.toml"
        path.write_text(f'kind = "arm"\n[uses]\nbase = "{base}"\n[robot]\n'
                        'urdf = "bundled:mobile_ur10"\n[noise]\nsigma_position = 0.0003\n'
                        "sigma_rotation = 0.001\n[verify]\ntolerance = { position_mm = 50, "
                        "rotation_deg = 5 }\n[plan]\nposes = 2\n"
                        "home = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]\nspan = 0.5\n"
                        "candidates = 40\n")
        assert main(["plan", str(path), "--out", str(tmp_path / name), "--verify",
                     "--against", str(lab["results"] / "arm")]) == 0
    capsys.readouterr()
    old = json.loads((lab["results"] / "arm" / "result.json").read_text())
    c = old["uses_variances"]["base"]
    shared, apart = seen[0], seen[-1]
    for block in ("T_ba", "T_et"):
        for comp, s in old["estimates"][block]["std"].items():
            label = f"{block}.{comp}"
            assert shared[label] == pytest.approx(math.sqrt(max(s * s - c[label], 0.0)),
                                                  rel=1e-12, abs=1e-15)
            assert apart[label] == pytest.approx(math.sqrt(s * s + c[label]), rel=1e-12)
    # c is the base's zero-pose variance seen through T_ba (rz: its own, one to one)
    base = json.loads((lab["results"] / "base" / "result.json").read_text())
    assert c["T_ba.rz"] == pytest.approx(base["estimates"]["zero_pose"]["std"]["rz"] ** 2,
                                         rel=0.01)


def test_an_old_unmodelled_error_counts_and_an_unwritable_out_loses_no_verdict(
        lab: dict[str, Path], tmp_path: Path, capsys: Any) -> None:
    # an old result with an unmodelled error of 1 mm / 0.1 deg per sample (result.json's
    # solves.arm.model_error, as the arm writes it when it estimates one)

    old = tmp_path / "arm"
    shutil.copytree(lab["results"] / "arm", old)
    doc = json.loads((old / "result.json").read_text())
    doc["solves"]["arm"]["model_error"] = {"tool": {
        "names": ["position", "rotation"], "units": ["m", "rad"],
        "sigma": [1e-3, math.radians(0.1)], "source": "estimated"}}
    (old / "result.json").write_text(json.dumps(doc))
    blocker = tmp_path / "no"
    blocker.write_text("a file where --out's parent would be")
    missing = blocker / "such"
    code = main(["verify", str(lab["same"] / "arm.toml"), "--against", str(old), "--out",
                 str(missing), "--json"])
    captured = capsys.readouterr()
    assert code == 1 and captured.err.count("\n") == 1 and "not written" in captured.err
    got = json.loads(captured.out)  # the verdict is printed all the same
    assert got["status"] == "holds" and got["old"]["model_error"]["arm"]["tool"]["sigma"][0] == 1e-3
    ev = got["evaluation"]
    assert ev["model_error"] == {"position_m": 1e-3, "rotation_rad": math.radians(0.1)}
    # each sample's position variance has the 3 (1 mm)^2 of the unmodelled error on top of
    # the noise's (0.1 mm per axis at most here): sqrt(3) mm <= expected < 1.80 mm
    assert math.sqrt(3) <= ev["expected_mm"] < 1.80
    assert ev["status"] == "below"  # residuals of noise only, against a 1 mm error
    assert not missing.exists()


def test_verify_skips_the_held_out_fits_that_solve_keeps(
        lab: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    # solve (run_batch, the lab's old result): the arm's leave-one-window-out and the base's
    # held-out drives and headings are in result.json
    for problem, solves in (("arm", {"arm": "leave-one-window-out"}),
                            ("base", {"yaw": "leave-one-drive-out",
                                      "centre": "leave-one-window-out"})):
        doc = json.loads((lab["results"] / problem / "result.json").read_text())["validation"]
        for name, method in solves.items():
            entry = doc if len(solves) == 1 else doc[name]
            assert entry["method"] == method and entry["per_sample"], (problem, name)
    # verify compares estimates only: none of the held-out fits runs, for the arm nor for the
    # base it uses, and its re-estimate says why it has no validation
    from casadi_calib.calibrations.validation import NOT_ASKED, NotValidated
    from casadi_calib.kinds import arm, base_centre, base_yaw
    from casadi_calib.verify.run import verify_problem

    def refused(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a held-out fit in verify")

    for module, name in ((arm, "validate_arm"), (base_yaw, "held_out_yaw"),
                         (base_centre, "held_out_centre")):
        monkeypatch.setattr(module, name, refused)
    v = verify_problem(load_problem(lab["same"] / "arm.toml"), lab["results"] / "arm")
    assert v.status == "holds"
    assert v.solved.validation == {"arm": NotValidated(NOT_ASKED)}


CLUSTER = ("r_e_tool_a", "r_e_tool_b", "r_e_tool_c", "r_e_tool_d")


def test_the_arm_compares_every_marker_offset_of_either_result() -> None:
    # the arm's verified estimates and a cluster's markers, of the old or the new result
    from casadi_calib.kinds import kind_named

    arm = kind_named("arm")
    assert arm.verified_in({"T_ba": {}, "r_e_tool_a": {}, "r_e_me": {}},
                           {"T_ba": {}, "r_e_tool_b": {}, "r_w_bw": {}}) == (
        "T_ba", "T_et", "r_e_me", "r_e_tool_a", "r_e_tool_b")
    assert kind_named("base").verified_in({"r_e_x": {}}, {}) == (
        "theta_vb", "r_v_bv", "zero_pose")


@pytest.mark.slow  # ~15 s on a loaded machine: the old cluster's solve (with its 10 folds)
def test_verify_compares_each_marker_offset_of_a_cluster(tmp_path: Path, capsys: Any) -> None:
    """A marker cluster (issue 27, ``tool_markers``) verified with a second recording of the
    same robot: holds, with T_ba and each marker's offset ``r_e_<name>`` compared as result.json
    states them (the change new - old of the two documents' values, the combined sigma of
    their 1-sigma); an old offset 2 mm off along x is named as moved."""
    from casadi_calib.simulate.layouts import T0_NS, write_layout
    from casadi_calib.simulate.markers import write_marker_cluster

    write_layout("marker_cluster", tmp_path)
    new = write_marker_cluster(tmp_path, seed=1, name="cluster_later",
                               start_ns=T0_NS + 3600 * 10**9)
    (outcome,) = run_batch([tmp_path / "marker_cluster.toml"], tmp_path / "results",
                           report=False)
    assert outcome.status == "ok", outcome.error
    against = tmp_path / "results" / "marker_cluster"
    code = main(["verify", str(new), "--against", str(against), "--out", str(tmp_path)])
    capsys.readouterr()
    doc = json.loads((tmp_path / "verify.json").read_text())
    assert (code, doc["status"], doc["moved"]) == (0, "holds", [])
    old = json.loads((against / "result.json").read_text())["estimates"]
    new_estimates = doc["new_fit"]["estimates"]
    for name in CLUSTER:
        got = {c["component"]: c for c in doc["changes"] if c["estimate"] == name}
        assert list(got) == ["x", "y", "z", "translation"], name
        for k in "xyz":
            c = got[k]
            assert c["unit"] == "m" and c["tolerance"] == pytest.approx(0.5e-3, rel=1e-12)
            assert c["change"] == pytest.approx(
                new_estimates[name]["value"][k] - old[name]["value"][k], rel=0, abs=1e-15)
            assert c["sigma"] == pytest.approx(math.hypot(
                old[name]["std"][k], new_estimates[name]["std"][k]), rel=1e-12)
    # the old result's tool_b 2 mm off along x: that offset, and no other estimate, moved
    shifted = json.loads(json.dumps(old))
    shifted["r_e_tool_b"]["value"]["x"] -= 2e-3
    from casadi_calib.kinds import kind_named

    moved = [c.label for c in compare(kind_named("arm").verified_in(shifted, new_estimates),
                                      shifted, new_estimates, Tolerance(0.5, 0.1)) if c.moved]
    assert moved == ["r_e_tool_b.x", "r_e_tool_b.translation"]

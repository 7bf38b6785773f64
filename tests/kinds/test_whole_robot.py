"""``kind = "whole_robot"`` (kinds/whole_robot.py) on the bundled recordings: through
``load_problem`` / ``solve_problem`` and the command's result folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from scipy import stats

from casadi_calib.errors import CalibError
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.records.exports import Exports

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "problems"


@pytest.fixture
def doc(bundled_solved: tuple[Path, dict[str, Any]]) -> dict[str, Any]:
    """whole_robot's result.json of the bundled problems solved by the command (conftest)."""
    return dict(json.loads((bundled_solved[0] / "whole_robot" / "result.json").read_text()))


def _T_vb(theta: float, r: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.utils.rpyToMatrix(0.0, 0.0, theta)
    T[:3, 3] = r
    return T


def _matrix(estimate: dict[str, Any]) -> np.ndarray:
    return np.array(estimate["matrix"], dtype=float)


def test_the_joint_estimates_are_the_truth_within_4_sigma(doc: dict[str, Any]) -> None:
    _truth_within_4_sigma(doc)


def _truth_within_4_sigma(doc: dict[str, Any]) -> None:
    truth = json.loads((PROBLEMS / "whole_robot.truth.json").read_text())["expected"]
    assert doc["status"] == "ok" and doc["kind"] == "whole_robot"
    e = doc["estimates"]
    assert abs(e["theta_vb"]["value"] - truth["theta_vb"]) < 4 * e["theta_vb"]["std"]
    for i, c in enumerate("xy"):
        assert abs(e["r_v_bv"]["value"][c] - truth["r_v_bv"][i]) < 4 * e["r_v_bv"]["std"][c]
    for name in ("T_ba", "T_et"):
        err = pin.log6(np.linalg.inv(np.array(e[name]["matrix"])) @ np.asarray(truth[name]))
        std = np.array([e[name]["std"][c] for c in ("x", "y", "z", "rx", "ry", "rz")])
        free = std > 0  # T_ba.z is held by the file's constraint
        assert np.all(np.abs(err.vector[free]) < 4 * std[free]), (name, err.vector / std)


def test_the_zero_pose_covariances_are_the_joint_covariance_carried_by_differences(
        doc: dict[str, Any]) -> None:
    _zero_pose_by_differences(doc)


def _zero_pose_by_differences(doc: dict[str, Any]) -> None:
    """``Z = T_vb(theta, r)^-1`` (no zero pose active while recording): its derivative by
    central differences of Pinocchio's log6 (step 1e-7, truncation ~1e-14), times the joint
    covariance (result.json's ``covariance``), against the zero pose's 1-sigma and its
    cross-covariances with T_ba and T_et (``zero_pose_T_ba``, ``zero_pose_T_et``)."""
    e = doc["estimates"]
    labels = e["covariance"]["labels"]
    P = np.array([[np.nan if v is None else v for v in row]
                  for row in e["covariance"]["matrix"]])
    theta = e["theta_vb"]["value"]
    r = np.array([e["r_v_bv"]["value"][c] for c in "xyz"])
    Z = np.linalg.inv(_T_vb(theta, r))
    h = 1e-7

    def xi(d: np.ndarray) -> np.ndarray:
        moved = np.linalg.inv(_T_vb(theta + d[0], r + np.r_[d[1], d[2], 0.0]))
        return np.asarray(pin.log6(np.linalg.inv(Z) @ moved).vector)

    G = np.column_stack([(xi(h * u) - xi(-h * u)) / (2 * h) for u in np.eye(3)])
    base = [labels.index(c) for c in ("theta.theta_vb", "r_v_bv.x", "r_v_bv.y")]
    zero_std = np.sqrt(np.diag(G @ P[np.ix_(base, base)] @ G.T))
    got_std = np.array([e["zero_pose"]["std"][c] for c in ("x", "y", "z", "rx", "ry", "rz")],
                       dtype=float)
    np.testing.assert_allclose(got_std[zero_std > 0], zero_std[zero_std > 0], rtol=1e-6)
    largest = 0.0
    for name in ("T_ba", "T_et"):
        cross = np.zeros((3, 6))
        std = np.zeros(6)
        for j, c in enumerate(("x", "y", "z", "rx", "ry", "rz")):
            if f"{name}.{c}" in labels:
                col = labels.index(f"{name}.{c}")
                cross[:, j], std[j] = P[base, col], np.sqrt(P[col, col])
        expected = G @ cross
        got = _matrix(e[f"zero_pose_{name}"])
        assert e[f"zero_pose_{name}"]["rows"] == "zero_pose"
        scale = np.outer(np.where(zero_std > 0, zero_std, 1.0), np.where(std > 0, std, 1.0))
        np.testing.assert_allclose(got / scale, expected / scale, rtol=0, atol=1e-6)
        largest = max(largest, float(np.max(np.abs(got / scale))))
    assert largest > 0.3  # the base's error does reach the arm's frames: one NLP


def test_its_files_are_the_union_of_the_base_and_arm_files(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    out = bundled_solved[0]
    files = {p.name for p in (out / "whole_robot").iterdir()} - {"report.html", "result.json"}
    assert files == ({p.name for p in (out / "base").iterdir()}
                     | {p.name for p in (out / "arm").iterdir()}) - {"report.html",
                                                                     "result.json"}
    yaml = (out / "whole_robot" / "calibration.yaml").read_text()
    assert all(f"{name}:" in yaml for name in ("T_vb", "T_ba", "T_et"))


@pytest.mark.parametrize(("edit", "message"), [
    (('kinematics', '[options]\nkinematics = "offsets"\n'), 'has kinematics = "offsets"'),
    (('kinematics', '[options]\nmode = "T_et"\n'),
     ': uses.arm: the joint problem takes an arm\'s frames from static poses with joints and a '
     'URDF; arm.toml has mode = "T_et": solve it on its own$'),
    (('uses', ''), "must use the base problem base.toml"),
])
def test_an_arm_it_cannot_take_is_one_clear_error_before_any_solve(
        tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    for f in ("base.toml", "arm.toml", "whole_robot.toml"):
        shutil.copy(PROBLEMS / f, tmp_path / f)
    shutil.copytree(PROBLEMS / "recordings", tmp_path / "recordings")
    arm = (tmp_path / "arm.toml").read_text()
    if edit[0] == "kinematics":
        arm = arm.replace("[noise]", edit[1] + "\n[noise]", 1) if "[options]" not in arm else \
            arm.replace("[options]", edit[1].rstrip("\n"), 1)
    else:
        arm = arm.replace('[uses]\nbase = "base.toml"\n', "")
    (tmp_path / "arm.toml").write_text(arm)
    spec = load_problem(tmp_path / "whole_robot.toml")
    with pytest.raises(CalibError, match=message) as err:
        solve_problem(spec, uses={"base": Exports(), "arm": Exports()})
    assert "\n" not in str(err.value)


def test_each_recording_is_gated_at_the_joint_solution_as_in_its_own_solve(
        bundled_solved: tuple[Path, dict[str, Any]], doc: dict[str, Any]) -> None:
    _gated_as_in_own_solves(bundled_solved[0], doc)


def _gated_as_in_own_solves(out: Path, doc: dict[str, Any]) -> None:
    """Per recording: the same dof and range as its own solve's result.json, status ok; the
    base's recordings' chi2 at the joint solution within 1 % of their own solves' (the joint
    fit moves the base by a fraction of its sigma: the arm's recording does not move it). The
    arm's, through the still base's one pose (``[options] base = "still"``, the default) and
    weighted by the tool's own noise, is another statistic of the same distribution: inside
    the range; and the still base's windows about that pose are gated on their own: dof
    ``6 (W - 1)``, the chi-square's 99.9 % range (scipy; the base noise estimated on many
    degrees of freedom: within 2 % of it)."""
    own = {"drive": ("base", "yaw"), "rotation": ("base", "centre"), "arm": ("arm", "arm")}
    fits = {f["recording"]: f for f in doc["estimates"]["recordings"]}
    assert set(fits) == {*own, "arm base"}
    for recording, (problem, solve) in own.items():
        seq = json.loads((out / problem / "result.json").read_text())["solves"][solve]
        f = fits[recording]
        assert f["status"] == "ok" and f["dof"] == seq["degrees_of_freedom"], recording
        if recording != "arm":
            assert abs(f["chi2"] - seq["chi2"]) < 0.01 * seq["chi2"], (recording, f, seq["chi2"])
        np.testing.assert_allclose(f["chi2_range"], seq["chi2_range"], rtol=1e-12)
        assert seq["chi2_range"][0] < f["chi2"] < seq["chi2_range"][1], (recording, f)
    windows = json.loads((out / "arm" / "result.json").read_text())["samples"]["arm"]["count"]
    still = fits["arm base"]
    assert still["status"] == "ok" and still["dof"] == 6 * (windows - 1)
    np.testing.assert_allclose(still["chi2_range"], stats.chi2.ppf([5e-4, 1 - 5e-4],
                                                                   still["dof"]), rtol=0.02)
    assert still["chi2_range"][0] < still["chi2"] < still["chi2_range"][1]


LOSS = "each recording keeps its own problem's robust loss: set it in the base's or the arm's file"


@pytest.mark.parametrize(("text", "message"), [
    ('[uses]\nbase = "{base}"\n',
     ':2: uses.arm: a whole_robot problem names its arm problem: [uses] arm = "arm.toml"'),
    ('[uses]\narm = "{arm}"\n',
     ':2: uses.base: a whole_robot problem names its base problem: [uses] base = "base.toml"'),
    ('[uses]\nbase = "{base}"\narm = "{arm}"\n[noise]\nloss = "huber"\n',
     f":6: noise.loss: {LOSS}"),
    ('[uses]\nbase = "{base}"\narm = "{arm}"\n[noise]\nloss_scale = 2.0\n',
     f":6: noise.loss_scale: {LOSS}"),
    ('[uses]\nbase = "{base}"\narm = "{base}"\n',
     ":4: uses.arm: base.toml is a base problem, expected arm"),
    ('[uses]\nbase = "{base}"\narm = "{arm}"\n[options]\nbase = "rocking"\n',
     ":6: options.base: expected one of still, per_window, got 'rocking'"),
])
def test_a_file_it_cannot_read_is_one_line_naming_the_key(
        tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "whole_robot.toml"
    path.write_text('kind = "whole_robot"\n' + text.format(base=PROBLEMS / "base.toml",
                                                           arm=PROBLEMS / "arm.toml"))
    with pytest.raises(CalibError) as err:
        load_problem(path)
    assert str(err.value) == f"{path}{message}"


def test_the_base_model_is_read_from_options(tmp_path: Path) -> None:
    """``[options] base``: "still" unless the file says "per_window"."""
    path = tmp_path / "whole_robot.toml"
    text = (f'kind = "whole_robot"\n[uses]\nbase = "{PROBLEMS / "base.toml"}"\n'
            f'arm = "{PROBLEMS / "arm.toml"}"\n')
    path.write_text(text)
    assert load_problem(path).options.base == "still"
    path.write_text(text + '[options]\nbase = "per_window"\n')
    assert load_problem(path).options.base == "per_window"


"""kinds/zero_pose.py in process on the bundled zero_pose.toml (no recording: the tool's
``T_vr`` from CAD): vicon_bridge's zero pose ``T_wv^0 = T_vr^-1 Z_0`` (note sec. 2) against
the inverse scipy computes from the file's numbers (read with tomllib, not the package's
parser) and the simulator's expected one, in m and quaternion (x, y, z, w); its sigma
unknown, not zero; the headline in mm; the files written; the frame entry; an active zero
pose; a zero pose re-written from a base problem's exports (a stand-in), whose sigma it
keeps; and the texts of a base problem that gives none and of the example."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import ZeroPose
from casadi_calib.calibrations.validation import NotValidated
from casadi_calib.errors import ProblemError, SpecError
from casadi_calib.kinds import zero_pose
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.pipeline import load_problem

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
FILE = tomllib.loads((PROBLEMS / "zero_pose.toml").read_text())
EXPECTED = np.asarray(
    json.loads((PROBLEMS / "zero_pose.truth.json").read_text())["expected"]["zero_pose"])
"""The zero pose ``casadi-calib simulate`` wrote as what the problem should find (4x4)."""
EXACT = 1e-12
"""Straight arithmetic on numbers of order 1 (a quaternion to a rotation, one inverse)."""


def _pose(xyz: Any, quat_xyzw: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    T[:3, 3] = xyz
    return T


T_VR = _pose(FILE["options"]["T_vr"]["xyz"], FILE["options"]["T_vr"]["quat_xyzw"])


def _estimate_matrix(est: Any) -> np.ndarray:
    return _pose(est.position, est.orientation_xyzw)


@pytest.fixture
def solved() -> Any:
    """zero_pose.toml solved for each test (a few ms: no recording)."""
    return zero_pose.KIND.solve(load_problem(PROBLEMS / "zero_pose.toml"), {}, [])


def test_the_zero_pose_is_the_inverse_of_t_vr(solved: Any) -> None:
    """``Z = T_vr^-1`` (no zero pose active): position in m, a unit quaternion (x, y, z, w),
    as scipy inverts the file's numbers and as the simulator expected; exported whole; its
    six sigmas unknown (None; NaN in the export), since numbers from CAD carry none."""
    want = np.linalg.inv(T_VR)
    np.testing.assert_allclose(want, EXPECTED, atol=EXACT)
    est = solved.estimates
    assert isinstance(est, zero_pose.ZeroPoseEstimates)
    z = est.zero_pose
    np.testing.assert_allclose(z.position, want[:3, 3], atol=EXACT)
    assert np.linalg.norm(z.orientation_xyzw) == pytest.approx(1.0, abs=EXACT)
    np.testing.assert_allclose(_estimate_matrix(z), want, atol=EXACT)
    assert z.std == (None,) * 6
    exported = solved.exports
    assert isinstance(exported, BaseExports)
    assert exported.zero_pose is not None
    np.testing.assert_allclose(exported.zero_pose.T, want, atol=EXACT)
    assert exported.zero_pose.covariance.shape == (6, 6)
    assert np.all(np.isnan(exported.zero_pose.covariance))
    assert exported.active_zero_pose is None and exported.yaw is None


def test_the_record_says_what_users_read(solved: Any, tmp_path: Path) -> None:
    """The headline's position in mm (to its 0.1 mm); the reason there is no validation; the
    frame entry names the file's subject and segment; zero_pose.yaml holds the pose for
    ``rosparam load`` and zero_pose.launch is written."""
    want = np.linalg.inv(T_VR)
    headline = solved.estimates.headline()
    assert headline.startswith("zero pose xyz [") and headline.endswith("] mm")
    xyz = [float(v) for v in re.findall(r"[-+]\d+\.\d", headline)]
    np.testing.assert_allclose(xyz, 1e3 * want[:3, 3], atol=0.05)
    ((name, check),) = solved.validation.items()
    assert name == "zero_pose" and isinstance(check, NotValidated)
    assert check.reason == ("no recording: the zero pose follows from a given T_vr or a used "
                            "problem")
    assert check.reason_last
    subject, segment = FILE["outputs"]["vicon_subject"], FILE["outputs"]["vicon_segment"]
    frame = solved.frames["zero_pose"]
    assert (frame.vicon_subject, frame.vicon_segment) == (subject, segment)
    assert frame.meaning == f"vicon_bridge's zero pose T_wv^0 of {subject}/{segment} (note sec. 2)"
    assert [name for name, _ in solved.writers] == ["zero_pose.yaml", "zero_pose.launch"]
    for name, write in solved.writers:
        write(tmp_path / name)
    doc = yaml.safe_load((tmp_path / "zero_pose.yaml").read_text())
    text = json.dumps(doc)
    assert subject in text
    numbers = [float(v) for v in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", text)]
    for value in want[:3, 3]:
        assert any(abs(n - value) < EXACT for n in numbers), (value, numbers)
    assert (tmp_path / "zero_pose.launch").read_text().strip()


def test_an_active_zero_pose_is_composed(tmp_path: Path) -> None:
    """``T_vr`` determined under vicon_bridge's zero pose ``Z_0``: the zero pose to set is
    ``T_vr^-1 Z_0`` (note sec. 2), by scipy."""
    xyz, quat = [0.1, -0.2, 0.05], [0.0, 0.0, float(np.sin(0.15)), float(np.cos(0.15))]
    path = tmp_path / "z.toml"
    path.write_text((PROBLEMS / "zero_pose.toml").read_text().replace(
        "\n[outputs]", f"active_zero_pose = {{ xyz = {xyz}, quat_xyzw = {quat} }}\n\n[outputs]"))
    solved = zero_pose.KIND.solve(load_problem(path), {}, [])
    want = np.linalg.inv(T_VR) @ _pose(xyz, quat)
    np.testing.assert_allclose(_estimate_matrix(solved.estimates.zero_pose), want, atol=EXACT)
    np.testing.assert_allclose(solved.exports.zero_pose.T, want, atol=EXACT)


def _uses_base(tmp_path: Path) -> Any:
    """A zero_pose problem re-writing base.toml's zero pose, read by the package's parser."""
    (tmp_path / "base.toml").write_text(
        (PROBLEMS / "base.toml").read_text().replace('"recordings/', f'"{PROBLEMS}/recordings/'))
    path = tmp_path / "u.toml"
    path.write_text('kind = "zero_pose"\n[uses]\nbase = "base.toml"\n'
                    '[outputs]\nvicon_subject = "robot"\nvicon_segment = "base_link"\n')
    return load_problem(path)


def test_a_base_problem_s_zero_pose_is_rewritten_with_its_sigma(tmp_path: Path) -> None:
    """With ``[uses] base`` the base problem's zero pose is written as it is (a stand-in
    exports it, as a worker would send it), its sigmas the square roots of its covariance's
    diagonal (m, rad), under this file's subject and segment."""
    T = _pose([0.04, -0.025, -0.32], Rotation.from_euler("z", 0.035).as_quat())
    cov = np.diag([1e-6, 4e-6, 9e-6, 1e-8, 4e-8, 9e-8])
    used = ZeroPose(T, cov)
    solved = zero_pose.KIND.solve(_uses_base(tmp_path), {"base": BaseExports(zero_pose=used)}, [])
    z = solved.estimates.zero_pose
    np.testing.assert_allclose(_estimate_matrix(z), T, atol=EXACT)
    np.testing.assert_allclose(z.std, [1e-3, 2e-3, 3e-3, 1e-4, 2e-4, 3e-4], rtol=EXACT)
    assert solved.exports.zero_pose is used
    assert solved.frames["zero_pose"].vicon_subject == "robot"
    assert solved.frames["zero_pose"].vicon_segment == "base_link"
    assert [name for name, _ in solved.writers] == ["zero_pose.yaml", "zero_pose.launch"]
    assert isinstance(solved.validation["zero_pose"], NotValidated)


def test_a_base_problem_without_a_zero_pose_is_refused(tmp_path: Path) -> None:
    """A base problem without ``[uses] yaw`` has no zero pose: the error says so and why."""
    spec = _uses_base(tmp_path)
    with pytest.raises(ProblemError) as caught:
        zero_pose.KIND.solve(spec, {"base": BaseExports()}, [])
    assert str(caught.value) == (f"{spec.path}: [uses] base: {spec.uses['base']} gives no zero "
                                 "pose (it needs [uses] yaw)")


def test_the_active_zero_pose_is_the_base_problem_s_with_uses_base(tmp_path: Path) -> None:
    """An ``active_zero_pose`` of its own next to ``[uses] base`` is refused at the key: the
    base problem's applies."""
    spec = _uses_base(tmp_path)
    path = spec.path
    path.write_text(path.read_text().replace(
        "[outputs]", "[options]\nactive_zero_pose = { xyz = [0.0, 0.0, 0.0], "
        "quat_xyzw = [0.0, 0.0, 0.0, 1.0] }\n[outputs]"))
    with pytest.raises(SpecError) as caught:
        load_problem(path)
    assert str(caught.value).endswith(
        "options.active_zero_pose: with [uses] base, the base problem's own active zero pose "
        "applies")


def test_the_example_is_the_tool_s_zero_pose_problem(tmp_path: Path) -> None:
    """``casadi-calib simulate``'s text reads back as a zero_pose problem of the tool model
    (no recording) whose solve gives the simulator's expected zero pose."""
    path = tmp_path / "zero_pose.toml"
    path.write_text(zero_pose.KIND.example.problem({}, {}, ""))
    spec = load_problem(path)
    assert spec.kind == "zero_pose" and spec.bags == {} and "base" not in spec.uses
    names = spec.output_options
    assert (names.vicon_subject, names.vicon_segment) == ("tool", "tool")
    solved = zero_pose.KIND.solve(spec, {}, [])
    np.testing.assert_allclose(_estimate_matrix(solved.estimates.zero_pose), EXPECTED,
                               atol=EXACT)


EXACTLY_ONE = ("options.T_vr: give the model's calibrated pose [options] T_vr = { xyz, "
               "quat_xyzw } or [uses] base, exactly one")


def test_t_vr_or_uses_base_exactly_one(tmp_path: Path) -> None:
    """Neither a ``T_vr`` nor ``[uses] base``, or both: refused at ``options.T_vr`` (at its
    line when the file has one), with the two ways to give the pose."""
    neither = tmp_path / "none.toml"
    neither.write_text('kind = "zero_pose"\n')
    with pytest.raises(SpecError) as caught:
        load_problem(neither)
    assert str(caught.value) == f"{neither}: {EXACTLY_ONE}"
    _uses_base(tmp_path)  # base.toml beside it
    both = tmp_path / "both.toml"
    text = (PROBLEMS / "zero_pose.toml").read_text() + '\n[uses]\nbase = "base.toml"\n'
    both.write_text(text)
    line = text.splitlines().index("[options]") + 3  # the T_vr line after the comment
    assert text.splitlines()[line - 1].startswith("T_vr = ")
    with pytest.raises(SpecError) as caught:
        load_problem(both)
    assert str(caught.value) == f"{both}:{line}: {EXACTLY_ONE}"

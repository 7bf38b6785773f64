"""The arm from the controller's flange poses (kinds/arm_flange.py, io/flange.py,
simulate/flange.py): the ``flange`` layout solved without joints or URDF gives what its joints
and URDF give on the same recording; the keys' one-line errors; the flange noise's term."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.cli import main
from casadi_calib.errors import SpecError
from casadi_calib.io.flange import flange_covariance
from casadi_calib.kinds.arm_flange import NO_URDF_NOTE
from casadi_calib.pipeline import load_problem
from casadi_calib.simulate.flange import write_flange

# one worker runs this module (--dist loadgroup): its fixture solves the flange poses once
pytestmark = pytest.mark.xdist_group("test_arm_kind_flange")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("flange")
    write_flange(out, joints=True)
    return out


@pytest.fixture(scope="module")
def solved(recording: Path) -> tuple[int, Path]:
    code = main(["solve", str(recording / "flange.toml"), str(recording / "flange_joints.toml"),
                 "--out", str(recording / "results"), "--no-report"])
    return code, recording / "results"


@pytest.mark.slow  # the module's recording (16k messages) and two solves: 10-16 s
def test_flange_poses_solve_as_joints_and_urdf(solved: tuple[int, Path],
                                               recording: Path) -> None:
    """The flange poses are the URDF's FK of the recorded joints (to float rounding): the same
    static windows, so the same T_ba and T_et to 1e-9 and the same 1-sigma; both at the truth
    within 4 sigma; calibration.yaml and the launch files written, no URDF outputs."""
    code, out = solved
    assert code == 0
    flange = json.loads((out / "flange" / "result.json").read_text())
    joints = json.loads((out / "flange_joints" / "result.json").read_text())
    truth = json.loads((recording / "flange.truth.json").read_text())
    assert flange["samples"]["arm"]["count"] == joints["samples"]["arm"]["count"] == 12
    for name in ("T_ba", "T_et"):
        T_f = np.asarray(flange["estimates"][name]["matrix"])
        T_j = np.asarray(joints["estimates"][name]["matrix"])
        np.testing.assert_allclose(np.asarray(lie.se3_log(np.linalg.inv(T_j) @ T_f)).ravel(),
                                   0.0, atol=1e-9)
        components = ("x", "y", "z", "rx", "ry", "rz")
        std_f = np.array([flange["estimates"][name]["std"][c] for c in components])
        std_j = np.array([joints["estimates"][name]["std"][c] for c in components])
        np.testing.assert_allclose(std_f, std_j, rtol=1e-6)
        z = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name])) @ T_f)).ravel()
        assert np.all(np.abs(z) < 4 * std_f), (name, z / std_f)
    files = sorted(p.name for p in (out / "flange").iterdir())
    assert files == ["calibration.yaml", "result.json", "static_transforms.launch",
                     "static_transforms.launch.py"]
    warnings = [w for w in flange["warnings"] if NO_URDF_NOTE in w]
    assert len(warnings) == 1
    assert flange["frames"]["T_ba"] == {"parent": "world", "child": "panda_link0"}


@pytest.mark.slow  # the same recording and solves as the test above
def test_a_tool_frame_the_urdf_lacks_is_added_under_the_flange(solved: tuple[int, Path]) -> None:
    """flange_joints.toml names tool_frame "vicon_hand", absent from panda.urdf: the closed-form
    start needs no nominal, and the calibrated URDF gains the joint panda_link8_to_vicon_hand
    whose origin is the estimated T_et (its xyz/rpy text against result.json's matrix)."""
    import xml.etree.ElementTree as ET

    code, out = solved
    assert code == 0
    T_et = np.asarray(json.loads((out / "flange_joints" / "result.json").read_text())
                      ["estimates"]["T_et"]["matrix"])
    root = ET.parse(out / "flange_joints" / "robot_calibrated.urdf").getroot()
    (joint,) = [j for j in root.iter("joint") if j.get("name") == "panda_link8_to_vicon_hand"]
    links = {e.tag: e.get("link") for e in joint if e.tag in ("parent", "child")}
    assert links == {"parent": "panda_link8", "child": "vicon_hand"}
    origin = joint.find("origin")
    assert origin is not None
    xyz = np.array(origin.get("xyz", "").split(), float)
    roll, pitch, yaw = np.array(origin.get("rpy", "").split(), float)
    c, s = np.cos, np.sin
    Rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    Ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    Rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    np.testing.assert_allclose(Rz @ Ry @ Rx, T_et[:3, :3], atol=1e-12)
    np.testing.assert_allclose(xyz, T_et[:3, 3], atol=1e-12)


def _refused(recording: Path, tmp_path: Path, old: str, new: str) -> str:
    text = (recording / "flange.toml").read_text()
    assert old in text
    path = tmp_path / "flange.toml"
    path.write_text(text.replace(old, new))
    for name in ("flange.bag", "panda.urdf"):
        (tmp_path / name).symlink_to(recording / name)
    with pytest.raises(SpecError) as err:
        load_problem(path)
    return str(err.value)


@pytest.mark.parametrize("old, new, expected", [
    ('time_offset = 0\n', 'time_offset = 0\n[options]\nkinematics = "placements"\n',
     r'flange.toml:\d+: options.kinematics: "placements" needs joint states and a robot model'),
    ('[robot]\n', '[robot]\nurdf = "panda.urdf"\n', r"flange.toml:\d+: robot.urdf: not with "),
    ('tool_topic', 'joints_topic = "/joint_states"\ntool_topic',
     r"flange.toml:\d+: data.joints_topic: not with the flange poses"),
    ('tool_topic', 'ee_tf = { frame = "panda_link8", reference = "panda_link0" }\ntool_topic',
     r"flange.toml:\d+: data.ee_tf: give ee_topic or ee_tf, not both"),
    ('ee_topic = "/franka_state_controller/O_T_EE"\n', '',
     r"flange.toml:\d+: robot.urdf: missing: .* or the flange poses"),
    ('time_offset = 0\n', 'time_offset = 0\nsampling = "motion"\n',
     r'flange.toml:\d+: data.sampling: flange poses .* sampling = "static"'),
])
def test_keys_that_do_not_go_with_flange_poses(recording: Path, tmp_path: Path, old: str,
                                               new: str, expected: str) -> None:
    import re

    message = _refused(recording, tmp_path, old, new)
    assert re.search(expected, message), message
    assert "\n" not in message


def test_flange_noise_enters_the_residual_through_the_tool(tmp_path: Path) -> None:
    """A measured ``T_ae exp(n)`` moves the residual ``log(T_pred^-1 A)`` by
    ``-Ad(T_et^-1) n`` to first order (central differences of the residual, numpy), so the
    covariance term is ``Ad S Ad^T`` (against the sample covariance of 20,000 draws)."""
    rng = np.random.default_rng(5)
    T_ba = np.asarray(lie.se3_exp(rng.normal(0, 0.5, 6)))
    T_ae = np.asarray(lie.se3_exp(rng.normal(0, 0.5, 6)))
    T_et = np.asarray(lie.se3_exp(np.r_[0.05, -0.02, 0.12, 0.3, -0.2, 1.1]))
    A = T_ba @ T_ae @ T_et

    def residual(n: np.ndarray) -> np.ndarray:
        T_pred = T_ba @ T_ae @ np.asarray(lie.se3_exp(n)) @ T_et
        return np.asarray(lie.se3_log(np.linalg.inv(T_pred) @ A)).ravel()

    h = 1e-6
    J = np.column_stack([(residual(h * e) - residual(-h * e)) / (2 * h) for e in np.eye(6)])
    S = np.diag([1e-6, 4e-6, 2e-6, 1e-5, 3e-5, 2e-5])
    np.testing.assert_allclose(J @ S @ J.T, flange_covariance(S, T_et), rtol=1e-6, atol=1e-16)
    draws = rng.multivariate_normal(np.zeros(6), S * 1e-4, 5_000)
    r = np.array([residual(n) for n in draws])
    C = np.cov(r.T)
    expected = flange_covariance(S * 1e-4, T_et)
    d = np.sqrt(np.diag(expected))
    # sample correlations of 5,000 draws: standard error at most 1/sqrt(N) = 0.014; 5 of them
    assert np.abs(C / np.outer(d, d) - expected / np.outer(d, d)).max() < 0.07


@pytest.mark.slow  # its own recording and four solves (two passes each): about 10 s
def test_noisy_flange_poses_weigh_in_the_gate(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Flange poses as noisy as the tracker (0.2 mm, 0.5 mrad per message): their windows'
    scatter, carried to the residual, keeps the fit within the gate's range and the truth
    within 4 sigma; weighted by the tracker's noise alone the same fit is suspect (the sensors'
    noise alone, ``model_error = "none"``: an estimated unmodelled error would take it up)."""
    from casadi_calib.kinds import arm_flange
    from casadi_calib.pipeline import solve_problem

    problem = write_flange(tmp_path, seed=3, ee_sigma=(2e-4, 5e-4))
    problem.write_text(problem.read_text() + '\n[noise]\nmodel_error = "none"\n')
    truth = json.loads((tmp_path / "flange.truth.json").read_text())
    solved = solve_problem(load_problem(problem))
    assert solved.status == "ok"
    result = solved.results["arm"]
    for name in ("T_ba", "T_et"):
        z = np.asarray(lie.pose_error(result[name].value, np.asarray(truth[name]))).ravel()
        assert np.all(np.abs(z) < 4 * result[name].std), (name, z / result[name].std)
    monkeypatch.setattr(arm_flange, "with_flange_noise", lambda tool, ee, T_et: tool)
    assert solve_problem(load_problem(problem)).status == "suspect"


def test_given_flange_sigmas_replace_the_windows_scatter() -> None:
    """``[noise] sigma_ee_position`` / ``sigma_ee_rotation``: the given part's covariance is
    sigma^2 on its diagonal, uncorrelated with the other part, which keeps its scatter."""
    from types import SimpleNamespace
    from typing import Any

    from casadi_calib.kinds.arm_flange import ee_covariance

    rng = np.random.default_rng(2)
    L = rng.normal(size=(3, 6, 6)) * 1e-4
    scatter = L @ L.transpose(0, 2, 1)
    samples: Any = SimpleNamespace(cov_q=scatter)
    spec: Any = SimpleNamespace(noise=SimpleNamespace(sigma_ee_position=2e-4,
                                                      sigma_ee_rotation=None))
    cov = ee_covariance(spec, samples)
    np.testing.assert_array_equal(cov[:, :3, :3], np.broadcast_to(np.eye(3) * 4e-8, (3, 3, 3)))
    np.testing.assert_array_equal(cov[:, :3, 3:], 0.0)
    np.testing.assert_array_equal(cov[:, 3:, :3], 0.0)
    np.testing.assert_array_equal(cov[:, 3:, 3:], scatter[:, 3:, 3:])
    spec.noise = SimpleNamespace(sigma_ee_position=None, sigma_ee_rotation=None)
    np.testing.assert_array_equal(ee_covariance(spec, samples), scatter)


def test_check_reads_the_flange_recording(recording: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(recording / "flange.toml")]) == 0
    assert "12 arm samples" in capsys.readouterr().out

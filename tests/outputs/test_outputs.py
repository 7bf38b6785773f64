"""Output text: vicon_bridge zero poses, transform YAML and URDF origins, atomic writes."""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from casadi_calib import lie
from casadi_calib.calibrations.force import calibrate_force_tilt
from casadi_calib.calibrations.zero_pose import zero_pose
from casadi_calib.engine.result import BlockEstimate
from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import (
    atomic_write,
    calibration_yaml,
    force_yaml,
    rpy_near,
    transform_yaml,
    urdf_origin,
    vicon_zero_pose_params,
    vicon_zero_pose_yaml,
    write_calibration_yaml,
    write_force_yaml,
    write_vicon_zero_pose,
)
from casadi_calib.outputs.launch import (
    vicon_zero_pose_launch_document,
    write_vicon_zero_pose_launch,
)


def _zero() -> object:
    T_vr = lie.se3_exp(np.array([0.1, -0.2, 0.05, 0.01, -0.02, 0.7]))
    return zero_pose(T_vr, np.diag([1e-6] * 3 + [1e-6] * 3))


def test_vicon_bridge_launch_and_yaml_carry_the_zero_pose() -> None:
    Z = _zero()
    launch = vicon_zero_pose_launch_document(Z, "ridgeback", "base")  # type: ignore[arg-type]
    root = ET.fromstring(launch)
    params = {p.get("name"): p for p in root.iter("param")}
    expected = [
        f"ridgeback/base/zero_pose/{k}"
        for k in ("position/x", "position/y", "position/z")
        + ("orientation/x", "orientation/y", "orientation/z", "orientation/w")
    ]
    assert list(params) == expected
    assert all(p.get("type") == "double" for p in params.values())
    values = np.array([float(params[k].get("value") or "nan") for k in expected])
    T = Z.T  # type: ignore[attr-defined]
    np.testing.assert_array_equal(values[:3], T[:3, 3])
    np.testing.assert_allclose(lie.quat_xyzw_to_rotation(values[3:]), T[:3, :3], atol=1e-15)
    assert vicon_zero_pose_params(Z, "ridgeback", "base")[expected[6]] == values[6]  # type: ignore[arg-type]
    text = vicon_zero_pose_yaml(Z, "ridgeback", "base")  # type: ignore[arg-type]
    lines = text.splitlines()
    assert lines[2:5] == ["ridgeback:", "  base:", "    zero_pose:"]
    pos = dict(re.findall(r"(\w): ([-+.\deE]+)", lines[5]))
    quat = dict(re.findall(r"(\w): ([-+.\deE]+)", lines[6]))
    assert lines[5].startswith("      position: {") and lines[6].startswith("      orientation: {")
    np.testing.assert_array_equal([float(pos[k]) for k in "xyz"], values[:3])
    np.testing.assert_array_equal([float(quat[k]) for k in "xyzw"], values[3:])
    with pytest.raises(InputError, match="plain YAML key"):
        vicon_zero_pose_yaml(Z, "my robot", "base")  # type: ignore[arg-type]


def test_transform_yaml_and_urdf_origin_round_trip() -> None:
    T = lie.transform(lie.rpy_to_rotation(np.array([0.1, -0.3, 2.0])), np.array([0.3, -0.05, 0.55]))
    text = transform_yaml("T_ba", T, std=[1e-3] * 3 + [2e-3] * 3)
    origin = yaml.safe_load(text)["T_ba"]["origin"]
    T_back = lie.transform(
        lie.rpy_to_rotation(np.array([float(v) for v in origin["rpy"].split()])),
        np.array([float(v) for v in origin["xyz"].split()]),
    )
    np.testing.assert_allclose(T_back, T, atol=1e-15)
    assert "quat_xyzw: [" in text and "std: {x: 0.001" in text and "matrix:\n  - [" in text
    element = ET.fromstring(urdf_origin(T))
    written = yaml.safe_load(text)["T_ba"]["origin"]["xyz"]
    assert element.tag == "origin" and element.get("xyz") == written
    full = calibration_yaml({"T_ba": T, "T_et": np.eye(4)})
    assert full.count("\nT_ba:") == 1 and full.count("\nT_et:") == 1
    assert "authoritative" in full


def test_rpy_stays_continuous_with_the_nominal_near_gimbal_lock() -> None:
    nominal = np.array([0.3, np.pi / 2 - 1e-3, -0.2])
    C = lie.rpy_to_rotation(nominal + np.array([1e-4, 2e-3, -1e-4]))  # pitch crosses pi/2
    rpy = rpy_near(C, nominal)
    np.testing.assert_allclose(lie.rpy_to_rotation(rpy), C, atol=1e-12)
    assert np.all(np.abs(rpy - nominal) < 0.01)
    exact = lie.rpy_to_rotation(np.array([0.0, np.pi / 2, 0.5]))
    locked = rpy_near(exact, nominal)
    np.testing.assert_allclose(lie.rpy_to_rotation(locked), exact, atol=1e-12)
    assert locked[0] == nominal[0]
    text = transform_yaml("T_et", lie.transform(C, np.zeros(3)), nominal_rpy=nominal)
    assert "use quat_xyzw (authoritative)" in text
    # Far from lock the nearer of the two solutions is picked, wrapped near the nominal.
    C2 = lie.rpy_to_rotation(np.array([3.1, 0.2, -3.1]))
    np.testing.assert_allclose(
        rpy_near(C2, [-3.1, 0.2, 3.1]), [3.1 - 2 * np.pi, 0.2, 2 * np.pi - 3.1]
    )


def test_force_yaml_has_both_quaternions() -> None:
    rng = np.random.default_rng(60)
    dC = lie.so3_exp(np.array([0.05, -0.02, 0.0]))
    f = dC.T @ np.array([0, 0, -9.81 * 2.0]) + 0.1 * rng.normal(size=(20, 3))
    cal = calibrate_force_tilt(f, np.eye(3), 2.0)
    text = force_yaml(cal)
    q = re.search(r"delta_C_quat_xyzw: \[([^\]]+)\]", text)
    assert q and "C_bf_quat_xyzw" in text
    np.testing.assert_allclose(
        [float(v) for v in q.group(1).split(",")], cal.delta_quat_xyzw, rtol=0, atol=0
    )


def test_atomic_write_replaces_whole_file(tmp_path: Path) -> None:
    target = tmp_path / "calib.yaml"
    target.write_text("old\n")
    atomic_write(target, "new\n")
    assert target.read_text() == "new\n"
    assert os.listdir(tmp_path) == ["calib.yaml"]  # no temporary file left behind
    with pytest.raises(InputError, match="does not exist"):
        atomic_write(tmp_path / "missing" / "x.yaml", "x")


def test_yaml_parses_when_pyyaml_is_available() -> None:
    yaml = pytest.importorskip("yaml", reason="PyYAML not installed (not a dependency)")
    Z = _zero()
    data = yaml.safe_load(vicon_zero_pose_yaml(Z, "robot", "base"))  # type: ignore[arg-type]
    assert set(data["robot"]["base"]["zero_pose"]) == {"position", "orientation"}
    data = yaml.safe_load(calibration_yaml({"T_ba": np.eye(4)}))
    assert data["T_ba"]["xyz"] == [0.0, 0.0, 0.0]
    assert data["T_ba"]["origin"]["xyz"] == "0.0 0.0 0.0"


def test_file_writers(tmp_path: Path) -> None:
    Z = _zero()
    launch = write_vicon_zero_pose_launch(tmp_path / "zero.launch", Z, "robot", "base")  # type: ignore[arg-type]
    yaml_path = write_vicon_zero_pose(tmp_path / "zero.yaml", Z, "robot", "base")  # type: ignore[arg-type]
    assert launch.read_text().count("<param ") == 7
    assert "zero_pose:" in yaml_path.read_text()
    T = lie.se3_exp(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    calib = write_calibration_yaml(tmp_path / "calib.yaml", {"T_ba": T})
    assert calib.read_text() == calibration_yaml({"T_ba": T})
    rng = np.random.default_rng(61)
    f = np.array([0, 0, -9.81]) + 0.1 * rng.normal(size=(10, 3))
    force = write_force_yaml(tmp_path / "force.yaml", calibrate_force_tilt(f, np.eye(3), 1.0))
    assert "C_bf_quat_xyzw" in force.read_text()
    assert sorted(os.listdir(tmp_path)) == sorted(
        ["zero.launch", "zero.yaml", "calib.yaml", "force.yaml"]
    )


def test_block_estimates_write_their_std() -> None:
    T = lie.se3_exp(np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.5]))
    est = BlockEstimate(
        "T_et",
        "se3",
        T,
        np.eye(4),
        ("x", "y", "z", "rx", "ry", "rz"),
        ("m",) * 3 + ("rad",) * 3,
        (),
        np.diag([1e-6, 4e-6, 9e-6, 1e-8, 1e-8, 1e-8]),
        {},
    )
    text = calibration_yaml({"T_et": est}, nominal_rpy={"T_et": [0.0, 0.0, 0.5]})
    assert "std: {x: 0.001, y: 0.002, z: 0.003, rx: 0.0001" in text

"""The files users paste, parsed as their readers parse them (YAML, xacro, URDF) and every number
compared with an independent computation (Pinocchio, or a closed form), never with the code that
wrote them."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.force import calibrate_force_orientation, calibrate_force_tilt
from casadi_calib.engine.result import BlockEstimate
from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import (
    calibration_yaml,
    force_yaml,
    write_calibration_yaml,
)

yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) parses the files written")


def pin_rotation_xyzw(q: Any) -> np.ndarray:
    """Rotation of a quaternion read as (x, y, z, w), through Pinocchio's (w, x, y, z) scalars."""
    x, y, z, w = (float(v) for v in q)
    return np.asarray(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix())


def pin_rpy(rpy: Any) -> np.ndarray:
    return np.asarray(pin.rpy.rpyToMatrix(*(float(v) for v in rpy)))


def transforms(rng: np.random.Generator) -> list[np.ndarray]:
    """Random poses, one near gimbal lock (pitch 89.9 deg) and one with a rotation near pi."""
    out = [
        np.asarray(pin.SE3(pin.exp3(rng.uniform(-2, 2, 3)), rng.normal(size=3)).homogeneous)
        for _ in range(6)
    ]
    out.append(lie.transform(pin_rpy([0.3, np.radians(89.9), -1.2]), np.array([0.1, 0.2, 0.3])))
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    out.append(lie.transform(np.asarray(pin.exp3((np.pi - 1e-7) * axis)), np.zeros(3)))
    return out


def check_entry(entry: dict[str, Any], T: np.ndarray) -> None:
    """Every number of one calibration.yaml entry against T (Pinocchio conversions)."""
    np.testing.assert_array_equal(entry["xyz"], T[:3, 3])
    assert all(isinstance(v, float) for v in entry["xyz"] + entry["rpy"])
    np.testing.assert_allclose(pin_rpy(entry["rpy"]), T[:3, :3], rtol=0, atol=1e-12)
    assert [float(v) for v in entry["origin"]["xyz"].split()] == entry["xyz"]
    assert [float(v) for v in entry["origin"]["rpy"].split()] == entry["rpy"]
    q = np.asarray(entry["quat_xyzw"])
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    np.testing.assert_allclose(pin_rotation_xyzw(q), T[:3, :3], rtol=0, atol=1e-12)
    expected = pin.Quaternion(T[:3, :3]).coeffs()  # Pinocchio's storage order is (x, y, z, w)
    sign = 1.0 if float(np.dot(q, expected)) > 0 else -1.0
    np.testing.assert_allclose(q, sign * expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(entry["matrix"], T)


def test_calibration_yaml_numbers_match_pinocchio() -> None:
    """Guards: quat_xyzw written as (w, x, y, z); xyz/rpy as strings or lost digits; rpy of
    another convention; the matrix transposed."""
    rng = np.random.default_rng(190)
    for T in transforms(rng):
        data = yaml.safe_load(calibration_yaml({"T_ba": T}))
        check_entry(data["T_ba"], T)


def test_quaternion_order_is_xyzw_for_a_known_rotation() -> None:
    """Hand-derived: a rotation of 0.8 rad about z is (0, 0, sin 0.4, cos 0.4) in (x, y, z, w);
    guards against (w, x, y, z) in calibration.yaml."""
    T = lie.transform(pin_rpy([0.0, 0.0, 0.8]), np.array([1.0, 2.0, 3.0]))
    entry = yaml.safe_load(calibration_yaml({"T_et": T}))["T_et"]
    np.testing.assert_allclose(entry["quat_xyzw"], [0, 0, np.sin(0.4), np.cos(0.4)], atol=1e-15)
    np.testing.assert_allclose(entry["rpy"], [0, 0, 0.8], atol=1e-15)
    assert entry["xyz"] == [1.0, 2.0, 3.0]


def test_names_choose_the_keys_and_std_is_written(tmp_path: Path) -> None:
    rng = np.random.default_rng(191)
    T_ba, T_et = transforms(rng)[:2]
    std = np.array([1e-3, 2e-3, 3e-3, 1e-4, 2e-4, 3e-4])
    est = BlockEstimate(
        "T_et", "se3", T_et, np.eye(4), ("x", "y", "z", "rx", "ry", "rz"),
        ("m",) * 3 + ("rad",) * 3, (), np.diag(std**2), {},
    )
    path = write_calibration_yaml(
        tmp_path / "calibration.yaml",
        {"T_ba": T_ba, "T_et": est},
        names={"T_ba": "base_to_arm_transform", "T_et": "ee_to_tool_transform"},
    )
    data = yaml.safe_load(path.read_text())
    assert list(data) == ["base_to_arm_transform", "ee_to_tool_transform"]
    check_entry(data["base_to_arm_transform"], T_ba)
    check_entry(data["ee_to_tool_transform"], T_et)
    assert "std" not in data["base_to_arm_transform"]
    written = data["ee_to_tool_transform"]["std"]
    np.testing.assert_allclose([written[k] for k in ("x", "y", "z", "rx", "ry", "rz")], std)
    # default names are the transforms' own; a name only for some keeps the others
    assert list(yaml.safe_load(calibration_yaml({"T_ba": T_ba, "T_et": T_et}))) == ["T_ba", "T_et"]
    partial = calibration_yaml({"T_ba": T_ba, "T_et": T_et}, names={"T_et": "tool"})
    assert list(yaml.safe_load(partial)) == ["T_ba", "tool"]
    with pytest.raises(InputError, match="unknown transforms"):
        calibration_yaml({"T_ba": T_ba}, names={"T_bx": "arm"})
    with pytest.raises(InputError, match="both named"):
        calibration_yaml({"T_ba": T_ba, "T_et": T_et}, names={"T_et": "T_ba"})
    with pytest.raises(InputError, match="plain YAML key"):
        calibration_yaml({"T_ba": T_ba}, names={"T_ba": "base to arm"})


def test_gimbal_note_names_the_written_key() -> None:
    T = transforms(np.random.default_rng(192))[6]
    text = calibration_yaml({"T_et": T}, names={"T_et": "tool_transform"})
    assert "# tool_transform: pitch is within 5 deg of +-90 deg" in text
    check_entry(yaml.safe_load(text)["tool_transform"], T)


MASS = 2.0
G = np.array([0.0, 0.0, -9.81])


def test_force_yaml_quaternions_match_the_hand_derived_tilt() -> None:
    """Noise-free data from dC = exp(w), w = (0.1, -0.05, 0): the file's delta_C quaternion is
    (sin(|w|/2) w/|w|, cos(|w|/2)), its C_bf quaternion that of dC Cbar_bf (Pinocchio), its tilt
    |w|. Guards: force.yaml's quaternions written as (w, x, y, z); the tilt's sigma."""
    w = np.array([0.1, -0.05, 0.0])
    angle = float(np.linalg.norm(w))
    dC = np.asarray(pin.exp3(w))
    C_nom = np.asarray(pin.exp3(np.array([0.4, -0.2, 1.0])))
    f = np.tile((dC @ C_nom).T @ (MASS * G), (25, 1))
    cal = calibrate_force_tilt(f, C_nom, MASS, sigma=0.1)
    entry = yaml.safe_load(force_yaml(cal, "ft_sensor"))["ft_sensor"]
    q_hand = np.r_[np.sin(angle / 2) * w / angle, np.cos(angle / 2)]
    np.testing.assert_allclose(entry["delta_C_quat_xyzw"], q_hand, atol=1e-8)
    C_bf = dC @ C_nom
    q_bf = np.asarray(entry["C_bf_quat_xyzw"])
    np.testing.assert_allclose(pin_rotation_xyzw(q_bf), C_bf, atol=1e-8)
    expected = pin.Quaternion(C_bf).coeffs()
    np.testing.assert_allclose(q_bf * np.sign(np.dot(q_bf, expected)), expected, atol=1e-8)
    assert entry["tilt"] == pytest.approx(angle, abs=1e-9)
    # One orientation, 25 samples of 0.1 N at lever m|g|: the tilt's sigma is
    # sigma / (m |g| sqrt(N)) (the mean force's perpendicular spread over its length).
    assert entry["tilt_std"] == pytest.approx(0.1 / (MASS * 9.81 * 5), rel=1e-6)
    assert entry["delta_C_std"]["rx"] == pytest.approx(0.1 / (MASS * 9.81 * 5), rel=1e-6)
    assert entry["magnitude_mismatch"] == pytest.approx(0.0, abs=1e-12)


def test_force_yaml_orientation_mode_quaternions() -> None:
    """Several orientations, noise-free, a full dC on the sensor side (yaw included)."""
    dC = np.asarray(pin.exp3(np.array([0.05, -0.03, 0.4])))
    axes = np.random.default_rng(193).uniform(-2, 2, (6, 3))
    C_nom = np.stack([np.asarray(pin.exp3(v)) for v in axes])
    f = np.einsum("nij,j->ni", (C_nom @ dC).transpose(0, 2, 1), MASS * G)
    cal = calibrate_force_orientation(f, C_nom, MASS, sigma=0.1)
    entry = yaml.safe_load(force_yaml(cal))["force_sensor"]
    np.testing.assert_allclose(pin_rotation_xyzw(entry["delta_C_quat_xyzw"]), dC, atol=1e-8)
    np.testing.assert_allclose(pin_rotation_xyzw(entry["C_bf_quat_xyzw"]), C_nom[0] @ dC, atol=1e-8)
    # the tilt of the same correction seen on the left of the first nominal orientation
    left = C_nom[0] @ dC @ C_nom[0].T
    assert entry["tilt"] == pytest.approx(np.arccos(left[2, 2]), abs=1e-8)


XACRO = """<?xml version="1.0"?>
<robot name="lab_robot" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="calib" value="${xacro.load_yaml('calibration.yaml')}"/>
  <xacro:macro name="calibrated_joint" params="name parent child T">
    <joint name="${name}" type="fixed">
      <parent link="${parent}"/>
      <child link="${child}"/>
      ORIGIN
    </joint>
  </xacro:macro>
  <link name="base_link"/>
  <link name="arm_base"/>
  <link name="tool"/>
  <xacro:calibrated_joint name="base_to_arm" parent="base_link" child="arm_base"
                          T="${calib['base_to_arm_transform']}"/>
  <xacro:calibrated_joint name="ee_to_tool" parent="arm_base" child="tool"
                          T="${calib['ee_to_tool_transform']}"/>
</robot>
"""
BY_INDEX = (
    """<origin xyz="${T['xyz'][0]} ${T['xyz'][1]} ${T['xyz'][2]}" """
    """rpy="${T['rpy'][0]} ${T['rpy'][1]} ${T['rpy'][2]}"/>"""
)
WHOLE = """<origin xyz="${T['origin']['xyz']}" rpy="${T['origin']['rpy']}"/>"""


@pytest.mark.parametrize("origin", [BY_INDEX, WHOLE], ids=["indexed", "string"])
def test_xacro_loads_the_yaml_into_urdf_origins(tmp_path: Path, origin: str) -> None:
    """The real xacro (load_yaml, then ${T['xyz'][0]} or ${T['origin']['xyz']}) on the written file;
    the URDF's origins, parsed and through Pinocchio, equal the written transforms to 1e-12."""
    import xacro  # the test extra: a real run, never skipped
    rng = np.random.default_rng(194)
    T_ba, T_et = transforms(rng)[:2]
    write_calibration_yaml(
        tmp_path / "calibration.yaml",
        {"T_ba": T_ba, "T_et": T_et},
        names={"T_ba": "base_to_arm_transform", "T_et": "ee_to_tool_transform"},
    )
    (tmp_path / "robot.urdf.xacro").write_text(XACRO.replace("ORIGIN", origin))
    urdf = xacro.process_file(str(tmp_path / "robot.urdf.xacro")).toprettyxml(indent="  ")
    joints = {j.get("name"): j.find("origin") for j in ET.fromstring(urdf).iter("joint")}
    for name, T in (("base_to_arm", T_ba), ("ee_to_tool", T_et)):
        o = joints[name]
        assert o is not None
        xyz = [float(v) for v in (o.get("xyz") or "").split()]
        rpy = [float(v) for v in (o.get("rpy") or "").split()]
        np.testing.assert_array_equal(xyz, T[:3, 3])
        np.testing.assert_allclose(pin_rpy(rpy), T[:3, :3], rtol=0, atol=1e-12)
    model = pin.buildModelFromXML(urdf)
    placement = {f.name: f.placement.homogeneous for f in model.frames}
    np.testing.assert_allclose(placement["arm_base"], T_ba, rtol=0, atol=1e-12)
    T_et_pin = np.linalg.inv(placement["arm_base"]) @ placement["tool"]
    np.testing.assert_allclose(T_et_pin, T_et, rtol=0, atol=1e-12)


def test_urdf_origins_match_pinocchio() -> None:
    """An <origin/> per transform, each equal to its transform (rpy by Pinocchio)."""
    from casadi_calib.outputs.calibration_files import urdf_origin

    rng = np.random.default_rng(195)
    Ts = transforms(rng)
    origins = [ET.fromstring(urdf_origin(Ts[0])),
               ET.fromstring(urdf_origin(Ts[6], [0.3, np.radians(89.9), -1.2]))]
    for o, T in zip(origins, (Ts[0], Ts[6]), strict=True):
        np.testing.assert_array_equal([float(v) for v in (o.get("xyz") or "").split()], T[:3, 3])
        rpy = [float(v) for v in (o.get("rpy") or "").split()]
        np.testing.assert_allclose(pin_rpy(rpy), T[:3, :3], rtol=0, atol=1e-12)
    # near gimbal lock the rpy written is the one nearest the nominal
    rpy = [float(v) for v in (origins[1].get("rpy") or "").split()]
    np.testing.assert_allclose(rpy, [0.3, np.radians(89.9), -1.2], atol=1e-9)

"""The output files' text: non-finite numbers, roll-pitch-yaw at both gimbal locks, the comments
and messages that tell a user what a number means (mutmut survivors of outputs.py)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.force import calibrate_force_orientation, calibrate_force_tilt
from casadi_calib.calibrations.zero_pose import ZeroPose
from casadi_calib.engine.result import BlockEstimate
from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import (
    calibration_yaml,
    force_yaml,
    number,
    rpy_near,
    transform_yaml,
    urdf_origin,
    vicon_zero_pose_yaml,
)
from casadi_calib.outputs.launch import vicon_zero_pose_launch_document

yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) parses the files written")


def test_non_finite_numbers_are_yaml_non_finite_floats() -> None:
    assert [number(v) for v in (np.inf, -np.inf, np.nan, 0.1, -2.0)] == [
        ".inf", "-.inf", ".nan", "0.1", "-2.0"
    ]
    values = yaml.safe_load("[" + ", ".join(number(v) for v in (np.inf, -np.inf, np.nan)) + "]")
    assert values[0] == math.inf and values[1] == -math.inf and math.isnan(values[2])
    T = lie.se3_exp(np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.5]))
    cov = np.diag([1e-6, np.inf, 4e-6, 1e-8, 1e-8, 1e-8])
    est = BlockEstimate("T_et", "se3", T, np.eye(4), ("x", "y", "z", "rx", "ry", "rz"),
                        ("m",) * 3 + ("rad",) * 3, (), cov, {})
    std = yaml.safe_load(calibration_yaml({"T_et": est}))["T_et"]["std"]
    assert std["y"] == math.inf and std["x"] == pytest.approx(1e-3) and std["z"] == 2e-3


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rpy_at_either_gimbal_lock_keeps_the_nominal_roll(pitch: float) -> None:
    """At pitch = +-pi/2 only yaw - roll (or yaw + roll) is defined: roll keeps its nominal value,
    pitch and yaw stay within pi of theirs, and the angles give back the rotation (Pinocchio)."""
    C = np.asarray(pin.rpy.rpyToMatrix(0.4, pitch, -0.7))
    # the last: yaw's nominal 6 rad, pitch's +-pi/2 (pitch must wrap near its own)
    for nominal in ([0.1, pitch, -0.2], [-0.5, pitch, 2.5], [0.3, pitch + 2 * np.pi, 5.0],
                    [0.3, pitch, 6.0]):
        rpy = rpy_near(C, nominal)
        assert rpy[0] == nominal[0]
        assert all(abs(a - b) <= np.pi for a, b in zip(rpy[1:], nominal[1:], strict=True))
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy), C, atol=1e-12)


def test_bad_nominal_rpy_is_refused_with_its_value() -> None:
    exact = r"^nominal rpy must be 3 finite angles, got \[0.1, 0.2\]$"
    with pytest.raises(InputError, match=exact):
        rpy_near(np.eye(3), [0.1, 0.2])
    with pytest.raises(InputError, match="must be 3 finite angles"):
        rpy_near(np.eye(3), [0.1, np.nan, 0.2])


def test_messages_name_what_is_wrong() -> None:
    with pytest.raises(InputError, match=r"^transform must have shape \(4, 4\), got \(3, 3\)$"):
        urdf_origin(np.eye(3))
    with pytest.raises(InputError, match=r"^T_x must have shape \(4, 4\)"):
        transform_yaml("T_x", np.eye(3))
    with pytest.raises(InputError,
                       match=r"^T_ba: std must have 6 entries \(x, y, z, rx, ry, rz\), got 3$"):
        transform_yaml("T_ba", np.eye(4), std=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"^transforms 'T_ba' and 'T_et' are both named 'arm'$"):
        calibration_yaml({"T_ba": np.eye(4), "T_et": np.eye(4)},
                         names={"T_ba": "arm", "T_et": "arm"})


def test_comments_say_what_the_numbers_mean() -> None:
    T = lie.transform(np.asarray(pin.rpy.rpyToMatrix(0.1, np.radians(88.0), 0.2)), np.zeros(3))
    text = transform_yaml("T_et", T, description="tool flange to tool tip")
    lines = text.splitlines()
    assert lines[0] == "# tool flange to tool tip"
    assert lines[1] == (
        "# T_et: pitch is within 5 deg of +-90 deg: rpy is ill-conditioned there, use quat_xyzw "
        "(authoritative)"
    )
    assert lines[2] == "T_et:"
    far = transform_yaml("T_et", lie.transform(np.eye(3), np.zeros(3)))
    assert far.splitlines()[0] == "T_et:"
    full = calibration_yaml({"T_ba": np.eye(4)}, header="lab robot, 2026-12-15")
    assert full.splitlines()[:6] == [
        "# lab robot, 2026-12-15",
        "# xyz in m, rpy in rad (URDF origin: R = Rz(yaw) Ry(pitch) Rx(roll)), as lists and as",
        "# origin strings; quat_xyzw is (x, y, z, w) and authoritative where rpy is ambiguous",
        "# (pitch near +-90 deg); std is of the right perturbation T = T_hat exp(xi),",
        "# xi = (x, y, z, rx, ry, rz) in m and rad.",
        "",
    ]
    assert calibration_yaml({"T_ba": np.eye(4)}).startswith("# casadi_calib calibration\n")


def zero(cov: np.ndarray) -> ZeroPose:
    return ZeroPose(lie.se3_exp(np.array([0.1, -0.2, 0.05, 0.01, -0.02, 0.7])), cov)


def test_vicon_zero_pose_yaml_and_launch_parse_to_the_pose() -> None:
    Z = zero(np.diag([1e-6, 4e-6, 9e-6, 1e-8, 1e-8, 1e-8]))
    text = vicon_zero_pose_yaml(Z, "robot", "base")
    assert text.splitlines()[1] == "# std (m, rad; right perturbation): " + (
        "[0.001, 0.002, 0.003, 0.0001, 0.0001, 0.0001]"
    )
    pose = yaml.safe_load(text)["robot"]["base"]["zero_pose"]
    np.testing.assert_array_equal([pose["position"][k] for k in "xyz"], Z.T[:3, 3])
    x, y, z, w = (pose["orientation"][k] for k in "xyzw")
    np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), Z.T[:3, :3],
                               atol=1e-12)
    unknown = vicon_zero_pose_yaml(zero(np.full((6, 6), np.nan)), "robot", "base")
    assert unknown.splitlines()[1] == (
        "# std: not known (the calibrated pose was given without an uncertainty)"
    )
    launch = vicon_zero_pose_launch_document(Z, "robot", "base")
    params = {p.get("name"): float(p.get("value") or "nan")
              for p in ET.fromstring(launch).iter("param")}
    assert len(params) == 7 and launch.endswith("</launch>\n")
    np.testing.assert_array_equal([params[f"robot/base/zero_pose/position/{k}"] for k in "xyz"],
                                  Z.T[:3, 3])


def test_force_yaml_says_which_side_the_correction_is_on() -> None:
    g = np.array([0.0, 0.0, -9.81])
    tilt = calibrate_force_tilt(np.tile(g, (5, 1)), np.eye(3), 1.0)
    lines = force_yaml(tilt).splitlines()
    assert lines[:2] == [
        "# force sensor calibration (casadi_calib, tilt mode): C_bf = dC Cbar_bf;",
        "# quaternions (x, y, z, w); tilt in rad; std of the perturbation of dC in rad.",
    ]
    C = np.stack([lie.so3_exp(v) for v in np.random.default_rng(3).uniform(-2, 2, (4, 3))])
    f = np.einsum("nij,j->ni", C.transpose(0, 2, 1), g)
    multi = calibrate_force_orientation(f, C, 1.0)
    assert force_yaml(multi).splitlines()[0] == (
        "# force sensor calibration (casadi_calib, orientation mode): C_bf = Cbar_bf dC;"
    )
    entry = yaml.safe_load(force_yaml(multi))["force_sensor"]
    assert list(entry["delta_C_std"]) == ["rx", "ry", "rz"]

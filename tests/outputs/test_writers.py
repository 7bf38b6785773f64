"""The output writers' edges: the nominal rpy reaching every writer, atomic writes through a
temporary file beside the target, file names and suffixes (mutmut survivors of outputs.py)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.force import calibrate_force_tilt
from casadi_calib.calibrations.zero_pose import zero_pose
from casadi_calib.errors import InputError
from casadi_calib.outputs.calibration_files import (
    atomic_write,
    urdf_origin,
    write_calibration_yaml,
    write_force_yaml,
    write_vicon_zero_pose,
)
from casadi_calib.outputs.launch import write_vicon_zero_pose_launch

yaml = pytest.importorskip("yaml", reason="PyYAML (the test extra) parses the files written")

# Far from gimbal lock, roll and yaw near +-pi: the nominal picks the wrapped solution.
RPY_TRUE = np.array([3.1, 0.2, -3.1])
NOMINAL = np.array([-3.1, 0.2, 3.1])
RPY_NEAR_NOMINAL = [3.1 - 2 * np.pi, 0.2, 2 * np.pi - 3.1]


def T_wrapped() -> np.ndarray:
    return lie.transform(np.asarray(pin.rpy.rpyToMatrix(*RPY_TRUE)), np.array([0.1, 0.2, 0.3]))


def floats(text: str | None) -> list[float]:
    return [float(v) for v in (text or "").split()]


def test_the_nominal_rpy_reaches_every_writer(tmp_path: Path) -> None:
    T = T_wrapped()
    # without a nominal: the principal solution
    np.testing.assert_allclose(floats(ET.fromstring(urdf_origin(T)).get("rpy")), RPY_TRUE,
                               atol=1e-12)
    np.testing.assert_allclose(floats(ET.fromstring(urdf_origin(T, NOMINAL)).get("rpy")),
                               RPY_NEAR_NOMINAL, atol=1e-12)
    path = write_calibration_yaml(tmp_path / "c.yaml", {"T_ba": T}, nominal_rpy={"T_ba": NOMINAL})
    np.testing.assert_allclose(yaml.safe_load(path.read_text())["T_ba"]["rpy"], RPY_NEAR_NOMINAL,
                               atol=1e-12)
    assert floats(ET.fromstring(urdf_origin(np.eye(4))).get("xyz")) == [0.0, 0.0, 0.0]
    with pytest.raises(InputError, match="transform"):
        urdf_origin(np.eye(3))


def test_atomic_write_goes_through_a_temporary_file_beside_the_target(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[str, str]] = []
    real_replace = os.replace

    def replace(src: str, dst: str) -> None:
        seen.append((str(src), str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    target = atomic_write(tmp_path / "calibration.yaml", "µ: 1 °\n")
    ((src, dst),) = seen
    assert Path(src).parent == tmp_path and Path(dst) == target
    assert Path(src).name.startswith(".calibration.yaml.") and src.endswith(".tmp")
    assert target.read_bytes() == "µ: 1 °\n".encode()

    def failing(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError, match=r"^disk full$"):
        atomic_write(tmp_path / "calibration.yaml", "new\n")
    assert os.listdir(tmp_path) == ["calibration.yaml"]  # the temporary file was removed
    assert target.read_text(encoding="utf-8") == "µ: 1 °\n"

    def vanishing(src: str, dst: str) -> None:
        os.unlink(src)
        raise OSError("gone")

    monkeypatch.setattr(os, "replace", vanishing)
    with pytest.raises(OSError, match=r"^gone$"):  # a failing clean-up does not hide the cause
        atomic_write(tmp_path / "calibration.yaml", "new\n")


def test_zero_pose_suffixes_and_force_file_name(tmp_path: Path) -> None:
    Z = zero_pose(lie.se3_exp(np.array([0.1, -0.2, 0.05, 0.01, -0.02, 0.7])))
    for suffix in (".yaml", ".yml", ".YAML"):
        text = write_vicon_zero_pose(tmp_path / f"z{suffix}", Z, "robot", "base").read_text()
        assert "zero_pose" in yaml.safe_load(text)["robot"]["base"]
    text = write_vicon_zero_pose_launch(tmp_path / "z.launch", Z, "robot", "base").read_text()
    assert len(list(ET.fromstring(text).iter("param"))) == 7
    f = np.tile([0.0, 0.0, -9.81], (5, 1))
    cal = calibrate_force_tilt(f, np.eye(3), 1.0)
    assert list(yaml.safe_load(write_force_yaml(tmp_path / "f.yaml", cal).read_text())) == [
        "force_sensor"
    ]
    named = write_force_yaml(tmp_path / "g.yaml", cal, "wrist_ft").read_text()
    assert list(yaml.safe_load(named)) == ["wrist_ft"]

"""Calibrated joint placements and offsets written into the URDF and urdf_origins.xml."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import InputError
from casadi_calib.outputs.urdf import calibrated_urdf, write_arm_urdfs
from casadi_calib.robot.model import bundled_urdf
from casadi_calib.simulate.layouts import panda_urdf

UR10 = bundled_urdf("ur10").read_text()
PANDA = panda_urdf()
UR10_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
               "wrist_2_joint", "wrist_3_joint")
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_finger_joint1",)


def _urdf_origin(xml: str, joint: str) -> np.ndarray:
    """The ``<origin>`` of ``joint`` in the URDF text, read with Pinocchio's rpy convention."""
    el = next(j for j in ET.fromstring(xml).findall("joint") if j.get("name") == joint)
    o = el.find("origin")
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0.0] * 3
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0.0] * 3
    return np.asarray(pin.SE3(pin.rpy.rpyToMatrix(np.array(rpy)), np.array(xyz)).homogeneous)


def _frames(model: pin.Model, q: np.ndarray) -> dict[str, np.ndarray]:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return {f.name: data.oMf[i].homogeneous for i, f in enumerate(model.frames)}


@pytest.mark.parametrize(("xml", "joints"), [(UR10, UR10_JOINTS), (PANDA, PANDA_JOINTS)],
                         ids=["ur10", "panda"])
def test_the_urdf_at_q_is_the_calibrated_model_at_q_plus_dq(xml: str, joints: tuple) -> None:
    rng = np.random.default_rng(len(joints))
    original = pin.buildModelFromXML(xml)
    calibrated = {}
    dq = {}
    for name in joints:
        xi = rng.normal(scale=[0.01] * 3 + [0.03] * 3)
        calibrated[name] = _urdf_origin(xml, name) @ pin.exp6(pin.Motion(xi)).homogeneous
        dq[name] = float(rng.normal(scale=0.02 if "finger" in name else 0.05))
    text, written = calibrated_urdf(xml, {}, dq, placements=calibrated)
    from_urdf = pin.buildModelFromXML(text)
    # independently: a copy of the original model with the calibrated placements; Pinocchio's
    # placement is the URDF origin behind the fixed joints it merged, P = F O, F = P_nom O_nom^-1
    expected = pin.Model(original)
    shift = np.zeros(original.nq)
    for name, O_cal in calibrated.items():
        j = original.getJointId(name)
        P_nom = original.jointPlacements[j].homogeneous
        F = P_nom @ np.linalg.inv(_urdf_origin(xml, name))
        expected.jointPlacements[j] = pin.SE3(F @ O_cal)
        shift[original.joints[j].idx_q] = dq[name]
    for _ in range(3):
        q = pin.randomConfiguration(original)
        got, want = _frames(from_urdf, q), _frames(expected, q + shift)
        assert set(got) == set(want)
        for frame, T in want.items():
            np.testing.assert_allclose(got[frame], T, atol=1e-9, err_msg=frame)
    # the offset is composed after the placement: origin = P Rot(axis, dq), not Rot(axis, dq) P
    assert [p.joint for p in written] == list(joints)
    for p in written:
        np.testing.assert_allclose(p.T, calibrated[p.joint], atol=0)
        np.testing.assert_allclose(_urdf_origin(text, p.joint), p.origin, atol=1e-12)


def test_urdf_origins_xml_holds_the_same_joints(tmp_path: Path) -> None:
    urdf = tmp_path / "panda.urdf"
    urdf.write_text(PANDA)
    rng = np.random.default_rng(0)
    calibrated = {n: _urdf_origin(PANDA, n) @ pin.exp6(pin.Motion(rng.normal(scale=0.01, size=6)))
                  .homogeneous for n in PANDA_JOINTS[:3]}
    dq = {"panda_joint2": 0.03, "panda_joint5": -0.02}
    T_hand = np.asarray(pin.exp6(pin.Motion(rng.normal(scale=0.05, size=6))).homogeneous)
    write_arm_urdfs(urdf, tmp_path / "cal.urdf", tmp_path / "origins.xml",
                    {"T_et": ("panda_link8", "panda_hand", T_hand)}, dq, placements=calibrated)
    urdf_joints = {j.get("name"): j for j in ET.parse(tmp_path / "cal.urdf").getroot()
                   .findall("joint")}
    pasted = ET.parse(tmp_path / "origins.xml").getroot().findall("joint")
    assert [j.get("name") for j in pasted] == ["panda_hand_joint", *PANDA_JOINTS[:3]]
    for j in pasted:
        full = urdf_joints[j.get("name")]
        assert j.find("origin").attrib == full.find("origin").attrib  # the same text
        if j.get("name") != "panda_hand_joint":  # a moving joint, written whole
            assert j.get("type") == "revolute"
            assert j.find("axis").attrib == full.find("axis").attrib
            assert j.find("limit").attrib == full.find("limit").attrib
    # joint 2: its placement and its offset in the one origin; joint 5: only its offset
    Rz = np.eye(4)
    Rz[:3, :3] = pin.exp3(np.array([0.0, 0.0, 0.03]))
    np.testing.assert_allclose(_urdf_origin((tmp_path / "cal.urdf").read_text(), "panda_joint2"),
                               calibrated["panda_joint2"] @ Rz, atol=1e-12)
    assert "panda_joint5" not in {j.get("name") for j in pasted}


def test_bad_placements_name_the_joint() -> None:
    with pytest.raises(InputError, match="placement of joint 'panda_joint8'"):
        calibrated_urdf(PANDA, {}, placements={"panda_joint8": np.eye(4)})
    with pytest.raises(InputError, match="placement of joint 'panda_joint1': not a rigid"):
        calibrated_urdf(PANDA, {}, placements={"panda_joint1": 2 * np.eye(4)})
    with pytest.raises(InputError, match="placement of joint 'panda_joint1': a finite 4x4"):
        calibrated_urdf(PANDA, {}, placements={"panda_joint1": np.eye(3)})

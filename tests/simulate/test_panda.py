"""simulate/panda.py: the URDF's joint origins are Craig's modified DH of the Franka Panda
(the published table, written out here), ``RotX(alpha) TransX(a) TransZ(d)`` multiplied out
by numpy; and at zero the flange (panda_link8) is where Franka documents it, (0.088, 0,
0.926) m in the base frame."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from casadi_calib.simulate.panda import panda_urdf

DH = ((0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2),
      (0.0825, 0.0, math.pi / 2), (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2),
      (0.088, 0.0, math.pi / 2))
"""a (m), d (m), alpha (rad) of joints 1-7 (Franka's documentation)."""


def _rot_x(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


def _origin(joint: ET.Element) -> np.ndarray:
    """The joint's ``<origin>``: a translation, then a roll (the DH joints have no pitch, yaw)."""
    origin = joint.find("origin")
    assert origin is not None
    x, y, z = (float(v) for v in origin.get("xyz", "0 0 0").split())
    roll, pitch, yaw = (float(v) for v in origin.get("rpy", "0 0 0").split())
    assert pitch == 0.0 and yaw == 0.0
    return _trans(x, y, z) @ _rot_x(roll)


def test_the_joint_origins_are_the_modified_dh_table() -> None:
    joints = {j.get("name"): j for j in ET.fromstring(panda_urdf()).iter("joint")}
    T_zero = np.eye(4)
    for i, (a, d, alpha) in enumerate(DH, start=1):
        expected = _rot_x(alpha) @ _trans(a, 0.0, 0.0) @ _trans(0.0, 0.0, d)
        got = _origin(joints[f"panda_joint{i}"])
        np.testing.assert_allclose(got, expected, atol=1e-6, err_msg=f"panda_joint{i}")
        T_zero = T_zero @ got
    T_zero = T_zero @ _origin(joints["panda_joint8"])
    np.testing.assert_allclose(T_zero[:3, 3], [0.088, 0.0, 0.926], atol=1e-6)

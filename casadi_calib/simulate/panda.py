"""The kinematic Franka Panda of the simulated labs (the ``tf``, ``vicon`` and ``flange``
layouts): its modified DH table as a URDF, joint names and home posture."""

from __future__ import annotations

import math

import numpy as np

_PANDA_DH = (  # Craig's modified DH of the Franka Panda: a (m), d (m), alpha (rad) of joint i
    (0.0, 0.333, 0.0), (0.0, 0.0, -math.pi / 2), (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2), (-0.0825, 0.384, -math.pi / 2), (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
PANDA_ARM = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def panda_urdf() -> str:
    """A kinematic Panda: joint origins ``RotX(alpha) TransX(a) TransZ(d)`` (modified DH),
    panda_link8 0.107 m along z of link 7, the hand turned -45 deg about z, two fingers."""
    links = [f"panda_link{i}" for i in range(9)] + ["panda_hand", "panda_leftfinger",
                                                     "panda_rightfinger"]
    out = ['<?xml version="1.0"?>', '<robot name="panda">']
    out += [f'  <link name="{name}"/>' for name in links]
    for i, (a, d, alpha) in enumerate(_PANDA_DH, start=1):
        xyz = f"{a:.6g} {-math.sin(alpha) * d:.6g} {math.cos(alpha) * d:.6g}"
        out.append(
            f'  <joint name="panda_joint{i}" type="revolute"><parent link="panda_link{i - 1}"/>'
            f'<child link="panda_link{i}"/><origin xyz="{xyz}" rpy="{alpha:.17g} 0 0"/>'
            '<axis xyz="0 0 1"/><limit lower="-3.0" upper="3.0" effort="87" velocity="2.6"/>'
            "</joint>"
        )
    out += [
        '  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/>'
        '<child link="panda_link8"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>',
        '  <joint name="panda_hand_joint" type="fixed"><parent link="panda_link8"/>'
        '<child link="panda_hand"/><origin xyz="0 0 0" rpy="0 0 -0.785398163397"/></joint>',
    ]
    for name, link, axis in (("panda_finger_joint1", "panda_leftfinger", "0 1 0"),
                             ("panda_finger_joint2", "panda_rightfinger", "0 -1 0")):
        out.append(
            f'  <joint name="{name}" type="prismatic"><parent link="panda_hand"/>'
            f'<child link="{link}"/><origin xyz="0 0 0.0584" rpy="0 0 0"/>'
            f'<axis xyz="{axis}"/><limit lower="0" upper="0.04" effort="20" velocity="0.2"/>'
            "</joint>"
        )
    out.append("</robot>")
    return "\n".join(out) + "\n"

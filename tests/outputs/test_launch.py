"""The launch files, whole: every line of static_transforms.launch, static_transforms.launch.py
and vicon_bridge's zero pose document against hand-written text (numbers masked as ``#``, then
compared with hand-derived values). A user pastes these files: a wrong package, executable,
node name, comment or parameter name is a defect even when the numbers are right."""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from casadi_calib.calibrations.zero_pose import ZeroPose
from casadi_calib.outputs.launch import (
    ros1_static_transforms,
    ros2_static_transforms,
    vicon_zero_pose_launch_document,
    write_static_transforms,
    write_vicon_zero_pose_launch,
)

NUMBER = re.compile(r"-?\d+\.\d+(?:e-?\d+)?")
H = float(np.sqrt(0.5))
# {a} 0.1, 0.2, 0.3 m from {b}, turned 90 deg about z: quaternion (0, 0, sin 45, cos 45)
T_BA = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.2], [0.0, 0.0, 1.0, 0.3],
                 [0.0, 0.0, 0.0, 1.0]])
POSE = [0.1, 0.2, 0.3, 0.0, 0.0, H, H]

ROS1 = """<?xml version="1.0"?>
<launch>
  <!-- casadi_calib: calibrated static transforms (tf2_ros: x y z qx qy qz qw frame_id child_frame_id; m, quaternion). Use these or the calibrated URDF, not both. -->
  <node pkg="tf2_ros" type="static_transform_publisher" name="calib_T_ba" args="# # # # # # # base_link arm_base"/>
</launch>
"""  # noqa: E501

ROS2 = '''"""casadi_calib: calibrated static transforms (m, quaternion x y z w); use these or the
calibrated URDF, not both."""

from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description():
    return LaunchDescription([
        Node(
            package="tf2_ros",
            executable="static_transform_publisher",
            name='calib_T_ba',
            arguments=['--x', '#', '--y', '#', '--z', '#', '--qx', '#', '--qy', '#', '--qz', '#', '--qw', '#', '--frame-id', 'base_link', '--child-frame-id', 'arm_base'],
        ),
    ])
'''  # noqa: E501

VICON = """<?xml version="1.0"?>
<launch>
  <!-- vicon_bridge zero pose of tool/tool (casadi_calib). The <param> lines go INSIDE vicon_bridge's <node> element (private parameters): copy them into yours, or run this node. -->
  <node pkg="vicon_bridge" type="vicon_bridge" name="vicon" output="screen">
    <param name="tool/tool/zero_pose/position/x" value="#" type="double"/>
    <param name="tool/tool/zero_pose/position/y" value="#" type="double"/>
    <param name="tool/tool/zero_pose/position/z" value="#" type="double"/>
    <param name="tool/tool/zero_pose/orientation/x" value="#" type="double"/>
    <param name="tool/tool/zero_pose/orientation/y" value="#" type="double"/>
    <param name="tool/tool/zero_pose/orientation/z" value="#" type="double"/>
    <param name="tool/tool/zero_pose/orientation/w" value="#" type="double"/>
  </node>
</launch>
"""  # noqa: E501


def _body(text: str) -> tuple[str, str]:
    """The XML declaration (its version is no number to mask) and the rest."""
    if text.startswith("<?xml"):
        head, _, rest = text.partition("\n")
        return head + "\n", rest
    return "", text


def _masked(text: str) -> str:
    head, rest = _body(text)
    return head + NUMBER.sub("#", rest)


def _numbers(text: str) -> list[float]:
    return [float(v) for v in NUMBER.findall(_body(text)[1])]


def test_ros1_static_transforms_line_by_line() -> None:
    text = ros1_static_transforms([("T_ba", "base_link", "arm_base", T_BA)])
    assert _masked(text) == ROS1
    assert np.allclose(_numbers(text), POSE, rtol=0, atol=1e-15)
    ET.fromstring(text)


def test_ros2_static_transforms_line_by_line() -> None:
    text = ros2_static_transforms([("T_ba", "base_link", "arm_base", T_BA)])
    assert _masked(text) == ROS2
    assert np.allclose(_numbers(text), POSE, rtol=0, atol=1e-15)
    ast.parse(text)


def test_one_node_per_transform_in_order() -> None:
    T_et = np.eye(4)
    T_et[:3, 3] = [0.0, 0.0, 0.25]
    both = [("T_ba", "base_link", "arm_base", T_BA), ("T_et", "ee", "tool", T_et)]
    ros1 = ET.fromstring(ros1_static_transforms(both))
    assert [n.get("name") for n in ros1.findall("node")] == ["calib_T_ba", "calib_T_et"]
    assert ros1.findall("node")[1].get("args") == "0.0 0.0 0.25 0.0 0.0 0.0 1.0 ee tool"
    ros2 = ros2_static_transforms(both)
    assert ros2.count("Node(") == 2 and ros2.index("'calib_T_ba'") < ros2.index("'calib_T_et'")
    calls = [n for n in ast.walk(ast.parse(ros2)) if isinstance(n, ast.Call)
             and getattr(n.func, "id", "") == "LaunchDescription"]
    (nodes,) = [c.args[0] for c in calls]
    assert isinstance(nodes, ast.List) and len(nodes.elts) == 2   # two nodes, nothing between


def test_write_chooses_the_ros_version_by_name(tmp_path: Path) -> None:
    transforms = [("T_ba", "base_link", "arm_base", T_BA)]
    one = write_static_transforms(tmp_path / "static_transforms.launch", transforms)
    two = write_static_transforms(tmp_path / "static_transforms.launch.py", transforms)
    assert _masked(one.read_text()) == ROS1
    assert _masked(two.read_text()) == ROS2


def test_vicon_zero_pose_document_line_by_line(tmp_path: Path) -> None:
    T = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, -1.0, 0.0, 2.0], [0.0, 0.0, -1.0, -3.0],
                  [0.0, 0.0, 0.0, 1.0]])   # 180 deg about x: quaternion (1, 0, 0, 0)
    zero = ZeroPose(T, np.zeros((6, 6)))
    text = vicon_zero_pose_launch_document(zero, "tool", "tool")
    assert _masked(text) == VICON
    assert np.allclose(_numbers(text), [1.0, 2.0, -3.0, 1.0, 0.0, 0.0, 0.0], atol=1e-15)
    path = write_vicon_zero_pose_launch(tmp_path / "zero.launch", zero, "tool", "tool")
    assert path.read_text() == text

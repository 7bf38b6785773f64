"""ROS launch files: ``static_transforms.launch`` (ROS1), ``static_transforms.launch.py`` (ROS2)
and vicon_bridge's zero pose as a ``<launch>`` document.

tf2_ros' ``static_transform_publisher`` takes, in ROS1, ``x y z qx qy qz qw frame_id
child_frame_id`` (quaternion form; metres) and, in ROS2 (Foxy and later), ``--x X --y Y --z Z
--qx QX --qy QY --qz QZ --qw QW --frame-id FRAME --child-frame-id CHILD``. Each transform is
published as the pose of ``child_frame_id`` in ``frame_id``: ``T_ba`` as ``{a}`` in ``{b}``.
Publish these OR load the calibrated URDF with robot_state_publisher, not both (two
publishers of one frame).

``xml.sax.saxutils`` (the attributes' quoting) is imported by the first ROS1 launch file
written, not with the module: it pulls in ``urllib.request``, ``http.client`` and ``ssl``, 40-60
ms on a 2-core machine at load 10, which ``casadi-calib verify`` never writes a file with.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.zero_pose import ZeroPose
from casadi_calib.outputs.calibration_files import atomic_write, number, vicon_zero_pose_params

StaticTransform = tuple[str, str, str, np.ndarray]
"""(name, frame_id, child_frame_id, T_frame_child)."""


def _pose_numbers(T: np.ndarray) -> list[str]:
    q = np.asarray(lie.rotation_to_quat_xyzw(np.asarray(T)[:3, :3])).ravel()
    return [number(v) for v in (*np.asarray(T)[:3, 3], *q)]


def ros1_static_transforms(transforms: Sequence[StaticTransform]) -> str:
    """A ROS1 launch file with one tf2_ros static_transform_publisher per transform."""
    from xml.sax.saxutils import quoteattr  # here: 40-60 ms of imports (module docstring)

    lines = [
        '<?xml version="1.0"?>',
        "<launch>",
        "  <!-- casadi_calib: calibrated static transforms (tf2_ros: x y z qx qy qz qw frame_id "
        "child_frame_id; m, quaternion). Use these or the calibrated URDF, not both. -->",
    ]
    for name, parent, child, T in transforms:
        args = " ".join([*_pose_numbers(T), parent, child])
        lines.append(
            f'  <node pkg="tf2_ros" type="static_transform_publisher" '
            f'name={quoteattr("calib_" + name)} args={quoteattr(args)}/>'
        )
    lines.append("</launch>")
    return "\n".join(lines) + "\n"


def ros2_static_transforms(transforms: Sequence[StaticTransform]) -> str:
    """A ROS2 Python launch file with one static_transform_publisher node per transform."""
    nodes = []
    for name, parent, child, T in transforms:
        x, y, z, qx, qy, qz, qw = _pose_numbers(T)
        args = ["--x", x, "--y", y, "--z", z, "--qx", qx, "--qy", qy, "--qz", qz, "--qw", qw,
                "--frame-id", parent, "--child-frame-id", child]
        nodes.append(
            "        Node(\n"
            '            package="tf2_ros",\n'
            '            executable="static_transform_publisher",\n'
            f"            name={('calib_' + name)!r},\n"
            f"            arguments={args!r},\n"
            "        ),\n"
        )
    return (
        '"""casadi_calib: calibrated static transforms (m, quaternion x y z w); use these or the\n'
        'calibrated URDF, not both."""\n\n'
        "from launch import LaunchDescription\n"
        "from launch_ros.actions import Node\n\n\n"
        "def generate_launch_description():\n"
        "    return LaunchDescription([\n" + "".join(nodes) + "    ])\n"
    )


def write_static_transforms(path: Path, transforms: Sequence[StaticTransform]) -> Path:
    """``.launch.py``: the ROS2 file; any other name: the ROS1 one."""
    ros2 = path.name.endswith(".py")
    text = ros2_static_transforms(transforms) if ros2 else ros1_static_transforms(transforms)
    return atomic_write(path, text)


def vicon_zero_pose_launch_document(zero: ZeroPose, subject: str, segment: str) -> str:
    """The zero pose as a ROS1 launch document: vicon_bridge's private parameters, inside its
    ``<node>`` element (copy the ``<param>`` lines into your own vicon_bridge node)."""
    lines = [
        '<?xml version="1.0"?>',
        "<launch>",
        f"  <!-- vicon_bridge zero pose of {subject}/{segment} (casadi_calib). The <param> "
        "lines go INSIDE vicon_bridge's <node> element (private parameters): copy them into "
        "yours, or run this node. -->",
        '  <node pkg="vicon_bridge" type="vicon_bridge" name="vicon" output="screen">',
    ]
    for name, value in vicon_zero_pose_params(zero, subject, segment).items():
        lines.append(f'    <param name="{name}" value="{number(value)}" type="double"/>')
    lines += ["  </node>", "</launch>"]
    return "\n".join(lines) + "\n"


def write_vicon_zero_pose_launch(path: Path, zero: ZeroPose, subject: str, segment: str) -> Path:
    return atomic_write(path, vicon_zero_pose_launch_document(zero, subject, segment))

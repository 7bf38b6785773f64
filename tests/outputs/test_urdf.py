"""robot_calibrated.urdf, urdf_origins.xml and the launch files: parsed, and the calibrated
URDF's forward kinematics (Pinocchio) against the transforms written into it."""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.outputs.launch import ros1_static_transforms, ros2_static_transforms
from casadi_calib.outputs.urdf import DEFAULT_ROOT, calibrated_urdf, urdf_origins_xml
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import bundled_urdf, load_urdf, load_urdf_string

URDF = bundled_urdf("mobile_ur10")


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.asarray(lie.se3_exp(rng.normal(scale=[0.3] * 3 + [1.0] * 3)))


@pytest.mark.parametrize("seed", range(5))
def test_calibrated_urdf_fk_equals_the_transforms(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T_ba, T_et = _random_pose(rng), _random_pose(rng)
    dq = {"elbow_joint": 0.01 * (seed + 1), "wrist_2_joint": -0.02}
    text, placements = calibrated_urdf(
        URDF.read_text(), {"T_ba": ("base_link", "arm_base", T_ba),
                           "T_et": ("ee", "tool", T_et)}, dq)
    model = load_urdf_string(text)
    original = load_urdf(URDF)
    q = rng.uniform(-1, 1, model.nv)
    assert np.allclose(pinocchio_pose(model, "arm_base", q, base="base_link"), T_ba, atol=1e-9)
    assert np.allclose(pinocchio_pose(model, "tool", q, base="ee"), T_et, atol=1e-9)
    shifted = q.copy()
    names = [original.names[j] for j in range(1, original.njoints)]
    for name, v in dq.items():
        shifted[original.joints[names.index(name) + 1].idx_v] += v
    assert np.allclose(pinocchio_pose(model, "ee", q, base="arm_base"),
                       pinocchio_pose(original, "ee", shifted, base="arm_base"), atol=1e-9)
    assert [p.joint for p in placements] == ["arm_mount", "tool_joint"]
    root = ET.fromstring(urdf_origins_xml(placements, "mobile_ur10.urdf"))
    assert [j.get("name") for j in root.findall("joint")] == ["arm_mount", "tool_joint"]


def test_a_missing_tool_frame_becomes_a_fixed_joint() -> None:
    T = np.asarray(lie.se3_exp(np.array([0.01, 0.02, 0.2, 0.1, 0.0, 0.0])))
    text, placements = calibrated_urdf(URDF.read_text(), {"T_et": ("ee", "marker", T)})
    assert placements[0].added and placements[0].joint == "ee_to_marker"
    model = load_urdf_string(text)
    assert np.allclose(pinocchio_pose(model, "marker", np.zeros(model.nv), base="ee"), T,
                       atol=1e-12)


def test_a_moving_joint_cannot_take_a_fixed_transform() -> None:
    with pytest.raises(InputError, match="not fixed"):
        calibrated_urdf(URDF.read_text(), {"T_ba": ("arm_base", "shoulder_link", np.eye(4))})


ARM_ONLY = bundled_urdf("ur10")  # an arm-only URDF whose root is the arm's base, base_link


@pytest.mark.parametrize(("base_frame", "root"), [("mount", "mount"),
                                                  ("base_link", DEFAULT_ROOT)])
def test_an_arm_base_at_the_root_gets_a_new_root_carrying_T_ba(base_frame: str, root: str
                                                               ) -> None:
    """The arm's base is the URDF's root: a new root link {b} (``base_frame``, or the default
    when that is the root's own name) and a fixed joint carrying T_ba; Pinocchio's FK of the
    written URDF from the new root is T_ba T_ae(q) T_et at random configurations."""
    rng = np.random.default_rng(7)
    T_ba, T_et = _random_pose(rng), _random_pose(rng)
    text, placements = calibrated_urdf(
        ARM_ONLY.read_text(), {"T_ba": (base_frame, "base_link", T_ba),
                               "T_et": ("ee", "tool", T_et)}, source="ur10.urdf")
    model, original = load_urdf_string(text), load_urdf(ARM_ONLY)
    assert model.frames[1].name == root  # the first frame after the universe: the root link
    assert placements[0].added and placements[0].joint == f"{root}_to_base_link"
    assert placements[0].parent_link == root and placements[0].parent_frame == base_frame
    assert model.nv == original.nv
    for _ in range(5):
        q = rng.uniform(-2, 2, model.nv)
        expected = T_ba @ pinocchio_pose(original, "ee", q, base="base_link") @ T_et
        assert np.abs(pinocchio_pose(model, "tool", q, base=root) - expected).max() < 1e-9
    xml = ET.fromstring(urdf_origins_xml(placements, "ur10.urdf"))
    joint = xml.findall("joint")[0]
    assert joint.find("parent").get("link") == root  # type: ignore[union-attr]
    assert joint.find("child").get("link") == "base_link"  # type: ignore[union-attr]


def test_a_new_root_cannot_hang_from_a_link_below_the_root() -> None:
    with pytest.raises(InputError, match=r"ur10.urdf: T_ba: link 'base_link' is the root.*"
                       r"'wrist_1_link' is a link below it.*base_frame"):
        calibrated_urdf(ARM_ONLY.read_text(), {"T_ba": ("wrist_1_link", "base_link",
                                                        np.eye(4))}, source="ur10.urdf")


def test_static_transform_publisher_arguments() -> None:
    T = np.asarray(lie.se3_exp(np.array([0.1, 0.2, 0.3, 0.2, -0.1, 0.4])))
    q = np.asarray(lie.rotation_to_quat_xyzw(T[:3, :3])).ravel()
    ros1 = ET.fromstring(ros1_static_transforms([("T_ba", "base_link", "arm_base", T)]))
    (node,) = ros1.findall("node")
    args = node.get("args", "").split()
    assert node.get("pkg") == "tf2_ros" and node.get("type") == "static_transform_publisher"
    assert np.allclose([float(a) for a in args[:7]], [*T[:3, 3], *q]) and args[7:] == [
        "base_link", "arm_base"]
    tree = ast.parse(ros2_static_transforms([("T_ba", "base_link", "arm_base", T)]))
    (call,) = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
               and getattr(n.func, "id", "") == "Node"]
    (kw,) = [k for k in call.keywords if k.arg == "arguments"]
    a = ast.literal_eval(kw.value)
    flags = a[0::2]
    assert flags == ["--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw", "--frame-id",
                     "--child-frame-id"]
    assert np.allclose([float(v) for v in a[1:14:2]], [*T[:3, 3], *q])
    assert a[15] == "base_link" and a[17] == "arm_base"


def test_bundled_arm_result_matches_its_calibrated_urdf(
    bundled_solved: tuple[Path, dict[str, Any]],
) -> None:
    import json

    folder = bundled_solved[0] / "arm"
    doc = json.loads((folder / "result.json").read_text())
    model = load_urdf(folder / "robot_calibrated.urdf")
    q = np.zeros(model.nv)
    for block, (frame, base) in {"T_ba": ("arm_base", "base_link"),
                                 "T_et": ("tool", "ee")}.items():
        expected = np.asarray(doc["estimates"][block]["matrix"])
        assert np.abs(pinocchio_pose(model, frame, q, base=base) - expected).max() < 1e-9
        assert doc["frames"][block] == {"parent": base, "child": frame}
    ET.parse(folder / "urdf_origins.xml")
    ET.parse(folder / "static_transforms.launch")
    v = doc["validation"]
    assert v["method"] == "leave-one-window-out" and len(v["per_sample"]) == 8

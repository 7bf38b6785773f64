"""robot_calibrated.urdf and urdf_origins.xml on a small hand-written URDF: transforms written
through chains of fixed joints (hand-composed origins), a joint without ``<axis>`` (URDF's
default x), comments and the prologue kept, and urdf_origins.xml's exact layout."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.errors import InputError
from casadi_calib.outputs.urdf import calibrated_urdf, urdf_origins_xml

# world -> base (fixed) -> mount (fixed, o_m) -> arm_base (fixed) ; base -> sensor (fixed, o_s);
# arm_base -> link1 (revolute j1, no <axis>), link1 -> link2 (revolute j2, axis z),
# base -> wheel (continuous).
O_M = ((0.1, -0.2, 0.3), (0.2, -0.1, 0.4))
O_S = ((-0.05, 0.15, 0.02), (0.0, 0.3, -0.2))
URDF = f"""<?xml version="1.0"?>
<!-- a hand-written test robot -->
<robot name="t">
  <!-- kept comment -->
  <link name="world"/>
  <link name="base"/>
  <link name="mount"/>
  <link name="arm_base"/>
  <link name="sensor"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="wheel"/>
  <joint name="world_base" type="fixed">
    <parent link="world"/><child link="base"/>
  </joint>
  <joint name="base_mount" type="fixed">
    <parent link="base"/><child link="mount"/>
    <origin xyz="{' '.join(map(str, O_M[0]))}" rpy="{' '.join(map(str, O_M[1]))}"/>
  </joint>
  <joint name="arm_mount" type="fixed">
    <parent link="mount"/><child link="arm_base"/>
  </joint>
  <joint name="base_sensor" type="fixed">
    <parent link="base"/><child link="sensor"/>
    <origin xyz="{' '.join(map(str, O_S[0]))}" rpy="{' '.join(map(str, O_S[1]))}"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="arm_base"/><child link="link1"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0.1 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="wheel_joint" type="continuous">
    <parent link="mount"/><child link="wheel"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
"""


def _T(xyz: tuple[float, ...] | np.ndarray, rpy: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """URDF origin: rpy is fixed-axis x, then y, then z (R = Rz Ry Rx)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def _origin(xml: str, joint: str) -> np.ndarray:
    el = next(j for j in ET.fromstring(xml).iter("joint") if j.get("name") == joint)
    o = el.find("origin")
    assert o is not None
    return _T([float(v) for v in o.get("xyz", "").split()],
              [float(v) for v in o.get("rpy", "").split()])


T_CAL = _T((0.01, 0.02, 0.05), (0.03, -0.02, 0.6))


def test_a_transform_from_a_frame_above_goes_through_the_fixed_joints() -> None:
    """T_ba of {arm_base} in {base}: arm_mount's parent is {mount}, so its origin is
    T_mount,base T_ba = o_m^-1 T_ba."""
    text, written = calibrated_urdf(URDF, {"T_ba": ("base", "arm_base", T_CAL)})
    expected = np.linalg.inv(_T(*O_M)) @ T_CAL
    np.testing.assert_allclose(_origin(text, "arm_mount"), expected, atol=1e-12)
    np.testing.assert_allclose(written[0].origin, expected, atol=1e-12)
    assert (written[0].block, written[0].parent_frame, written[0].joint,
            written[0].parent_link) == ("T_ba", "base", "arm_mount", "mount")


def test_a_transform_from_a_sibling_branch() -> None:
    """{arm_base} in {sensor} (base -> sensor and base -> mount -> arm_base): the origin is
    T_mount,sensor T = o_m^-1 o_s T."""
    text, _ = calibrated_urdf(URDF, {"T_sa": ("sensor", "arm_base", T_CAL)})
    expected = np.linalg.inv(_T(*O_M)) @ _T(*O_S) @ T_CAL
    np.testing.assert_allclose(_origin(text, "arm_mount"), expected, atol=1e-12)


def test_a_moving_joint_between_the_frames_is_named() -> None:
    with pytest.raises(InputError, match=r"^<URDF>: T_x: joint 'wheel_joint' \(continuous\) "
                                         r"moves between 'mount' and 'wheel'"):
        calibrated_urdf(URDF, {"T_x": ("wheel", "arm_base", T_CAL)})


def test_an_offset_on_a_joint_without_axis_turns_about_x() -> None:
    """URDF's default axis is x: j1's origin becomes P Rot_x(dq)."""
    dq = 0.07
    text, _ = calibrated_urdf(URDF, {}, {"j1": dq, "j2": -0.03})
    np.testing.assert_allclose(_origin(text, "j1"), _T((0, 0, 0.2), (dq, 0, 0)), atol=1e-12)
    np.testing.assert_allclose(_origin(text, "j2"), _T((0, 0.1, 0.3), (0, 0, -0.03)),
                               atol=1e-12)


def test_comments_and_the_prologue_are_kept() -> None:
    text, _ = calibrated_urdf(URDF, {"T_ba": ("base", "arm_base", T_CAL)})
    assert text.startswith('<?xml version="1.0"?>\n<!-- a hand-written test robot -->\n<robot')
    assert "<!-- kept comment -->" in text
    text, _ = calibrated_urdf(URDF[URDF.index("<robot"):], {})
    assert text.startswith('<?xml version="1.0"?>\n<robot name="t">')


def test_placements_are_recorded_and_laid_out_in_urdf_origins_xml() -> None:
    """A calibrated placement of j2 (with its offset) and a transform: each Placement's fields
    against the URDF, and urdf_origins.xml's text exactly (numbers replaced by N; checked above
    and in tests/outputs/test_urdf_placements.py)."""
    P = _T((0.001, 0.1, 0.3), (0.002, 0.0, 0.01))
    text, written = calibrated_urdf(URDF, {"T_ba": ("mount", "arm_base", T_CAL)},
                                    {"j2": 0.02}, placements={"j2": P})
    t, p = written
    assert (t.joint, t.parent_link) == ("arm_mount", "mount")
    np.testing.assert_allclose(t.origin, T_CAL, atol=0)  # {mount} is the joint's parent
    assert (p.block, p.parent_frame, p.child, p.joint, p.parent_link, p.added) == (
        "P_j2", "link1", "link2", "j2", "link1", False)
    np.testing.assert_allclose(p.T, P, atol=0)
    np.testing.assert_allclose(p.origin, P @ _T((0, 0, 0), (0, 0, 0.02)), atol=1e-12)
    np.testing.assert_allclose(_T(p.origin[:3, 3], p.rpy), p.origin, atol=1e-12)
    np.testing.assert_allclose(_origin(text, "j2"), p.origin, atol=1e-12)
    xml = urdf_origins_xml(written, "t.urdf")
    skeleton = re.sub(r'(xyz|rpy)="[^"]*"', r'\1="N"', xml)
    assert skeleton == (
        '<?xml version="1.0"?>\n'
        '<calibrated_joints generator="casadi_calib" urdf="t.urdf">\n'
        "  <!-- T_ba: {arm_base} in {mount} (m, rad); replaces joint arm_mount; rpy is "
        "ambiguous near pitch +-90 deg -->\n"
        '  <joint name="arm_mount" type="fixed">\n'
        '    <parent link="mount" />\n'
        '    <child link="arm_base" />\n'
        '    <origin xyz="N" rpy="N" />\n'
        "  </joint>\n"
        "  <!-- P_j2: joint j2's calibrated origin, {link2} in {link1} at zero motion (m, rad), "
        "its offset folded in (origin Rot(axis, dq)); replaces the joint; rpy is ambiguous "
        "near pitch +-90 deg -->\n"
        '  <joint name="j2" type="revolute">\n'
        '    <parent link="link1" />\n'
        '    <child link="link2" />\n'
        '    <origin xyz="N" rpy="N" />\n'
        '    <axis xyz="N" />\n'
        '    <limit lower="-3" upper="3" effort="1" velocity="1" />\n'
        "  </joint>\n"
        "</calibrated_joints>\n"
    )
    root = ET.fromstring(xml)
    o = root.findall("joint")[1].find("origin")
    assert o is not None
    np.testing.assert_allclose(_T([float(v) for v in o.get("xyz", "").split()],
                                  [float(v) for v in o.get("rpy", "").split()]), p.origin,
                               atol=1e-12)
    # the last joint ends the file; one before it is followed by the next comment
    xml = urdf_origins_xml(written[::-1], "t.urdf")
    assert xml.endswith("  </joint>\n</calibrated_joints>\n")
    assert "</joint>\n  <!-- T_ba" in xml

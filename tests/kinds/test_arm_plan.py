"""kinds/arm_plan.py: the ``[plan]`` table's refusals, read whole, and the limits it checks
home +- span against (the URDF's own ``<limit>`` elements, read here by ElementTree)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib.resources import files
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import CalibError
from casadi_calib.kinds.arm_plan import coordinate_limits
from casadi_calib.pipeline import load_problem
from casadi_calib.robot.model import describe_joints
from casadi_calib.simulate import default_model

HOME = "[0.0, -1.57, 1.57, -1.57, -1.57, 0.0]"
TWO_PI = 6.283185307179586  # the bundled UR10's wrist_3_joint limit, rad


def _problem(tmp_path: Path, plan: str) -> Path:
    """An arm problem of the bundled robot with ``[plan]`` at line 8."""
    path = tmp_path / "plan.toml"
    path.write_text('kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n[noise]\n'
                    "sigma_position = 0.0005\nsigma_rotation = 0.001\n[plan]\n" + plan)
    return path


@pytest.mark.parametrize(
    ("plan", "says"),
    [
        (f"poses = 6.5\nhome = {HOME}\nspan = 0.5\n",
         "8: plan.poses: expected a whole number, got 6.5"),
        ('poses = 6\nhome = [0.0, "a"]\nspan = 0.5\n',
         "9: plan.home: expected a list of numbers, got list [0.0, 'a']"),
        (f'poses = 6\nhome = {HOME}\nspan = "wide"\n',
         "10: plan.span: expected a number or a table of numbers, got string 'wide'"),
        (f'poses = 6\nhome = {HOME}\nspan = {{ elbow_joint = "x" }}\n',
         "10: plan.span.elbow_joint: expected a number, got string 'x'"),
        (f"poses = 6\nhome = {HOME}\nspan = {{}}\n",
         "10: plan.span: expected at least one coordinate"),
        (f"poses = 6\nhome = {HOME}\nspan = 0.5\ntool_box = 3\n",
         "11: plan.tool_box: expected a table, got integer 3"),
        (f"poses = 6\nhome = {HOME}\nspan = 0.5\ntool_box = {{ min = [0, 0, 0] }}\n",
         "11: plan.tool_box: expected both min = [x, y, z] and max = [x, y, z] (m)"),
        ("poses = 6\nhome = [0.0, -1.57, 1.57, -1.57, -1.57, 5.0]\nspan = 1.3\n",
         "10: plan.span: wrist_3_joint: home 5 +- 1.3 leaves the URDF's limits "
         "[-6.28319, 6.28319]"),
    ],
)
def test_a_bad_plan_is_one_whole_line(tmp_path: Path, plan: str, says: str) -> None:
    path = _problem(tmp_path, plan)
    with pytest.raises(CalibError) as raised:
        load_problem(path)
    assert str(raised.value) == f"{path}:{says}"


def test_home_plus_span_may_reach_a_limit_exactly(tmp_path: Path) -> None:
    span = TWO_PI - 5.0
    assert 5.0 + span == TWO_PI  # the sum in floating point is the limit itself
    spec = load_problem(_problem(
        tmp_path, f"poses = 6\nhome = [0.0, -1.57, 1.57, -1.57, -1.57, 5.0]\nspan = {span!r}\n"))
    assert spec.kind == "arm"


def test_the_limits_are_the_urdf_s() -> None:
    urdf = ET.parse(str(files("casadi_calib") / "data" / "mobile_ur10.urdf"))
    limits = {j.get("name"): (float(lim.get("lower")), float(lim.get("upper")))
              for j in urdf.iter("joint") if (lim := j.find("limit")) is not None
              and j.get("type") in ("revolute", "prismatic")}
    model = default_model()
    lower, upper = coordinate_limits(model)
    assert lower.shape == upper.shape == (model.nv,)
    got = {s.name: (lower[s.idx_v], upper[s.idx_v]) for s in describe_joints(model)}
    assert got == limits and len(got) == 6


def test_a_continuous_joint_and_a_planar_joint_have_no_limits() -> None:
    """A continuous joint (nq 2, nv 1) and a planar one (nq 4, nv 3) beside a limited one."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "spin")
    j = model.addJoint(j, pin.JointModelRY(), pin.SE3.Identity(), "lift")
    model.addJoint(j, pin.JointModelPlanar(), pin.SE3.Identity(), "base")
    model.lowerPositionLimit[2], model.upperPositionLimit[2] = -1.5, 0.5  # lift's q index
    lower, upper = coordinate_limits(model)
    np.testing.assert_array_equal(lower, [-np.inf, -1.5, -np.inf, -np.inf, -np.inf])
    np.testing.assert_array_equal(upper, [np.inf, 0.5, np.inf, np.inf, np.inf])

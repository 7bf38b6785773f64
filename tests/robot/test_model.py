"""robot/model.py in this process: the joints' coordinates against Pinocchio's own indices,
``q`` in its accepted shapes, random configurations against the same seeded draw scaled by
hand, the frame list of an error, and every URDF refusal's line in full (the checks run on the
XML before Pinocchio parses it, so a loop cannot reach Pinocchio, which crashes on one; the
subprocess test in test_kinematics.py guards that end to end). Cheap: no bundled model."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot import model as rm

LINKS = '<link name="a"/><link name="b"/><link name="c"/><link name="d"/>'


def joint(name: str | None, parent: str | None, child: str | None, kind: str = "fixed",
          axis: str | None = None) -> str:
    named = "" if name is None else f' name="{name}"'
    ax = "" if axis is None else f'<axis xyz="{axis}"/>'
    limit = ('<limit lower="-1" upper="1" effort="1" velocity="1"/>'
             if kind in ("revolute", "prismatic") else "")
    up = "" if parent is None else f'<parent link="{parent}"/>'
    down = "" if child is None else f'<child link="{child}"/>'
    return f'<joint{named} type="{kind}">{up}{down}{ax}{limit}</joint>'


def robot(*joints: str) -> str:
    return f'<robot name="r">{LINKS}{"".join(joints)}</robot>'


def arm(root_joint: str | None = "planar") -> Any:
    """a -(revolute z)- b -(continuous x)- c -(prismatic y)- d, on a planar root joint."""
    return rm.load_urdf_string(robot(joint("j1", "a", "b", "revolute", "0 0 1"),
                                     joint("j2", "b", "c", "continuous", "1 0 0"),
                                     joint("j3", "c", "d", "prismatic", "0 1 0")),
                               root_joint=root_joint)


@pytest.mark.parametrize("root_joint", ["planar", "xy_yaw", None])
def test_each_joints_coordinates_are_pinocchios(root_joint: str | None) -> None:
    model = arm(root_joint)
    specs = rm.describe_joints(model)
    assert [s.name for s in specs] == list(model.names)[1:]
    for i, spec in enumerate(specs, start=1):
        assert (spec.idx_v, spec.nv, spec.idx_q, spec.nq) == (
            model.joints[i].idx_v, model.joints[i].nv, model.joints[i].idx_q, model.joints[i].nq)
    assert [s.kind for s in specs[-3:]] == ["revolute", "revolute", "prismatic"]
    assert [s.axis for s in specs[-3:]] == [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]
    assert [s.unbounded for s in specs[-3:]] == [False, True, False]


def test_q_as_a_row_or_a_column_is_a_vector() -> None:
    model = arm()
    q = np.arange(1.0, 7.0) / 10
    for shaped in (q, q.reshape(1, -1), q.reshape(-1, 1), list(q)):
        out = rm.check_q(model, shaped)
        assert out.shape == (6,) and out.tolist() == q.tolist()
    with pytest.raises(InputError) as err:
        rm.check_q(model, q.reshape(2, 3))
    assert str(err.value) == ("q has shape (2, 3); model 'r' expects 6 coordinates "
                              "(base_joint/x, base_joint/y, base_joint/yaw, j1, j2, j3)")


def test_random_q_scales_angles_and_distances() -> None:
    """Planar root (x, y: distance; yaw: angle), j1 and j2 angles, j3 a distance: the same
    seeded uniform draw in [-1, 1] times those scales."""
    model = arm()
    q = rm.random_q(model, np.random.default_rng(3), angle=0.5, distance=2.0)
    expected = np.random.default_rng(3).uniform(-1.0, 1.0, 6) * [2.0, 2.0, 0.5, 0.5, 0.5, 2.0]
    np.testing.assert_array_equal(q, expected)


@pytest.mark.parametrize("root_joint", ["planar", "xy_yaw", None])
def test_position_limits_are_the_bounded_revolute_and_prismatic_joints(
        root_joint: str | None) -> None:
    """The arm's j1 (revolute, -1..1 rad) and j3 (prismatic, -1..1 m) as the URDF writes
    them; not the continuous j2, not a revolute j4 whose ``<limit>`` has no lower/upper
    (urdfdom's 0, 0), nor the root joint's coordinates (Pinocchio: +-1.797e308)."""
    no_bounds = ('<joint name="j4" type="revolute"><parent link="d"/><child link="e"/>'
                 '<axis xyz="0 0 1"/><limit effort="1" velocity="1"/></joint>')
    xml = robot(joint("j1", "a", "b", "revolute", "0 0 1"),
                joint("j2", "b", "c", "continuous", "1 0 0"),
                joint("j3", "c", "d", "prismatic", "0 1 0"), no_bounds)
    model = rm.load_urdf_string(xml.replace(LINKS, LINKS + '<link name="e"/>'),
                                root_joint=root_joint)
    assert rm.position_limits(model) == {"j1": rm.PositionLimit(-1.0, 1.0, "revolute"),
                                         "j3": rm.PositionLimit(-1.0, 1.0, "prismatic")}
    assert rm.position_limits(model)["j1"].range == 2.0


def test_frames_like_adds_how_many_more_only_when_some_are_left_out() -> None:
    model = arm(None)
    names = [n for n in rm.frame_names(model) if n != "universe"]
    every = rm.frames_like(model, "zzz", most=len(names))
    assert "more" not in every and sorted(every.split(", ")) == sorted(names)
    fewer = rm.frames_like(model, "zzz", most=len(names) - 2)
    assert fewer.endswith(" (2 more)") and len(fewer.split(", ")) == len(names) - 2


@pytest.mark.parametrize(("body", "line"), [
    (joint("j1", "a", None), "r.urdf: joint 'j1' has no <parent link=...> or <child link=...>"),
    (joint("j1", None, "b"), "r.urdf: joint 'j1' has no <parent link=...> or <child link=...>"),
    (joint(None, "a", None), "r.urdf: joint '?' has no <parent link=...> or <child link=...>"),
    (joint("j1", "c", "c"), "r.urdf: joint 'j1': its parent and its child are the same link "
                            "'c'; a URDF's joints make a tree"),
    (joint("j1", "a", "b") + joint("j2", "b", "c") + joint("j3", "c", "d")
     + joint("j4", "d", "b"),
     "r.urdf: link 'b' is the child of two joints, 'j1' and 'j4': a URDF's joints make a tree "
     "(a kinematic loop cannot be described; remove the joint that closes it)"),
    (joint("j1", "b", "c") + joint("j2", "c", "d") + joint("j3", "d", "b"),
     # parents followed from c (the first child): j1 to b, j3 to d, j2 back to c
     "r.urdf: joints 'j1', 'j3', 'j2' form a loop through link 'c': a URDF's joints make a "
     "tree"),
])
def test_a_urdf_that_is_not_a_tree_is_one_line(body: str, line: str) -> None:
    with pytest.raises(ModelError) as err:
        rm._check_tree(ET.fromstring(robot(body)), "r.urdf")
    assert str(err.value) == line


@pytest.mark.parametrize("axis", ["0 0 0", "1 0", "1 x 0", "nan 0 1"])
def test_a_moving_joints_axis_is_three_numbers_not_all_zero(axis: str) -> None:
    element = ET.fromstring(joint("j1", "a", "b", "revolute", axis))
    with pytest.raises(ModelError) as err:
        rm._check_axis(element, "r.urdf")
    assert str(err.value) == (f"r.urdf: joint 'j1' has axis xyz={axis!r}: expected three "
                              "numbers, not all zero (its direction, e.g. '0 0 1')")
    rm._check_axis(ET.fromstring(joint("j1", "a", "b", "revolute", "0 0 2")), "r.urdf")
    rm._check_axis(ET.fromstring(joint("j1", "a", "b", "revolute")), "r.urdf")


def test_a_refusal_without_a_reason_on_stderr_gives_pinocchios(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def refuses(*_: Any) -> Any:
        raise ValueError("the URDF is not valid")

    monkeypatch.setattr(pin, "buildModelFromXML", refuses)
    with pytest.raises(ModelError) as err:
        rm.load_urdf_string(robot(joint("j1", "a", "b")), source="r.urdf")
    assert str(err.value) == "r.urdf: Pinocchio cannot read this URDF: the URDF is not valid"


def test_a_parses_warnings_stay_on_stderr_line_by_line(
        monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]) -> None:
    build = pin.buildModelFromXML

    def warns(xml: str, *rest: Any) -> Any:
        os.write(2, b"Warning: one\nWarning: two\n")
        return build(xml, *rest)

    monkeypatch.setattr(pin, "buildModelFromXML", warns)
    model = rm.load_urdf_string('<robot name="r"><link name="a"/><link name="b"/>'
                                + joint("j1", "a", "b", "revolute", "0 0 1") + "</robot>")
    assert model.nv == 1
    assert capfd.readouterr().err == "Warning: one\nWarning: two\n"

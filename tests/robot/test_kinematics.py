"""Symbolic forward kinematics against pinocchio.framesForwardKinematics and the UR10's DH table."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot.kinematics import (
    evaluate_pose,
    fk_expression,
    forward_kinematics,
    pinocchio_pose,
)
from casadi_calib.robot.model import (
    bundled_urdf,
    coordinate_names,
    describe_joints,
    joint_positions_to_q,
    load_urdf,
    load_urdf_string,
    random_q,
    to_pinocchio_q,
)

TOL = 1e-12
N_CONFIGS = 100

UR10_DH = {  # standard DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
    "d": [0.1273, 0, 0, 0.163941, 0.1157, 0.0922],
    "a": [0, -0.612, -0.5723, 0, 0, 0],
    "alpha": [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0],
}


def rot(axis: str, t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T = np.eye(4)
    T[i, i], T[j, j], T[i, j], T[j, i] = c, c, -s, s
    return T


def trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def ur10_dh(theta: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    for th, d, a, al in zip(theta, UR10_DH["d"], UR10_DH["a"], UR10_DH["alpha"], strict=True):
        T = T @ rot("z", th) @ trans(0, 0, d) @ trans(a, 0, 0) @ rot("x", al)
    return T


def random_configs(model: Any, seed: int, n: int = N_CONFIGS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([random_q(model, rng) for _ in range(n)])


def max_error(model: Any, frame: str, base: str | None = None, seed: int = 0,
              fk: ca.Function | None = None, reference: Any = None) -> float:
    """Max entry error of the CasADi FK against Pinocchio over random configurations."""
    fk = fk if fk is not None else forward_kinematics(model, frame, base)
    Q = random_configs(model, seed)
    T = evaluate_pose(fk, Q)
    T_ref = np.stack([pinocchio_pose(reference or model, frame, q, base) for q in Q])
    return float(np.max(np.abs(T - T_ref)))


def random_origin(rng: np.random.Generator) -> str:
    xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.5, 0.5, 3))
    rpy = " ".join(f"{v:.6f}" for v in rng.uniform(-np.pi, np.pi, 3))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def chain_urdf(joints: Sequence[tuple[str, str | None]], seed: int = 0) -> str:
    """A serial URDF l0 - j1 - l1 - ... with random origins; joints are (type, axis)."""
    rng = np.random.default_rng(seed)
    parts = ['<robot name="chain">', '<link name="l0"/>']
    for k, (kind, axis) in enumerate(joints, start=1):
        axis_el = f'<axis xyz="{axis}"/>' if axis else ""
        limit = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
        parts += [f'<link name="l{k}"/>',
                  f'<joint name="j{k}" type="{kind}"><parent link="l{k - 1}"/>'
                  f'<child link="l{k}"/>{random_origin(rng)}{axis_el}{limit}</joint>']
    return "\n".join([*parts, "</robot>"])


def mobile(root_joint: str = "planar") -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"), root_joint=root_joint)


def with_origin(xml: str, joint: str, T: np.ndarray) -> str:
    """The URDF text with ``joint``'s origin replaced by the pose T (rpy = Rz Ry Rx)."""
    xyz = " ".join(f"{v:.17g}" for v in T[:3, 3])
    rpy = " ".join(f"{v:.17g}" for v in pin.rpy.matrixToRpy(T[:3, :3]))
    origin = f'<origin xyz="{xyz}" rpy="{rpy}"/>'
    pattern = rf'(<joint name="{joint}".*?)<origin [^>]*/>'
    return re.sub(pattern, rf"\g<1>{origin}", xml, count=1, flags=re.S)


def random_transform(rng: np.random.Generator) -> np.ndarray:
    return np.array(pin.SE3.Random().homogeneous) @ trans(*rng.uniform(-0.3, 0.3, 3))


# --- bundled models ---------------------------------------------------------------------------

BUNDLED = [("ur10", None), ("arm7_prismatic", None), ("mobile_ur10", "planar"),
           ("mobile_ur10", "xy_yaw")]


@pytest.mark.parametrize(("name", "root_joint"), BUNDLED)
def test_bundled_models_match_pinocchio_on_every_frame(name: str, root_joint: str | None) -> None:
    model = load_urdf(bundled_urdf(name), root_joint=root_joint)
    for seed, frame in enumerate(f.name for f in model.frames):
        assert max_error(model, frame, seed=seed) <= TOL, frame


def test_ur10_is_the_dh_product() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    fk = forward_kinematics(model, "ee")
    Q = random_configs(model, seed=1)
    err = max(np.abs(evaluate_pose(fk, q) - ur10_dh(q)).max() for q in Q)
    assert err <= TOL


def test_mobile_arm_between_mount_and_flange_is_the_ur10_and_ignores_the_base() -> None:
    model = mobile()
    q = ca.SX.sym("q", model.nv)
    T_ae = fk_expression(model, "ee", q, base="arm_base")
    assert not ca.depends_on(T_ae, q[:3])  # the base joint is above {a}: not in the expression
    fk = ca.Function("T_ae", [q], [T_ae])
    Q = random_configs(model, seed=2)
    assert max(np.abs(np.array(fk(q)) - ur10_dh(q[3:])).max() for q in Q) <= TOL


def test_arm7_has_the_joint_types_it_claims() -> None:
    model = load_urdf(bundled_urdf("arm7_prismatic"))
    assert [s.shortname for s in describe_joints(model)] == [
        "RZ", "RY", "RevoluteUnaligned", "RUBX", "RevoluteUnaligned",
        "RevoluteUnboundedUnaligned", "RX", "PY", "PrismaticUnaligned"]
    assert (model.nq, model.nv) == (11, 9)


def test_urdf_planar_joint_carrying_the_arm() -> None:
    xml = bundled_urdf("mobile_ur10").read_text()
    xml = xml.replace('<link name="base_link"/>', '<link name="odom"/><link name="base_link"/>'
                      '<joint name="base_joint" type="planar"><parent link="odom"/>'
                      '<child link="base_link"/><origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>'
                      '<axis xyz="0 0 1"/></joint>', 1)
    model = load_urdf_string(xml)
    assert describe_joints(model)[0].shortname == "Planar"
    assert max_error(model, "tool", seed=3) <= TOL
    assert max_error(model, "tool", base="odom", seed=4) <= TOL


def test_planar_coordinates_are_x_y_yaw() -> None:
    for root_joint in ("planar", "xy_yaw"):
        model = mobile(root_joint)
        assert coordinate_names(model)[:3] == ["base_joint/x", "base_joint/y", "base_joint/yaw"]
        q = np.zeros(model.nv)
        q[:3] = (1.5, -2.0, 0.7)
        T = evaluate_pose(forward_kinematics(model, "base_link"), q)
        np.testing.assert_allclose(T, trans(1.5, -2.0, 0) @ rot("z", 0.7), atol=TOL)


# --- every joint type -------------------------------------------------------------------------

JOINT_TYPES = [
    ("revolute", "1 0 0", "RX"), ("revolute", "0 1 0", "RY"), ("revolute", "0 0 1", "RZ"),
    ("revolute", "0.3 0.5 0.81", "RevoluteUnaligned"), ("revolute", "0 0 -1", "RevoluteUnaligned"),
    ("continuous", "1 0 0", "RUBX"), ("continuous", "0 1 0", "RUBY"),
    ("continuous", "0 0 1", "RUBZ"), ("continuous", "-0.2 0.9 0.4", "RevoluteUnboundedUnaligned"),
    ("prismatic", "1 0 0", "PX"), ("prismatic", "0 1 0", "PY"), ("prismatic", "0 0 1", "PZ"),
    ("prismatic", "0.3 -0.5 0.81", "PrismaticUnaligned"), ("planar", "0 0 1", "Planar"),
]


@pytest.mark.parametrize(("kind", "axis", "shortname"), JOINT_TYPES)
def test_each_joint_type(kind: str, axis: str, shortname: str) -> None:
    # the joint between two others, then a fixed joint: placements before and after it matter
    model = load_urdf_string(chain_urdf([("revolute", "0 0 1"), (kind, axis), ("fixed", None),
                                         ("revolute", "1 0 0")], seed=len(shortname)))
    assert describe_joints(model)[1].shortname == shortname
    assert max_error(model, "l4") <= TOL
    assert max_error(model, "l3", base="l1", seed=5) <= TOL


def composite_model() -> Any:
    """A composite root of every kind of component, with non-trivial internal placements."""
    rng = np.random.default_rng(7)
    place = [pin.SE3(random_transform(rng)) for _ in range(4)]
    inner = pin.JointModelComposite(pin.JointModelRUBZ(), place[0])
    inner.addJoint(pin.JointModelPrismaticUnaligned(0.6, 0.0, 0.8), place[1])
    root = pin.JointModelComposite(pin.JointModelPX())
    root.addJoint(pin.JointModelPlanar(), place[2])
    root.addJoint(inner, place[3])
    root.addJoint(pin.JointModelRevoluteUnaligned(0.0, 0.6, -0.8))
    return load_urdf(bundled_urdf("ur10"), root_joint=root)


def test_composite_root_joint() -> None:
    model = composite_model()
    spec = describe_joints(model)[0]
    assert (spec.kind, spec.nv, spec.nq) == ("composite", 7, 9)
    assert coordinate_names(model)[:7] == [f"base_joint/{k}" for k in range(7)]
    assert max_error(model, "ee", seed=8) <= TOL
    assert max_error(model, "wrist_1_link", base="base_link", seed=9) <= TOL


def test_to_pinocchio_q_stores_cos_sin() -> None:
    model = load_urdf_string(chain_urdf([("continuous", "0 0 1"), ("planar", "0 0 1"),
                                         ("prismatic", "1 0 0")]))
    q_pin = to_pinocchio_q(model, [0.5, 1.0, 2.0, -0.3, 0.25])
    expected = [np.cos(0.5), np.sin(0.5), 1.0, 2.0, np.cos(-0.3), np.sin(-0.3), 0.25]
    np.testing.assert_allclose(q_pin, expected, atol=0)


# --- bases, backends, MX ----------------------------------------------------------------------

@pytest.mark.parametrize(("frame", "base"), [
    ("tool", "arm_base"), ("base_link", "tool"), ("wrist_2_link", "upper_arm_link"),
    ("universe", "ee"), ("tool", "tool")])
def test_base_frames(frame: str, base: str) -> None:
    assert max_error(mobile(), frame, base=base, seed=10) <= TOL


def test_base_in_another_branch() -> None:
    model = load_urdf(bundled_urdf("arm7_prismatic"))
    assert max_error(model, "finger_left", base="finger_right", seed=11) <= TOL


def test_mx_q_gives_the_same_pose() -> None:
    model = load_urdf(bundled_urdf("arm7_prismatic"))
    q = ca.MX.sym("q", model.nv)
    fk_mx = ca.Function("fk", [q], [fk_expression(model, "tool", q, base="link2")])
    assert max_error(model, "tool", base="link2", fk=fk_mx, seed=12) <= TOL


def pinocchio_casadi_available() -> bool:
    try:
        import pinocchio.casadi  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not pinocchio_casadi_available(), reason="pinocchio.casadi not installed")
def test_backends_agree() -> None:
    model = mobile()
    rng = np.random.default_rng(13)
    T_ba = random_transform(rng)
    ours = forward_kinematics(model, "tool", "arm_base", {"tool_joint": T_ba}, backend="casadi")
    theirs = forward_kinematics(model, "tool", "arm_base", {"tool_joint": T_ba},
                                backend="pinocchio")
    Q = random_configs(model, seed=14)
    assert np.abs(evaluate_pose(ours, Q) - evaluate_pose(theirs, Q)).max() <= TOL


@pytest.mark.skipif(pinocchio_casadi_available(), reason="pinocchio.casadi is installed")
def test_pinocchio_backend_unavailable_is_an_error() -> None:
    with pytest.raises(InputError, match=r"pinocchio\.casadi"):
        forward_kinematics(mobile(), "tool", backend="pinocchio")


# --- symbolic placements ----------------------------------------------------------------------

def test_symbolic_arm_mount_matches_the_urdf_with_that_origin() -> None:
    """T_ba replaces the fixed joint arm_mount, which Pinocchio folded into the arm's joints."""
    model = mobile()
    xml = bundled_urdf("mobile_ur10").read_text()
    T_ba = ca.SX.sym("T_ba", 4, 4)
    fk = forward_kinematics(model, "tool", placements={"arm_mount": T_ba},
                            parameters={"T_ba": T_ba})
    rng = np.random.default_rng(15)
    for seed in range(3):
        T_value = random_transform(rng)
        reference = load_urdf_string(with_origin(xml, "arm_mount", T_value), root_joint="planar")
        Q = random_configs(model, seed=seed)
        T = evaluate_pose(fk, Q, T_value)
        T_ref = np.stack([pinocchio_pose(reference, "tool", q) for q in Q])
        assert np.abs(T - T_ref).max() <= TOL


def test_tool_and_moving_joint_placements_against_a_modified_copy() -> None:
    model = load_urdf(bundled_urdf("mobile_ur10"), root_joint="xy_yaw")
    before = [np.array(M.homogeneous) for M in model.jointPlacements]
    rng = np.random.default_rng(16)
    T_elbow, T_et = random_transform(rng), random_transform(rng)
    copy = pin.Model(model)
    elbow = copy.getJointId("elbow_joint")
    # upper_arm_link sits at shoulder_lift_joint's origin, so the URDF origin of elbow_joint is
    # its Pinocchio joint placement and the copy can be edited directly.
    copy.jointPlacements[elbow] = pin.SE3(T_elbow)
    tool_frame = copy.frames[copy.getFrameId("tool")]
    tool_frame.placement = copy.frames[copy.getFrameId("ee")].placement * pin.SE3(T_et)
    copy.frames[copy.getFrameId("tool")] = tool_frame
    fk = forward_kinematics(model, "tool", placements={"elbow_joint": T_elbow,
                                                       "tool_joint": ca.DM(T_et)})
    assert max_error(model, "tool", fk=fk, reference=copy, seed=17) <= TOL
    after = [np.array(M.homogeneous) for M in model.jointPlacements]
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_nominal_placements_change_nothing() -> None:
    model = mobile()
    mount = model.frames[model.getFrameId("arm_mount")]
    nominal = {"arm_mount": np.array(mount.placement.homogeneous), "shoulder_pan_joint": np.eye(4)}
    fk = forward_kinematics(model, "tool", placements=nominal)
    assert max_error(model, "tool", fk=fk, seed=18) <= TOL


def test_operational_frame_and_frameless_joint_placements() -> None:
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRY(), pin.SE3(trans(0, 0, 0.4)), "j1")
    j2 = model.addJoint(j1, pin.JointModelPZ(), pin.SE3(rot("x", 0.3)), "j2")
    model.addFrame(pin.Frame("marker", j2, pin.SE3(trans(0.1, 0, 0)), pin.FrameType.OP_FRAME))
    rng = np.random.default_rng(19)
    T_j2, T_m = random_transform(rng), random_transform(rng)
    copy = pin.Model(model)
    copy.jointPlacements[j2] = pin.SE3(T_j2)  # no frame tree: relative to the parent joint
    marker = copy.frames[copy.getFrameId("marker")]
    marker.placement = pin.SE3(T_m)
    copy.frames[copy.getFrameId("marker")] = marker
    fk = forward_kinematics(model, "marker", placements={"j2": T_j2, "marker": T_m})
    assert max_error(model, "marker", fk=fk, reference=copy, seed=20) <= TOL


def test_bad_placements() -> None:
    model = mobile()
    with pytest.raises(ModelError, match=r"'arm_base' is a link.*'arm_mount'"):
        forward_kinematics(model, "tool", placements={"arm_base": np.eye(4)})
    with pytest.raises(ModelError, match=r"names no joint or frame.*arm_mount"):
        forward_kinematics(model, "tool", placements={"mount": np.eye(4)})
    with pytest.raises(InputError, match="shape"):
        forward_kinematics(model, "tool", placements={"arm_mount": np.eye(3)})
    with pytest.raises(InputError, match="parameters"):
        forward_kinematics(model, "tool", placements={"arm_mount": ca.SX.sym("T", 4, 4)})
    with pytest.raises(InputError, match="MX"):
        forward_kinematics(model, "tool", placements={"arm_mount": ca.MX.sym("T", 4, 4)})


# --- JointState -------------------------------------------------------------------------------

def test_joint_positions_to_q_order_extra_and_missing() -> None:
    model = mobile()
    names = coordinate_names(model)
    rng = np.random.default_rng(21)
    q = random_q(model, rng)
    order = rng.permutation(len(names))
    shuffled = [names[k] for k in order] + ["gripper_joint", "wheel_left"]
    positions = [q[k] for k in order] + [0.1, 2.0]
    np.testing.assert_array_equal(joint_positions_to_q(model, shuffled, positions), q)
    keep = [k for k, n in enumerate(shuffled) if n not in ("elbow_joint", "base_joint/yaw")]
    with pytest.raises(InputError, match=r"lacks joints.*: base_joint/yaw, elbow_joint$"):
        joint_positions_to_q(model, [shuffled[k] for k in keep], [positions[k] for k in keep])
    with pytest.raises(InputError, match="twice"):
        joint_positions_to_q(model, [*names, "elbow_joint"], [*q, 0.0])
    with pytest.raises(InputError, match="names but"):
        joint_positions_to_q(model, names, q[:-1])


# --- bad input --------------------------------------------------------------------------------

def test_missing_file(tmp_path: Any) -> None:
    path = tmp_path / "nope.urdf"
    with pytest.raises(ModelError, match=f"{re.escape(str(path))}: no such URDF file"):
        load_urdf(path)


@pytest.mark.parametrize(("text", "reason"), [
    ("<robot name='x'><link name='a'>", "invalid XML.*line 1"),
    ("<sdf version='1.6'/>", "root element is <sdf>"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
     "<parent link='a'/><child link='b'/></joint></robot>", "does not specify limits"),
    ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='planar'>"
     "<parent link='a'/><child link='b'/><axis xyz='1 0 0'/></joint></robot>", "planar joint 'j'"),
])
def test_unparsable_urdf_names_file_and_reason(tmp_path: Any, text: str, reason: str) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=f"{re.escape(str(path))}: .*{reason}"):
        load_urdf(path)


def test_unknown_frame_and_base_list_the_frames() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    with pytest.raises(ModelError, match=r"frame 'flange' is not a frame.*wrist_3_link, ee"):
        forward_kinematics(model, "flange")
    with pytest.raises(ModelError, match=r"base 'world'.*its frames, nearest first: base_link, "
                                         r"shoulder_link, .* \(3 more\)$"):
        forward_kinematics(model, "ee", base="world")


def test_wrong_q_length_gives_the_expected_length() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    fk = forward_kinematics(model, "ee")
    with pytest.raises(InputError, match="expects 6 coordinates"):
        evaluate_pose(fk, np.zeros(5))
    with pytest.raises(InputError, match="expects 6 coordinates"):
        evaluate_pose(fk, np.zeros((3, 7)))
    with pytest.raises(InputError, match=r"expects 6 coordinates \(shoulder_pan_joint"):
        to_pinocchio_q(model, np.zeros(7))
    with pytest.raises(InputError, match="vector of 6 coordinates"):
        fk_expression(model, "ee", ca.SX.sym("q", 7))
    with pytest.raises(InputError, match="takes 0 parameters"):
        evaluate_pose(fk, np.zeros(6), np.eye(4))


def test_unsupported_joints_are_named() -> None:
    spherical = pin.Model()
    spherical.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "shoulder_ball")
    spherical.addFrame(pin.Frame("tip", 1, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ModelError, match="joint 'shoulder_ball' has type JointModelSpherical"):
        forward_kinematics(spherical, "tip")
    floating = load_urdf_string(chain_urdf([("floating", None)]))
    with pytest.raises(ModelError, match="joint 'j1' has type JointModelFreeFlyer"):
        forward_kinematics(floating, "l1")


def test_bad_loader_arguments() -> None:
    with pytest.raises(ModelError, match="bundled: ur10"):
        bundled_urdf("pr2")
    with pytest.raises(InputError, match="root_joint 'omni'"):
        load_urdf(bundled_urdf("ur10"), root_joint="omni")


@pytest.mark.parametrize(("name", "base", "frame"), [
    ("ur10", "base_link", "ee"),
    ("arm7_prismatic", "link2", "finger_right"),
    ("mobile_ur10", "arm_base", "tool"),
])
def test_chain_expression_poses_of_the_frame_in_each_joint(name: str, base: str,
                                                           frame: str) -> None:
    """T_bf as Pinocchio's; per joint j, T_bf = T_b,j- T_jf_placed with T_b,j- the pose of the
    frame right after P_j (Pinocchio's joint frame times M_j^-1), and T_jf_placed =
    M_j(q_j) T_jf_moved with T_jf_moved the frame in Pinocchio's joint frame."""
    from casadi_calib.robot.kinematics import chain_expression, chain_joints

    model = load_urdf(bundled_urdf(name))
    q = ca.SX.sym("q", model.nv)
    chain = chain_expression(model, frame, q, base)
    assert [j.name for j in chain.joints] == chain_joints(model, frame, base)[0]
    n = len(chain.joints)
    f = ca.Function("f", [q], [chain.T_bf, *[j.T_jf_moved for j in chain.joints],
                               *[j.T_jf_placed for j in chain.joints]])
    rng = np.random.default_rng(8)
    for _ in range(5):
        qv = random_q(model, rng)
        out = [np.asarray(x) for x in f(qv)]
        T_bf = pinocchio_pose(model, frame, qv, base=base)
        assert np.abs(out[0] - T_bf).max() < TOL
        data = model.createData()
        pin.framesForwardKinematics(model, data, to_pinocchio_q(model, qv))
        T_0f = np.asarray(data.oMf[model.getFrameId(frame, pin.FrameType.BODY)].homogeneous)
        for k, joint in enumerate(chain.joints):
            j = model.getJointId(joint.name)
            T_0j = np.asarray(data.oMi[j].homogeneous)
            T_0placed = (np.asarray(data.oMi[model.parents[j]].homogeneous)
                         @ np.asarray(model.jointPlacements[j].homogeneous))
            assert np.abs(out[1 + k] - np.linalg.inv(T_0j) @ T_0f).max() < 1e-10
            assert np.abs(out[1 + n + k] - np.linalg.inv(T_0placed) @ T_0f).max() < 1e-10


def test_chain_expression_refuses_a_base_off_the_path() -> None:
    from casadi_calib.robot.kinematics import chain_expression

    model = load_urdf(bundled_urdf("arm7_prismatic"))
    with pytest.raises(ModelError, match="finger_left"):
        chain_expression(model, "finger_right", ca.SX.sym("q", model.nv), "finger_left")


BAD_TREES = r"""
import sys
from casadi_calib.errors import ModelError
from casadi_calib.robot.model import load_urdf_string

LINKS = '<link name="a"/><link name="b"/><link name="c"/>'


def joint(name, parent, child, kind="fixed", axis=None):
    ax = "" if axis is None else f'<axis xyz="{axis}"/>'
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind == "revolute" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{ax}{limit}</joint>')


cases = {
    "closing": LINKS + joint("j1", "a", "b", "revolute", "0 0 1") + joint("j2", "b", "c")
    + joint("closing", "c", "b"),
    "self": LINKS + joint("j1", "a", "b") + joint("selfie", "c", "c"),
    "cycle": LINKS + joint("j1", "a", "b") + joint("j2", "b", "c") + joint("j3", "c", "b"),
    "ring": LINKS + joint("j1", "a", "b") + joint("j2", "b", "a"),
    "axis": LINKS + joint("j1", "a", "b", "revolute", "0 0 0") + joint("j2", "b", "c"),
}
for name, body in cases.items():
    try:
        load_urdf_string(f'<robot name="r">{body}</robot>', source="r.urdf")
        print(name, "loaded")
    except ModelError as err:
        print(name, err)
"""


def test_a_urdf_that_is_not_a_tree_is_refused_before_pinocchio_parses_it() -> None:
    """A kinematic loop (a link that is the child of two joints, joints in a ring) or a joint
    whose parent is its child: one ModelError naming the URDF and the joints (Pinocchio itself
    crashes with SIGSEGV: run in a child process so that a regression fails this test only);
    a revolute joint with axis 0 0 0 is named with its URDF too."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", BAD_TREES], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    assert lines["closing"] == ("r.urdf: link 'b' is the child of two joints, 'j1' and "
                                "'closing': a URDF's joints make a tree (a kinematic loop cannot "
                                "be described; remove the joint that closes it)")
    assert lines["self"].startswith("r.urdf: joint 'selfie': its parent and its child are the "
                                    "same link 'c'")
    assert lines["cycle"].startswith("r.urdf: link 'b' is the child of two joints, 'j1' and 'j3'")
    assert lines["ring"].startswith("r.urdf: joints 'j1', 'j2' form a loop through link")
    assert lines["axis"].startswith("r.urdf: joint 'j1' has axis xyz='0 0 0': expected three "
                                    "numbers, not all zero")


# --- errors and edges, in this process (cheap: a two- or three-joint URDF) ------------------

SHARED_NAME = ('<robot name="r"><link name="a"/><link name="b"/><link name="x"/>'
               '<joint name="x" type="revolute"><parent link="a"/><child link="b"/>'
               '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
               '<joint name="y" type="fixed"><parent link="b"/><child link="x"/>'
               '<origin xyz="0.1 0 0"/></joint></robot>')


def test_a_joint_and_a_link_of_one_name_at_two_poses_are_ambiguous() -> None:
    """Joint x and link x (0.1 m from it, on the same joint): two frames named x whose poses
    differ, so the name cannot say which."""
    model = load_urdf_string(SHARED_NAME)
    with pytest.raises(ModelError) as err:
        fk_expression(model, "x", ca.SX.sym("q", 1))
    assert str(err.value) == ("frame 'x' is ambiguous: model 'r' has several frames of that "
                              "name at different poses")


def test_no_deprecated_pinocchio_member_is_read() -> None:
    import warnings

    model = load_urdf_string(SHARED_NAME)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        fk_expression(model, "b", ca.SX.sym("q", 1), backend="casadi")


def test_a_q_of_the_wrong_size_names_its_shape() -> None:
    model = load_urdf_string(SHARED_NAME)
    with pytest.raises(InputError) as err:
        fk_expression(model, "b", ca.SX.sym("q", 2))
    assert str(err.value) == "q must be an SX or MX vector of 1 coordinates (x); got (2, 1)"
    with pytest.raises(InputError) as err:
        fk_expression(model, "b", [0.0])
    assert str(err.value) == "q must be an SX or MX vector of 1 coordinates (x); got list"


TWO_JOINTS = ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>'
              '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/>'
              '<origin xyz="0.1 0.2 0.3" rpy="0 0 0.5"/><axis xyz="0 0 1"/>'
              '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
              '<joint name="f" type="fixed"><parent link="b"/><child link="c"/>'
              '<origin xyz="0.4 0 0" rpy="0.3 0 0"/></joint>'
              '<joint name="j2" type="revolute"><parent link="c"/><child link="d"/>'
              '<origin xyz="0 0.5 0" rpy="0 0.2 0"/><axis xyz="1 0 0"/>'
              '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')


def test_joint_origins_are_the_urdfs() -> None:
    """j2 hangs from link c, a fixed joint away from j1: its origin is still its own URDF
    origin (in c), not its placement in j1's frame."""
    from casadi_calib.robot.kinematics import joint_origin

    model = load_urdf_string(TWO_JOINTS)
    np.testing.assert_allclose(joint_origin(model, "j1"), trans(0.1, 0.2, 0.3) @ rot("z", 0.5),
                               atol=1e-15)
    np.testing.assert_allclose(joint_origin(model, "j2"), trans(0, 0.5, 0) @ rot("y", 0.2),
                               atol=1e-15)
    with pytest.raises(ModelError) as err:
        joint_origin(model, "f")
    assert str(err.value) == "'f' is not a moving joint of model 'r'; joints: j1, j2"


def test_a_chain_with_a_tool_is_the_tools_pose() -> None:
    from casadi_calib.robot.kinematics import chain_expression

    model = load_urdf_string(TWO_JOINTS)
    tool = trans(0.01, 0.02, 0.03) @ rot("x", 0.4)
    q = ca.SX.sym("q", 2)
    chain = chain_expression(model, "d", q, "a", tool=ca.DM(tool))
    q0 = np.array([0.3, -0.6])
    T = np.asarray(ca.Function("f", [q], [chain.T_bf])(q0))
    np.testing.assert_allclose(T, pinocchio_pose(model, "d", q0, "a") @ tool, atol=1e-14)
    assert [j.name for j in chain.joints] == ["j1", "j2"]
    with pytest.raises(ModelError) as err:
        chain_expression(model, "d", q, "nope")
    assert str(err.value).startswith("base 'nope' is not a frame of model 'r'; its frames, "
                                     "nearest first: ")


def test_a_free_symbol_in_the_placements_is_casadis_reason() -> None:
    model = load_urdf_string(TWO_JOINTS)
    s = ca.SX.sym("s")
    T = ca.SX.eye(4)
    T[0, 3] = s
    with pytest.raises(InputError) as err:
        forward_kinematics(model, "d", placements={"j2": T})
    # CasADi's own wording after "(CasADi: " changes between its releases: only its names
    message = str(err.value)
    assert message.startswith(
        "cannot build fk_d: every symbol of the placements must be one of the parameters, each "
        "a plain SX symbol (CasADi: ")
    assert "[s]" in message and message.endswith(")")


def test_evaluate_pose_names_the_sizes_it_expects() -> None:
    model = load_urdf_string(TWO_JOINTS)
    P = ca.SX.sym("P", 4, 4)
    fk = forward_kinematics(model, "d", placements={"j2": P}, parameters={"P": P})
    with pytest.raises(InputError) as err:
        evaluate_pose(fk, np.zeros(3), np.eye(4))
    assert str(err.value) == "q has shape (3,); fk_d expects 2 coordinates (or N rows of them)"
    with pytest.raises(InputError) as err:
        evaluate_pose(fk, np.zeros(2), np.eye(3))
    assert str(err.value) == "parameter 'P' has 9 entries, expected 16"
    with pytest.raises(InputError) as err:
        evaluate_pose(fk, np.zeros(2))
    assert str(err.value) == "fk_d takes 1 parameters (P), got 0"

"""The arm's geometry as parameters (:mod:`casadi_calib.calibrations.arm_kinematics`) against
Pinocchio and finite differences: the tool pose with perturbed joint placements against
Pinocchio's forward kinematics of a model whose placements were moved the same way, the
closed-form columns ``du / d delta`` against central differences of ``log(T_pred^-1 T_pred')``
(Pinocchio's log), the blocks against the URDF. Cheap (no solve): the mutation runs use it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import ArmCalibrator
from casadi_calib.calibrations.arm_kinematics import (
    JointFreedom,
    closed_form_supported,
    columns,
    moving_joints,
    nominal_jacobian,
    parameter_blocks,
    placement_block,
    tool_pose,
)
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot.model import (
    bundled_urdf,
    coordinate_names,
    load_urdf,
    random_q,
    to_pinocchio_q,
)

ARMS = {"ur10": ("base_link", "ee"), "arm7_prismatic": ("base_link", "finger_right")}


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> tuple[Any, str, str, str]:
    return (load_urdf(bundled_urdf(request.param)), *ARMS[request.param], request.param)


def _fid(model: Any, name: str) -> int:
    """The link (body) frame ``name``: arm7's finger_right names a joint and a link."""
    kind = pin.FrameType.BODY if model.existFrame(name, pin.FrameType.BODY) else None
    return int(model.getFrameId(name) if kind is None else model.getFrameId(name, kind))


def _se3(T: np.ndarray) -> Any:
    return pin.SE3(np.asarray(T[:3, :3]), np.asarray(T[:3, 3]))


def _pin_tool(model: Any, base: str, ee: str, q: np.ndarray, moved: dict[str, np.ndarray],
              T_ba: np.ndarray, T_et: np.ndarray) -> np.ndarray:
    """T_ba T_ae(q) T_et by Pinocchio on a copy of the model whose joint j's placement is
    right-multiplied by ``moved[j]`` (the URDF origin perturbed on the right)."""
    m = pin.Model(model)
    for j, D in moved.items():
        jid = m.getJointId(j)
        m.jointPlacements[jid] = m.jointPlacements[jid] * _se3(D)
    d = m.createData()
    pin.framesForwardKinematics(m, d, to_pinocchio_q(model, q))
    T_ae = d.oMf[_fid(m, base)].actInv(d.oMf[_fid(m, ee)])
    return np.asarray(T_ba @ T_ae.homogeneous @ T_et)


def _random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(rng.normal(0, scale, 6))).homogeneous)


def _values(model: Any, base: str, ee: str, rng: np.random.Generator
            ) -> tuple[list[str], dict[str, np.ndarray], dict[str, np.ndarray]]:
    chain = moving_joints(model, base, ee)
    moved = {j: _random_pose(rng, 0.05) for j in chain}
    _, blocks = parameter_blocks(model, base, ee, "placements", chain, None)
    values = {"T_ba": _random_pose(rng), "T_et": _random_pose(rng, 0.3)}
    for j, b in zip(chain, blocks, strict=True):
        values[b.name] = b.nominal @ moved[j]
    return chain, moved, values


def test_moving_joints_follow_the_pinocchio_parents(arm: tuple[Any, str, str, str]) -> None:
    model, base, ee, _ = arm
    j = model.frames[_fid(model, ee)].parentJoint
    stop = model.frames[_fid(model, base)].parentJoint
    path = []
    while j != stop:
        path.append(model.names[j])
        j = model.parents[j]
    assert moving_joints(model, base, ee) == path[::-1]
    assert closed_form_supported(model, base, ee)


def test_closed_form_is_refused_off_the_path_and_for_a_planar_joint() -> None:
    arm7 = load_urdf(bundled_urdf("arm7_prismatic"))
    assert not closed_form_supported(arm7, "finger_left", "finger_right")  # joint below {a}
    mobile = load_urdf(bundled_urdf("mobile_ur10"), root_joint="planar")
    assert moving_joints(mobile, "universe", "ee")[0] == "base_joint"
    assert not closed_form_supported(mobile, "universe", "ee")
    assert closed_form_supported(mobile, "arm_base", "ee")
    with pytest.raises(ModelError, match=r"revolute or prismatic.*base_joint are not"):
        parameter_blocks(mobile, "universe", "ee", "placements", [], None)
    with pytest.raises(ModelError, match=r"'finger_left' above every joint.*'finger_right'"):
        parameter_blocks(arm7, "finger_left", "finger_right", "placements", [], None)


def test_tool_pose_is_pinocchios_with_the_moved_placements(arm: tuple[Any, str, str, str]) -> None:
    model, base, ee, _ = arm
    rng = np.random.default_rng(1)
    q = ca.SX.sym("q", model.nv)
    for _ in range(3):
        chain, moved, values = _values(model, base, ee, rng)
        f = ca.Function("T", [q], [tool_pose(model, base, ee, values, q, chain)])
        qi = random_q(model, rng)
        expected = _pin_tool(model, base, ee, qi, moved, values["T_ba"], values["T_et"])
        np.testing.assert_allclose(np.asarray(f(qi)), expected, atol=1e-12)
        # only the placed joints' blocks are read: the others stay at the URDF
        g = ca.Function("T", [q], [tool_pose(model, base, ee, values, q, chain[1:])])
        moved.pop(chain[0])
        expected = _pin_tool(model, base, ee, qi, moved, values["T_ba"], values["T_et"])
        np.testing.assert_allclose(np.asarray(g(qi)), expected, atol=1e-12)


def _fd_columns(model: Any, base: str, ee: str, values: dict[str, np.ndarray], qi: np.ndarray,
                chain: list[str], h: float = 1e-6) -> np.ndarray:
    """u per unit step of each parameter (T_ba, T_et, dq, P_j in order), by central
    differences of Pinocchio's log6(T_pred^-1 T_pred') with T_pred from Pinocchio."""
    moved0 = {j: np.linalg.solve(joint_nominal(model, base, ee, j), values[placement_block(j)])
              for j in chain}

    def pred(v: dict[str, np.ndarray], q: np.ndarray, moved: dict[str, np.ndarray]
             ) -> np.ndarray:
        return _pin_tool(model, base, ee, q, moved, v["T_ba"], v["T_et"])

    T0 = _se3(pred(values, qi, moved0))
    cols = []

    def diff(plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
        up = pin.log6(T0.actInv(_se3(plus))).vector
        down = pin.log6(T0.actInv(_se3(minus))).vector
        return (up - down) / (2 * h)

    for name in ("T_ba", "T_et"):
        for k in range(6):
            step = np.zeros(6)
            step[k] = h
            vp, vm = dict(values), dict(values)
            vp[name] = values[name] @ np.asarray(pin.exp6(pin.Motion(step)).homogeneous)
            vm[name] = values[name] @ np.asarray(pin.exp6(pin.Motion(-step)).homogeneous)
            cols.append(diff(pred(vp, qi, moved0), pred(vm, qi, moved0)))
    for k in range(model.nv):
        step = np.zeros(model.nv)
        step[k] = h
        cols.append(diff(pred(values, qi + step, moved0), pred(values, qi - step, moved0)))
    for j in chain:
        for k in range(6):
            step = np.zeros(6)
            step[k] = h
            mp, mm = dict(moved0), dict(moved0)
            mp[j] = moved0[j] @ np.asarray(pin.exp6(pin.Motion(step)).homogeneous)
            mm[j] = moved0[j] @ np.asarray(pin.exp6(pin.Motion(-step)).homogeneous)
            cols.append(diff(pred(values, qi, mp), pred(values, qi, mm)))
    return np.column_stack(cols)


def joint_nominal(model: Any, base: str, ee: str, joint: str) -> np.ndarray:
    _, blocks = parameter_blocks(model, base, ee, "placements", [], None)
    return next(b.nominal for b in blocks if b.name == placement_block(joint))


def test_columns_are_the_finite_differences(arm: tuple[Any, str, str, str]) -> None:
    """du/d delta of T_ba, T_et, every dq and every placement at random values: the closed
    form's columns equal Pinocchio's central differences (and T_pred equals Pinocchio's)."""
    model, base, ee, _ = arm
    rng = np.random.default_rng(2)
    q = ca.SX.sym("q", model.nv)
    chain, _, values = _values(model, base, ee, rng)
    blocks = ("T_ba", "T_et", "dq", *(placement_block(j) for j in chain))
    dm = {k: ca.DM(v) for k, v in values.items()}
    f = ca.Function("c", [q], list(columns(model, base, ee, dm, q, blocks, chain)))
    for _ in range(2):
        qi = random_q(model, rng)
        T_pred, du = (np.asarray(x) for x in f(qi))
        moved = {j: np.linalg.solve(joint_nominal(model, base, ee, j), values[placement_block(j)])
                 for j in chain}
        np.testing.assert_allclose(
            T_pred, _pin_tool(model, base, ee, qi, moved, values["T_ba"], values["T_et"]),
            atol=1e-12)
        assert du.shape == (6, 12 + model.nv + 6 * len(chain))
        np.testing.assert_allclose(du, _fd_columns(model, base, ee, values, qi, chain),
                                   atol=2e-7)
    # a coordinate off the path (none here) would be a zero column; blocks come in the order
    # asked for
    g = ca.Function("c", [q], [columns(model, base, ee, dm, q, ("dq", "T_et"), chain)[1]])
    np.testing.assert_allclose(np.asarray(g(qi)), np.hstack([du[:, 12:12 + model.nv],
                                                              du[:, 6:12]]), atol=1e-12)


def test_a_coordinate_off_the_path_has_a_zero_column() -> None:
    arm7 = load_urdf(bundled_urdf("arm7_prismatic"))
    q = ca.SX.sym("q", arm7.nv)
    values = {"T_ba": ca.DM.eye(4), "T_et": ca.DM.eye(4)}
    f = ca.Function("c", [q], [columns(arm7, "base_link", "finger_right", values, q, ("dq",),
                                       [])[1]])
    du = np.asarray(f(random_q(arm7, np.random.default_rng(3))))
    names = coordinate_names(arm7)
    assert np.all(du[:, names.index("finger_left")] == 0)
    # the prismatic screw moves the tool by a unit translation, no rotation
    assert np.linalg.norm(du[:3, names.index("finger_right")]) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(du[3:, names.index("finger_right")]) < 1e-15


@pytest.mark.parametrize("closed", [True, False])
def test_nominal_jacobian_is_minus_the_finite_differences(arm: tuple[Any, str, str, str],
                                                          closed: bool) -> None:
    """At the blocks' nominal values de/d delta = -du/d delta, by the closed form or by AD."""
    model, base, ee, _ = arm
    rng = np.random.default_rng(4)
    chain = moving_joints(model, base, ee)
    dq, placed = parameter_blocks(model, base, ee, "placements", chain, None)
    assert dq is not None
    T_ba, T_et = _random_pose(rng), _random_pose(rng, 0.3)
    blocks = [SE3Block("T_ba", T_ba), SE3Block("T_et", T_et), dq, *placed]
    names = tuple(b.name for b in blocks)

    def predict(v: Any, q: Any) -> Any:
        return tool_pose(model, base, ee, v, q, chain)

    def chain_columns(v: Any, q: Any) -> Any:
        return columns(model, base, ee, v, q, names, chain)

    J = nominal_jacobian(blocks, model.nv, predict, chain_columns if closed else None)
    qi = random_q(model, rng)
    values = {"T_ba": T_ba, "T_et": T_et, **{b.name: b.nominal for b in placed}}
    np.testing.assert_allclose(np.asarray(J(qi)), -_fd_columns(model, base, ee, values, qi, chain),
                               atol=2e-7)


def test_blocks_are_the_urdf_origins_with_the_freedoms(arm: tuple[Any, str, str, str]) -> None:
    model, base, ee, name = arm
    chain = moving_joints(model, base, ee)
    names = coordinate_names(model)
    first, last = chain[0], chain[-1]
    joints = {first: JointFreedom(fixed=("x", "dq"), prior_sigma={"rz": 1e-3}),
              last: JointFreedom(prior_sigma={"dq": 2e-3})}
    dq, placed = parameter_blocks(model, base, ee, "placements", chain, joints)
    assert dq is not None
    assert dq.names == tuple(names)
    # Pinocchio's prismatic joint types: JointModelPX/PY/PZ, JointModelPrismaticUnaligned
    kinds = ["m" if model.joints[model.getJointId(c)].shortname().startswith("JointModelP")
             else "rad" for c in names]
    assert dq.units == tuple(kinds)
    assert set(dq.fixed) == {*(set(names) - set(chain)), first}
    assert dq.prior is not None
    expected = np.full(len(names), np.inf)
    expected[names.index(last)] = 2e-3
    np.testing.assert_array_equal(dq.prior.sigma, expected)
    # the user's priors are meant to carry what the data leave (no "prior only" warning)
    assert dq.prior.intended
    assert [b.name for b in placed] == [placement_block(j) for j in chain]
    # the nominal is the joint's <origin> in the URDF text (rpy: extrinsic x, y, z)
    origins = {}
    for joint in ET.parse(bundled_urdf(name)).getroot().iter("joint"):
        o = joint.find("origin")
        xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
        rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        T[:3, 3] = xyz
        origins[joint.get("name")] = T
    for j, b in zip(chain, placed, strict=True):
        np.testing.assert_allclose(b.nominal, origins[j], atol=1e-15)
    assert placed[0].fixed == ("x",)
    assert placed[0].prior is not None
    np.testing.assert_array_equal(placed[0].prior.sigma, [np.inf] * 5 + [1e-3])
    assert placed[0].prior.intended
    assert all(b.fixed == () and b.prior is None for b in placed[1:])
    # offsets only: no placements, the dq of the chosen coordinates free
    dq, placed = parameter_blocks(model, base, ee, "offsets", names[:2], None)
    assert dq is not None and placed == [] and dq.prior is None
    assert set(dq.fixed) == set(names[2:])
    assert parameter_blocks(model, base, ee, "none", [], None) == (None, [])


def test_placement_block_names() -> None:
    assert placement_block("wrist_1_joint") == "P_wrist_1_joint"
    assert placement_block("arm/joint-2.a") == "P_arm_joint_2_a"


@pytest.mark.parametrize(("freedom", "match"), [
    (JointFreedom(fixed=("roll",)), r"joints\.J: unknown component\(s\) \['roll'\]; "
                                    r"components are x, y, z, rx, ry, rz, dq$"),
    (JointFreedom(prior_sigma={"yaw": 1.0}), r"unknown component\(s\) \['yaw'\]"),
    (JointFreedom(prior_sigma={"x": 0.0}), r"joints\.J\.prior_sigma\.x: must be finite and > 0, "
                                           r"got 0\.0$"),
    (JointFreedom(prior_sigma={"x": -1e-3}), r"prior_sigma\.x: must be finite and > 0"),
    (JointFreedom(prior_sigma={"x": np.inf}), r"prior_sigma\.x: must be finite"),
    (JointFreedom(prior_sigma={"x": np.nan}), r"prior_sigma\.x: must be finite"),
    (JointFreedom(fixed=("y", "rz"), prior_sigma={"rz": 1e-3}),
     r"joints\.J: \['rz'\] both fixed and given a prior$"),
])
def test_joint_freedom_mistakes_name_the_joint_and_key(freedom: JointFreedom, match: str) -> None:
    with pytest.raises(InputError, match=match):
        freedom.check("J", ("x", "y", "z", "rx", "ry", "rz", "dq"))
    JointFreedom(fixed=("x",), prior_sigma={"y": 1e-9}).check("J", ("x", "y"))


def test_parameter_block_mistakes_name_the_joint() -> None:
    ur10 = load_urdf(bundled_urdf("ur10"))
    chain = moving_joints(ur10, "base_link", "ee")
    with pytest.raises(InputError, match=r"joints\.elbow_joint: expected a JointFreedom, got dict"):
        parameter_blocks(ur10, "base_link", "ee", "placements", chain,
                         {"elbow_joint": {"fixed": ["x"]}})  # type: ignore[dict-item]
    with pytest.raises(InputError, match=r"joints\.nope: not a joint whose parameters are "
                                         r"estimated; those are shoulder_pan_joint, "):
        parameter_blocks(ur10, "base_link", "ee", "placements", chain, {"nope": JointFreedom()})
    # with offsets, only the chosen coordinates, and only their dq
    with pytest.raises(InputError, match=r"joints\.elbow_joint: .* those are "
                                         r"shoulder_pan_joint$"):
        parameter_blocks(ur10, "base_link", "ee", "offsets", ["shoulder_pan_joint"],
                         {"elbow_joint": JointFreedom()})
    with pytest.raises(InputError, match=r"those are none$"):
        parameter_blocks(ur10, "base_link", "ee", "none", [], {"elbow_joint": JointFreedom()})
    with pytest.raises(InputError, match=r"unknown component\(s\) \['x'\]; components are dq$"):
        parameter_blocks(ur10, "base_link", "ee", "offsets", chain,
                         {"elbow_joint": JointFreedom(fixed=("x",))})


def _fd_rank_deficiency(model: Any, base: str, ee: str, rng: np.random.Generator,
                        n: int = 24, h: float = 1e-6) -> int:
    """Columns minus rank of the stacked d(tool pose)/d(T_ba, T_et, dq) at ``n`` random
    configurations, by Pinocchio and central differences (SVD, relative threshold 1e-6)."""
    T_ba, T_et = _random_pose(rng), _random_pose(rng, 0.3)
    rows = []
    for _ in range(n):
        qi = random_q(model, rng)
        T0 = _se3(_pin_tool(model, base, ee, qi, {}, T_ba, T_et))
        cols = []
        for k in range(12 + model.nv):
            poses = []
            for sign in (1.0, -1.0):
                a, e, q = T_ba, T_et, qi.copy()
                if k < 12:
                    step = np.zeros(6)
                    step[k % 6] = sign * h
                    D = np.asarray(pin.exp6(pin.Motion(step)).homogeneous)
                    a, e = (a @ D, e) if k < 6 else (a, e @ D)
                else:
                    q[k - 12] += sign * h
                poses.append(pin.log6(T0.actInv(_se3(_pin_tool(model, base, ee, q, {}, a, e))))
                             .vector)
            cols.append((poses[0] - poses[1]) / (2 * h))
        rows.append(np.column_stack(cols))
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    return int(np.sum(s < 1e-6 * s[0]))


@pytest.mark.parametrize("case", ["left T_ba", "planar joint"])
def test_offsets_through_ad_hold_only_what_the_frames_absorb(case: str) -> None:
    """Bug guarded: the AD path of :func:`nominal_jacobian` (a left-perturbed T_ba, or a chain
    with a planar joint) predicted at ``q`` instead of ``q + dq``, so every offset column was
    zero and every offset held. The number held must be the rank deficiency of the
    finite-difference Jacobian (Pinocchio), and each held offset a combination of the rest."""
    rng = np.random.default_rng(12)
    if case == "left T_ba":
        model, base, ee = load_urdf(bundled_urdf("ur10")), "base_link", "ee"
        T_ba: Any = SE3Block("T_ba", np.eye(4), side="left")
    else:
        model = load_urdf(bundled_urdf("mobile_ur10"), root_joint="planar")
        base, ee, T_ba = "universe", "ee", None
    cal = ArmCalibrator(model, arm_base=base, ee=ee, kinematics="offsets", T_ba=T_ba,
                        backend="vm")
    assert cal.problem.residuals[0].jacobian is None  # the AD path
    deficiency = _fd_rank_deficiency(model, base, ee, rng)
    assert 0 < deficiency < model.nv
    assert len(cal.reduction.held) == deficiency
    assert all(h.startswith("dq.") for h in cal.reduction.held)
    for h in cal.reduction.held:
        assert any(h in combo for combo in cal.reduction.combinations.values()), h


def test_placements_without_offsets_accept_every_joint_on_the_chain() -> None:
    """With ``"placements"`` the joints that may be given freedoms are the chain's, whatever
    coordinates carry an offset (here none: every dq held at 0)."""
    ur10 = load_urdf(bundled_urdf("ur10"))
    chain = moving_joints(ur10, "base_link", "ee")
    dq, placed = parameter_blocks(ur10, "base_link", "ee", "placements", [],
                                  {"elbow_joint": JointFreedom(fixed=("x",))})
    assert dq is not None and set(dq.fixed) == set(coordinate_names(ur10))
    assert [b.fixed for b in placed] == [("x",) if j == "elbow_joint" else () for j in chain]


def test_nominal_jacobian_of_the_frames_alone(arm: tuple[Any, str, str, str]) -> None:
    """Without a dq block (frames only) the AD path equals the closed form's -du/d delta:
    T_ba's columns -Ad(X^-1), T_et's -I (X = T_ae T_et, Pinocchio)."""
    model, base, ee, _ = arm
    rng = np.random.default_rng(14)
    T_ba, T_et = _random_pose(rng), _random_pose(rng, 0.3)
    blocks = [SE3Block("T_ba", T_ba), SE3Block("T_et", T_et)]

    def predict(v: Any, q: Any) -> Any:
        return tool_pose(model, base, ee, v, q, [])

    J = nominal_jacobian(blocks, model.nv, predict, None)
    qi = random_q(model, rng)
    X = _se3(np.linalg.solve(T_ba, _pin_tool(model, base, ee, qi, {}, T_ba, T_et)))
    np.testing.assert_allclose(np.asarray(J(qi)),
                               -np.hstack([X.inverse().action, np.eye(6)]), atol=1e-12)


@pytest.mark.parametrize("closed", [True, False])
def test_a_compliance_column_is_its_offsets_times_the_torque(arm: tuple[Any, str, str, str],
                                                             closed: bool) -> None:
    """``q + dq + c tau``: the compliances' block ``c`` moves the tool as the offsets times
    each sample's torque, by the closed form and by AD (central differences of Pinocchio's
    tool pose in ``q``, times a random torque)."""
    from casadi_calib.calibrations.arm_kinematics import COMPLIANCE, compliance_block

    model, base, ee, _ = arm
    rng = np.random.default_rng(6)
    chain = moving_joints(model, base, ee)
    dq, _ = parameter_blocks(model, base, ee, "offsets", coordinate_names(model), None)
    assert dq is not None
    T_ba, T_et = _random_pose(rng), _random_pose(rng, 0.3)
    c = compliance_block(model, coordinate_names(model))
    blocks = [SE3Block("T_ba", T_ba), SE3Block("T_et", T_et), dq, c]
    names = tuple(b.name for b in blocks)

    def predict(v: Any, q: Any) -> Any:
        return tool_pose(model, base, ee, v, q, [])

    def chain_columns(v: Any, q: Any, tau: Any) -> Any:
        return columns(model, base, ee, v, q, names, [], tau)

    J = nominal_jacobian(blocks, model.nv, predict, chain_columns if closed else None)
    qi, tau = random_q(model, rng), rng.normal(0.0, 30.0, model.nv)  # N m
    fd = _fd_columns(model, base, ee, {"T_ba": T_ba, "T_et": T_et}, qi, [])
    expected = -np.hstack([fd, fd[:, 12:] * tau])
    assert c.name == COMPLIANCE
    np.testing.assert_allclose(np.asarray(J(qi, tau)), expected, atol=2e-7 * 30.0 * 4)
    assert chain  # the arm has joints whose compliance moves the tool

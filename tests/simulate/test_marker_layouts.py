"""The marker layouts' recordings (simulate/markers.py) read back from their bags: each marker
where the bundled UR10's forward kinematics (Pinocchio on the URDF, not the package's model
code) puts the documented offset, with the documented noise; the other markers, the flags, the
stamps and the problem files as the module docstring describes them."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib.simulate.lab import T0_NS, UR10_HOME
from casadi_calib.simulate.markers import (
    CLUSTER,
    cluster_motion,
    translation_path,
    write_marker_cluster,
    write_markers,
)
from tests.simulate.ros1_reference import Message, read_bag, stamp_ns

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

UR10_URDF = Path(__file__).resolve().parents[2] / "casadi_calib" / "data" / "ur10.urdf"
SIGMA = 2e-4
"""m: the noise per axis the module docstring gives ("0.2 mm noise per axis")."""


def _ur10() -> tuple[Any, Any]:
    model = pin.buildModelFromUrdf(str(UR10_URDF))
    return model, model.createData()


def _T_base_ee(model: Any, data: Any, q: np.ndarray) -> np.ndarray:
    """The ee frame in base_link by Pinocchio's framesForwardKinematics."""
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    base = data.oMf[model.getFrameId("base_link")].homogeneous
    return np.asarray(np.linalg.inv(base) @ data.oMf[model.getFrameId("ee")].homogeneous)


def _quintic(s: np.ndarray) -> np.ndarray:
    """The C2 quintic step by hand: 10 s^3 - 15 s^4 + 6 s^5 on [0, 1], clipped."""
    s = np.clip(s, 0.0, 1.0)
    return np.asarray(10 * s**3 - 15 * s**4 + 6 * s**5)


def _of(messages: list[Message], topic: str) -> list[Message]:
    return [m for m in messages if m.topic == topic]


def _assert_standard_normal(z: np.ndarray) -> None:
    """z ~ N(0, 1) i.i.d.: the mean within 4 of its sigmas 1/sqrt(n), the standard deviation
    within 4 of its sigmas 1/sqrt(2 n) of 1 (k-sigma bounds on estimates)."""
    n = z.size
    assert abs(z.mean()) < 4 / np.sqrt(n), z.mean()
    assert abs(z.std() - 1.0) < 4 / np.sqrt(2 * n), z.std()


def _joints(messages: list[Message], start_ns: int, step_s: float, count: int,
            model: Any) -> np.ndarray:
    """The /joint_states messages: ``count`` of them every ``step_s`` from ``start_ns``,
    received 1 ms after their stamp, named as the URDF's joints; their positions (N, 6)."""
    joints = _of(messages, "/joint_states")
    assert len(joints) == count
    stamps = np.array([stamp_ns(m.msg) for m in joints])
    expected = start_ns + np.round(np.arange(count) * step_s * 1e9).astype(np.int64)
    np.testing.assert_array_equal(stamps, expected)
    np.testing.assert_array_equal([m.recv_ns for m in joints], expected + 1_000_000)
    assert {m.msgtype for m in joints} == {"sensor_msgs/msg/JointState"}
    assert all(list(m.msg.name) == list(model.names[1:]) for m in joints)
    return np.array([m.msg.position for m in joints])


def test_cluster_motion_is_still_at_home_outside_its_fades() -> None:
    """cluster_motion's docstring: home before 0.5 s and after 7.5 s, moving between."""
    t = np.array([0.0, 0.25, 0.5, 7.5, 7.9, 9.0])
    np.testing.assert_allclose(cluster_motion(t), np.broadcast_to(UR10_HOME, (6, 6)),
                               rtol=0, atol=1e-12)  # sin(phase) - sin(phase): rounding only
    moving = cluster_motion(np.array([3.0, 4.0]))
    assert np.all(np.abs(moving - UR10_HOME).max(axis=1) > 0.05)


def test_cluster_markers_are_the_cluster_on_the_tool(tmp_path: Path) -> None:
    """write_marker_cluster's recording: joints at 125 Hz (cluster_motion's angles, within
    the URDF's velocity limits), the four labelled markers where Pinocchio's FK of those
    joints and the truth's T_ba put CLUSTER's offsets, the residuals N(0, 0.2 mm) per axis;
    the wand's and the unlabelled marker fixed; tool_d flagged occluded in [3, 4) s only;
    the truth and problem files as documented."""
    model, data = _ur10()
    problem = write_marker_cluster(tmp_path)
    assert problem == tmp_path / "marker_cluster.toml"
    messages = read_bag(tmp_path / "marker_cluster.bag")
    q = _joints(messages, T0_NS, 0.008, 1000, model)
    np.testing.assert_allclose(q, cluster_motion(np.arange(1000) * 0.008), rtol=1e-12, atol=0)
    # a motion the UR10 can make: each joint's speed (finite differences, which only
    # underestimate a sine's peak by (w h)^2 / 24 < 1e-3) within the URDF's velocity limit
    assert np.all(np.abs(np.diff(q, axis=0)).max(axis=0) / 0.008 <= model.velocityLimit)
    truth = json.loads((tmp_path / "marker_cluster.truth.json").read_text())
    assert truth["problem"] == "marker_cluster"
    expected = {"T_ba", "sigma_marker", "r_e_tool_a", "r_e_tool_b", "r_e_tool_c", "r_e_tool_d"}
    assert set(truth["expected"]) == expected and expected < set(truth)
    assert truth["sigma_marker"] == SIGMA
    for name, offset in CLUSTER.items():
        np.testing.assert_array_equal(truth["expected"][f"r_e_{name}"], offset)
    T_ba = np.asarray(truth["T_ba"])
    np.testing.assert_allclose(T_ba[:3, :3].T @ T_ba[:3, :3], np.eye(3), atol=1e-12)

    vicon = _of(messages, "/vicon/markers")
    t = np.arange(799) * 0.01 + 0.0043
    assert len(vicon) == 799
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    np.testing.assert_array_equal([stamp_ns(m.msg) for m in vicon], stamps)
    np.testing.assert_array_equal([m.recv_ns for m in vicon], stamps + 2_000_000)
    assert [m.msg.frame_number for m in vicon] == list(range(799))
    assert {m.msg.header.frame_id for m in vicon} == {"world"}
    offsets = np.array(list(CLUSTER.values()))
    z = []
    for i, (ti, m) in enumerate(zip(t, vicon, strict=True)):
        markers = m.msg.markers
        assert [(k.marker_name, k.subject_name, k.segment_name) for k in markers] == [
            *((n, "tool", "tool") for n in CLUSTER), ("wand1", "wand", "wand"), ("", "", "")]
        assert [bool(k.occluded) for k in markers] == [False] * 3 + [3.0 <= ti < 4.0] + [
            False, False]
        fixed = [[k.translation.x, k.translation.y, k.translation.z] for k in markers[4:]]
        assert fixed == [[2100.0, -400.0, 12.0], [-300.0, 800.0, 5.0]]
        if i % 3:
            continue  # the FK of every third message: 800 residuals of 12 components
        T = T_ba @ _T_base_ee(model, data, cluster_motion(np.array([ti]))[0])
        seen = 1e-3 * np.array([[k.translation.x, k.translation.y, k.translation.z]
                                for k in markers[:4]])
        z.append((seen - (offsets @ T[:3, :3].T + T[:3, 3])) / SIGMA)
    _assert_standard_normal(np.array(z))

    spec = tomllib.loads(problem.read_text())
    assert spec["kind"] == "arm"
    assert spec["description"] == ("a rigid cluster of four Vicon markers on the tool "
                                   "(vicon_bridge Markers, mm)")
    assert spec["data"] == {"bags": ["marker_cluster.bag"], "joints_topic": "/joint_states",
                            "tool_topic": "/vicon/markers",
                            "tool_markers": ["tool_a", "tool_b", "tool_c", "tool_d"],
                            "sampling": "motion", "time_offset": 0}
    assert spec["robot"] == {"urdf": "bundled:ur10", "arm_base": "base_link", "ee": "ee"}
    assert spec["options"] == {"measurement": "point"}
    assert set(spec) == {"kind", "description", "data", "robot", "options"}


def test_cluster_at_stops_on_point_topics(tmp_path: Path) -> None:
    """``stops=2, topics=True``: 7 s; pose 0 held from the start, then a 1 s quintic move
    (the hand formula) to pose 1 from 3.5 s, held to the end; both within 0.6 rad of home;
    each labelled marker on /vicon/<name> as PointStamped in metres where Pinocchio's FK puts
    it, N(0, 0.2 mm), tool_d's left out in [3, 4) s; ``sampling = "static"``, tool_topics."""
    model, data = _ur10()
    problem = write_marker_cluster(tmp_path, name="points", stops=2, start_ns=T0_NS + 10**9,
                                   topics=True)
    messages = read_bag(tmp_path / "points.bag")
    q = _joints(messages, T0_NS + 10**9, 0.008, 875, model)
    t = np.arange(875) * 0.008
    p0, p1 = q[0], q[-1]
    assert np.all(np.abs(np.array([p0, p1]) - UR10_HOME) <= 0.6)
    assert np.abs(p1 - p0).max() > 0.1
    u = _quintic(t - 3.5)[:, None]
    np.testing.assert_allclose(q, p0 * (1 - u) + p1 * u, rtol=1e-12, atol=1e-15)
    assert not _of(messages, "/vicon/markers")
    tv = np.arange(699) * 0.01 + 0.0043
    stamps = T0_NS + 10**9 + np.round(tv * 1e9).astype(np.int64)
    T_ba = np.asarray(json.loads((tmp_path / "points.truth.json").read_text())["T_ba"])
    z = []
    for name, offset in CLUSTER.items():
        got = _of(messages, f"/vicon/{name}")
        seen = ~((tv >= 3.0) & (tv < 4.0)) if name == "tool_d" else np.full(699, True)
        assert len(got) == seen.sum()
        assert {g.msgtype for g in got} == {"geometry_msgs/msg/PointStamped"}
        assert {g.msg.header.frame_id for g in got} == {"world"}
        np.testing.assert_array_equal([stamp_ns(g.msg) for g in got], stamps[seen])
        np.testing.assert_array_equal([g.recv_ns for g in got], stamps[seen] + 2_000_000)
        for ti, g in list(zip(tv[seen], got, strict=True))[::3]:
            ui = _quintic(np.array([ti - 3.5]))[0]
            T = T_ba @ _T_base_ee(model, data, p0 * (1 - ui) + p1 * ui)
            z.append((np.array([g.msg.point.x, g.msg.point.y, g.msg.point.z])
                      - (T[:3, :3] @ np.array(offset) + T[:3, 3])) / SIGMA)
    _assert_standard_normal(np.array(z))
    spec = tomllib.loads(problem.read_text())
    assert spec["data"]["tool_topics"] == [f"/vicon/{n}" for n in CLUSTER]
    assert "tool_markers" not in spec["data"]
    assert spec["description"] == ("a rigid cluster of four Vicon markers on the tool "
                                   "(one PointStamped topic each, m)")
    assert tomllib.loads(problem.read_text())["data"]["sampling"] == "static"


def test_one_marker_translating_at_a_constant_orientation(tmp_path: Path) -> None:
    """write_markers: joints at 125 Hz whose ee pose (Pinocchio) keeps home's orientation and
    moves by translation_path, within the documented amplitudes (0.15, 0.10, 0.08 m), still
    in the first and last second (IK to 1e-9 m and rad: 8 damped Newton steps converge to
    1e-12); the unlabelled marker at r_e_me on the ee along the joints linearly interpolated
    to the Vicon stamps, N(0, 0.2 mm); a wand's marker and an occluded one beside it."""
    model, data = _ur10()
    start = T0_NS + 5 * 10**9
    problem = write_markers(tmp_path, seed=3, name="m", start_ns=start)
    assert problem == tmp_path / "m.toml"
    messages = read_bag(tmp_path / "m.bag")
    q = _joints(messages, start, 0.008, 1875, model)
    t = np.arange(1875) * 0.008
    home = _T_base_ee(model, data, UR10_HOME)
    poses = np.array([_T_base_ee(model, data, qk) for qk in q[::3]])  # every third
    np.testing.assert_allclose(poses[:, :3, :3], np.broadcast_to(home[:3, :3], (625, 3, 3)),
                               rtol=0, atol=1e-9)
    offset = poses[:, :3, 3] - home[:3, 3]
    np.testing.assert_allclose(offset, translation_path(t[::3]), rtol=0, atol=1e-9)
    amplitude = np.array([0.15, 0.10, 0.08])
    assert np.all(np.abs(offset) <= amplitude + 1e-9)
    assert np.all(np.abs(offset).max(axis=0) > 0.5 * amplitude)
    np.testing.assert_allclose(offset[(t[::3] <= 1.0) | (t[::3] >= 14.0)], 0.0, rtol=0, atol=1e-9)

    truth = json.loads((tmp_path / "m.truth.json").read_text())
    assert truth["problem"] == "m" and truth["sigma_marker"] == SIGMA
    assert set(truth["expected"]) == {"T_ba", "r_e_me", "sigma_marker"}
    T_ba, r_e_me = np.asarray(truth["T_ba"]), np.asarray(truth["r_e_me"])
    vicon = _of(messages, "/vicon/markers")
    tv = np.arange(len(vicon)) * 0.01 + 0.0043
    assert len(vicon) == 1499 and tv[-1] < t[-1]
    stamps = start + np.round(tv * 1e9).astype(np.int64)
    np.testing.assert_array_equal([stamp_ns(m.msg) for m in vicon], stamps)
    np.testing.assert_array_equal([m.recv_ns for m in vicon], stamps + 2_000_000)
    assert [m.msg.frame_number for m in vicon] == list(range(1499))
    z = []
    for i, (ti, m) in enumerate(zip(tv, vicon, strict=True)):
        first, wand, hidden = m.msg.markers
        assert (first.marker_name, first.subject_name, first.segment_name,
                first.occluded) == ("", "", "", False)
        assert (wand.marker_name, wand.subject_name, wand.segment_name) == ("wand1", "wand",
                                                                           "wand")
        assert [wand.translation.x, wand.translation.y, wand.translation.z] == [2100.0, -400.0,
                                                                               12.0]
        assert (hidden.marker_name, hidden.occluded) == ("", True)
        if i % 3:
            continue  # every third message: 1500 residual components
        qi = np.array([np.interp(ti, t, q[:, j]) for j in range(6)])
        T = T_ba @ _T_base_ee(model, data, qi)
        seen = 1e-3 * np.array([first.translation.x, first.translation.y, first.translation.z])
        z.append((seen - (T[:3, :3] @ r_e_me + T[:3, 3])) / SIGMA)
    _assert_standard_normal(np.array(z))

    spec = tomllib.loads(problem.read_text())
    assert spec["data"] == {"bags": ["m.bag"], "joints_topic": "/joint_states",
                            "tool_topic": "/vicon/markers", "sampling": "motion",
                            "time_offset": 0}
    assert spec["outputs"] == {"files": ["calibration.yaml"]}
    assert spec["options"] == {"measurement": "point"}
    assert spec["description"].startswith("one unlabelled Vicon marker on the tool")

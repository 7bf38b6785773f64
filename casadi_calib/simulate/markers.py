"""A marker-only recording: an arm carrying one unlabelled Vicon marker, translating only.

The bundled UR10 (``bundled:ur10``) moves its end effector continuously along a 3-D Lissajous
path (amplitudes 0.15, 0.10, 0.08 m) at a constant orientation (damped least-squares inverse
kinematics), still for 1 s at the start and the end. vicon_bridge's ``/vicon/markers``
(``vicon_bridge/msg/Markers``, positions in MILLIMETRES) at 100 Hz holds the tool's marker,
unlabelled, with 0.2 mm noise per axis, a labelled marker of another subject, and an occluded
unlabelled one; ``/joint_states`` at 125 Hz on the same clock. The ROS1 bag carries the
Markers definition in its connection header, as ``rosbag record`` writes it.

Translation only: ``r_e_me`` and ``T_ba``'s translation trade along three directions, which the
solve names; ``T_ba``'s rotation is determined.

The ``marker_cluster`` layout (:func:`write_marker_cluster`): four labelled markers on a
turning tool, the realistic lab case, one offset each.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from rosbags.typesys import get_types_from_msg

from casadi_calib import lie
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf
from casadi_calib.simulate.lab import (
    T0_NS,
    UR10_HOME,
    header,
    joint_state,
    ros1_typestore,
    save_truth,
    smooth_step,
    write_problem,
    write_ros1,
)

MARKERS_MSG = """std_msgs/Header header
uint32 frame_number
vicon_bridge/Marker[] markers
"""
MARKER_MSG = """string marker_name
string subject_name
string segment_name
geometry_msgs/Point translation
bool occluded
"""
SIGMA_MARKER = 2e-4
"""m: the marker's noise per axis."""


def _store() -> Any:
    store = ros1_typestore()
    types = get_types_from_msg(MARKER_MSG, "vicon_bridge/msg/Marker")
    types.update(get_types_from_msg(MARKERS_MSG, "vicon_bridge/msg/Markers"))
    store.register(types)
    return store


def translation_path(t: np.ndarray) -> np.ndarray:
    """The end effector's offset (N, 3) (m) from its home position."""
    fade = smooth_step(t, 1.0, 2.0) * (1.0 - smooth_step(t, 13.0, 14.0))
    w = 2 * np.pi * np.array([0.13, 0.21, 0.17])
    return np.asarray(fade[:, None] * np.array([0.15, 0.10, 0.08]) * np.sin(w * (t[:, None] - 1)))


def inverse_kinematics(model: Any, ee: str, targets: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Joint angles (N, nv) reaching each target pose (N, 4, 4) of ``ee`` in the model's root,
    by damped least squares from the previous solution (5 steps each)."""
    data = model.createData()
    fid = model.getFrameId(ee)
    q = q0.copy()
    out = np.empty((len(targets), model.nv))
    for i, T in enumerate(targets):
        for _ in range(8):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(pin.SE3(T[:3, :3], T[:3, 3]))).vector
            if np.linalg.norm(err) < 1e-12:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-12 * np.eye(6), err)
        out[i] = q
    return out


def write_markers(out: Path, seed: int = 0, name: str = "markers",
                  start_ns: int = T0_NS) -> Path:
    """The ``markers`` layout, its first stamp ``start_ns``, its files named ``name``;
    returns the problem file."""
    rng = np.random.default_rng(seed)
    store = _store()
    model = load_urdf(bundled_urdf("ur10"))
    names = coordinate_names(model)
    data = model.createData()
    pin.framesForwardKinematics(model, data, UR10_HOME)
    fid = model.getFrameId("ee")
    home = data.oMf[fid].homogeneous
    base = data.oMf[model.getFrameId("base_link")].homogeneous
    T_ba = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.015, 0.6])),
                                    np.array([0.4, -0.2, 0.3])))
    r_e_me = np.array([0.012, -0.034, 0.165])
    t_joints = np.arange(0.0, 15.0, 0.008)
    targets = np.broadcast_to(home, (t_joints.size, 4, 4)).copy()
    targets[:, :3, 3] += translation_path(t_joints)
    q = inverse_kinematics(model, "ee", targets, UR10_HOME.copy())
    messages: list[tuple[str, str, int, Any]] = []
    for k, t in enumerate(t_joints):
        t_ns = start_ns + round(t * 1e9)
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1_000_000,
                         joint_state(store, t_ns, names, q[k])))
    t_vicon = np.arange(0.0, 15.0, 0.01) + 0.0043
    t_vicon = t_vicon[t_vicon < t_joints[-1]]
    ee = np.empty((t_vicon.size, 3))
    T_root_ee = np.empty((t_vicon.size, 4, 4))
    for i, t in enumerate(t_vicon):
        k = min(int(np.searchsorted(t_joints, t)), len(q) - 1)
        u = (t - t_joints[k - 1]) / (t_joints[k] - t_joints[k - 1]) if k else 0.0
        qi = (1 - u) * q[k - 1] + u * q[k] if k else q[0]
        pin.framesForwardKinematics(model, data, qi)
        T_root_ee[i] = data.oMf[fid].homogeneous
    T_ae = np.linalg.inv(base) @ T_root_ee
    ee = (T_ba @ T_ae)[:, :3, :3] @ r_e_me + (T_ba @ T_ae)[:, :3, 3]
    measured = ee + rng.normal(0.0, SIGMA_MARKER, ee.shape)
    ts = store.types
    Marker, Point = ts["vicon_bridge/msg/Marker"], ts["geometry_msgs/msg/Point"]
    for i, t in enumerate(t_vicon):
        t_ns = start_ns + round(t * 1e9)
        mm = 1e3 * measured[i]
        markers = [
            Marker(marker_name="", subject_name="", segment_name="",
                   translation=Point(x=mm[0], y=mm[1], z=mm[2]), occluded=False),
            Marker(marker_name="wand1", subject_name="wand", segment_name="wand",
                   translation=Point(x=2100.0, y=-400.0, z=12.0), occluded=False),
            Marker(marker_name="", subject_name="", segment_name="",
                   translation=Point(x=0.0, y=0.0, z=0.0), occluded=True),
        ]
        messages.append(("/vicon/markers", "vicon_bridge/msg/Markers", t_ns + 2_000_000,
                         ts["vicon_bridge/msg/Markers"](header=header(store, t_ns, "world"),
                                                        frame_number=i, markers=markers)))
    write_ros1(out / f"{name}.bag", messages, store)
    save_truth(out / f"{name}.truth.json", {"T_ba": T_ba, "r_e_me": r_e_me,
                                        "sigma_marker": SIGMA_MARKER})
    return _marker_problem(
        out, name, "one unlabelled Vicon marker on the tool (vicon_bridge Markers, mm), "
        "translating", 'tool_topic = "/vicon/markers"', "motion",
        '\n[outputs]\n# the URDF\'s root link is the arm base: no URDF joint to write T_ba into\n'
        'files = ["calibration.yaml"]\n')


CLUSTER = {"tool_a": (0.04, 0.0, 0.12), "tool_b": (-0.03, 0.05, 0.14),
           "tool_c": (-0.02, -0.06, 0.10), "tool_d": (0.0, 0.01, 0.19)}
"""m: the ``marker_cluster`` layout's markers in {e} (subject ``tool``)."""
OCCLUDED_S = (3.0, 4.0)
"""s: when ``tool_d`` is occluded (flagged in each message)."""


def cluster_motion(t: np.ndarray) -> np.ndarray:
    """Joint angles (N, 6) of the bundled UR10 about its home: sines of several frequencies,
    faded in over 0.5-1.5 s and out over 6.5-7.5 s (still before and after)."""
    fade = smooth_step(t, 0.5, 1.5) * (1.0 - smooth_step(t, 6.5, 7.5))
    freq = np.array([0.23, 0.31, 0.27, 0.37, 0.41, 0.29])
    amp = np.array([0.5, 0.3, 0.4, 0.7, 0.8, 0.9])
    phase = np.arange(6) * 0.9
    return np.asarray(UR10_HOME + fade[:, None] * amp * (
        np.sin(2 * np.pi * freq * (t[:, None] - 0.5) + phase) - np.sin(phase)))


def cluster_stops(count: int) -> Any:
    """Joint angles (N, 6) at times t (s): ``count`` random poses about home (seed 5), each
    held 2.5 s after a 1 s quintic move from the last."""
    poses = UR10_HOME + np.random.default_rng(5).uniform(-0.6, 0.6, (count, 6))

    def at(t: np.ndarray) -> np.ndarray:
        i = np.minimum((t // 3.5).astype(int), count - 1)
        u = smooth_step(t - 3.5 * i, 0.0, 1.0)[:, None]
        return np.asarray(poses[np.maximum(i - 1, 0)] * (1 - u) + poses[i] * u)

    return at


def write_marker_cluster(out: Path, seed: int = 0, name: str = "marker_cluster",
                         start_ns: int = T0_NS, topics: bool = False, stops: int = 0) -> Path:
    """The ``marker_cluster`` layout: a rigid cluster of four labelled markers on the bundled
    UR10's tool (:data:`CLUSTER`, subject ``tool``), the arm turning continuously for 8 s
    (:func:`cluster_motion`); vicon_bridge's ``/vicon/markers`` at 100 Hz (mm, noise
    :data:`SIGMA_MARKER` per axis, white) with the cluster, a wand's marker and an unlabelled
    one, ``tool_d`` flagged occluded over :data:`OCCLUDED_S`; joints at 125 Hz on the same
    clock. Solved with ``tool_markers``: ``T_ba`` and the four offsets ``r_e_tool_a`` ...;
    returns the problem file. ``topics``: each marker on its own ``geometry_msgs/PointStamped``
    topic instead (``/vicon/tool_a``, ..., metres; tool_d's skipped while occluded), solved
    with ``tool_topics`` (offsets ``r_e_vicon_tool_a``, ...). ``stops``: the arm stops at
    that many poses instead (:func:`cluster_stops`), ``sampling = "static"``."""
    rng = np.random.default_rng(seed)
    store = _store()
    model = load_urdf(bundled_urdf("ur10"))
    names = coordinate_names(model)
    data = model.createData()
    fid, bid = model.getFrameId("ee"), model.getFrameId("base_link")
    T_ba = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.015, 0.6])),
                                    np.array([0.4, -0.2, 0.3])))
    offsets = np.array(list(CLUSTER.values()))
    messages: list[tuple[str, str, int, Any]] = []
    motion = cluster_stops(stops) if stops else cluster_motion
    end = 3.5 * stops if stops else 8.0
    for t in np.arange(0.0, end, 0.008):
        t_ns = start_ns + round(t * 1e9)
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1_000_000,
                         joint_state(store, t_ns, names, motion(np.array([t]))[0])))
    ts = store.types
    Marker, Point = ts["vicon_bridge/msg/Marker"], ts["geometry_msgs/msg/Point"]
    for i, t in enumerate(np.arange(0.0, end - 0.01, 0.01) + 0.0043):
        pin.framesForwardKinematics(model, data, motion(np.array([t]))[0])
        T_be = T_ba @ np.linalg.inv(data.oMf[bid].homogeneous) @ data.oMf[fid].homogeneous
        points = 1e3 * (offsets @ T_be[:3, :3].T + T_be[:3, 3]
                        + rng.normal(0.0, SIGMA_MARKER, offsets.shape))
        markers = [Marker(marker_name=n, subject_name="tool", segment_name="tool",
                          translation=Point(x=p[0], y=p[1], z=p[2]),
                          occluded=n == "tool_d" and OCCLUDED_S[0] <= t < OCCLUDED_S[1])
                   for n, p in zip(CLUSTER, points, strict=True)]
        markers += [
            Marker(marker_name="wand1", subject_name="wand", segment_name="wand",
                   translation=Point(x=2100.0, y=-400.0, z=12.0), occluded=False),
            Marker(marker_name="", subject_name="", segment_name="",
                   translation=Point(x=-300.0, y=800.0, z=5.0), occluded=False),
        ]
        t_ns = start_ns + round(t * 1e9)
        if topics:
            for m in markers[:len(CLUSTER)]:
                if not m.occluded:
                    p = m.translation
                    messages.append((f"/vicon/{m.marker_name}", "geometry_msgs/msg/PointStamped",
                                     t_ns + 2_000_000, ts["geometry_msgs/msg/PointStamped"](
                                         header=header(store, t_ns, "world"),
                                         point=Point(x=p.x / 1e3, y=p.y / 1e3, z=p.z / 1e3))))
            continue
        messages.append(("/vicon/markers", "vicon_bridge/msg/Markers", t_ns + 2_000_000,
                         ts["vicon_bridge/msg/Markers"](header=header(store, t_ns, "world"),
                                                        frame_number=i, markers=markers)))
    write_ros1(out / f"{name}.bag", messages, store)
    save_truth(out / f"{name}.truth.json", {
        "T_ba": T_ba, "sigma_marker": SIGMA_MARKER,
        **{f"r_e_{n}": np.array(p) for n, p in CLUSTER.items()}})
    listed = ", ".join(f'"{n}"' for n in CLUSTER)
    what = "one PointStamped topic each, m" if topics else "vicon_bridge Markers, mm"
    paths = ", ".join(f'"/vicon/{n}"' for n in CLUSTER)
    tool = (f"tool_topics = [{paths}]" if topics else
            f'tool_topic = "/vicon/markers"\ntool_markers = [{listed}]')
    return _marker_problem(out, name, f"a rigid cluster of four Vicon markers on the tool ({what})",
                           tool, "static" if stops else "motion")


def _marker_problem(out: Path, name: str, description: str, tool: str, sampling: str,
                    tail: str = "") -> Path:
    """The marker layouts' problem file: the bundled UR10 (its root the arm base), joint states
    and the tool's markers (``tool``: its data keys) in ``name.bag`` on one clock (PTP), point
    measurements; ``tail`` appended."""
    return write_problem(out / f"{name}.toml", f"""kind = "arm"
description = "{description}"

[data]
bags = ["{name}.bag"]
joints_topic = "/joint_states"
{tool}
sampling = "{sampling}"
# the Vicon PC and the robot share one clock (PTP)
time_offset = 0

[robot]
urdf = "bundled:ur10"
arm_base = "base_link"
ee = "ee"

[options]
measurement = "point"
{tail}""")

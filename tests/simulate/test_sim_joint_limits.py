"""Every joint recording the simulator writes is one a lab could have: each joint within its
URDF's position limits and its speed within the URDF's velocity limit, both as Pinocchio reads
the URDF (``model.lowerPositionLimit``, ``upperPositionLimit``, ``velocityLimit``; not the
package's model code), the speeds by finite differences of the written positions and stamps.

The arithmetic of the tolerances: a finite difference ``(q_k+1 - q_k) / (t_k+1 - t_k)`` of a
smooth motion is its speed at some instant between (mean value theorem), so it never exceeds
the peak speed and a noise-free recording within its limits passes with no tolerance at all.
Encoder noise ``n ~ N(0, sigma_q^2)`` (the procedures' ``SensorModel.joint_noise_rad``; the
layouts write noise-free joints) moves a position by at most ``6 sigma_q`` and a difference
by ``12 sigma_q / dt`` (a 6-sigma bound: 2e-9 a message), which the bounds allow; the stamps
are whole nanoseconds, a relative error of 1e-9 / dt < 3e-7 of a speed, far below the margins.

The Panda layouts are also checked against Franka's own URDF (tests/data/panda_description):
the simulated Panda moves as a real one can."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from rosbags.rosbag1 import Reader

from casadi_calib.simulate import SimConfig, default_model
from casadi_calib.simulate.flange import write_flange
from casadi_calib.simulate.layouts import panda_motion
from casadi_calib.simulate.markers import cluster_motion, cluster_stops
from casadi_calib.simulate.panda import panda_urdf
from casadi_calib.simulate.procedures import generate
from tests.simulate.ros1_reference import reference_store, stamp_ns

ROOT = Path(__file__).resolve().parents[2]
UR10 = ROOT / "casadi_calib" / "data" / "ur10.urdf"
MOBILE_UR10 = ROOT / "casadi_calib" / "data" / "mobile_ur10.urdf"
FRANKA = ROOT / "tests" / "data" / "panda_description" / "panda.urdf"
JOINT_STATE = "sensor_msgs/msg/JointState"
SIGMA_Q = SimConfig().sensors.joint_noise_rad
"""rad: the procedures' encoder noise (1e-5 rad); the layouts' joints are noise-free."""


class States(NamedTuple):
    """One JointState topic: stamps (s from its first), names, positions (N, n) and the
    velocity fields (N, n; None where the messages carry none)."""

    t_s: np.ndarray
    names: list[str]
    q: np.ndarray
    v: np.ndarray | None


def _states(msgs: list[Any], stamps_ns: np.ndarray) -> States:
    names = list(msgs[0].name)
    assert all(list(m.name) == names for m in msgs)
    v = np.array([m.velocity for m in msgs]) if len(msgs[0].velocity) else None
    return States((stamps_ns - stamps_ns[0]) * 1e-9, names,
                  np.array([m.position for m in msgs]), v)


def _joint_states(bag: Path) -> list[States]:
    """Each JointState topic of a ROS1 bag."""
    store = reference_store()
    rows: dict[str, list[Any]] = {}
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.msgtype == JOINT_STATE]
        # (rosbags reads every message for an empty list of connections)
        for c, _, raw in reader.messages(connections=connections) if connections else ():
            rows.setdefault(c.topic, []).append(store.deserialize_ros1(raw, JOINT_STATE))
    return [_states(msgs, np.array([stamp_ns(m) for m in msgs], dtype=np.int64))
            for msgs in rows.values()]


def _assert_within(what: str, states: States, urdf: Path, sigma_q: float = 0.0) -> int:
    """Each column named as a 1-coordinate joint of the URDF (revolute with limits,
    prismatic) within its limits and speed limit, with the noise allowance of the module
    docstring, and its velocity field (the simulator's: noise-free central differences over
    1 ms, a mean speed, which never exceeds the peak) within the speed limit; returns how
    many joints were checked."""
    t_s, names, q, v = states
    model = pin.buildModelFromUrdf(str(urdf))
    assert len(t_s) > 1 and np.all(np.diff(t_s) > 0), what
    dt_min = float(np.diff(t_s).min())
    checked = 0
    for k, name in enumerate(names):
        if not model.existJointName(name):
            continue  # wheels, a gripper the URDF lacks
        joint = model.joints[model.getJointId(name)]
        assert joint.nq == 1, (what, name)  # no continuous joint in these URDFs
        lower = model.lowerPositionLimit[joint.idx_q]
        upper = model.upperPositionLimit[joint.idx_q]
        v_max = model.velocityLimit[joint.idx_v]
        values = q[:, k]
        assert lower - 6 * sigma_q <= values.min() and values.max() <= upper + 6 * sigma_q, (
            what, name, values.min(), values.max(), lower, upper)
        speed = np.abs(np.diff(values) / np.diff(t_s)).max()
        assert speed <= v_max + 12 * sigma_q / dt_min, (what, name, speed, v_max)
        if v is not None:
            assert np.abs(v[:, k]).max() <= v_max, (what, name, np.abs(v[:, k]).max(), v_max)
        checked += 1
    return checked


def test_every_layout_s_joints_are_within_their_urdf_s_limits(simulated_layouts: Path) -> None:
    """The run's layouts (conftest): the Panda's (tf, vicon, clock_jump) against the URDF
    they write and Franka's, the bundled UR10's (snapshot, repair, table, wrist_camera,
    markers, marker_cluster) against ur10.urdf; the flange layout records no joints."""
    panda = {"tf", "vicon", "clock_jump"}
    ur10 = {"snapshot", "repair", "table", "wrist_camera", "markers", "marker_cluster"}
    for name in sorted(panda | ur10):
        (states,) = _joint_states(simulated_layouts / f"{name}.bag")
        urdfs = [simulated_layouts / "panda.urdf", FRANKA] if name in panda else [UR10]
        for urdf in urdfs:
            assert _assert_within(f"{name} {urdf}", states, urdf) == (9 if name in panda else 6)
    assert _joint_states(simulated_layouts / "flange.bag") == []


def test_the_flange_layout_s_joints_are_within_the_panda_s_limits(tmp_path: Path) -> None:
    """``write_flange(joints=True)`` at its default stops, spread and travel (the dwell cut
    to 0.06 s: the same postures, drawn first, and the same linear moves between them, so the
    same range and speeds in a 20th of the messages)."""
    write_flange(tmp_path, joints=True, dwell_s=0.06)
    (states,) = _joint_states(tmp_path / "flange.bag")
    for urdf in (tmp_path / "panda.urdf", FRANKA):
        assert _assert_within(f"flange {urdf}", states, urdf) == 9


def test_the_motion_generators_stay_within_their_robots_limits() -> None:
    """The marker layouts' motions at the instants they are written (every 8 ms: the
    turning cluster's 8 s, and the 8 stops test_layouts.py records, 3.5 s each): within
    ur10.urdf's limits."""
    names = [f"{j}_joint" for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1",
                                    "wrist_2", "wrist_3")]
    t = np.arange(0.0, 8.0, 0.008)
    assert _assert_within("cluster_motion", States(t, names, cluster_motion(t), None),
                          UR10) == 6
    t = np.arange(0.0, 3.5 * 8, 0.008)
    assert _assert_within("cluster_stops", States(t, names, cluster_stops(8)(t), None),
                          UR10) == 6


def test_panda_motion_keeps_its_documented_margins() -> None:
    """panda_motion's docstring: 0.1 rad or more inside both URDFs' position limits and
    below 90 % of their velocity limits, on a 1 ms grid; the speed by central differences
    over 0.1 ms (truncation ``h^2 |q'''| / 6`` < 2e-7 rad/s: its third differences give
    ``|q'''|`` < 63 rad/s^3)."""
    h = 1e-4
    t = np.arange(0.0, 12.0, 1e-3)
    q = panda_motion(t)
    speed = np.abs(panda_motion(t + h) - panda_motion(t - h)) / (2 * h)
    written = pin.buildModelFromXML(panda_urdf())
    for model in (written, pin.buildModelFromUrdf(str(FRANKA))):
        lower, upper = model.lowerPositionLimit[:7], model.upperPositionLimit[:7]
        assert np.all(q.min(axis=0) >= lower + 0.1) and np.all(q.max(axis=0) <= upper - 0.1)
        assert np.all(speed.max(axis=0) < 0.9 * model.velocityLimit[:7])


def test_the_procedures_recordings_are_within_the_default_model_s_limits() -> None:
    """The bundled examples' recordings (problems/recordings: the scenarios' rates and
    motion, kept current by tests/test_batch.py) and the default configuration's arm
    procedure (simulate()'s, decoded from the rows it would write) on the default model
    (mobile_ur10.urdf): the arm joints within its limits (the wheels and the gripper are not
    in it), with the encoder noise's allowance, and the velocities the messages carry. Seed
    132: of seeds 0-199 the one whose servos' ringing was fastest before Plan.within kept it
    within the limits (at arrival 2.19 rad/s on a shoulder joint, limit 2.094: its velocity
    fields read up to 2.113; 125 Hz differences average the ring's first 8 ms, below it)."""
    for bag in sorted((ROOT / "problems" / "recordings").glob("*.bag")):
        (states,) = _joint_states(bag)
        assert _assert_within(bag.name, states, MOBILE_UR10, SIGMA_Q) == 6
    scenario = generate("arm", SimConfig(seed=132), default_model(), cdr=False)
    (joints,) = [r for r in scenario.topics if r.msgtype == JOINT_STATE]
    store = reference_store()
    msgs = [store.deserialize_ros1(row.tobytes(), JOINT_STATE) for row in joints.rows]
    states = _states(msgs, joints.stamp_ns)
    assert states.v is not None  # simulate() writes the joints' velocities
    assert _assert_within("arm seed 132", states, MOBILE_UR10, SIGMA_Q) == 6

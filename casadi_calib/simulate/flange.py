"""The ``flange`` layout: an FR3/Panda-like arm recorded as its controller's flange poses and
the tracker's poses only, no joint states and no URDF (as several public hand-eye datasets).

The Panda of :func:`~casadi_calib.simulate.layouts.panda_urdf` stops at ``STOPS`` postures
(``dwell_s`` still, ``travel_s`` moving linearly in joint space between them); the controller
publishes ``T_ae`` (``panda_link8`` in ``panda_link0``, its own forward kinematics, here the
URDF's, noise-free) on ``/franka_state_controller/O_T_EE`` as ``geometry_msgs/PoseStamped`` at
100 Hz, and Vicon the hand's model ``T_wt = T_ba T_ae T_et exp(n)`` on ``/vicon/hand/hand`` at
100 Hz (white noise ``VICON_SIGMA``), stamped on the same clock. ``joints=True`` also records
the joint states (at the flange poses' stamps) and writes ``flange_joints.toml``, the same
recording read through joints and ``panda.urdf``: both must give the same ``T_ba``, ``T_et``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.robot.model import load_urdf_string
from casadi_calib.simulate.lab import (
    T0_NS,
    fk_of,
    header,
    joint_state,
    ros1_typestore,
    save_truth,
    tf_msg,
    write_problem,
    write_ros1,
)
from casadi_calib.simulate.panda import PANDA_ARM, PANDA_FINGERS, PANDA_HOME, panda_urdf

STOPS = 12
VICON_SIGMA = (2e-4, 5e-4)
"""m, rad: the tracker's white noise per message."""
EE_TOPIC = "/franka_state_controller/O_T_EE"
T_BA = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 0.7])),
                                np.array([0.4, -0.3, 0.8])))
"""The arm's base {a} in the Vicon world {b} (the arm stands still: no base stream)."""
T_ET = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.15, -0.1, 0.9])),
                                np.array([0.02, -0.015, 0.11])))
"""The hand's Vicon model {t} on the flange {e}."""


def _pose_stamped(store: Any, t_ns: int, frame: str, T: np.ndarray) -> Any:
    ts = store.types
    q = np.asarray(lie.rotation_to_quat_xyzw(T[:3, :3])).ravel()
    return ts["geometry_msgs/msg/PoseStamped"](
        header=header(store, t_ns, frame),
        pose=ts["geometry_msgs/msg/Pose"](
            position=ts["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=ts["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def write_flange(out: Path, seed: int = 0, joints: bool = False, dwell_s: float = 4.0,
                 travel_s: float = 0.5, ee_sigma: tuple[float, float] = (0.0, 0.0),
                 stops: int = STOPS, spread: Any = 0.6) -> Path:
    """The ``flange`` layout (module docstring) into ``out``; returns ``flange.toml``.
    ``ee_sigma`` (m, rad): white noise on each published flange pose (right perturbation),
    as a controller's encoders would give it. ``stops`` postures, each joint uniform within
    ``spread`` (rad; one number, or one per arm joint) of the home posture."""

    rng = np.random.default_rng(seed)
    store = ros1_typestore()
    (out / "panda.urdf").write_text(panda_urdf())
    model = load_urdf_string(panda_urdf())
    fk = fk_of(model, "panda_link8", "panda_link0")
    half = np.broadcast_to(np.asarray(spread, dtype=float), (7,))
    postures = PANDA_HOME + rng.uniform(-1.0, 1.0, (stops, 7)) * half
    fingers = np.full(2, 0.04)
    period = dwell_s + travel_s
    messages: list[tuple[str, str, int, Any]] = []
    for t in np.arange(0.0, stops * period, 0.01):
        i = int(t // period)
        u = min((t - period * i) / travel_s, 1.0)
        q = (postures[i - 1] if i else postures[0]) * (1 - u) + postures[i] * u
        q_all = np.concatenate([q, fingers])
        T_ae = fk(q_all)
        t_ns = T0_NS + round(t * 1e9)
        n_e = np.r_[rng.normal(0, ee_sigma[0], 3), rng.normal(0, ee_sigma[1], 3)]
        messages.append((EE_TOPIC, "geometry_msgs/msg/PoseStamped", t_ns + 1_000_000,
                         _pose_stamped(store, t_ns, "panda_link0",
                                       T_ae @ np.asarray(lie.se3_exp(n_e)))))
        if joints:
            messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1_000_001,
                             joint_state(store, t_ns, (*PANDA_ARM, *PANDA_FINGERS), q_all)))
        xi = np.r_[rng.normal(0, VICON_SIGMA[0], 3), rng.normal(0, VICON_SIGMA[1], 3)]
        T_wt = T_BA @ T_ae @ T_ET @ np.asarray(lie.se3_exp(xi))
        messages.append(("/vicon/hand/hand", "geometry_msgs/msg/TransformStamped",
                         t_ns + 3_000_000, tf_msg(store, t_ns, "world", "vicon/hand/hand",
                                                      T_wt)))
    write_ros1(out / "flange.bag", messages, store)
    save_truth(out / "flange.truth.json", {"T_ba": T_BA, "T_et": T_ET})
    common = """time_offset = 0

[robot]
arm_base = "panda_link0"
ee = "panda_link8"
"""
    if joints:
        fixed = ", ".join(f"{n} = 0.04" for n in PANDA_FINGERS)
        write_problem(out / "flange_joints.toml", f"""kind = "arm"
description = "the flange layout read through its joint states and the URDF"

[data]
bags = ["flange.bag"]
joints_topic = "/joint_states"
tool_topic = "/vicon/hand/hand"
{common}urdf = "panda.urdf"
joints = [{", ".join(f'"{n}"' for n in PANDA_ARM)}]
fixed_joints = {{ {fixed} }}
tool_frame = "vicon_hand"        # not in panda.urdf: added under panda_link8
""")
    return write_problem(out / "flange.toml", f"""kind = "arm"
description = "an arm recorded as the controller's flange poses and Vicon, no joints, no URDF"

[data]
bags = ["flange.bag"]
ee_topic = "{EE_TOPIC}"
tool_topic = "/vicon/hand/hand"
{common}base_frame = "world"
tool_frame = "vicon_hand"
""")

"""Recordings laid out as real labs record them, each with the problem file that reads it.

``casadi-calib simulate arm --layout NAME --out DIR`` (or :func:`write_layout`):

- ``tf``: a ``rosbag record`` of a Panda-like arm (``panda.urdf``, 7 joints from the published
  modified DH parameters, a hand and two finger joints): the joint states (arm and fingers) at
  100 Hz, the arm moving continuously for 11 s (still 1 s at the start and the end); poses only
  on ``/tf`` (world -> panda_hand, at the joint states' stamps, noise-free) and ``/tf_static``
  (world -> panda_link0, latched 7 minutes before the recording). Read with ``tool_tf``,
  ``base_tf``, ``fixed_joints`` and ``sampling = "motion"``; the truth is the URDF's own
  ``T_et`` (panda_link8 -> panda_hand) and ``T_ba`` = identity.
- ``vicon``: the same Panda and motion with the hand tracked by Vicon (noise, a 12.3 ms clock
  offset, joints at 250 Hz): ``sampling = "motion"`` with ``time_offset = "estimate"``.
- ``clock_jump``: the ``vicon`` recording's motion three times (36 s), its Vicon stamps 0.3
  s later from 18 s on (:data:`CLOCK_JUMP`): the clock offsets of the recording's parts
  disagree.
- ``snapshot``: one JointState message per pose of the bundled UR10 (``bundled:ur10``), the
  arm still for 3 s about each, and the tool's Vicon pose at 100 Hz throughout (noise 0.2 mm,
  0.5 mrad): ``sampling = "messages"``.
- ``repair``: the ``snapshot`` recording whose Vicon topic repeats and reorders some stamps:
  ``stamps = "repair"``.
- ``markers``: an arm carrying one unlabelled Vicon marker (:mod:`.markers`).
- ``marker_cluster``: a rigid cluster of four labelled markers on the tool, the arm turning
  (:func:`.markers.write_marker_cluster`): ``[data] tool_markers``, one offset per marker.
- ``table``: the ``snapshot`` recording whose Vicon topic replays one logged pose per arm pose
  while the arm stands (a table of poses replayed, or a driver repeating its last value): every
  message of a static window identical, so no noise to estimate; the problem file gives
  ``[noise] sigma_position`` and ``sigma_rotation`` (the noise of each logged pose).

- ``wrist_camera``: the bundled UR10 with a camera on its wrist reporting a fixed target's
  pose in the camera frame (``/camera/target_pose`` at 30 Hz and the same on ``/tf``, camera ->
  target; noise ``CAMERA_SIGMA`` in the target's frame), 15 stops of 4 s, joints at 50 Hz:
  ``tool_pose = "inverse"``; the world is the target, ``T_ba`` the arm base in the target's
  frame and ``T_et`` the camera on the flange.

- ``flange``: a Panda recorded as its controller's flange poses and Vicon only, no joint states
  and no URDF (:mod:`.flange`): ``[data] ee_topic``.

Every layout writes ``<layout>.bag``, ``<layout>.toml`` and ``<layout>.truth.json`` (the
transforms the problem should find, under ``expected`` as ``casadi-calib simulate KIND`` writes
them, so the report's truth table reads it; :func:`~.lab.save_truth`).
The Panda's and the UR10's URDFs are arm-only, their root the arm's base: the problem files
write the default outputs, robot_calibrated.urdf with a new root link carrying ``T_ba``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.outputs.folders import output_folder
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf, load_urdf_string
from casadi_calib.simulate.flange import write_flange
from casadi_calib.simulate.lab import (
    T0_NS,
    UR10_HOME,
    fk_of,
    joint_state,
    ros1_typestore,
    save_truth,
    smooth_step,
    tf_msg,
    write_problem,
    write_ros1,
)
from casadi_calib.simulate.markers import write_marker_cluster, write_markers
from casadi_calib.simulate.panda import PANDA_ARM, PANDA_FINGERS, PANDA_HOME, panda_urdf

FloatArray = np.ndarray
LAYOUTS = ("tf", "vicon", "snapshot", "repair", "markers", "table", "wrist_camera", "clock_jump",
           "flange", "marker_cluster")
VICON_LATENCY_S = 0.0123
"""s: how much later the ``vicon`` layout stamps a Vicon pose than the same instant's joints."""

def panda_motion(t: FloatArray) -> FloatArray:
    """Joint angles (N, 7) of the continuous motion: sines of several frequencies about home,
    faded in over 1-2 s and out over 10-11 s (still before 1 s and after 11 s),

        q_j(t) = home_j + a_j f(t) (sin(2 pi nu_j (t - 1) + phi_j) - sin(phi_j)),   phi_j = 0.7 j.

    A motion a real Panda can make: every joint stays 0.1 rad or more inside the position
    limits of :func:`~.panda.panda_urdf` and of Franka's own URDF (joint 4 in [-3.0, -0.0698]
    rad: it reaches -2.878), and below 90 % of both's velocity limits (2.175 rad/s joints 1-4,
    2.6 rad/s joints 5-7); the speed's peaks are the fade-out's ``f' (sin - sin phi)`` term
    (``f'`` up to 1.875 /s), which sets joint 7's amplitude (peak 2.24 rad/s)."""
    fade = smooth_step(t, 1.0, 2.0) * (1.0 - smooth_step(t, 10.0, 11.0))
    freq = np.array([0.31, 0.23, 0.37, 0.29, 0.41, 0.33, 0.27])
    amp = np.array([0.6, 0.4, 0.5, 0.28, 0.75, 0.5, 0.65])
    phase = np.arange(7) * 0.7
    return np.asarray(PANDA_HOME + fade[:, None] * amp * np.sin(
        2 * np.pi * freq * (t[:, None] - 1.0) + phase) - fade[:, None] * amp * np.sin(phase))


def write_tf(out: Path) -> Path:
    """The ``tf`` layout (module docstring); returns the problem file."""
    store = ros1_typestore()
    (out / "panda.urdf").write_text(panda_urdf())
    model = load_urdf_string(panda_urdf())
    T_wb = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, 0.5])),
                                    np.array([1.2, -0.4, 0.75])))
    fk_hand = fk_of(model, "panda_hand", "panda_link0")
    fk_link8 = fk_of(model, "panda_link8", "panda_link0")
    t = np.arange(0.0, 12.0, 0.01)
    q_arm = panda_motion(t)
    fingers = np.full((t.size, 2), 0.04)
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    messages: list[tuple[str, str, int, Any]] = []
    for k, t_ns in enumerate(stamps):
        q = np.concatenate([q_arm[k], fingers[k]])
        recv = int(t_ns) + 2_000_000
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", recv,
                         joint_state(store, int(t_ns), (*PANDA_ARM, *PANDA_FINGERS), q)))
        T_wt = T_wb @ fk_hand(q)
        messages.append(("/tf", "tf2_msgs/msg/TFMessage", recv + 1000, TFMessage(
            transforms=[tf_msg(store, int(t_ns), "world", "panda_hand", T_wt)])))
    latched = T0_NS - 420 * 10**9
    messages.append(("/tf_static", "tf2_msgs/msg/TFMessage", int(stamps[0]), TFMessage(
        transforms=[tf_msg(store, latched, "/world", "panda_link0", T_wb)])))
    write_ros1(out / "tf.bag", messages, store)
    q0 = np.concatenate([PANDA_HOME, [0.04, 0.04]])
    T_et = np.linalg.inv(fk_link8(q0)) @ fk_hand(q0)
    save_truth(out / "tf.truth.json", {"T_ba": np.eye(4), "T_et": T_et, "T_wb": T_wb})
    fixed = ", ".join(f"{n} = 0.04" for n in PANDA_FINGERS)
    return write_problem(out / "tf.toml", f"""kind = "arm"
description = "Panda recorded with rosbag record: poses on /tf and /tf_static only"

[data]
bags = ["tf.bag"]
joints_topic = "/joint_states"
tool_tf = {{ frame = "panda_hand", reference = "world" }}
base_tf = {{ frame = "panda_link0", reference = "/world" }}
sampling = "motion"
# the TF of the hand is published at the joint states' own stamps: one clock
time_offset = 0

[robot]
urdf = "panda.urdf"
arm_base = "panda_link0"
base_frame = "panda_link0"
ee = "panda_link8"
tool_frame = "panda_hand"
joints = [{", ".join(f'"{n}"' for n in PANDA_ARM)}]
fixed_joints = {{ {fixed} }}

[noise]
# noise-free TF: residuals far below any Vicon noise; only a too large chi2 is suspect
gate = "upper"
""")


CLOCK_JUMP = (18.0, 0.3)
"""s: when the ``clock_jump`` layout's Vicon stamps jump (from the recording's start, the
middle of its three motions), and by how much they are later from then on."""


def write_vicon(out: Path, seed: int = 0, name: str = "vicon",
                jump: tuple[float, float] | None = None, motions: int = 1) -> Path:
    """The ``vicon`` layout: the ``tf`` layout's Panda and motion, seen by Vicon instead (the
    hand's model on ``/vicon/hand/hand`` at 100 Hz, 0.2 mm and 0.5 mrad white noise, its
    stamps ``VICON_LATENCY_S`` later than the joints' for the same instant), joints at 250 Hz;
    ``sampling = "motion"`` with the clock offset estimated. ``jump`` (the ``clock_jump``
    layout): from ``jump[0]`` s on, the Vicon stamps are ``jump[1]`` s later still; ``motions``
    12 s motions one after the other."""
    rng = np.random.default_rng(seed)
    store = ros1_typestore()
    (out / "panda.urdf").write_text(panda_urdf())
    model = load_urdf_string(panda_urdf())
    T_wa = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 0.5])),
                                    np.array([1.2, -0.4, 0.75])))
    T_et = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.1, -0.2, 0.3])),
                                    np.array([0.03, -0.02, 0.11])))
    fk = fk_of(model, "panda_link8", "panda_link0")
    fingers = np.array([0.04, 0.04])
    messages: list[tuple[str, str, int, Any]] = []
    for t in np.arange(0.0, 12.0 * motions, 0.004):
        t_ns = T0_NS + round(t * 1e9)
        q = np.concatenate([panda_motion(np.array([t % 12.0]))[0], fingers])
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1_000_000,
                         joint_state(store, t_ns, (*PANDA_ARM, *PANDA_FINGERS), q)))
    for t in np.arange(0.0, 12.0 * motions, 0.01) + 0.0017:
        q = np.concatenate([panda_motion(np.array([t % 12.0]))[0], fingers])
        noise = np.asarray(lie.se3_exp(np.r_[rng.normal(0, 2e-4, 3), rng.normal(0, 5e-4, 3)]))
        T = T_wa @ fk(q) @ T_et @ noise
        late = VICON_LATENCY_S + (jump[1] if jump is not None and t >= jump[0] else 0.0)
        t_ns = T0_NS + round((t + late) * 1e9)
        messages.append(("/vicon/hand/hand", "geometry_msgs/msg/TransformStamped",
                         t_ns + 3_000_000, tf_msg(store, t_ns, "world", "vicon/hand/hand",
                                                      T)))
    write_ros1(out / f"{name}.bag", messages, store)
    truth = {"T_ba": T_wa, "T_et": T_et, "time_offset_s": VICON_LATENCY_S}
    if jump is not None:
        truth.update(jump_at_s=jump[0], jump_s=jump[1])
    save_truth(out / f"{name}.truth.json", truth)
    return write_problem(out / f"{name}.toml", f"""kind = "arm"
description = "Panda moving continuously, its hand tracked by Vicon"

[data]
bags = ["{name}.bag"]
joints_topic = "/joint_states"
tool_topic = "/vicon/hand/hand"
sampling = "motion"
time_offset = "estimate"

[robot]
urdf = "panda.urdf"
arm_base = "panda_link0"
base_frame = "panda_link0"
ee = "panda_link8"
tool_frame = "panda_link8"
joints = [{", ".join(f'"{n}"' for n in PANDA_ARM)}]
fixed_joints = {{ {", ".join(f"{n} = 0.04" for n in PANDA_FINGERS)} }}
""")




def snapshot_poses(count: int, rng: np.random.Generator) -> FloatArray:
    return np.asarray(UR10_HOME + rng.uniform(-0.8, 0.8, (count, 6)))


def write_snapshot(out: Path, name: str = "snapshot", repair: bool = False,
                   seed: int = 0, table: bool = False) -> Path:
    """The ``snapshot`` (``repair``, ``table``) layout (module docstring); returns the problem
    file."""
    rng = np.random.default_rng(seed)
    store = ros1_typestore()
    model = load_urdf(bundled_urdf("ur10"))
    names = coordinate_names(model)
    frames = {model.frames[i].name for i in range(len(model.frames))}
    ee, base = "ee", "arm_base" if "arm_base" in frames else model.frames[1].name
    fk = fk_of(model, ee, base)
    T_ba = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 0.4])),
                                    np.array([0.3, 0.1, 0.55])))
    T_et = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.2, 0.1, -0.3])),
                                    np.array([0.02, -0.03, 0.12])))
    poses = snapshot_poses(12, rng)
    dwell, travel = 3.0, 2.0
    messages: list[tuple[str, str, int, Any]] = []
    t_vicon = np.arange(0.0, len(poses) * (dwell + travel), 0.01)
    held: dict[int, FloatArray] = {}
    for i, q in enumerate(poses):
        t_ns = T0_NS + int(((dwell + travel) * i + travel + dwell / 2) * 1e9)
        messages.append(("/calibration_joint_states", "sensor_msgs/msg/JointState", t_ns,
                         joint_state(store, t_ns, names, q)))
    for t in t_vicon:
        i = int(t // (dwell + travel))
        u = (t - (dwell + travel) * i) / travel
        q = poses[i] if u >= 1.0 else (poses[i - 1] if i else poses[0]) * (1 - u) + poses[i] * u
        T = T_ba @ fk(q) @ T_et
        noise = np.asarray(lie.se3_exp(np.r_[rng.normal(0, 2e-4, 3), rng.normal(0, 5e-4, 3)]))
        if table and u >= 1.0:  # the pose's one logged value, replayed while the arm stands
            noise = held.setdefault(i, noise)
        t_ns = T0_NS + round(t * 1e9)
        messages.append(("/vicon/tool/tool", "geometry_msgs/msg/TransformStamped",
                         t_ns + 3_000_000, tf_msg(store, t_ns, "world", "vicon/tool/tool",
                                                      T @ noise)))
    if repair:
        vicon = [m for m in messages if m[0] == "/vicon/tool/tool"]
        for j, k in enumerate(range(50, len(vicon), 97)):
            # every other one a repeated stamp, the others a step back
            vicon[k][3].header.stamp = vicon[k - 1 - j % 2][3].header.stamp
    write_ros1(out / f"{name}.bag", messages, store)
    save_truth(out / f"{name}.truth.json", {"T_ba": T_ba, "T_et": T_et})
    return write_problem(out / f"{name}.toml", f"""kind = "arm"
description = "one JointState message per pose (a snapshot bag), Vicon throughout"

[data]
bags = ["{name}.bag"]
joints_topic = "/calibration_joint_states"
tool_topic = "/vicon/tool/tool"
sampling = "messages"
time_offset = 0
{'stamps = "repair"' if repair else ''}
{NOISE_OF_TABLE if table else ''}

[robot]
urdf = "bundled:ur10"
arm_base = "{base}"
ee = "{ee}"
""")


CAMERA_SIGMA = (2e-4, 1e-3)
"""m, rad: the wrist camera's noise of one reported target pose ``T_ct``, a right perturbation
``T_ct exp(xi)`` (in the target's frame: the rotation's noise turns the target about its own
origin and does not move it; 0.2 mm of position noise per axis whatever the distance)."""


def write_wrist_camera(out: Path, seed: int = 0) -> Path:
    """The ``wrist_camera`` layout (module docstring); returns the problem file."""
    rng = np.random.default_rng(seed)
    store = ros1_typestore()
    model = load_urdf(bundled_urdf("ur10"))
    names = coordinate_names(model)
    fk = fk_of(model, "ee", "base_link")
    # the arm's base in the target's frame (seed 0's stops see the target 1.15-1.57 m away)
    T_ba = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([3.1, 0.05, 1.2])),
                                    np.array([0.2, -0.9, 0.6])))
    T_et = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.02, -0.03, 1.57])),
                                    np.array([0.05, 0.0, 0.06])))
    poses = np.asarray(np.array([0.0, -1.9, 1.9, -1.6, -1.57, 0.0])
                       + rng.uniform(-0.35, 0.35, (15, 6)))
    dwell, travel = 4.0, 2.0

    def joints_at(t: float) -> FloatArray:
        i = int(t // (dwell + travel))
        u = min((t - (dwell + travel) * i) / travel, 1.0)
        return np.asarray((poses[i - 1] if i else poses[0]) * (1 - u) + poses[i] * u)

    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    messages: list[tuple[str, str, int, Any]] = []
    end = len(poses) * (dwell + travel)
    for t in np.arange(0.0, end, 0.02):
        t_ns = T0_NS + round(t * 1e9)
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1_000_000,
                         joint_state(store, t_ns, names, joints_at(t))))
    for t in np.arange(0.0, end, 1.0 / 30.0):
        T_target_camera = T_ba @ fk(joints_at(t)) @ T_et
        xi = np.r_[rng.normal(0, CAMERA_SIGMA[0], 3), rng.normal(0, CAMERA_SIGMA[1], 3)]
        T_ct = np.linalg.inv(T_target_camera) @ np.asarray(lie.se3_exp(xi))
        t_ns = T0_NS + round(t * 1e9)
        messages.append(("/camera/target_pose", "geometry_msgs/msg/TransformStamped",
                         t_ns + 5_000_000, tf_msg(store, t_ns, "camera", "target", T_ct)))
        messages.append(("/tf", "tf2_msgs/msg/TFMessage", t_ns + 5_000_001, TFMessage(
            transforms=[tf_msg(store, t_ns, "camera", "target", T_ct)])))
    write_ros1(out / "wrist_camera.bag", messages, store)
    save_truth(out / "wrist_camera.truth.json", {"T_ba": T_ba, "T_et": T_et})
    return write_problem(out / "wrist_camera.toml", """kind = "arm"
description = "a camera on the wrist reporting a fixed target (the target in the camera)"

[data]
bags = ["wrist_camera.bag"]
joints_topic = "/joint_states"
tool_topic = "/camera/target_pose"
# or: tool_tf = { frame = "target", reference = "camera" }
tool_pose = "inverse"
time_offset = 0

[robot]
urdf = "bundled:ur10"
arm_base = "base_link"
ee = "ee"

[outputs]
# the URDF's root link is the arm base: no URDF joint to write T_ba into
files = ["calibration.yaml"]
""")


NOISE_OF_TABLE = """
[noise]
# every message of a window is the same logged pose: give the noise of one logged pose
sigma_position = 2e-4
sigma_rotation = 5e-4
"""


def write_layout(layout: str, out: str | Path, seed: int = 0) -> Path:
    """Write one layout's recording, truth and problem file into ``out``; the problem file."""
    if layout not in LAYOUTS:  # before the folder is made: nothing on disk for a typo
        raise InputError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    out = output_folder(out)
    if layout == "tf":
        return write_tf(out)
    if layout == "vicon":
        return write_vicon(out, seed=seed)
    if layout == "snapshot":
        return write_snapshot(out, seed=seed)
    if layout == "repair":
        return write_snapshot(out, "repair", repair=True, seed=seed)
    if layout == "clock_jump":
        return write_vicon(out, seed=seed, name="clock_jump", jump=CLOCK_JUMP, motions=3)
    if layout == "wrist_camera":
        return write_wrist_camera(out, seed=seed)
    if layout == "table":
        return write_snapshot(out, "table", table=True, seed=seed)
    if layout == "markers":
        return write_markers(out, seed=seed)
    if layout == "flange":
        return write_flange(out, seed=seed)
    if layout == "marker_cluster":
        return write_marker_cluster(out, seed=seed)
    raise InputError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")

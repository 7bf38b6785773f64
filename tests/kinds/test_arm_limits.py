"""kinds/arm_limits.py: the recorded joints against the URDF's position limits, read through
an arm problem file as ``casadi-calib`` reads it (``read_samples`` of a tiny snapshot bag
written here with the simulator's message helpers): a joint beyond its limit is one warning
line naming the bag, topic, message, stamp, joint, value, limit and what to check (the
expected line written out by hand); within the tolerance, a continuous joint and a joint whose
``<limit>`` has no ``lower``/``upper`` never warn; degrees are named. And the real
recordings: the real Panda bag within Franka's URDF's limits, the UBR-1 bag against the limits
of its successor's URDF (Fetch: another variant of the robot) named where it exceeds them."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib.errors import CalibWarning, collecting
from casadi_calib.io import JointTopic, Recording
from casadi_calib.kinds.arm_limits import TOLERANCE_M, TOLERANCE_RAD, check_joint_limits
from casadi_calib.kinds.arm_samples import ReadRecord, read_samples
from casadi_calib.pipeline import load_problem
from casadi_calib.robot.model import coordinate_names, load_urdf, load_urdf_string
from casadi_calib.simulate.lab import T0_NS, joint_state, ros1_typestore, tf_msg, write_ros1
from tests.simulate.ros1_reference import read_bag

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data"
FRANKA_BAG = SHARED / "franka_tf" / "rosbagFrankaPanda.bag"
UBR1_BAG = SHARED / "robot_calibration" / "ubr1_calibration_poses.bag"

URDF = """<robot name="four">
  <link name="arm_base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="ee"/>
  <joint name="limited" type="revolute"><parent link="arm_base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="turning" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="placeholder" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0"/><axis xyz="1 0 0"/><limit effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="l3"/><child link="ee"/>
    <origin xyz="0.2 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.1" effort="1"
    velocity="0.1"/></joint>
</robot>
"""
"""A revolute joint limited to +-1 rad, a continuous one, one whose ``<limit>`` gives no
``lower``/``upper`` (urdfdom's 0, 0) and a slide of 0-0.1 m."""
NAMES = ("limited", "turning", "placeholder", "slide")
WITHIN = np.array([[0.2, 5.0, 2.0, 0.1005],
                   [1.0 + 0.9 * TOLERANCE_RAD, -7.0, -2.5, 0.0],
                   [-0.5, 12.0, 3.0, 0.05]])
"""Three snapshots: ``limited`` and ``slide`` at most 0.9 tolerance beyond their limits, the
continuous ``turning`` beyond +-pi (and beyond the +-1.01 Pinocchio bounds its cos and sin),
``placeholder`` anywhere."""
CHECK = ("check the URDF (another variant of the robot?), the joint names (joints mapped to "
         "the wrong names, or another arm's joint states) and the units (radians, metres)")


def _problem(folder: Path, q: np.ndarray) -> Path:
    """A snapshot bag in ``folder``: one /joint_states message of ``q[i]`` at 1.5 + 3 i s,
    the tool's pose at 100 Hz still over each 3 s about it (0.2 mm noise); its problem file
    (``sampling = "messages"``) on URDF, returned."""
    store, rng = ros1_typestore(), np.random.default_rng(4)
    messages: list[tuple[str, str, int, Any]] = []
    for i, row in enumerate(q):
        t_ns = T0_NS + (3 * i + 1) * 10**9 + 500_000_000
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", t_ns + 1000,
                         joint_state(store, t_ns, NAMES, row)))
    for k in range(3 * 100 * len(q)):
        T = np.eye(4)
        T[:3, 3] = [0.8 + 0.1 * (k // 300), 0.0, 0.0]
        T[:3, 3] += rng.normal(0, 2e-4, 3)
        t_ns = T0_NS + k * 10_000_000
        messages.append(("/vicon/tool/tool", "geometry_msgs/msg/TransformStamped",
                         t_ns + 2000, tf_msg(store, t_ns, "world", "tool", T)))
    write_ros1(folder / "snap.bag", messages, store)
    (folder / "four.urdf").write_text(URDF)
    path = folder / "arm.toml"
    path.write_text('kind = "arm"\n[data]\nbags = ["snap.bag"]\njoints_topic = "/joint_states"\n'
                    'tool_topic = "/vicon/tool/tool"\nsampling = "messages"\ntime_offset = 0\n'
                    '[noise]\nsigma_position = 2e-4\nsigma_rotation = 5e-4\n'
                    '[robot]\nurdf = "four.urdf"\narm_base = "arm_base"\nee = "ee"\n')
    return path


def _read(problem: Path) -> tuple[list[str], ReadRecord]:
    """read_samples of the problem: the package's warnings issued (their text) and the
    record (result.json's notes)."""
    spec = load_problem(problem)
    record = ReadRecord()
    with collecting() as got:
        samples = read_samples(spec, load_urdf(problem.parent / "four.urdf"), record)
    assert len(samples.q_a) == 3  # every snapshot a sample: the check drops nothing
    assert all(issubclass(n.category, CalibWarning) for n in got)
    return [n.message for n in got], record


def test_joints_within_their_limits_a_continuous_joint_and_no_limits_never_warn(
        tmp_path: Path) -> None:
    notes, record = _read(_problem(tmp_path, WITHIN))
    assert notes == [] and record.notes == []


def test_a_joint_beyond_its_limit_is_one_line_naming_where_and_what_to_check(
        tmp_path: Path) -> None:
    """``limited`` at 1.3 rad in message 1 (stamp T0 + 4.5 s): 0.3 rad beyond its upper
    limit 1 rad, 15 % of its range 2 rad; the slide at 0.1 + 2.5 mm in message 2; the others
    as in WITHIN. The lines by hand, also in the record's notes."""
    q = WITHIN.copy()
    q[1, 0], q[2, 3] = 1.3, 0.1025
    notes, record = _read(_problem(tmp_path, q))
    bag = tmp_path / "snap.bag"
    sec = T0_NS // 10**9
    assert notes == [
        f"{bag}: topic /joint_states: message 1 (stamp {sec + 4}.500000000 s): joint limited "
        "reads 1.3 rad, 0.3 rad beyond its URDF upper limit 1 rad (15 % of its range [-1, 1]; "
        f"1 of 3 messages beyond it by more than 0.01 rad); {CHECK}",
        f"{bag}: topic /joint_states: message 2 (stamp {sec + 7}.500000000 s): joint slide "
        "reads 0.1025 m, 0.0025 m beyond its URDF upper limit 0.1 m (2.5 % of its range "
        f"[0, 0.1]; 1 of 3 messages beyond it by more than 0.001 m); {CHECK}"]
    assert record.notes == notes


def test_degrees_are_named_and_the_most_extreme_message_is_the_one_named() -> None:
    """``limited`` recorded in degrees (10, 50, -30: in radians 0.17, 0.87, -0.52, within
    +-1): message 1's 50 is named, 49 rad beyond the upper limit (2450 % of the range), all
    three beyond, and the degrees suspected; a joint within a full turn never is (0.9 rad
    beyond the limit, which in degrees would be within it too)."""
    model = load_urdf_string(URDF)
    t_ns = np.array([1, 3, 5], dtype=np.int64) * 10**9
    q = WITHIN.copy()
    q[:, 0] = [10.0, 50.0, -30.0]
    from casadi_calib.io.streams import JointStream
    stream = JointStream(t_ns, NAMES, q, topic="/joint_states", source="deg.bag")
    (note,) = check_joint_limits(stream, model)
    assert note == (
        "deg.bag: topic /joint_states: message 1 (stamp 3.000000000 s): joint limited reads "
        "50 rad, 49 rad beyond its URDF upper limit 1 rad (2.45e+03 % of its range [-1, 1]; "
        "3 of 3 messages beyond it by more than 0.01 rad); its values in degrees would be "
        f"within the limits: is the recording in degrees? JointState positions are radians; "
        f"{CHECK}")
    q[:, 0] = [0.2, 1.9, -0.5]
    (note,) = check_joint_limits(replace(stream, position=q), model)
    assert "degrees" not in note and "reads 1.9 rad, 0.9 rad beyond" in note
    assert (TOLERANCE_RAD, TOLERANCE_M) == (0.01, 0.001)


def test_degrees_of_a_joint_limited_away_from_zero_are_named_to_its_ends() -> None:
    """A joint limited to [2, 3] rad recorded in degrees at both ends (114.59 and 171.89 deg,
    ``180 / pi`` times its limits, written out): read as degrees its values lie within the
    limits to the rounding, so the degrees are named; a conversion a little off (``pi /
    181``: 1.989 rad, more than the 0.01 rad tolerance below 2) would not be."""
    model = load_urdf_string(URDF.replace('lower="-1" upper="1"', 'lower="2" upper="3"'))
    from casadi_calib.io.streams import JointStream
    q = np.tile([2.5, 0.0, 0.0, 0.05], (2, 1))
    q[:, 0] = [2.0 * 180.0 / math.pi, 3.0 * 180.0 / math.pi]
    stream = JointStream(np.array([1, 2], dtype=np.int64) * 10**9, NAMES, q,
                         topic="/joint_states", source="deg.bag")
    (note,) = check_joint_limits(stream, model)
    assert "joint limited reads 171.887 rad" in note and "is the recording in degrees?" in note


@pytest.mark.skipif(not FRANKA_BAG.exists(), reason=f"the real Panda bag is not at {FRANKA_BAG}")
def test_the_real_panda_recording_is_within_its_urdf_s_limits() -> None:
    """The real Panda's /joint_states (110 messages) against Franka's URDF: no line. Its
    closest approach, computed here with numpy, is 0.15 rad (joint 1 at 2.748 rad of 2.8973):
    15 tolerances inside, so the check is not at the edge of warning."""
    model = load_urdf(ROOT / "tests" / "data" / "panda_description" / "panda.urdf")
    names = coordinate_names(model)
    with Recording([FRANKA_BAG]) as rec:
        joints = rec.read({"q": JointTopic("/joint_states", names)})["q"]
    assert len(joints) == 110 and check_joint_limits(joints, model) == []
    lower = np.array([model.lowerPositionLimit[model.joints[model.getJointId(n)].idx_q]
                      for n in names])
    upper = np.array([model.upperPositionLimit[model.joints[model.getJointId(n)].idx_q]
                      for n in names])
    margin = np.minimum(joints.position - lower, upper - joints.position).min(axis=0)
    assert margin[:7].min() > 0.14  # fingers at 0.035 m of [0, 0.04]: 5 mm inside


FETCH_LIMITS = {"shoulder_pan_joint": (-1.6056, 1.6056), "shoulder_lift_joint": (-1.221, 1.518),
                "upperarm_roll_joint": None, "elbow_flex_joint": (-2.251, 2.251),
                "forearm_roll_joint": None, "wrist_flex_joint": (-2.16, 2.16),
                "wrist_roll_joint": None}
"""rad: the arm joints' limits in Fetch's URDF (fetch_description/robots/fetch.urdf of
fetch_ros; None: continuous), the UBR-1's successor with the same joint names."""


@pytest.mark.skipif(not UBR1_BAG.exists(), reason=f"the UBR-1 bag is not at {UBR1_BAG}")
def test_the_ubr1_recording_against_another_variant_s_limits_names_the_wrist() -> None:
    """The UBR-1's 61 calibration poses against a chain carrying Fetch's arm limits (the
    wrong URDF, another variant of the robot): one line, wrist_flex_joint at its most
    negative reading, found here in the bag by rosbags and numpy (-2.268 rad, 0.108 beyond
    -2.16); the continuous rolls (upperarm_roll to -3.96 rad) never."""
    links = "".join(f'<link name="l{i}"/>' for i in range(len(FETCH_LIMITS) + 1))
    joints = "".join(
        f'<joint name="{n}" type="{"continuous" if lim is None else "revolute"}">'
        f'<parent link="l{i}"/><child link="l{i + 1}"/><axis xyz="0 0 1"/>'
        + ("" if lim is None else f'<limit lower="{lim[0]}" upper="{lim[1]}" effort="1" '
           'velocity="1"/>') + "</joint>" for i, (n, lim) in enumerate(FETCH_LIMITS.items()))
    model = load_urdf_string(f'<robot name="fetch_arm">{links}{joints}</robot>')
    names = list(FETCH_LIMITS)
    with Recording([UBR1_BAG]) as rec:
        stream = rec.read({"q": JointTopic("calibration_joint_states", names)})["q"]
    msgs = [m.msg for m in read_bag(UBR1_BAG)]
    wrist = np.array([m.position[list(m.name).index("wrist_flex_joint")] for m in msgs])
    k = int(np.argmin(wrist))
    assert wrist.min() < -2.16 - 0.1 and np.sort(wrist)[1] > -2.16  # one message beyond
    stamp = msgs[k].header.stamp
    assert check_joint_limits(stream, model) == [
        f"{UBR1_BAG}: topic calibration_joint_states: message {k} (stamp "
        f"{stamp.sec}.{stamp.nanosec:09d} s): joint wrist_flex_joint reads {wrist[k]:.6g} rad, "
        f"{-2.16 - wrist[k]:.3g} rad beyond its URDF lower limit -2.16 rad "
        f"({100 * (-2.16 - wrist[k]) / 4.32:.3g} % of its range [-2.16, 2.16]; 1 of 61 "
        f"messages beyond it by more than 0.01 rad); {CHECK}"]
    assert math.isclose(wrist[k], -2.2683, abs_tol=5e-5)

"""The lab layouts' recordings (simulate/layouts.py) written small and read back from their
bags: each pose where Pinocchio's framesForwardKinematics of the recorded joints (on the same
URDF, not the package's model code) and the truth file's transforms put it, with the documented
noise (k-sigma), stamps, repaired stamps and replayed poses as the module docstring describes
them; write_layout's names. test_layouts.py solves the full-size recordings."""

from __future__ import annotations

import inspect
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import InputError
from casadi_calib.simulate import layouts
from casadi_calib.simulate.lab import T0_NS, UR10_HOME
from casadi_calib.simulate.layouts import panda_motion, write_layout
from casadi_calib.simulate.panda import PANDA_ARM, PANDA_FINGERS, PANDA_HOME, panda_urdf
from tests.simulate.noise_reference import log6, within_sigma
from tests.simulate.ros1_reference import Message, pose_matrix, read_bag, stamp_ns

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

UR10_URDF = Path(__file__).resolve().parents[2] / "casadi_calib" / "data" / "ur10.urdf"
VICON_SIGMA = (2e-4, 5e-4)
"""m, rad: the Vicon noise the module docstring gives (0.2 mm, 0.5 mrad)."""


def _of(messages: list[Message], topic: str) -> list[Message]:
    return [m for m in messages if m.topic == topic]


class _FK:
    """Pinocchio's framesForwardKinematics of a URDF: ``frame`` in ``base``."""

    def __init__(self, model: Any) -> None:
        self.model, self.data = model, model.createData()

    def __call__(self, q: np.ndarray, frame: str, base: str) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        oMf = self.data.oMf
        return np.asarray(np.linalg.inv(oMf[self.model.getFrameId(base)].homogeneous)
                          @ oMf[self.model.getFrameId(frame)].homogeneous)


@pytest.fixture(autouse=True)
def _direct_fk(monkeypatch: pytest.MonkeyPatch) -> None:
    """The writers' ``fk_of`` (lab.py: the package's pinocchio_pose, 0.4 ms a pose, which
    test_lab.py checks against Pinocchio) stood in for by Pinocchio's FK called directly on
    the same model (20 us): the same poses for these models (their q is Pinocchio's q), a
    quarter of the test's time."""
    def fk_of(model: Any, frame: str, base: str) -> Any:
        fk = _FK(model)
        return lambda q: fk(q, frame, base)
    monkeypatch.setattr(layouts, "fk_of", fk_of)


def _stamps(messages: list[Message]) -> np.ndarray:
    return np.array([stamp_ns(m.msg) for m in messages])


def _problem(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text())


def test_panda_motion_is_still_at_home_outside_its_fades() -> None:
    """panda_motion's docstring: home before 1 s and after 11 s (the fade's sines cancel
    there: rounding only), moving between."""
    t = np.array([0.0, 0.5, 1.0, 11.0, 11.5, 20.0])
    np.testing.assert_allclose(panda_motion(t), np.broadcast_to(PANDA_HOME, (6, 7)),
                               rtol=0, atol=1e-12)
    assert np.all(np.abs(panda_motion(np.array([4.0, 7.0])) - PANDA_HOME).max(axis=1) > 0.05)


def test_tf_layout_poses_are_the_urdf_fk(tmp_path: Path) -> None:
    """The ``tf`` layout (every 7th message read): joints at 100 Hz for 12 s (panda_motion,
    fingers at 0.04) received 2 ms after their stamp; on /tf the hand in the world at each
    joint stamp, the world -> panda_link0 of /tf_static times Pinocchio's FK (rounding:
    absolute 1e-12); /tf_static once, latched 420 s before the recording, from "/world"; the
    truth's T_et the URDF's link8 -> hand, T_ba the identity; the problem file's keys."""
    problem = layouts.write_tf(tmp_path)
    assert problem == tmp_path / "tf.toml"
    assert (tmp_path / "panda.urdf").read_text() == panda_urdf()
    fk = _FK(pin.buildModelFromXML(panda_urdf()))
    messages = read_bag(tmp_path / "tf.bag", thin={"/joint_states": 7, "/tf": 7})
    t = np.arange(1200) * 0.01
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    joints = _of(messages, "/joint_states")
    np.testing.assert_array_equal([m.recv_ns for m in joints], stamps + 2_000_000)
    joints, t, every7 = joints[::7], t[::7], stamps[::7]  # every 7th read
    np.testing.assert_array_equal(_stamps(joints), every7)
    assert all(tuple(m.msg.name) == (*PANDA_ARM, *PANDA_FINGERS) for m in joints)
    q = np.array([m.msg.position for m in joints])
    np.testing.assert_allclose(q[:, :7], panda_motion(t), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(q[:, 7:], 0.04)
    (static,) = _of(messages, "/tf_static")
    assert static.recv_ns == T0_NS
    (wb,) = static.msg.transforms
    assert (wb.header.frame_id, wb.child_frame_id) == ("/world", "panda_link0")
    assert stamp_ns(wb) == T0_NS - 420 * 10**9
    T_wb = pose_matrix(wb.transform.rotation, wb.transform.translation)
    truth = json.loads((tmp_path / "tf.truth.json").read_text())
    np.testing.assert_allclose(truth["T_wb"], T_wb, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(truth["T_ba"], np.eye(4))
    home = np.r_[PANDA_HOME, 0.04, 0.04]
    np.testing.assert_allclose(truth["T_et"], fk(home, "panda_hand", "panda_link8"),
                               rtol=0, atol=1e-12)
    assert truth["problem"] == "tf" and set(truth["expected"]) == {"T_ba", "T_et", "T_wb"}
    tf = _of(messages, "/tf")
    np.testing.assert_array_equal([m.recv_ns for m in tf], stamps + 2_001_000)
    tf = tf[::7]
    for m, qk in zip(tf, q, strict=True):
        (wt,) = m.msg.transforms
        assert (wt.header.frame_id, wt.child_frame_id) == ("world", "panda_hand")
        np.testing.assert_allclose(pose_matrix(wt.transform.rotation, wt.transform.translation),
                                   T_wb @ fk(qk, "panda_hand", "panda_link0"),
                                   rtol=0, atol=1e-12)
    np.testing.assert_array_equal([stamp_ns(m.msg.transforms[0]) for m in tf], every7)
    spec = _problem(problem)
    assert spec["data"] == {
        "bags": ["tf.bag"], "joints_topic": "/joint_states",
        "tool_tf": {"frame": "panda_hand", "reference": "world"},
        "base_tf": {"frame": "panda_link0", "reference": "/world"},
        "sampling": "motion", "time_offset": 0}
    assert spec["robot"] == {
        "urdf": "panda.urdf", "arm_base": "panda_link0", "base_frame": "panda_link0",
        "ee": "panda_link8", "tool_frame": "panda_hand", "joints": list(PANDA_ARM),
        "fixed_joints": dict.fromkeys(PANDA_FINGERS, 0.04)}
    assert spec["noise"] == {"gate": "upper"} and spec["kind"] == "arm"
    assert spec["description"] == ("Panda recorded with rosbag record: poses on /tf and "
                                   "/tf_static only")


def test_vicon_layout_with_a_clock_jump(tmp_path: Path) -> None:
    """write_vicon with a jump at 6 s: joints at 250 Hz (panda_motion, every 10th read)
    received 1 ms late; Vicon at 100 Hz from 1.7 ms, stamped VICON_LATENCY_S (12.3 ms) later
    than the instant it saw and 0.3 s later still from 6 s on, received 3 ms after its
    stamp; its poses T_ba FK(q) T_et exp(n) of the joints at the instant seen (Pinocchio),
    n N(0, (0.2 mm, 0.5 mrad)); the truth holds the offset and the jump."""
    problem = layouts.write_vicon(tmp_path, seed=2, jump=(6.0, 0.3))
    assert problem == tmp_path / "vicon.toml"  # the default name: the layout's
    fk = _FK(pin.buildModelFromXML(panda_urdf()))
    messages = read_bag(tmp_path / "vicon.bag", thin={"/joint_states": 10})
    tj = np.arange(3000) * 0.004
    joints = _of(messages, "/joint_states")
    stamps = T0_NS + np.round(tj * 1e9).astype(np.int64)
    np.testing.assert_array_equal([m.recv_ns for m in joints], stamps + 1_000_000)
    joints = joints[::10]  # every 10th read
    np.testing.assert_array_equal(_stamps(joints), stamps[::10])
    q = np.array([m.msg.position for m in joints])
    np.testing.assert_allclose(q[:, :7], panda_motion(tj[::10]), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(q[:, 7:], 0.04)
    truth = json.loads((tmp_path / "vicon.truth.json").read_text())
    assert truth["problem"] == "vicon"
    assert (truth["time_offset_s"], truth["jump_at_s"], truth["jump_s"]) == (0.0123, 6.0, 0.3)
    T_ba, T_et = np.asarray(truth["T_ba"]), np.asarray(truth["T_et"])
    vicon = _of(messages, "/vicon/hand/hand")
    tv = np.arange(1200) * 0.01 + 0.0017
    late = 0.0123 + np.where(tv >= 6.0, 0.3, 0.0)
    vstamps = T0_NS + np.round((tv + late) * 1e9).astype(np.int64)
    np.testing.assert_array_equal(_stamps(vicon), vstamps)
    np.testing.assert_array_equal([m.recv_ns for m in vicon], vstamps + 3_000_000)
    xi = []
    for ti, m in list(zip(tv, vicon, strict=True))[::3]:
        assert (m.msg.header.frame_id, m.msg.child_frame_id) == ("world", "vicon/hand/hand")
        T = pose_matrix(m.msg.transform.rotation, m.msg.transform.translation)
        qi = np.r_[panda_motion(np.array([ti]))[0], 0.04, 0.04]
        xi.append(log6(np.linalg.inv(T_ba @ fk(qi, "panda_link8", "panda_link0") @ T_et) @ T))
    within_sigma(np.array(xi), VICON_SIGMA)
    spec = _problem(problem)
    assert spec["data"] == {"bags": ["vicon.bag"], "joints_topic": "/joint_states",
                            "tool_topic": "/vicon/hand/hand", "sampling": "motion",
                            "time_offset": "estimate"}
    assert spec["robot"] == {
        "urdf": "panda.urdf", "arm_base": "panda_link0", "base_frame": "panda_link0",
        "ee": "panda_link8", "tool_frame": "panda_link8", "joints": list(PANDA_ARM),
        "fixed_joints": dict.fromkeys(PANDA_FINGERS, 0.04)}
    assert spec["description"] == "Panda moving continuously, its hand tracked by Vicon"


def _few_poses(monkeypatch: pytest.MonkeyPatch, count: int) -> None:
    """The snapshot layouts at ``count`` poses (5 s each) instead of 12: the same draws,
    fewer."""
    original = layouts.snapshot_poses
    monkeypatch.setattr(layouts, "snapshot_poses", lambda _, rng: original(count, rng))


def _snapshot(out: Path, name: str, count: int) -> tuple[
        np.ndarray, list[Message], list[Message], dict[str, Any], _FK]:
    """The snapshot recording's poses, joint and Vicon messages, truth and the UR10's FK:
    one JointState per pose, stamped mid-dwell (2 s travel, then 3 s still) and received at
    its stamp, each pose within 0.8 rad of home; Vicon every 10 ms, received 3 ms late."""
    fk = _FK(pin.buildModelFromUrdf(str(UR10_URDF)))
    messages = read_bag(out / f"{name}.bag")
    joints = _of(messages, "/calibration_joint_states")
    stamps = T0_NS + np.array([int((5.0 * i + 3.5) * 1e9) for i in range(count)])
    np.testing.assert_array_equal(_stamps(joints), stamps)
    np.testing.assert_array_equal([m.recv_ns for m in joints], stamps)
    assert all(list(m.msg.name) == list(fk.model.names[1:]) for m in joints)
    poses = np.array([m.msg.position for m in joints])
    assert np.all(np.abs(poses - UR10_HOME) <= 0.8)
    assert np.all(np.abs(np.diff(poses, axis=0)).max(axis=1) > 0.1)
    vicon = _of(messages, "/vicon/tool/tool")
    assert len(vicon) == 500 * count
    assert {(m.msg.header.frame_id, m.msg.child_frame_id) for m in vicon} == {
        ("world", "vicon/tool/tool")}
    truth = json.loads((out / f"{name}.truth.json").read_text())
    assert truth["problem"] == name and set(truth["expected"]) == {"T_ba", "T_et"}
    return poses, joints, vicon, truth, fk


def _snapshot_noise(poses: np.ndarray, vicon: list[Message], truth: dict[str, Any],
                    fk: _FK) -> np.ndarray:
    """Each Vicon message's noise exp(n) = (T_ba FK(q(t)) T_et)^-1 T, q(t) the poses' linear
    interpolation over each 2 s travel (by hand), held after."""
    T_ba, T_et = np.asarray(truth["T_ba"]), np.asarray(truth["T_et"])
    xi = []
    for k, m in enumerate(vicon):
        i, u = divmod(k, 500)
        s = min(u / 200, 1.0)
        q = poses[max(i - 1, 0)] * (1 - s) + poses[i] * s
        T = pose_matrix(m.msg.transform.rotation, m.msg.transform.translation)
        xi.append(log6(np.linalg.inv(T_ba @ fk(q, "ee", "base_link") @ T_et) @ T))
    return np.array(xi)


def test_snapshot_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The ``snapshot`` layout at 1 pose (5 s): the Vicon poses T_ba FK T_et exp(n) of the
    joints, fresh noise n N(0, (0.2 mm, 0.5 mrad)) in every message, stamped every 10 ms
    from the start; ``sampling = "messages"``, no repaired stamps, no noise given."""
    _few_poses(monkeypatch, 1)
    problem = layouts.write_snapshot(tmp_path, seed=1)
    assert problem == tmp_path / "snapshot.toml"
    poses, _, vicon, truth, fk = _snapshot(tmp_path, "snapshot", 1)
    stamps = T0_NS + np.round(np.arange(500) * 0.01 * 1e9).astype(np.int64)
    np.testing.assert_array_equal(_stamps(vicon), stamps)
    np.testing.assert_array_equal([m.recv_ns for m in vicon], stamps + 3_000_000)
    within_sigma(_snapshot_noise(poses, vicon, truth, fk), VICON_SIGMA)
    spec = _problem(problem)
    assert spec["data"] == {"bags": ["snapshot.bag"],
                            "joints_topic": "/calibration_joint_states",
                            "tool_topic": "/vicon/tool/tool", "sampling": "messages",
                            "time_offset": 0}
    assert spec["robot"] == {"urdf": "bundled:ur10", "arm_base": "base_link", "ee": "ee"}
    assert set(spec) == {"kind", "description", "data", "robot"} and spec["kind"] == "arm"
    assert spec["description"] == ("one JointState message per pose (a snapshot bag), Vicon "
                                   "throughout")


def test_repaired_and_replayed_snapshot(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``repair`` and ``table`` at once, at 2 poses: the Vicon stamps of messages 50, 147,
    ... (every 97th) the previous one's and the one before's in turn; while the arm stands
    every message of a window the same pose (one logged value, its noise N(0, sigma) across
    the two windows' values at most, so only checked to be the same), while it moves fresh
    noise N(0, (0.2 mm, 0.5 mrad)); the problem file asks for the repair and gives the
    noise of one logged pose (2e-4 m, 5e-4 rad)."""
    _few_poses(monkeypatch, 2)
    problem = layouts.write_snapshot(tmp_path, "both", repair=True, table=True)
    poses, _, vicon, truth, fk = _snapshot(tmp_path, "both", 2)
    stamps = T0_NS + np.round(np.arange(1000) * 0.01 * 1e9).astype(np.int64)
    np.testing.assert_array_equal([m.recv_ns for m in vicon], stamps + 3_000_000)
    repaired = stamps.copy()
    for j, k in enumerate(range(50, 1000, 97)):
        repaired[k] = stamps[k - 1 - j % 2]
    np.testing.assert_array_equal(_stamps(vicon), repaired)
    xi = _snapshot_noise(poses, vicon, truth, fk)
    standing = (np.arange(1000) % 500) >= 200
    for window in (slice(200, 500), slice(700, 1000)):
        np.testing.assert_allclose(xi[window], np.broadcast_to(xi[window][0], (300, 6)),
                                   rtol=0, atol=1e-9)  # one pose replayed: FK rounding only
    assert np.abs(xi[200] - xi[700]).max() > 1e-6
    within_sigma(xi[~standing], VICON_SIGMA)
    spec = _problem(problem)
    assert spec["data"]["stamps"] == "repair"
    assert spec["noise"] == {"sigma_position": 2e-4, "sigma_rotation": 5e-4}


def test_write_layout_names_each_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """write_layout: an unknown name refused before the folder is made, naming the layouts;
    each layout name writes that layout's files (the writers stood in for by recorders of
    their arguments: the full-size recordings are test_layouts.py's), clock_jump as three
    vicon motions with CLOCK_JUMP, each writer given (or defaulting to) the layout's name."""
    with pytest.raises(InputError, match=r"unknown layout 'tff'; expected one of tf, vicon, "
                                         r"snapshot, repair, markers, table, wrist_camera, "
                                         r"clock_jump, flange, marker_cluster"):
        write_layout("tff", tmp_path / "never")
    assert not (tmp_path / "never").exists()
    calls: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []
    named: list[str] = []
    for writer in ("write_tf", "write_vicon", "write_snapshot", "write_wrist_camera",
                   "write_markers", "write_flange", "write_marker_cluster"):
        signature = inspect.signature(getattr(layouts, writer))

        def record(*args: Any, _name: str = writer, _signature: inspect.Signature = signature,
                   **kwargs: Any) -> Path:
            calls.append((_name, args, kwargs))
            bound = _signature.bind(*args, **kwargs)
            bound.apply_defaults()  # the files' name the real writer would be given
            named.append(bound.arguments.get("name", ""))
            return Path(args[0]) / "x.toml"
        monkeypatch.setattr(layouts, writer, record)
    out = tmp_path / "out"
    for name in layouts.LAYOUTS:
        assert write_layout(name, out, seed=7) == out / "x.toml"
    assert out.is_dir()
    # <layout>.bag, .toml, .truth.json: the writers with a name write those of the layout's
    # (write_tf, write_wrist_camera and write_flange name theirs: test_layouts.py reads them)
    assert named == [n if n not in ("tf", "wrist_camera", "flange") else ""
                     for n in layouts.LAYOUTS]
    assert calls == [
        ("write_tf", (out,), {}),
        ("write_vicon", (out,), {"seed": 7}),
        ("write_snapshot", (out,), {"seed": 7}),
        ("write_snapshot", (out, "repair"), {"repair": True, "seed": 7}),
        ("write_markers", (out,), {"seed": 7}),
        ("write_snapshot", (out, "table"), {"table": True, "seed": 7}),
        ("write_wrist_camera", (out,), {"seed": 7}),
        ("write_vicon", (out,), {"seed": 7, "name": "clock_jump", "jump": (18.0, 0.3),
                                 "motions": 3}),
        ("write_flange", (out,), {"seed": 7}),
        ("write_marker_cluster", (out,), {"seed": 7}),
    ]


class _TwoStops:
    """A numpy Generator drawing as ``np.random.default_rng(seed)`` does, whose (15, 6) uniform
    draw (the wrist camera's stops) keeps its first 2 rows: the layout at 2 stops (12 s)."""

    def __init__(self, seed: int) -> None:
        self._rng = _DEFAULT_RNG(seed)

    def uniform(self, low: float, high: float, size: tuple[int, int]) -> np.ndarray:
        drawn = self._rng.uniform(low, high, size)
        return drawn[:2] if size == (15, 6) else drawn

    def normal(self, *args: Any) -> Any:
        return self._rng.normal(*args)


_DEFAULT_RNG = np.random.default_rng
CAMERA_SIGMA = (2e-4, 1e-3)
"""m, rad: the wrist camera's noise of one reported target pose (the module's CAMERA_SIGMA)."""


def test_wrist_camera_reports_the_target_in_the_camera(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """The ``wrist_camera`` layout at 2 stops: joints every 20 ms (received 1 ms late), 4 s
    still at each stop after a 2 s linear move (by hand); at 30 Hz the target in the camera
    on /camera/target_pose and the same on /tf (camera -> target, received 5 ms late), the
    inverse of T_ba FK(q) T_et (Pinocchio on the bundled UR10, the truth's transforms) times
    exp(n), n N(0, (0.2 mm, 1 mrad)); the problem reads it with ``tool_pose = "inverse"``."""
    monkeypatch.setattr(np.random, "default_rng", _TwoStops)
    problem = layouts.write_wrist_camera(tmp_path, seed=3)
    monkeypatch.undo()
    assert problem == tmp_path / "wrist_camera.toml"
    fk = _FK(pin.buildModelFromUrdf(str(UR10_URDF)))
    messages = read_bag(tmp_path / "wrist_camera.bag")
    tj = np.arange(600) * 0.02
    joints = _of(messages, "/joint_states")
    stamps = T0_NS + np.round(tj * 1e9).astype(np.int64)
    np.testing.assert_array_equal(_stamps(joints), stamps)
    np.testing.assert_array_equal([m.recv_ns for m in joints], stamps + 1_000_000)
    q = np.array([m.msg.position for m in joints])
    first, second = q[0], q[-1]
    u = np.clip((tj - 6.0) / 2.0, 0.0, 1.0)[:, None]
    np.testing.assert_allclose(q, first * (1 - u) + second * u, rtol=1e-12, atol=1e-15)
    start = np.array([0.0, -1.9, 1.9, -1.6, -1.57, 0.0])
    assert np.all(np.abs(np.array([first, second]) - start) <= 0.35)
    truth = json.loads((tmp_path / "wrist_camera.truth.json").read_text())
    assert truth["problem"] == "wrist_camera" and set(truth["expected"]) == {"T_ba", "T_et"}
    T_ba, T_et = np.asarray(truth["T_ba"]), np.asarray(truth["T_et"])
    tc = np.arange(0.0, 12.0, 1.0 / 30.0)
    cstamps = T0_NS + np.round(tc * 1e9).astype(np.int64)
    pose, tf = _of(messages, "/camera/target_pose"), _of(messages, "/tf")
    np.testing.assert_array_equal(_stamps(pose), cstamps)
    np.testing.assert_array_equal([m.recv_ns for m in pose], cstamps + 5_000_000)
    np.testing.assert_array_equal([m.recv_ns for m in tf], cstamps + 5_000_001)
    xi = []
    for ti, m, n in zip(tc, pose, tf, strict=True):
        (same,) = n.msg.transforms
        for msg in (m.msg, same):
            assert (msg.header.frame_id, msg.child_frame_id) == ("camera", "target")
        assert stamp_ns(same) == stamp_ns(m.msg)
        T_ct = pose_matrix(m.msg.transform.rotation, m.msg.transform.translation)
        np.testing.assert_allclose(
            pose_matrix(same.transform.rotation, same.transform.translation), T_ct,
            rtol=0, atol=1e-15)
        s = min(max((ti - 6.0) / 2.0, 0.0), 1.0)
        T_tc = T_ba @ fk(first * (1 - s) + second * s, "ee", "base_link") @ T_et
        xi.append(log6(T_tc @ T_ct))
    within_sigma(np.array(xi), CAMERA_SIGMA)
    spec = _problem(problem)
    assert spec["data"] == {"bags": ["wrist_camera.bag"], "joints_topic": "/joint_states",
                            "tool_topic": "/camera/target_pose", "tool_pose": "inverse",
                            "time_offset": 0}
    assert spec["robot"] == {"urdf": "bundled:ur10", "arm_base": "base_link", "ee": "ee"}
    assert spec["outputs"] == {"files": ["calibration.yaml"]}
    assert spec["description"] == ("a camera on the wrist reporting a fixed target (the target "
                                   "in the camera)")

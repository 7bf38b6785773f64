"""The recording simulator: deterministic, realistic timing, truth consistent with the model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.errors import InputError, ModelError
from casadi_calib.io import JointTopic, PoseTopic, Recording
from casadi_calib.simulate import KINDS, MotionProfile, SensorModel, SimConfig, simulate
from casadi_calib.simulate.motion import Plan

QUICK = MotionProfile(hold_s=3.0, move_s=1.0)


def small_arm() -> pin.Model:
    """Two revolute joints between frames arm_base and ee (no base_link or tool frame)."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.1, 0, 0.2])), "j1")
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0, 0, 0.4])), "j2")
    model.lowerPositionLimit[:] = -2.0
    model.upperPositionLimit[:] = 2.0
    model.addFrame(pin.Frame("arm_base", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    model.addFrame(
        pin.Frame("ee", j2, 0, pin.SE3(np.eye(3), np.array([0, 0, 0.3])), pin.FrameType.OP_FRAME)
    )
    return model


def test_same_seed_same_recording_other_seed_other(tmp_path: Path) -> None:
    cfg = SimConfig(seed=4, poses=3, motion=QUICK)
    a = simulate("arm", tmp_path / "a", config=cfg)
    b = simulate("arm", tmp_path / "b", config=cfg)
    c = simulate("arm", tmp_path / "c", config=SimConfig(seed=5, poses=3, motion=QUICK))
    assert a.bag.read_bytes() == b.bag.read_bytes()
    assert a.truth == b.truth
    assert a.truth["static_poses"] != c.truth["static_poses"]
    assert json.loads(a.truth_path.read_text()) == a.truth


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_in_every_format(tmp_path: Path, kind: str) -> None:
    for fmt in ("ros1", "sqlite3", "mcap"):
        sim = simulate(kind, tmp_path, fmt=fmt, config=SimConfig(poses=2, motion=QUICK))
        with Recording(sim.bag) as rec:
            assert rec.topics == sim.topics
            # the messages decode in the bag's own serialisation (CDR for ROS2, ROS1's own)
            q = rec.read({"q": JointTopic("/joint_states")})["q"]
        assert set(q.names) == set(sim.truth["joint_names_published"])
        assert q.t_ns.size > 10 and np.isfinite(q.position).all()
        assert sim.kind == kind and sim.bag.name == sim.truth["bag"]
        if fmt != "ros1":  # the storage the format names: one .db3 or one .mcap file
            suffix = {"sqlite3": ".db3", "mcap": ".mcap"}[fmt]
            assert [f.suffix for f in sim.bag.iterdir() if f.suffix != ".yaml"] == [suffix]
        assert sim.truth["format"] == fmt and sim.bag.exists()
        # a generated recording of this size stays far below what may be committed
        size = (
            sim.bag.stat().st_size
            if sim.bag.is_file()
            else sum(p.stat().st_size for p in sim.bag.iterdir())
        )
        assert size < 3_000_000


def test_rates_latency_jitter_and_occlusions(tmp_path: Path) -> None:
    sensors = SensorModel(occlusions_per_minute=0.0, extra_occlusions=(("tool", 5.0, 5.4),))
    sim = simulate("arm", tmp_path, config=SimConfig(poses=3, motion=QUICK, sensors=sensors))
    with Recording(sim.bag) as rec:
        s = rec.read({"q": JointTopic("/joint_states"), "tool": PoseTopic("/vicon/tool/tool")})
        received = rec.poses("/vicon/tool/tool", stamp="receive")
    q, tool = s["q"], s["tool"]
    assert np.median(np.diff(q.t_ns)) / 1e9 == pytest.approx(1 / 125, rel=0.01)
    assert np.median(np.diff(tool.t_ns)) / 1e9 == pytest.approx(1 / 200, rel=0.01)
    gaps = np.diff(tool.t_ns) / 1e9
    assert gaps.max() == pytest.approx(0.4, abs=0.011)
    assert np.sum(gaps > 0.02) == 1
    lag = (received.t_ns - tool.t_ns) / 1e9
    assert lag.min() >= sensors.transport_s - 1e-9
    start = SimConfig().start_stamp_ns
    assert (tool.t_ns[0] - start) / 1e9 == pytest.approx(sensors.vicon_latency_s, abs=1e-3)
    assert set(q.names) == set(sim.truth["joint_names_published"])
    assert list(q.names) != sorted(q.names) or len(q.names) < 3  # published in a shuffled order


def test_truth_is_the_kinematic_chain_of_the_given_model(tmp_path: Path) -> None:
    model = small_arm()
    sim = simulate("arm", tmp_path, model=model, config=SimConfig(poses=3, motion=QUICK))
    truth = sim.truth
    assert truth["arm_joints"] == ["j1", "j2"]
    data = model.createData()
    for hold in truth["static_poses"]:
        q = np.array([hold["joints"]["j1"], hold["joints"]["j2"]])
        pin.framesForwardKinematics(model, data, q)
        T_ae = (
            data.oMf[model.getFrameId("arm_base")].inverse() * data.oMf[model.getFrameId("ee")]
        ).homogeneous
        T_wt = np.array(hold["T_wb"]) @ np.array(truth["T_ba"]) @ T_ae @ np.array(truth["T_et"])
        np.testing.assert_allclose(np.array(hold["T_wt"]), T_wt, atol=1e-12)
    # no tool frame: T_et is the configured nominal translation, perturbed by T_et_xi
    nominal = np.array(truth["T_et_nominal"])
    np.testing.assert_allclose(nominal[:3, 3], SimConfig().truth.tool_nominal_xyz)
    np.testing.assert_allclose(
        lie.se3_log(lie.se3_inverse(nominal) @ np.array(truth["T_et"])),
        SimConfig().truth.T_et_xi,
        atol=1e-12,
    )


def test_motion_overshoots_then_settles() -> None:
    profile = MotionProfile(hold_s=2.0, move_s=1.0, overshoot=0.05, ring_hz=3.0, ring_decay_s=0.1)
    plan = Plan.through([[0.0], [1.0]], profile)
    t = np.linspace(0, plan.duration_s, 4001)
    x = plan(t)[:, 0]
    arrival = 3.0
    assert x.max() > 1.02  # overshoot
    assert x[t < 2.0].max() == 0.0 and abs(x[-1] - 1.0) < 1e-6  # held before, settled after
    after = t > arrival + 1.0
    assert np.abs(x[after] - 1.0).max() < 0.05 * np.exp(-10) * 1.01


def test_trapezoidal_moves_and_stops_without_ringing() -> None:
    """Constant acceleration for a quarter of the move (b = 0.25): the speed peaks at
    |dx| / (move_s (1 - b)) = 1 / 0.75 for a unit step in 1 s, the acceleration is
    |dx| / (move_s^2 b (1 - b)) = 16 / 3; no overshoot: exactly at the target once arrived."""
    profile = MotionProfile(hold_s=2.0, move_s=1.0, overshoot=0.0, shape="trapezoid")
    plan = Plan.through([[0.0], [1.0]], profile)
    dt = 1e-4
    t = np.arange(0.0, plan.duration_s, dt)
    x = plan(t)[:, 0]
    v = np.diff(x) / dt
    assert v.max() == pytest.approx(1 / 0.75, rel=1e-3) and v.min() >= -1e-12
    moving = (t[1:-1] > 2.0 + 1e-3) & (t[1:-1] < 2.25 - 1e-3)
    np.testing.assert_allclose(np.diff(x, 2)[moving] / dt**2, 16 / 3, rtol=1e-6)
    assert np.all(x[t >= 3.0] == 1.0) and np.all(x[t < 2.0] == 0.0)
    # the move takes longer when the speed limit asks: peak |dx| / speed = (4 / 3) 3 / 2
    assert Plan.through([[0.0], [3.0]], profile, speed=2.0).move_s[0] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="motion shape 'sine'"):
        MotionProfile(shape="sine")


def test_bad_requests(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown procedure"):
        simulate("dance", tmp_path)
    with pytest.raises(InputError, match="unknown bag format"):
        simulate("arm", tmp_path, fmt="ros3")  # type: ignore[arg-type]
    model = small_arm()
    model.addFrame(pin.Frame("elsewhere", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    from casadi_calib.simulate.procedures import Arm

    with pytest.raises(ModelError, match="no frame 'nope'"):
        Arm.of(model, (0.0, 0.0, 0.1), ee="nope")
    simulate("force", tmp_path, config=SimConfig(poses=2, motion=QUICK))
    with pytest.raises(InputError, match="exists already"):
        simulate("force", tmp_path, config=SimConfig(poses=2, motion=QUICK))


@pytest.mark.slow  # ~6 s on a loaded machine: a base rotation simulated, then two solves
def test_held_vicon_values_need_the_noise_given(tmp_path: Path) -> None:
    """SensorModel(hold_still=True): the Vicon topic repeats its last pose while the model
    stands (a replayed table, a driver repeating its value), so every static window of a base
    rotation is one value. base_centre's check and solve refuse it naming [noise]; with the
    sigmas of one message (each sample is one held message) the fit is within its chi2 range."""
    from casadi_calib.check import check_data
    from casadi_calib.errors import DataError
    from casadi_calib.pipeline import load_problem, solve_problem

    sensors = SensorModel()
    config = SimConfig(seed=3, sensors=SensorModel(hold_still=True))
    bag = simulate("base_rotation", tmp_path, config=config, name="rotation1").bag
    (tmp_path / "centre1.toml").write_text(
        f'kind = "base_centre"\n[data]\nrotation_bags = ["{bag.name}"]\n'
        'base_topic = "/vicon/base/base"\n')
    held = load_problem(tmp_path / "centre1.toml")
    expected = (r"centre1.toml: data.base_topic: topic /vicon/base/base in .*rotation1.bag: the "
                r"messages averaged into each of the \d+ samples are all the same \(its x, y, z, "
                r"rx, ry, rz never change\).* give \[noise\] sigma_position \(m\) and "
                r"sigma_rotation \(rad\)")
    with pytest.raises(DataError, match=expected):
        check_data(held)
    with pytest.raises(DataError, match=expected):
        solve_problem(held)
    given = tmp_path / "centre1.toml"
    given.write_text(given.read_text() + f"[noise]\nsigma_position = {sensors.position_noise_m}\n"
                     f"sigma_rotation = {sensors.rotation_noise_rad}\n")
    assert solve_problem(load_problem(given)).status == "ok"


def _exp6(xi: object) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(np.asarray(xi, dtype=float))).homogeneous)


def _log6(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.log6(pin.SE3(T[:3, :3], T[:3, 3])).vector)


def _T_bv(truth: object) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(*truth.T_bv_rpy)  # type: ignore[attr-defined]
    T[:3, 3] = truth.T_bv_xyz  # type: ignore[attr-defined]
    return T


def test_faults_move_what_they_name_by_their_size() -> None:
    from casadi_calib.simulate import RobotTruth, default_model
    from casadi_calib.simulate.faults import Fault, apply, fault
    from casadi_calib.simulate.procedures import Arm

    t = RobotTruth()
    p, r = 1e-3, np.radians(0.2)
    # tool: T_et' = T_et exp(delta), |v| = 1 mm, |w| = 0.2 deg; nothing else changes
    f = Fault("tool_remounted", p, r, seed=4)
    t2 = apply(t, f)
    d = _log6(np.linalg.inv(_exp6(t.T_et_xi)) @ _exp6(t2.T_et_xi))
    assert np.allclose(d, f.delta(), atol=1e-12)
    assert np.linalg.norm(d[:3]) == pytest.approx(p) and np.linalg.norm(d[3:]) == pytest.approx(r)
    assert (t2.T_ba_xi, t2.T_bv_xyz, t2.T_bv_rpy) == (t.T_ba_xi, t.T_bv_xyz, t.T_bv_rpy)
    # mount: exp(delta) T_ba in the base frame, its height kept
    N = Arm.of(default_model(), t.tool_nominal_xyz).T_ba_nominal
    f = Fault("mount_shifted", p, r, seed=5)
    t2 = apply(t, f)
    old, new = N @ _exp6(t.T_ba_xi), N @ _exp6(t2.T_ba_xi)
    d = _log6(new @ np.linalg.inv(old))
    assert np.allclose(d, f.delta(), atol=1e-12) and f.delta()[2] == 0.0
    assert new[2, 3] == pytest.approx(old[2, 3], abs=1e-12)
    assert np.linalg.norm(new[:3, 3] - old[:3, 3]) > 0
    # Vicon model re-created: T_bv exp(delta), horizontal 2 mm; the height stays
    f = fault("vicon_model_recreated", seed=6)
    t2 = apply(t, f)
    d = _log6(np.linalg.inv(_T_bv(t)) @ _T_bv(t2))
    assert np.allclose(d, f.delta(), atol=1e-12)
    assert np.linalg.norm(d[:3]) == pytest.approx(2e-3) and t2.T_bv_xyz[2] == pytest.approx(0.32)
    # base yaw: the yaw offset only
    f = fault("base_yaw_changed", rotation_deg=0.5, seed=7)
    t2 = apply(t, f)
    assert abs(t2.T_bv_rpy[2] - t.T_bv_rpy[2]) == pytest.approx(np.radians(0.5))
    assert t2.T_bv_xyz == t.T_bv_xyz
    with pytest.raises(InputError, match="unknown fault 'bent'"):
        fault("bent")
    with pytest.raises(InputError, match="sizes must be >= 0"):
        Fault("tool_remounted", -1e-3, 0.0)


def test_simulate_writes_a_faulted_truth(tmp_path: Path) -> None:
    from casadi_calib.cli import main

    assert main(["simulate", "arm", "--out", str(tmp_path / "a"), "--fault", "tool_remounted",
                 "--fault-mm", "2", "--seed", "3"]) == 0
    truth = json.loads((tmp_path / "a" / "arm.truth.json").read_text())
    assert truth["fault"]["name"] == "tool_remounted"
    assert np.linalg.norm(truth["fault"]["delta"][:3]) == pytest.approx(2e-3)
    plain = tmp_path / "b"
    assert main(["simulate", "arm", "--out", str(plain), "--seed", "3"]) == 0
    T_old = np.asarray(json.loads((plain / "arm.truth.json").read_text())["expected"]["T_et"])
    T_new = np.asarray(truth["expected"]["T_et"])
    assert np.allclose(_log6(np.linalg.inv(T_old) @ T_new), truth["fault"]["delta"], atol=1e-9)
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", "arm", "--out", str(tmp_path / "c"), "--fault-mm", "2"])
    assert exit_info.value.code == 2

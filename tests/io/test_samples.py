"""Round trip: simulated bags in all three formats -> samples that match the simulator's truth.

Tolerances come from the simulated noise: a mean of n messages with per-axis sigma s is within
4 s / sqrt(n) of the truth, per component (pose errors are ``log(T_true^-1 T_mean)``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.io import (
    JointStream,
    JointTopic,
    PoseStream,
    PoseTopic,
    Recording,
    WrenchTopic,
    arm_samples,
    base_drive_samples,
    base_rotation_samples,
    force_samples,
)
from casadi_calib.simulate import MotionProfile, SensorModel, SimConfig, simulate
from tests.stats import variance_ratio_band

SENSORS = SensorModel(occlusions_per_minute=0.0)
FAST = MotionProfile(hold_s=4.5, move_s=1.5)


def config(poses: int, seed: int = 0, sensors: SensorModel = SENSORS) -> SimConfig:
    return SimConfig(seed=seed, poses=poses, motion=FAST, sensors=sensors)


def hold_of(truth: dict[str, Any], window: np.ndarray) -> dict[str, Any]:
    """The simulator's static pose whose hold contains the window's midpoint."""
    mid = (int(window[0]) + int(window[1])) // 2
    (hold,) = [p for p in truth["static_poses"] if p["start_ns"] <= mid <= p["stop_ns"]]
    return hold


def pose_sigma(n: np.ndarray) -> np.ndarray:
    """(W, 6) standard error of a mean pose from the simulated Vicon noise."""
    s = np.array([SENSORS.position_noise_m] * 3 + [SENSORS.rotation_noise_rad] * 3)
    return s[None, :] / np.sqrt(n)[:, None]


def assert_poses_match(T_true: np.ndarray, T_mean: np.ndarray, n: np.ndarray) -> None:
    errors = np.asarray(lie.pose_error(T_true, T_mean)).reshape(-1, 6)
    # Position noise is isotropic in {w}, so it is isotropic with the same sigma in the body
    # frame of the pose error too.
    assert np.all(np.abs(errors) < 4 * pose_sigma(n)), (errors / pose_sigma(n)).round(1)


def read(bag: Path, **requests: Any) -> dict[str, Any]:
    with Recording(bag) as rec:
        return rec.read(requests)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_base_rotation_round_trip(tmp_path: Path, fmt: str) -> None:
    sim = simulate("base_rotation", tmp_path, fmt=fmt, config=config(6))
    s = read(sim.bag, base=PoseTopic("/vicon/base/base"), q=JointTopic("/joint_states"))
    samples = base_rotation_samples(s["base"], s["q"])
    assert len(samples.windows) == 6 and not samples.rejected
    truth = np.array([hold_of(sim.truth, w)["T_wv"] for w in samples.windows])
    assert_poses_match(truth, samples.T_wv, samples.n)
    # the spread is the per-message noise: each sigma within 4 of its relative standard error
    n = samples.n[:, None]
    sd = np.sqrt(np.diagonal(samples.cov_wv, axis1=1, axis2=2))
    per_message = pose_sigma(samples.n) * np.sqrt(n)
    assert np.all(np.abs(sd / per_message - 1) < 4 / np.sqrt(2 * n))
    yaws = np.unwrap(samples.yaw)
    np.testing.assert_allclose(np.diff(yaws), 2 * np.pi / 6, atol=1e-2)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_base_drive_pairs_poses_with_joint_stamps(tmp_path: Path, fmt: str) -> None:
    sim = simulate("base_drive", tmp_path, fmt=fmt, config=config(3, seed=1))
    s = read(
        sim.bag,
        base=PoseTopic("/vicon/base/base"),
        q=JointTopic("/joint_states", ["front_left_wheel", "rear_right_wheel"]),
    )
    samples = base_drive_samples(s["base"], s["q"], time_offset_ns="estimate")
    assert abs(samples.time_offset_ns / 1e9 - sim.truth["time_offset_s"]) < 1e-3
    assert samples.static.T.shape == (3, 4, 4)
    assert_poses_match(
        np.array(sim.truth["static_poses"][0]["T_wv"])[None],
        samples.T_wv0[None],
        samples.static.n[:1],
    )
    assert set(samples.t_ns.tolist()) <= set(s["q"].t_ns.tolist())
    assert samples.q.shape == (samples.t_ns.size, 2)
    assert len(samples.drives) == 2 and set(samples.leg.tolist()) == {0, 1}
    for k, drive in enumerate(samples.drives):
        np.testing.assert_array_equal(drive[0], samples.static.T[k])
        np.testing.assert_array_equal(drive[-1], samples.static.T[k + 1])
        assert drive.shape[0] == 2 + np.sum(samples.leg == k)
    # driving along x_b, seen in the Vicon model frame: direction yaw = -yaw(T_bv) (eq. 3)
    C0, r0 = samples.T_wv0[:3, :3], samples.T_wv0[:3, 3]
    p = (samples.T_wv[:, :3, 3] - r0) @ C0
    far = np.linalg.norm(p[:, :2], axis=1) > 0.25
    angle = np.arctan2(p[far, 1], p[far, 0])
    yaw_bv = np.arctan2(np.array(sim.truth["T_bv"])[1][0], np.array(sim.truth["T_bv"])[0][0])
    # each angle carries ~sigma_p sqrt(2) / 0.25 m of noise; the rotation noise of T_wv0 adds
    bound = 4 * (
        SENSORS.position_noise_m * np.sqrt(2) / 0.25 / np.sqrt(far.sum())
        + SENSORS.rotation_noise_rad / np.sqrt(samples.static.n[0])
    )
    assert abs(angle.mean() + yaw_bv) < bound


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_arm_round_trip(tmp_path: Path, fmt: str) -> None:
    sim = simulate("arm", tmp_path, fmt=fmt, config=config(5, seed=2))
    names = sim.truth["arm_joints"]
    s = read(
        sim.bag,
        q=JointTopic("/joint_states", names),
        tool=PoseTopic("/vicon/tool/tool"),
        base=PoseTopic("/vicon/base/base"),
    )
    samples = arm_samples(s["q"], s["tool"], s["base"], time_offset_ns="estimate")
    assert abs(samples.time_offset_ns / 1e9 - sim.truth["time_offset_s"]) < 1e-3
    assert len(samples.windows) == 5 and samples.joint_names == tuple(names)
    holds = [hold_of(sim.truth, w) for w in samples.windows]
    q_true = np.array([[h["joints"][n] for n in names] for h in holds])
    bound = 4 * SENSORS.joint_noise_rad / np.sqrt(samples.n_joints)[:, None]
    assert np.all(np.abs(samples.q_a - q_true) < bound)
    assert_poses_match(np.array([h["T_wt"] for h in holds]), samples.T_wt, samples.n_tool)
    assert samples.T_wb is not None
    assert_poses_match(np.array([h["T_wv"] for h in holds]), samples.T_wb, samples.n_tool)
    # the covariances of the means: the window means' errors whitened by them are chi-square
    assert samples.cov_T_wb is not None and set(samples.noise) == {"tool", "base", "joints"}
    errors = np.concatenate(
        [
            np.asarray(lie.pose_error(np.array([h[k] for h in holds]), T)).reshape(-1, 1, 6)
            for k, T in (("T_wt", samples.T_wt), ("T_wv", samples.T_wb))
        ],
        axis=1,
    )
    cov = np.stack([samples.cov_T_wt, samples.cov_T_wb], axis=1)
    z2 = np.einsum("wki,wkij,wkj->", errors, np.linalg.inv(cov), errors) / errors.size
    lo, hi = variance_ratio_band(errors.size)
    assert lo < z2 < hi, z2
    assert samples.cov_q.shape == (5, len(names), len(names))
    assert samples.noise_summary()["tool"]["messages"] == samples.n_tool.tolist()


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_force_round_trip(tmp_path: Path, fmt: str) -> None:
    sim = simulate("force", tmp_path, fmt=fmt, config=config(3, seed=3))
    s = read(sim.bag, f=WrenchTopic("/ft_sensor/wrench"), q=JointTopic("/joint_states"))
    samples = force_samples(s["f"], sim.truth["mass_kg"], s["q"])
    assert len(samples.windows) == 3
    assert sum("unloaded" in r.reason for r in samples.rejected) == 4
    f_true = np.array([hold_of(sim.truth, w)["f_f"] for w in samples.windows])
    sigma = SENSORS.force_noise_n / np.sqrt(samples.n)[:, None]
    assert np.all(np.abs(samples.f_f - f_true) < 4 * sigma)
    assert np.all(np.abs(samples.f_stderr / sigma - 1) < 4 / np.sqrt(2 * samples.n[:, None]))
    z2 = (
        np.einsum(
            "wi,wij,wj->", samples.f_f - f_true, np.linalg.inv(samples.cov_f), samples.f_f - f_true
        )
        / f_true.size
    )
    lo, hi = variance_ratio_band(f_true.size)
    assert lo < z2 < hi, z2
    assert samples.q is not None and samples.q.shape[0] == 3


def test_occluded_window_is_dropped_with_its_reason(tmp_path: Path) -> None:
    first = simulate("arm", tmp_path / "a", config=config(4, seed=5))
    hold = first.truth["static_poses"][2]
    t_gap = (hold["start_ns"] + hold["stop_ns"]) / 2e9 - 1_700_000_000
    sensors = SensorModel(
        occlusions_per_minute=0.0, extra_occlusions=(("tool", t_gap, t_gap + 0.3),)
    )
    sim = simulate("arm", tmp_path / "b", config=config(4, seed=5, sensors=sensors))
    s = read(
        sim.bag,
        q=JointTopic("/joint_states", sim.truth["arm_joints"]),
        tool=PoseTopic("/vicon/tool/tool"),
    )
    samples = arm_samples(s["q"], s["tool"], min_windows=3)
    assert len(samples.windows) == 3
    (rejected,) = samples.rejected
    assert "gap of 0.3" in rejected.reason and "/vicon/tool/tool" in rejected.reason
    assert rejected.start_ns < hold["stop_ns"] and rejected.stop_ns > hold["start_ns"]
    assert isinstance(s["tool"], PoseStream)


def test_a_given_clock_offset_moves_the_mocap_to_the_joints_clock() -> None:
    """``time_offset_ns`` is mocap minus joints: a tool pose stamped ``t + offset`` on the mocap
    clock was seen at joint time ``t``. Joints hold 0, 0.3, ... 1.5 rad for 3.5 s each (0.5 s
    ramps, 100 Hz); the tool's x is the joint value it was recorded at (so each sample pairs
    ``q`` with ``x = q`` by construction), stamped 2 s late. Read with the opposite sign the
    mocap would be 4 s (one hold and ramp) off and pair each ``q`` with the previous hold's x."""
    rng = np.random.default_rng(31)
    t0, rate, offset_ns = 1_700_000_000_000_000_000, 100, 2_000_000_000
    t = t0 + (10**9 // rate) * np.arange(24 * rate, dtype=np.int64)
    s = (t - t0) / 1e9
    q = np.zeros(s.size)
    for k in range(1, 6):
        q += 0.3 * np.clip((s - 4.0 * k + 0.5) / 0.5, 0.0, 1.0)
    joints = JointStream(t, ("j1",), (q + 1e-6 * rng.normal(size=s.size))[:, None],
                         topic="/joint_states")
    position = np.column_stack([q, 0 * q + 0.2, 0 * q + 1.0]) + 1e-5 * rng.normal(size=(s.size, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (s.size, 1))
    tool = PoseStream(t + offset_ns, position, quat, topic="/vicon/tool/tool")
    samples = arm_samples(joints, tool, time_offset_ns=offset_ns)
    assert samples.time_offset_ns == offset_ns
    np.testing.assert_allclose(samples.T_wt[:, 0, 3], samples.q_a[:, 0], atol=1e-5)
    np.testing.assert_allclose(samples.q_a[:, 0], 0.3 * np.arange(6), atol=1e-6)

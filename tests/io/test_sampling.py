"""io/sampling.py and the clock offset of a moving arm: motion samples and their drop rules,
snapshot samples, the offset from the turning speed and its standard error."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.errors import DataError
from casadi_calib.io.sampling import (
    MAX_INTERPOLATION_ERROR,
    Dropped,
    message_noise,
    message_samples,
    midpoint_deviation,
    motion_samples,
    noise_scale,
    rotation_offset,
    turning,
    turning_grid,
)
from casadi_calib.io.streams import JointStream, PoseStream
from casadi_calib.io.timing import (
    estimate_time_offset,
    offset_change,
    segment_offsets,
    time_offset_std,
)

T0 = 1_000_000_000_000


def _turning(t_s: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of a motion that turns 80 % of the time, still at both ends."""
    fade = np.clip(t_s - 1.0, 0, 1) * np.clip(11.0 - t_s, 0, 1)
    return np.stack([0.5 * np.sin(0.9 * t_s), 0.3 * np.sin(1.7 * t_s + 1), 0.4 * np.sin(
        0.5 * t_s + 2)], axis=1) * fade[:, None]


def _poses(t_ns: np.ndarray, rotvec: np.ndarray, sigma: float, rng: np.random.Generator,
           position: np.ndarray | None = None) -> PoseStream:
    C = np.asarray(lie.so3_exp(rotvec + rng.normal(0, sigma, rotvec.shape))).reshape(-1, 3, 3)
    quat = np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4)
    p = np.zeros((len(t_ns), 3)) if position is None else position
    return PoseStream(t_ns, p + rng.normal(0, sigma, p.shape), quat, "w", "t", "/mocap", "sim")


@pytest.mark.parametrize("true_offset_ms", [0.0, 7.3, -21.0])
def test_rotation_offset_of_a_mostly_moving_arm(true_offset_ms: float) -> None:
    rng = np.random.default_rng(1)
    t_j = np.arange(0.0, 12.0, 0.004)
    fk = _poses(T0 + np.round(t_j * 1e9).astype(np.int64), _turning(t_j), 0.0, rng)
    t_m = np.arange(0.0, 12.0, 0.01) + 0.0031
    # the mocap sees the world true_offset_ms later than the joints' clock says
    stamps = T0 + np.round((t_m + true_offset_ms / 1e3) * 1e9).astype(np.int64)
    tool = _poses(stamps, _turning(t_m), 5e-4, rng)
    offset, std = rotation_offset(fk, tool)
    assert std is not None and std < 2e-3
    assert abs(offset / 1e9 - true_offset_ms / 1e3) < max(4 * std, 2e-4)


def test_segments_cut_from_the_turning_grid_are_their_own_grids_offsets() -> None:
    """The clock-jump check's segments are cut from the whole recording's turning speeds on its
    0.5 ms grid (:func:`turning_grid`: the base interpolated, ``C_bt`` computed and the speeds
    interpolated once) instead of each segment's streams interpolated on a grid of their own:
    the whole recording's offset is :func:`rotation_offset`'s to the bit, and each segment's
    offset and standard error are within 0.1 of its standard error of :func:`rotation_offset` on
    the streams cut to it (both a part's error, ``leverage``). Why 0.1 sigma: the two estimates
    differ (1) by the grid's phase, under one step ``h = 0.5 ms``, which moves the
    parabola-refined peak of a correlation about ``W = 0.1 s`` wide (the speed span) by ``~(h /
    W)^2 h``, nanoseconds; (2) by the speeds within half a speed span (0.05 s) of the segment's
    two ends, which its own grid interpolates from its messages alone: a fraction ``f = 0.1 s /
    10 s = 1 %`` of a segment's samples, and an estimate from data differing in a fraction ``f``
    moves by at most ``~sqrt(f) = 0.1`` of its sigma (less: the segments are cut in stills,
    where the speeds carry no information). The joints at 123 Hz and the mocap at 100.3 Hz, so
    that the two grids' phases differ (measured: 5 and 51 ns, 5e-5 and 1e-3 sigma). A simulated
    recording with a base that turns and drives, 12 moves between stills (two segments) and the
    mocap clock jumping 40 ms half-way: the jump is still found."""
    rng = np.random.default_rng(11)
    moves = 12
    t_j = np.arange(0.0, 1.6 * moves + 1.0, 0.00813)
    phase = sum(np.clip((t_j - 0.5 - 1.6 * k) / 0.8, 0.0, 1.0) for k in range(moves))
    phase = phase - np.sin(2 * np.pi * phase) / (2 * np.pi)  # each move starts and stops still

    def arm(p: np.ndarray) -> np.ndarray:
        return np.stack([0.4 * np.sin(1.3 * p), 0.3 * np.cos(0.7 * p) - 0.3, 0.1 * p], axis=1)

    stamps_j = T0 + np.round(t_j * 1e9).astype(np.int64)
    joints = JointStream(stamps_j, ("j",), phase[:, None], None, "/joint_states", "sim")
    fk = _poses(stamps_j, arm(phase), 0.0, rng)
    t_m = np.arange(0.0, t_j[-1], 0.00997) + 0.00311
    yaw = 0.05 * t_m
    C_wb = np.asarray(lie.so3_exp(np.stack([0 * yaw, 0 * yaw, yaw], axis=1))).reshape(-1, 3, 3)
    C_bt = np.asarray(lie.so3_exp(arm(np.interp(t_m, t_j, phase)))).reshape(-1, 3, 3)
    rotvec_wt = np.asarray(lie.so3_log(C_wb @ C_bt)).reshape(-1, 3)
    late = np.where(t_m > 9.7, 0.052, 0.012)  # the mocap clock jumps 40 ms
    stamps_m = T0 + np.round((t_m + late) * 1e9).astype(np.int64)
    tool = _poses(stamps_m, rotvec_wt, 5e-4, rng, np.zeros((t_m.size, 3)))
    base = _poses(T0 + np.round((t_m + 0.012) * 1e9).astype(np.int64),
                  np.stack([0 * yaw, 0 * yaw, yaw], axis=1), 2e-4, rng,
                  np.stack([0.2 * t_m, 0.1 * np.sin(t_m), 0 * t_m], axis=1))
    fk_turning, tool_turning = turning(fk), turning(tool, base)
    grid = turning_grid(fk_turning, tool_turning)
    assert grid.offset() == rotation_offset(fk, tool, base)
    span = (int(stamps_m[0]), int(stamps_j[-1]))
    own = segment_offsets(lambda lo, hi: rotation_offset(
        fk.between(lo, hi), tool.between(lo, hi), base, leverage=True), joints, *span)
    cut = segment_offsets(lambda lo, hi: grid.part(
        fk_turning.between(lo, hi), tool_turning.between(lo, hi)), joints, *span)
    assert len(cut) == 2 and all(g.offset_ns is not None and g.std_s for g in cut), cut
    for g, h in zip(cut, own, strict=True):
        assert (g.start_ns, g.stop_ns) == (h.start_ns, h.stop_ns)
        assert g.offset_ns is not None and h.offset_ns is not None and h.std_s is not None
        assert g.std_s is not None
        assert abs(g.offset_ns - h.offset_ns) / 1e9 <= 0.1 * h.std_s, (g, h)
        assert abs(g.std_s - h.std_s) <= 0.1 * h.std_s, (g, h)
    assert offset_change(cut, T0) is not None  # the jump is found
    assert offset_change(own, T0) is not None


def test_motion_check_passes_a_mostly_moving_stream() -> None:
    """The old test (99th percentile above 5x the median) refused an arm moving 80 % of the
    time; the 5th percentile is the still noise as long as it is still some of the time."""
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 12.0, 0.01)
    stamps = T0 + np.round(t * 1e9).astype(np.int64)
    poses = _poses(stamps, _turning(t), 1e-4, rng)
    joints = JointStream(stamps, ("j",), _turning(t)[:, :1], None, "/joint_states", "sim")
    assert abs(estimate_time_offset(joints, poses)) < 0.05e9
    assert time_offset_std(joints, poses) is not None
    still = _poses(stamps, np.zeros((t.size, 3)), 1e-4, rng)
    with pytest.raises(DataError, match="no motion to align clocks with"):
        estimate_time_offset(joints, still)
    # one still joint's noise: |N(0, 1)| has q99 / q05 ~ 41, yet it is no motion
    noise = JointStream(stamps, ("j",), rng.normal(0, 1e-4, (t.size, 1)), None, "/j", "sim")
    with pytest.raises(DataError, match="topic /j: no motion to align clocks with"):
        estimate_time_offset(noise, poses)


def test_motion_samples_drop_accelerations_and_jumps() -> None:
    rng = np.random.default_rng(3)
    t_j = np.arange(0.0, 4.0, 0.01)
    q = np.zeros((t_j.size, 1))
    q[t_j >= 2.0, 0] = 0.5 * (t_j[t_j >= 2.0] - 2.0) ** 2 * 30.0  # a hard start at 2 s
    joints = JointStream(T0 + np.round(t_j * 1e9).astype(np.int64), ("j",), q, None,
                         "/joint_states", "sim")
    t_m = np.arange(0.0, 3.0, 0.01) + 0.005
    pos = rng.normal(0, 2e-4, (t_m.size, 3))
    pos[100] += 0.02  # a 20 mm jump (a swapped marker)
    tool = _poses(T0 + np.round(t_m * 1e9).astype(np.int64), np.zeros((t_m.size, 3)), 0.0,
                  rng, pos)
    samples = motion_samples(joints, tool, None, 0)
    assert "1 jumps" in samples.summary and "accelerating" in samples.summary
    kept = samples.windows[:, 0]
    assert T0 + int(t_m[100] * 1e9) not in kept
    # near 2 s the joint's second difference (30 rad/s^2 * dt^2 / 8) is above the limit
    assert MAX_INTERPOLATION_ERROR < 30.0 * 0.01**2 / 8
    sigma, _ = message_noise(tool)
    assert np.allclose(sigma[:3], 2e-4, rtol=0.2)
    assert np.allclose(samples.cov_T_wt[0, :3, :3], np.diag(sigma[:3] ** 2))
    # the joints' rate at each sample: the slope of the two messages it lies between
    t_s = (kept - T0) / 1e9
    k = np.floor(t_s / 0.01 + 1e-9).astype(int)
    slope = (q[k + 1, 0] - q[k, 0]) / 0.01
    assert samples.q_rate is not None
    assert np.allclose(samples.q_rate[:, 0], slope, rtol=1e-6, atol=1e-9)
    # the noise was estimated from every tool message: one pool, not a list of ones
    summary = samples.noise_summary()["tool"]
    assert summary["messages"] == [len(tool)] and summary["n_eff"] == [float(len(tool))]
    with pytest.raises(DataError, match="no mocap message has a joint value"):
        motion_samples(joints, tool, None, int(100e9))


def test_motion_samples_read_the_base_at_the_mocap_stamps() -> None:
    """The base is tracked by the same mocap as the tool: each sample's base pose is the one at
    the tool message's own stamp, whatever the clock offset to the joints (it was read one
    offset early)."""
    rng = np.random.default_rng(5)
    t_j = np.arange(0.0, 3.0, 0.004)
    joints = JointStream(T0 + np.round(t_j * 1e9).astype(np.int64), ("j",),
                         np.sin(t_j)[:, None], None, "/joint_states", "sim")
    t_m = np.arange(0.2, 2.8, 0.01)
    stamps = T0 + np.round(t_m * 1e9).astype(np.int64)
    tool = _poses(stamps, np.zeros((t_m.size, 3)), 0.0, rng, np.zeros((t_m.size, 3)))
    drive = np.stack([0.5 * t_m, np.zeros_like(t_m), np.zeros_like(t_m)], axis=1)  # 0.5 m/s
    base = _poses(stamps, np.zeros((t_m.size, 3)), 0.0, rng, drive)
    offset_ns = 50_000_000
    samples = motion_samples(joints, tool, base, offset_ns)
    assert samples.T_wb is not None
    # the sample's stamp is on the joints' clock: the tool message's stamp minus the offset
    x_expected = 0.5 * ((samples.windows[:, 0] + offset_ns - T0) / 1e9)
    assert np.allclose(samples.T_wb[:, 0, 3], x_expected, atol=1e-9)


def test_message_samples_move_the_mocap_to_the_joints_clock() -> None:
    """``offset_ns`` is mocap minus joints: one joint-state message per pose (at 2, 6, ... 18 s,
    q = 0.3 k) and a tool whose x is the pose's q for 1.5 s either side of it (1 s ramps),
    stamped 2 s late on the mocap clock. Each sample pairs its q with x = q (by construction);
    the opposite sign would look 4 s (one pose) away."""
    rng = np.random.default_rng(9)
    offset_ns = 2_000_000_000
    t_q = 2.0 + 4.0 * np.arange(5)
    joints = JointStream(T0 + np.round(t_q * 1e9).astype(np.int64), ("j",),
                         0.3 * np.arange(5)[:, None], None, "/joint_states", "sim")
    t_m = np.arange(0.0, 22.0, 0.01)
    x = np.zeros(t_m.size)
    for k in range(1, 5):
        x += 0.3 * np.clip((t_m - (t_q[k] - 2.5)), 0.0, 1.0)
    position = np.column_stack([x, 0 * x, 0 * x])
    tool = _poses(T0 + offset_ns + np.round(t_m * 1e9).astype(np.int64),
                  np.zeros((t_m.size, 3)), 1e-5, rng, position)
    samples = message_samples(joints, tool, None, offset_ns)
    np.testing.assert_allclose(samples.T_wt[:, 0, 3], samples.q_a[:, 0], atol=1e-5)
    np.testing.assert_allclose(samples.q_a[:, 0], 0.3 * np.arange(5))


def _translations(t_ns: np.ndarray, position: np.ndarray) -> PoseStream:
    """Poses without rotation: ``log(T_k^-1 T_j)`` is ``(p_j - p_k, 0)`` exactly."""
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t_ns), 1))
    return PoseStream(t_ns, position, quat, "w", "t", "/mocap", "sim")


def test_dropped_names_its_rules_in_words() -> None:
    """The drop summary spells each rule's field name with spaces, and says so when none
    dropped (text, compared as text)."""
    assert Dropped(no_joints=2, few_messages=1).text() == "2 no joints, 1 few messages"
    assert Dropped().text() == "none"


def test_message_noise_of_a_short_stream_and_a_single_jump() -> None:
    """Positions only (the module docstring's ``d_k`` is then ``(p_k-1 + p_k+1) / 2 - p_k``,
    written out here with numpy). Five messages (one fourth difference, too few for its
    RMS): the sigma is the robust spread of the three inner ``d``, ``1.4826 MAD / sqrt(1.5)``
    (``Var(d) = 1.5 s^2`` for white noise). 300 messages of 0.2 mm noise and one 20 mm jump:
    ``d``'s robust sigma is ~0.24 mm, so only the jump (100 sigma, its neighbours at half of
    it are no peaks) passes 8 of them; the absolute JUMP_FLOOR alone (0.1 mm) would flag
    every other message."""
    rng = np.random.default_rng(21)
    p = rng.normal(0.0, 1e-3, (5, 3))
    stamps = T0 + np.arange(5) * 10_000_000
    stream = _translations(stamps, p)
    d = np.zeros((5, 6))
    d[1:-1, :3] = 0.5 * (p[:-2] + p[2:]) - p[1:-1]
    np.testing.assert_allclose(midpoint_deviation(stream), d, rtol=1e-12, atol=1e-15)
    inner = d[1:-1]
    mad = 1.4826 * np.median(np.abs(inner - np.median(inner, axis=0)), axis=0)
    sigma, _ = message_noise(stream)
    # straight arithmetic: 1e-9 relative covers the log's rounding of 1e-3 m steps
    np.testing.assert_allclose(sigma, np.maximum(mad / np.sqrt(1.5), 1e-6), rtol=1e-9)
    p = rng.normal(0.0, 2e-4, (300, 3))
    p[100] += 0.02
    _, jumps = message_noise(_translations(T0 + np.arange(300) * 10_000_000, p))
    assert np.flatnonzero(jumps).tolist() == [100]


def test_a_marker_displaced_for_two_messages_drops_both() -> None:
    """Noise-free, messages 10 and 11 displaced by 10 mm: ``d`` is +5, -5, -5, +5 mm at
    messages 9-12 (by hand: ``(p_k-1 + p_k+1) / 2 - p_k``), all above JUMP_FLOOR and ties
    with their equal neighbours, so each is a peak (at least its neighbours') and all four
    are jumps: neither displaced message is kept."""
    p = np.zeros((30, 3))
    p[10:12, 0] = 0.01
    _, jumps = message_noise(_translations(T0 + np.arange(30) * 10_000_000, p))
    assert np.flatnonzero(jumps).tolist() == [9, 10, 11, 12]


def test_noise_scale_of_hand_summed_stencils() -> None:
    """``c^T c / c^T R c`` summed by hand over the stencil c = (-1/4, 1, -3/2, 1, -1/4):
    ``c^T c = 4.375``; the lag sums ``sum c_i c_i+1 = -3.5``, ``sum c_i c_i+2 = 1.75``, so
    ``c^T R c = 4.375 + 2 (-3.5 rho_1 + 1.75 rho_2)``; rho_1 = 0.625 makes it 0 and the
    factor the cap 1000 (straight arithmetic: 1e-12 relative)."""
    assert noise_scale(np.array([1.0])) == pytest.approx(1.0, rel=1e-12)
    assert noise_scale(np.array([1.0, 0.1, 0.2])) == pytest.approx(
        4.375 / (4.375 + 2 * (-3.5 * 0.1 + 1.75 * 0.2)), rel=1e-12)
    assert noise_scale(np.array([1.0, 0.625])) == pytest.approx(1000.0, rel=1e-12)


def test_motion_samples_with_a_base_keep_only_messages_with_joints() -> None:
    """The joints stop at 3 s, the tool and base run to 3.5 s (both at 100 Hz): the messages
    past the joints' end are dropped though the base has them. The joints' rate is the slope
    of the two messages each sample lies between (sin at 250 Hz, numpy), each sample's base
    covariance the base's per-message sigma squared, the noise's period the 10 ms spacing
    (straight arithmetic: 1e-12 relative)."""
    rng = np.random.default_rng(6)
    t_j = np.arange(0.0, 3.0, 0.004)
    stamps_j = T0 + np.round(t_j * 1e9).astype(np.int64)
    joints = JointStream(stamps_j, ("j",), np.sin(t_j)[:, None], None, "/joint_states", "sim")
    t_m = np.arange(0.2, 3.5, 0.01)
    stamps = T0 + np.round(t_m * 1e9).astype(np.int64)
    tool = _poses(stamps, np.zeros((t_m.size, 3)), 1e-4, rng, np.zeros((t_m.size, 3)))
    base = _poses(stamps, np.zeros((t_m.size, 3)), 1e-4, rng, np.zeros((t_m.size, 3)))
    samples = motion_samples(joints, tool, base, 0)
    expected = stamps[stamps <= stamps_j[-1]]
    np.testing.assert_array_equal(samples.windows[:, 0], expected)
    k = np.searchsorted(stamps_j, expected, side="right") - 1
    k = np.minimum(k, len(t_j) - 2)
    slope = (np.sin(t_j[k + 1]) - np.sin(t_j[k])) / ((stamps_j[k + 1] - stamps_j[k]) / 1e9)
    assert samples.q_rate is not None
    np.testing.assert_allclose(samples.q_rate[:, 0], slope, rtol=1e-9)
    sigma_b, _ = message_noise(base)
    assert samples.cov_wb is not None
    np.testing.assert_allclose(samples.cov_wb, np.broadcast_to(np.diag(sigma_b**2),
                                                               (len(expected), 6, 6)))
    assert samples.noise["tool"].period_s == pytest.approx(0.01, rel=1e-12)


def _ramps(t_s: np.ndarray, centres: np.ndarray, amounts: np.ndarray) -> np.ndarray:
    """A value that ramps by ``amounts[k]`` across the 2 s about ``centres[k]``, constant
    between."""
    return np.sum([a * np.clip((t_s - (c - 1.0)) / 2.0, 0.0, 1.0)
                   for c, a in zip(centres, amounts, strict=True)], axis=0)


def test_message_samples_drop_moving_and_sparse_snapshots() -> None:
    """Five joint-state messages at 2, 6, 10, 14, 18 s, the default dwell 2 s (windows of
    +-1 s), the thresholds ``linear_speed_max * dwell_s = 20 mm`` and ``angular_speed_max *
    dwell_s = 0.04 rad``: across its window the tool drifts 15 mm (kept), turns 0.015 rad
    about z (kept), drifts 25 mm (moving), turns 0.05 rad (moving), and is not seen after
    17 s (few messages). With a base that drifts 25 mm across the second window, that one is
    moving too (each stream is checked)."""
    t_q = 2.0 + 4.0 * np.arange(5)
    joints = JointStream(T0 + np.round(t_q * 1e9).astype(np.int64), ("j",),
                         np.arange(5.0)[:, None], None, "/joint_states", "sim")
    t_m = np.arange(0.0, 17.0, 0.01)
    stamps = T0 + np.round(t_m * 1e9).astype(np.int64)
    x = _ramps(t_m, t_q[[0, 2]], np.array([0.015, 0.025]))
    yaw = _ramps(t_m, t_q[[1, 3]], np.array([0.015, 0.05]))
    quat = np.column_stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)])
    tool = PoseStream(stamps, np.column_stack([x, 0 * x, 0 * x]), quat, "w", "t", "/mocap",
                      "sim")
    samples = message_samples(joints, tool, None, 0)
    np.testing.assert_array_equal(samples.q_a[:, 0], [0.0, 1.0])
    centre = T0 + np.round(t_q[:2] * 1e9).astype(np.int64)
    np.testing.assert_array_equal(samples.windows,
                                  np.column_stack([centre - 10**9, centre + 10**9 + 1]))
    assert samples.summary.endswith("(dropped: 2 moving, 1 few messages)")
    drift = _ramps(t_m, t_q[[1]], np.array([0.025]))
    base = _translations(stamps, np.column_stack([drift, 0 * drift, 0 * drift]))
    with_base = message_samples(joints, tool, base, 0)
    np.testing.assert_array_equal(with_base.q_a[:, 0], [0.0])
    assert with_base.T_wb is not None
    np.testing.assert_allclose(with_base.T_wb[0], np.eye(4), atol=1e-12)

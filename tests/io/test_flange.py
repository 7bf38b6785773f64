"""io/flange: the flange poses' covariance as the residual sees it, ``Ad(T_et^-1) S Ad(T_et^-1)^T``
with Pinocchio's action matrix of ``T_et^-1`` (``[v; w]`` order, the package's), for one
covariance and a stack of them. tests/kinds/test_arm_kind_flange.py covers the samples."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io.flange import flange_covariance, flange_samples
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.windows import StaticConfig


def test_the_flange_covariance_is_moved_to_the_tool_by_the_adjoint() -> None:
    rng = np.random.default_rng(9)
    T_et = pin.exp6(pin.Motion(np.array([0.05, -0.02, 0.12, 0.4, -0.3, 1.1]))).homogeneous
    Ad = pin.SE3(T_et).inverse().action
    A = rng.normal(size=(3, 6, 6)) * 1e-3
    S = A @ A.transpose(0, 2, 1)  # three covariances, m^2, m rad, rad^2
    got = flange_covariance(S, T_et)
    assert got.shape == (3, 6, 6)
    for S_i, got_i in zip(S, got, strict=True):
        np.testing.assert_allclose(got_i, Ad @ S_i @ Ad.T, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(flange_covariance(S[0], T_et), Ad @ S[0] @ Ad.T, rtol=1e-12,
                               atol=1e-20)


def _streams(holds: int) -> tuple[PoseStream, PoseStream, PoseStream]:
    """The flange's x holds 0, 0.3, .. for 3.5 s each (0.5 s ramps, 100 Hz; its rotation
    shaking by about 2 mrad), the tool at the flange's x (so each sample's tool x is its
    flange x), a still base 0.7 m along y."""
    rng = np.random.default_rng(31)
    t0, rate = 1_700_000_000_000_000_000, 100
    t = t0 + (10**9 // rate) * np.arange(4 * holds * rate, dtype=np.int64)
    s = (t - t0) / 1e9
    q = np.zeros(s.size)
    for k in range(1, holds):
        q += 0.3 * np.clip((s - 4.0 * k + 0.5) / 0.5, 0.0, 1.0)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (s.size, 1))
    shaky = quat + np.column_stack([1e-3 * rng.normal(size=(s.size, 3)), 0 * q])  # ~2 mrad
    shaky /= np.linalg.norm(shaky, axis=1, keepdims=True)
    flange = PoseStream(t, np.column_stack([q, 0 * q, 0 * q + 0.5])
                        + 1e-6 * rng.normal(size=(s.size, 3)), shaky, topic="/franka/O_T_EE",
                        source="rec.bag")
    tool = PoseStream(t, np.column_stack([q, 0 * q + 0.2, 0 * q + 1.0])
                      + 1e-5 * rng.normal(size=(s.size, 3)), quat, topic="/vicon/tool/tool")
    base = PoseStream(t, np.tile([0.0, 0.7, 0.0], (s.size, 1))
                      + 1e-5 * rng.normal(size=(s.size, 3)), quat, topic="/vicon/base/base")
    return flange, tool, base


def test_flange_samples_pair_each_still_flange_pose_with_the_tool_and_the_base() -> None:
    """Three holds, the fewest accepted by default: each sample's mean flange x (the first of
    the 12 coordinates, column-major 3x4: T[0, 0] .. T[2, 3]; x is entry 9) is its tool's x;
    no offset given, none applied; the base's mean pose is the base's (0.7 m along y)."""
    flange, tool, base = _streams(3)
    samples = flange_samples(flange, tool, base)
    assert samples.time_offset_ns == 0
    np.testing.assert_allclose(samples.q_a[:, 9], 0.3 * np.arange(3), atol=1e-5)
    np.testing.assert_allclose(samples.T_wt[:, 0, 3], samples.q_a[:, 9], atol=1e-4)
    assert samples.T_wb is not None
    np.testing.assert_allclose(samples.T_wb[:, 1, 3], 0.7, atol=1e-4)
    assert "flange" in samples.noise and "joints" not in samples.noise
    strict = StaticConfig(min_messages=1000)  # more than a 3.5 s hold holds at 100 Hz
    with pytest.raises(DataError, match="/franka/O_T_EE"):
        flange_samples(flange, tool, base, config=strict)


def test_flange_samples_take_the_given_offset_and_window_count() -> None:
    """The tool stamped 2 s late on its clock and that offset given: each sample still pairs
    the tool's x with its flange's; four windows asked of three holds: refused."""
    flange, tool, base = _streams(3)
    late = PoseStream(tool.t_ns + 2_000_000_000, tool.position, tool.quat_xyzw, topic=tool.topic)
    samples = flange_samples(flange, late, time_offset_ns=2_000_000_000)
    assert samples.time_offset_ns == 2_000_000_000
    np.testing.assert_allclose(samples.T_wt[:, 0, 3], samples.q_a[:, 9], atol=1e-4)
    assert sorted(flange_samples(flange, tool, base).noise) == ["base", "flange", "tool"]
    with pytest.raises(DataError, match="4 needed"):
        flange_samples(flange, tool, base, min_windows=4)


def test_each_flange_sample_is_the_se3_mean_of_its_windows_messages() -> None:
    """The 12 coordinates are an SE(3) mean's: their rotation is orthonormal to rounding (a
    mean per coordinate of rotations shaking by 2 mrad is off by about 1e-6); the message
    counts are the flange messages in each window; the per-coordinate spread is zero (the
    covariance of the mean is ``cov_q``)."""
    flange, tool, base = _streams(3)
    samples = flange_samples(flange, tool, base)
    for q in samples.q_a:
        C = q.reshape(4, 3).T[:, :3]  # column-major 3x4: the first 9 entries are R's columns
        np.testing.assert_allclose(C.T @ C, np.eye(3), rtol=0, atol=1e-12)
    counts = [np.sum((flange.t_ns >= lo) & (flange.t_ns < hi)) for lo, hi in samples.windows]
    assert np.asarray(samples.n_joints).tolist() == counts and min(counts) > 100
    assert samples.q_std.shape == samples.q_a.shape and not samples.q_std.any()

"""kinds/arm_samples.py's functions on arrays (no recording): several markers' samples stacked
into one set, grouped by marker; the tracker's windows checked for noise, a static base;
the base poses through the used base's zero pose."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import ZeroPose
from casadi_calib.errors import DataError
from casadi_calib.io.samples import ArmSamples
from casadi_calib.kinds.arm_samples import base_poses, checked_samples, stacked_markers
from casadi_calib.kinds.base_centre import BaseExports


def _part(windows: int, offset: float, noise: Any) -> ArmSamples:
    """``windows`` samples of two joints whose every number is ``offset`` plus its index."""
    def block(*shape: int) -> np.ndarray:
        return offset + np.arange(windows * int(np.prod(shape)), dtype=float).reshape(
            windows, *shape)
    return ArmSamples(
        windows=np.arange(windows) + int(offset), joint_names=("j1", "j2"), q_a=block(2),
        q_std=block(2), T_wt=block(4, 4), cov_wt=block(6, 6), T_wb=block(4, 4),
        cov_wb=block(6, 6), n_joints=np.full(windows, 10 + int(offset)),
        n_tool=np.full(windows, 20 + int(offset)), time_offset_ns=5, rejected=(),
        summary=f"{windows} windows", cov_T_wt=block(6, 6), cov_T_wb=block(6, 6),
        cov_q=block(2, 2), noise={"tool": noise, "joints": "joint noise"}, q_rate=block(2))


def test_several_markers_samples_are_one_set_grouped_by_marker() -> None:
    a_noise, b_noise = SimpleNamespace(dof=30.0), SimpleNamespace(dof=12.0)
    a, b = _part(2, 0.0, a_noise), _part(1, 100.0, b_noise)
    got = stacked_markers([a, b], ("tip", "side"))
    for name in ("windows", "q_a", "q_std", "T_wt", "cov_wt", "T_wb", "cov_wb", "n_joints",
                 "n_tool", "cov_T_wt", "cov_T_wb", "cov_q", "q_rate"):
        want = np.r_[getattr(a, name), getattr(b, name)]
        np.testing.assert_array_equal(getattr(got, name), want, err_msg=name)
    np.testing.assert_array_equal(got.marker, [0, 0, 1])
    assert got.summary == "marker tip: 2 windows; marker side: 1 windows"
    assert got.noise == {"tool": a_noise, "joints": "joint noise", "marker tip": a_noise,
                         "marker side": b_noise}
    assert got.joint_names == ("j1", "j2") and got.time_offset_ns == 5


def test_constant_tool_poses_are_refused_and_a_static_base_is_known_exactly() -> None:
    """A tool stream whose windows never vary is refused by default, naming its key, topic
    and recording; a base given by one message is that pose for every sample, covariance 0."""
    constant = SimpleNamespace(cov=np.zeros((6, 6)), labels=("x", "y", "z", "rx", "ry", "rz"),
                               n=np.array([30, 30]))
    samples = _part(2, 0.0, constant)
    spec: Any = SimpleNamespace(data=SimpleNamespace(tool_tf=None, base_tf=None),
                                noise=SimpleNamespace(sigma_position=None, sigma_rotation=None),
                                path=Path("arm.toml"))
    streams = {"tool": SimpleNamespace(topic="/vicon/tool/tool", source="rec.bag")}
    with pytest.raises(DataError, match=r"^arm\.toml: data\.tool_topic: topic /vicon/tool/tool "
                       r"in rec\.bag: .* \(its x, y, z, rx, ry, rz never change\)"):
        checked_samples(spec, samples, streams, None)
    T_base = np.eye(4)
    T_base[:3, 3] = [1.0, 2.0, 0.0]
    got = checked_samples(spec, samples, streams, T_base, require_noise=False)
    np.testing.assert_array_equal(got.T_wb, [T_base, T_base])
    np.testing.assert_array_equal(got.cov_T_wb, np.zeros((2, 6, 6)))
    assert checked_samples(spec, samples, {}, None) is samples


def test_the_base_poses_go_through_the_used_base_s_zero_pose() -> None:
    """Recorded under vicon_bridge's zero pose Z_0 and re-zeroed by the base problem's Z:
    T_wb = T_recorded Z_0 Z^-1, by numpy; without a used base, as recorded."""
    def pose(rotvec: list[float], xyz: list[float]) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), xyz
        return T
    samples = replace(_part(2, 0.0, None), T_wb=np.stack(
        [pose([0.0, 0.0, 0.3], [1.0, 2.0, 0.1]), pose([0.0, 0.1, -0.4], [0.5, -1.0, 0.2])]),
        cov_T_wb=None)
    Z0, Z = pose([0.0, 0.0, 0.2], [0.1, 0.0, 0.0]), pose([0.01, -0.02, 0.5], [0.3, -0.2, 0.05])
    base = BaseExports(status="ok", zero_pose=ZeroPose(Z, 1e-6 * np.eye(6)), active_zero_pose=Z0)
    T_wb, cov = base_poses(samples, {"base": base})
    np.testing.assert_allclose(T_wb, samples.T_wb @ Z0 @ np.linalg.inv(Z), atol=1e-14)
    assert cov is None
    same, _ = base_poses(samples, {})
    assert same is samples.T_wb

"""kinds/arm_samples.py: its functions on arrays (no recording): several markers' samples
stacked into one set, grouped by marker; the tracker's windows checked for noise, a static
base; the base poses through the used base's zero pose, the clock's and the zero pose's
uncertainty added to the result; the clock offset's segments from the recording. And the
still base (``[options] base = "still"``) on simulated window means with known truth, against
a Monte Carlo of the per-window model on the same draws."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from unittest import mock

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib import lie
from casadi_calib.calibrations import ZeroPose
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.calibrations.clock import ClockFit
from casadi_calib.errors import CalibError, DataError, FitQualityWarning
from casadi_calib.io.samples import ArmSamples
from casadi_calib.io.sampling import rotation_offset
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.timing import Segment, segment_offsets
from casadi_calib.kinds import arm_samples, common
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.kinds.arm_samples import (
    base_poses,
    checked_samples,
    read_samples,
    stacked_markers,
    still_poses,
    with_clock_uncertainty,
    with_still_base_error,
    with_zero_pose_error,
)
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.pipeline import load_problem
from casadi_calib.records.exports import Exports
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q

T_BA = lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 1.6])),
                     np.array([0.31, -0.04, 0.72]))
T_ET = lie.transform(lie.rpy_to_rotation(np.array([0.1, 0.05, -0.3])),
                     np.array([0.01, 0.03, 0.17]))
PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
PER_MESSAGE = np.diag([3e-4, 3e-4, 4e-4, 1e-3, 1e-3, 1.5e-3]) ** 2


@pytest.fixture(scope="module")
def calibrator() -> ArmCalibrator:
    return ArmCalibrator(load_urdf(bundled_urdf("mobile_ur10")))


def _perturbed(rng: np.random.Generator, T: np.ndarray, cov: np.ndarray) -> np.ndarray:
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(len(T), 6)))
    return np.asarray(T @ np.asarray(lie.se3_exp(xi)).reshape(-1, 4, 4))


def _setup(rng: np.random.Generator, calibrator: ArmCalibrator, windows: int = 10) -> Any:
    q = np.stack([random_q(calibrator.model, rng) for _ in range(windows)])
    T_wb = np.broadcast_to(planar_base(np.array([[1.5, -0.6, 0.4]])), (windows, 4, 4))
    T_wt = T_wb @ T_BA @ calibrator.fk_poses(q) @ T_ET
    cov_t = np.stack([PER_MESSAGE / n for n in rng.uniform(60, 140, windows)])
    cov_b = np.stack([PER_MESSAGE / n for n in rng.uniform(60, 140, windows)])
    return q, T_wb, T_wt, cov_t, cov_b


@pytest.mark.slow
def test_a_still_base_has_its_sigma_and_beats_the_per_window_model(
        calibrator: ArmCalibrator) -> None:
    """The base stands still 1.6 m from the world origin, the arm reaching ~1 m: 40 draws of
    10 windows' means (tool and base, ~100 messages each). The still base's T_ba and T_et
    (one base pose, the windows' weighted mean, its error added to T_ba's covariance): mean
    NEES of the 12 components within 4 sigma of 12 (sqrt(2 * 12 / 40) * 4 = 3.1); T_ba's
    position RMSE below the per-window model's on the same draws (its base orientation noise
    times the ~1 m lever in every window, not averaged).

    80 arm solves (~0.06 s each): a Monte Carlo is the only check of a sigma against its
    spread (marked slow)."""
    rng = np.random.default_rng(61)
    q, T_wb, T_wt, cov_t, cov_b = _setup(rng, calibrator)
    nees, still_err, window_err = [], [], []
    for _ in range(40):
        meas_t, meas_b = _perturbed(rng, T_wt, cov_t), _perturbed(rng, T_wb, cov_b)
        T_still, cov_still, still = still_poses(meas_b, cov_b)
        assert still is not None and not np.any(cov_still)
        cal = calibrator.solve(q, meas_t, T_wb=T_still, cov_T_wt=cov_t, cov_T_wb=cov_still)
        result = with_still_base_error(cal.result, still, cal.T_ba)
        e = np.r_[lie.pose_error(T_BA, cal.T_ba), lie.pose_error(T_ET, cal.T_et)]
        nees.append(float(e @ np.linalg.solve(result.covariance, e)))
        still_err.append(e[:3])
        per_window = calibrator.solve(q, meas_t, T_wb=meas_b, cov_T_wt=cov_t, cov_T_wb=cov_b)
        window_err.append(lie.pose_error(T_BA, per_window.T_ba)[:3])
    assert abs(np.mean(nees) - 12) < 3.1, np.mean(nees)
    assert np.sqrt(np.mean(np.square(still_err))) < np.sqrt(np.mean(np.square(window_err)))


def test_a_base_that_moved_keeps_its_own_poses(calibrator: ArmCalibrator) -> None:
    """A base rocked by 5 sigma of a window mean's rotation noise per window: warned (one
    line, the chi2 named), each window's own pose and covariance kept."""
    rng = np.random.default_rng(62)
    _, T_wb, _, _, cov_b = _setup(rng, calibrator)
    rock = np.sqrt(np.diag(PER_MESSAGE)[3:] / 60)
    moved = np.stack([T @ np.asarray(lie.se3_exp(np.r_[0, 0, 0, 5 * rock * rng.normal(size=3)]))
                      for T in _perturbed(rng, T_wb, cov_b)])
    with pytest.warns(FitQualityWarning, match=r"arm.toml: the base moved .* chi2 \d+"):
        T, cov, still = still_poses(moved, cov_b, where="arm.toml: ")
    assert still is None and T is moved and cov is cov_b
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        assert still_poses(_perturbed(rng, T_wb, cov_b), cov_b)[2] is not None


def test_a_still_base_with_a_known_part_of_T_ba_is_one_line(tmp_path: Path) -> None:
    """``base = "still"`` on the bundled arm, whose T_ba.z is a constraint: refused at load
    (kinds/arm.py ``_validate_still_base``), one line naming the file, line and key."""
    text = (PROBLEMS / "arm.toml").read_text().replace('"recordings/',
                                                       f'"{PROBLEMS}/recordings/')
    text = text.replace('"base.toml"', f'"{PROBLEMS / "base.toml"}"')
    assert "[options]" not in text
    path = tmp_path / "arm.toml"
    path.write_text(text + '\n[options]\nbase = "still"\n')
    with pytest.raises(CalibError) as err:
        load_problem(path)
    message = str(err.value)
    assert message.startswith(f"{path}:") and "options.base" in message, message
    assert "a constraint on T_ba" in message and "\n" not in message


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


@dataclass(frozen=True)
class _Response:
    """Stands in for an engine Result: its labels and correlation, and what it was given."""

    labels: tuple[str, ...]
    correlation: dict[str, Any]
    added: tuple[Any, ...] = ()

    def with_response(self, s: np.ndarray, variance: np.ndarray) -> _Response:
        return replace(self, added=("response", s, variance))

    def with_systematic(self, E: np.ndarray, S: np.ndarray) -> _Response:
        return replace(self, added=("systematic", E, S))


@dataclass(frozen=True)
class _Calibration:
    result: _Response


def test_the_clock_offset_s_variance_is_inflated_by_the_noise_found() -> None:
    """Var(dtau) = std^2 f max(g, 1): std 2 ms, f = 1.5, g = 4 -> (2 ms)^2 6, sigma 4.899 ms;
    the response per label its sensitivity (0 for a label without one)."""
    clock = ClockFit(0.001, 0.002, {"T_ba.x": 3.0}, 4, 1.0)
    found = SimpleNamespace(inefficiency=4.0)
    cal = _Calibration(_Response(("T_ba.x", "T_ba.y"), {"tool": found}))
    record = SimpleNamespace(time_offset_std_s=None)
    correlation: Any = SimpleNamespace(noise_scale=1.5)
    got = with_clock_uncertainty(cal, clock, correlation, record)
    kind, s, variance = got.result.added
    assert kind == "response"
    np.testing.assert_array_equal(s, [[3.0], [0.0]])
    np.testing.assert_allclose(variance, [[0.002**2 * 6.0]], rtol=1e-15)
    assert record.time_offset_std_s == pytest.approx(0.002 * np.sqrt(6.0), rel=1e-15)
    # no correlation found in the result: the white variance
    white = _Calibration(_Response(("T_ba.x",), {}))
    _, _, variance = with_clock_uncertainty(white, clock, correlation, record).result.added
    np.testing.assert_allclose(variance, [[0.002**2]], rtol=1e-15)


def test_the_zero_pose_error_moves_T_ba_through_its_adjoint() -> None:
    """T_ba's rows of the systematic response are Ad(T_ba^-1 Z) (Pinocchio's action matrix,
    (linear, angular) as xi), other labels' rows zero, the zero pose's covariance as S."""
    rotation = Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix()
    Z, T_ba = np.eye(4), np.eye(4)
    Z[:3, :3], Z[:3, 3] = rotation, [0.4, -0.1, 0.05]
    T_ba[:3, 3] = [0.2, 0.3, 0.9]
    S = np.diag([1e-6, 2e-6, 3e-6, 1e-5, 2e-5, 3e-5])
    base = BaseExports(status="ok", zero_pose=ZeroPose(Z, S), active_zero_pose=None)
    labels = ("T_et.x", "T_ba.x", "T_ba.y", "T_ba.z", "T_ba.rx", "T_ba.ry", "T_ba.rz")
    got: Any = with_zero_pose_error(_Response(labels, {}), {"base": base}, T_ba)
    kind, E, S_got = got.added
    M = np.linalg.inv(T_ba) @ Z
    Ad = pin.SE3(M[:3, :3], M[:3, 3]).action
    np.testing.assert_allclose(E[1:], Ad, atol=1e-15)
    np.testing.assert_array_equal(E[0], np.zeros(6))
    np.testing.assert_array_equal(S_got, S)
    assert kind == "systematic"
    unknown = BaseExports(status="ok", zero_pose=ZeroPose(Z, np.full((6, 6), np.inf)))
    plain: Any = _Response(labels, {})
    assert with_zero_pose_error(plain, {"base": unknown}, T_ba) is plain
    assert with_zero_pose_error(plain, {}, T_ba) is plain
    with pytest.raises(CalibError, match=r"\[uses\] base: got the exports Exports, expected "
                       "BaseExports"):
        with_zero_pose_error(plain, {"base": Exports(status="ok")}, T_ba)


class _Read(Exception):
    """Raised by a spy once the clock offsets are known: the windows are not cut."""


def test_the_bundled_arms_segments_are_their_own_grids_offsets() -> None:
    """The bundled arm recording (a base, 8 windows, the offset estimated): the whole
    recording's clock offset, as ``read_samples`` computes it, is :func:`rotation_offset` of
    ``T_ae(q)``'s turning and the tool's (relative to the base), to the bit; each of the
    clock-jump check's 6 segments, cut from that computation's grid, is within 0.1 of its
    standard error of :func:`rotation_offset` on the streams cut to the segment (the base
    interpolated again and a grid of its own: what the kind computed before). The bound as
    in ``tests/io/test_sampling.py``'s segments test: the grids' phase (under the 0.2 ms
    step) moves the refined peak by nanoseconds, and the speeds within 0.05 s of a
    segment's ends (about 1 % of a 40 s segment, cut in a still) by at most ``~sqrt(0.01)``
    = 0.1 of its sigma; measured on this recording: 7-116 ns, at most 1e-4 sigma. Spies
    keep the streams, the grid and the segments and stop the read before the windows.
    1.7-2.3 s on a 2-core machine at load 4-12 (the arm's forward kinematics built, the
    recording read, its offset and the segments twice): the kind's wiring on a real
    recording, which the simulated streams of ``tests/io/test_sampling.py`` (0.4-0.6 s) do
    not exercise."""
    spec: Any = load_problem(PROBLEMS / "arm.toml")
    calibrator = arm_calibrator(spec)
    streams: dict[str, Any] = {}
    grids: list[Any] = []
    segments: list[Segment] = []
    read = common.read
    grid_of = arm_samples.turning_grid

    def spy_read(*args: Any, **kwargs: Any) -> Any:
        streams.update(out := read(*args, **kwargs))
        return out

    def spy_grid(*args: Any, **kwargs: Any) -> Any:
        grids.append(out := grid_of(*args, **kwargs))
        return out

    def stop(found: list[Segment], origin_ns: int) -> None:
        segments.extend(found)
        raise _Read

    with (mock.patch.object(arm_samples.common, "read", spy_read),
          mock.patch.object(arm_samples, "turning_grid", spy_grid),
          mock.patch.object(arm_samples, "offset_change", stop), pytest.raises(_Read)):
        read_samples(spec, calibrator.model, None, calibrator.fk_poses)
    joints, tool, base = streams["q"], streams["tool"], streams["base"]
    C_ae = np.asarray(calibrator.fk_poses(joints.position))[:, :3, :3]
    fk_ae = PoseStream(joints.t_ns, np.zeros((len(joints), 3)), np.asarray(
        lie.rotation_to_quat_xyzw(C_ae)).reshape(-1, 4), topic=joints.topic)
    assert len(grids) == 1 and grids[0].offset() == rotation_offset(fk_ae, tool, base)
    own = segment_offsets(
        lambda lo, hi: rotation_offset(fk_ae.between(lo, hi), tool.between(lo, hi), base),
        joints, max(int(joints.t_ns[0]), int(tool.t_ns[0])),
        min(int(joints.t_ns[-1]), int(tool.t_ns[-1])))
    assert len(segments) == 6 and all(g.offset_ns is not None and g.std_s for g in segments)
    assert [(g.start_ns, g.stop_ns) for g in segments] == [(h.start_ns, h.stop_ns) for h in own]
    for g, h in zip(segments, own, strict=True):
        assert g.offset_ns is not None and g.std_s is not None
        assert h.offset_ns is not None and h.std_s is not None
        assert abs(g.offset_ns - h.offset_ns) / 1e9 <= 0.1 * h.std_s, (g, h)
        assert abs(g.std_s - h.std_s) <= 0.1 * h.std_s, (g, h)

"""kinds/arm_samples.py: its functions on arrays (no recording): several markers' samples
stacked into one set, grouped by marker; the tracker's windows checked for noise, a static
base; the base poses through the used base's zero pose, the clock's and the zero pose's
uncertainty added to the result; the clock offset's segments from the recording. And the
still base (``[options] base = "still"``) on simulated window means with known truth, against
a Monte Carlo of the per-window model on the same draws."""

from __future__ import annotations

import math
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
    with pytest.warns(FitQualityWarning, match=r"arm.toml: the base moved .* chi2 \d+") as got:
        T, cov, still = still_poses(moved, cov_b, where="arm.toml: ")
    assert str(got[0].message).endswith(
        '; solved with each window\'s own base pose (fix the base, or set [options] base = '
        '"per_window")')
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
    # each marker's rejected candidates (result.json's samples.rejected), in the markers' order
    first: Any = ("tip's moving window",)
    second: Any = ("side's few-message window", "side's moving window")
    both = stacked_markers([replace(a, rejected=first), replace(b, rejected=second)],
                           ("tip", "side"))
    assert both.rejected == first + second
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
    # no zero pose active in vicon_bridge while recording: T_wb = T_recorded Z^-1
    plain = BaseExports(status="ok", zero_pose=ZeroPose(Z, 1e-6 * np.eye(6)))
    T_wb, _ = base_poses(samples, {"base": plain})
    np.testing.assert_allclose(T_wb, samples.T_wb @ np.linalg.inv(Z), atol=1e-14)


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
    interpolated again and a grid of its own: what the kind computed before; both with a
    part's standard error, ``leverage``). The bound as
    in ``tests/io/test_sampling.py``'s segments test: the grids' phase (under the 0.5 ms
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
        lambda lo, hi: rotation_offset(fk_ae.between(lo, hi), tool.between(lo, hi), base,
                                       leverage=True),
        joints, max(int(joints.t_ns[0]), int(tool.t_ns[0])),
        min(int(joints.t_ns[-1]), int(tool.t_ns[-1])))
    assert len(segments) == 6 and all(g.offset_ns is not None and g.std_s for g in segments)
    assert [(g.start_ns, g.stop_ns) for g in segments] == [(h.start_ns, h.stop_ns) for h in own]
    for g, h in zip(segments, own, strict=True):
        assert g.offset_ns is not None and g.std_s is not None
        assert h.offset_ns is not None and h.std_s is not None
        assert abs(g.offset_ns - h.offset_ns) / 1e9 <= 0.1 * h.std_s, (g, h)
        assert abs(g.std_s - h.std_s) <= 0.1 * h.std_s, (g, h)


# --- read_samples and marker_streams on small bags written here -------------------------
# Recording A: 11 s; the arm still at Q[k] for 3 s, moving 1 s (a quintic), three stills;
# joints at 50 Hz on /joint_states (the six coordinates) and /joints5 (without the elbow);
# the tool (TransformStamped, noise 0.2 mm and 1 mrad per axis) and the base (a constant
# pose, the same noise) at 50 Hz; the base also as one /tf_static message; two probe points
# (PointStamped, m) and the same two as labelled Markers (mm; marker b occluded in 5 single
# messages) at 50 Hz, noise 0.2 mm. Windows average over >= 120 messages (2.42 s or more):
# a mean's 1-sigma is <= 0.2 mm / sqrt(120) = 18 um (1 mrad: 91 urad), the bounds 6 sigma.

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
STILL_Q = np.array([[0.0, -1.5, 1.5, -1.5, -1.5, 0.0], [0.3, -1.2, 1.4, -1.7, -1.4, 0.2],
                    [-0.2, -1.7, 1.2, -1.3, -1.6, -0.3]])
STILL_P = np.array([[1.0, 0.2, 0.8], [1.1, 0.0, 0.9], [0.9, 0.3, 0.7]])
STILL_R = np.array([[0.0, 0.0, 0.1], [0.2, 0.0, 0.3], [0.0, -0.2, -0.1]])
T_WB_STILL = lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, 0.4])),
                           np.array([2.0, -1.0, 0.1]))
PROBE = {"a": np.array([0.05, 0.0, 0.0]), "b": np.array([0.0, -0.04, 0.01])}
POSITION_BOUND, ROTATION_BOUND = 1.1e-4, 5.5e-4  # 6 sigma of a window's mean (above)


def _stills(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values[0]`` moved to ``values[1]`` over 3-4 s and to ``values[2]`` over 7-8 s."""
    from casadi_calib.simulate.lab import smooth_step
    return np.asarray(values[0] + (values[1] - values[0]) * smooth_step(t, 3, 4)[:, None]
                      + (values[2] - values[1]) * smooth_step(t, 7, 8)[:, None])


def _pose(rotvec: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), xyz
    return T


@pytest.fixture(scope="module")
def recording_a(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from casadi_calib.simulate.lab import T0_NS, header, joint_state, tf_msg, write_ros1
    from casadi_calib.simulate.markers import _store
    store = _store()
    ts = store.types
    rng = np.random.default_rng(7)
    out: list[tuple[str, str, int, Any]] = []

    def put(topic: str, kind: str, t_s: float, msg: Any) -> None:
        out.append((topic, kind, T0_NS + round(t_s * 1e9) + 1000, msg))

    def ns(t_s: float) -> int:
        return T0_NS + round(t_s * 1e9)

    t_j = np.arange(0.0, 11.0, 0.02)
    five = [n for n in ARM_JOINTS if n != "elbow_joint"]
    for t, q in zip(t_j, _stills(t_j, STILL_Q), strict=True):
        put("/joint_states", "sensor_msgs/msg/JointState", t,
            joint_state(store, ns(t), ARM_JOINTS, q))
        put("/joints5", "sensor_msgs/msg/JointState", t,
            joint_state(store, ns(t), five, np.delete(q, 2)))
    t_m = np.arange(0.0, 11.0, 0.02)
    Point, Marker = ts["geometry_msgs/msg/Point"], ts["vicon_bridge/msg/Marker"]
    for i, (t, p, r) in enumerate(zip(t_m, _stills(t_m, STILL_P), _stills(t_m, STILL_R),
                                      strict=True)):
        tool = _pose(r + rng.normal(0, 1e-3, 3), p + rng.normal(0, 2e-4, 3))
        put("/vicon/tool/tool", "geometry_msgs/msg/TransformStamped", t,
            tf_msg(store, ns(t), "world", "tool", tool))
        base = T_WB_STILL @ _pose(rng.normal(0, 1e-3, 3), rng.normal(0, 2e-4, 3))
        put("/vicon/base/base", "geometry_msgs/msg/TransformStamped", t,
            tf_msg(store, ns(t), "world", "base", base))
        markers = []
        for name, offset in PROBE.items():
            x = p + offset + rng.normal(0, 2e-4, 3)
            put(f"/probe/{name}", "geometry_msgs/msg/PointStamped", t,
                ts["geometry_msgs/msg/PointStamped"](header=header(store, ns(t), "world"),
                                                     point=Point(x=x[0], y=x[1], z=x[2])))
            mm = 1000.0 * x
            markers.append(Marker(marker_name=name, subject_name="probe", segment_name="probe",
                                  translation=Point(x=mm[0], y=mm[1], z=mm[2]),
                                  occluded=name == "b" and i % 100 == 50))
        put("/vicon/markers", "vicon_bridge/msg/Markers", t, ts["vicon_bridge/msg/Markers"](
            header=header(store, ns(t), "world"), frame_number=i, markers=markers))
    put("/tf_static", "tf2_msgs/msg/TFMessage", 0.0, ts["tf2_msgs/msg/TFMessage"](
        transforms=[tf_msg(store, ns(0.0), "world", "base_link", T_WB_STILL)]))
    path = tmp_path_factory.mktemp("recording_a") / "a.bag"
    write_ros1(path, out, store)
    return path


def _arm_spec(folder: Path, bag: Path, data: str = "", robot: str = "",
              options: str = "", name: str = "arm.toml") -> Any:
    bags = f'bags = ["{bag}"]\n'
    path = folder / name
    path.write_text(
        f'kind = "arm"\n[data]\n{bags}{data}\n[robot]\nurdf = "bundled:mobile_ur10"\n'
        f'arm_base = "arm_base"\nee = "ee"\n{robot}\n[options]\n{options}\n[outputs]\n')
    return load_problem(path)


POSE_DATA = 'joints_topic = "/joint_states"\ntool_topic = "/vicon/tool/tool"\ntime_offset = 0.002'


@pytest.fixture(scope="module")
def ur10() -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"))


def test_read_samples_cuts_a_recording_into_its_still_windows(
        recording_a: Path, tmp_path: Path, ur10: Any) -> None:
    """Three stills: the joints as written (constant in each window: to rounding), the tool's
    mean within 6 sigma of the written pose; result.json's sampling record: the counts of
    messages read, the offset given in the file, no segments, the windows' summary."""
    spec = _arm_spec(tmp_path, recording_a, POSE_DATA)
    record = arm_samples.ReadRecord()
    got = read_samples(spec, ur10, record)
    np.testing.assert_allclose(got.q_a, STILL_Q, rtol=0, atol=1e-12)  # the quintic's sums
    np.testing.assert_allclose(got.T_wt[:, :3, 3], STILL_P, rtol=0, atol=POSITION_BOUND)
    rotvecs = Rotation.from_matrix(got.T_wt[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(rotvecs, STILL_R, rtol=0, atol=ROTATION_BOUND)
    assert got.T_wb is None and got.time_offset_ns == 2_000_000
    sampling = record.done()
    assert (sampling.mode, sampling.samples) == ("static", 3)
    assert sampling.messages_per_source == {"joints": 550, "tool": 550}
    assert sampling.time_offset_s == 0.002 and sampling.time_offset_std_s is None
    assert sampling.time_offset_source == "problem file" and sampling.time_offset_segments == []
    assert sampling.summary == got.summary and got.summary.startswith("3 still stretches")
    assert record.notes == []


def test_fixed_joints_are_held_in_the_model_s_order(
        recording_a: Path, tmp_path: Path, ur10: Any) -> None:
    """``/joints5`` lacks the elbow: ``[robot] joints`` names the five, ``fixed_joints``
    holds the elbow at 1.25 rad; the samples' q has the model's six coordinates in order."""
    data = POSE_DATA.replace("/joint_states", "/joints5")
    five = ", ".join(f'"{n}"' for n in ARM_JOINTS if n != "elbow_joint")
    spec = _arm_spec(tmp_path, recording_a, data,
                     f"joints = [{five}]\nfixed_joints = {{ elbow_joint = 1.25 }}")
    got = read_samples(spec, ur10)
    want = STILL_Q.copy()
    want[:, 2] = 1.25
    np.testing.assert_allclose(got.q_a, want, rtol=0, atol=1e-12)
    assert tuple(got.joint_names) == ARM_JOINTS


def test_an_inverse_tool_pose_is_inverted_before_the_windows(
        recording_a: Path, tmp_path: Path, ur10: Any) -> None:
    """``tool_pose = "inverse"``: each message inverted, the windows' means the written
    poses' inverses (positions ``-R^T p``: the rotation noise times |p| <= 1.4 m adds at
    most 1.4 x 91 um a sigma, so 6 sigma is 0.77 mm)."""
    spec = _arm_spec(tmp_path, recording_a, POSE_DATA + '\ntool_pose = "inverse"')
    got = read_samples(spec, ur10)
    want = np.linalg.inv(np.stack([_pose(r, p) for r, p in zip(STILL_R, STILL_P,
                                                                strict=True)]))
    np.testing.assert_allclose(got.T_wt[:, :3, 3], want[:, :3, 3], rtol=0, atol=8e-4)
    rotvecs = Rotation.from_matrix(got.T_wt[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(rotvecs, Rotation.from_matrix(want[:, :3, :3]).as_rotvec(),
                               rtol=0, atol=ROTATION_BOUND)


def test_a_base_topic_and_a_static_base_tf(recording_a: Path, tmp_path: Path,
                                           ur10: Any) -> None:
    """A base topic: each window's mean base pose (within 6 sigma of the written one), its
    messages counted; a base on /tf_static (one message): that pose for every window, with
    zero covariance."""
    spec = _arm_spec(tmp_path, recording_a, POSE_DATA + '\nbase_topic = "/vicon/base/base"')
    record = arm_samples.ReadRecord()
    got = read_samples(spec, ur10, record)
    assert got.T_wb is not None and got.cov_T_wb is not None
    np.testing.assert_allclose(got.T_wb[:, :3, 3], np.tile(T_WB_STILL[:3, 3], (3, 1)),
                               rtol=0, atol=POSITION_BOUND)
    assert np.all(np.trace(got.cov_T_wb, axis1=1, axis2=2) > 0)
    assert record.done().messages_per_source == {"joints": 550, "tool": 550, "base": 550}
    static = _arm_spec(tmp_path, recording_a,
                       POSE_DATA + '\nbase_tf = { frame = "base_link", reference = "world" }',
                       name="static.toml")
    record = arm_samples.ReadRecord()
    got = read_samples(static, ur10, record)
    assert got.T_wb is not None and got.cov_T_wb is not None
    np.testing.assert_allclose(got.T_wb, np.tile(T_WB_STILL, (3, 1, 1)), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.cov_T_wb, np.zeros((3, 6, 6)))
    assert record.done().messages_per_source == {"joints": 550, "tool": 550, "base": 1}


def test_a_problem_without_recordings_says_how_to_plan_one(
        recording_a: Path, tmp_path: Path, ur10: Any) -> None:
    """A file with ``[plan]`` and no ``[data]`` has no bags (problem_file/spec.py ``_data``):
    one line naming the plan command."""
    spec = replace(_arm_spec(tmp_path, recording_a, POSE_DATA), bags={})
    with pytest.raises(DataError) as err:
        read_samples(spec, ur10)
    assert str(err.value) == (f"{tmp_path / 'arm.toml'}: data: missing: nothing is recorded "
                              "yet (a plan: casadi-calib plan arm.toml --out DIR)")


POINT_DATA = 'joints_topic = "/joint_states"\ntime_offset = 0.0\n'


def test_one_probe_point_is_the_tool_s_position(recording_a: Path, tmp_path: Path,
                                                ur10: Any) -> None:
    """``measurement = "point"`` on a PointStamped topic: the windows' mean points (within 6
    sigma of the written ones), identity rotations, no noise check (points have no
    rotation); the same marker labelled on Markers (mm) by ``tool_marker``."""
    spec = _arm_spec(tmp_path, recording_a, POINT_DATA + 'tool_topic = "/probe/a"',
                     options='measurement = "point"')
    got = read_samples(spec, ur10)
    np.testing.assert_allclose(got.T_wt[:, :3, 3], STILL_P + PROBE["a"], rtol=0,
                               atol=POSITION_BOUND)
    np.testing.assert_allclose(got.T_wt[:, :3, :3], np.tile(np.eye(3), (3, 1, 1)), atol=1e-12)
    labelled = _arm_spec(tmp_path, recording_a,
                         POINT_DATA + 'tool_topic = "/vicon/markers"\ntool_marker = "a"',
                         options='measurement = "point"', name="labelled.toml")
    again = read_samples(labelled, ur10)
    np.testing.assert_allclose(again.T_wt[:, :3, 3], got.T_wt[:, :3, 3], rtol=0, atol=1e-9)


def test_several_probe_points_are_stacked_by_marker(recording_a: Path, tmp_path: Path,
                                                   ur10: Any) -> None:
    """``tool_topics`` (one PointStamped topic a marker) and ``tool_markers`` (labelled on
    Markers): three windows per marker, grouped in the listed order; the occluded messages of
    marker b are a note of the record and a warning."""
    spec = _arm_spec(tmp_path, recording_a,
                     POINT_DATA + 'tool_topics = ["/probe/b", "/probe/a"]',
                     options='measurement = "point"')
    got = read_samples(spec, ur10)
    np.testing.assert_array_equal(got.marker, [0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(got.T_wt[:, :3, 3], np.r_[STILL_P + PROBE["b"],
                                                         STILL_P + PROBE["a"]],
                               rtol=0, atol=POSITION_BOUND)
    assert got.summary.startswith("marker /probe/b: 3 still stretches")
    assert "; marker /probe/a: 3 still stretches" in got.summary
    assert set(got.noise) >= {"marker /probe/b", "marker /probe/a"}
    markers = _arm_spec(tmp_path, recording_a,
                        POINT_DATA + 'tool_topic = "/vicon/markers"\ntool_markers = ["a", "b"]',
                        options='measurement = "point"', name="markers.toml")
    record = arm_samples.ReadRecord()
    with pytest.warns(arm_samples.CalibWarning, match="occluded in 5 of 550") as caught:
        got = read_samples(markers, ur10, record)
    np.testing.assert_array_equal(got.marker, [0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(got.T_wt[3:, :3, 3], STILL_P + PROBE["b"], rtol=0,
                               atol=POSITION_BOUND)
    assert record.notes == [str(w.message) for w in caught]
    assert record.done().messages_per_source["tool"] == 550  # the first marker's stream


def test_a_missing_probe_topic_names_its_key(recording_a: Path, tmp_path: Path,
                                            ur10: Any) -> None:
    spec = _arm_spec(tmp_path, recording_a,
                     POINT_DATA + 'tool_topics = ["/probe/a", "/probe/c"]',
                     options='measurement = "point"')
    with pytest.raises(DataError, match=r"^data\.tool_topics: .*/probe/c"):
        read_samples(spec, ur10)


def test_validation_bags_must_be_a_separate_recording(recording_a: Path, tmp_path: Path,
                                                      ur10: Any) -> None:
    """``validation_bags`` naming a file of ``bags``, or a copy of it (the same receive
    times), refused before any message is read; samples whose stamps overlap the training
    samples' refused by :func:`separate_recording`."""
    same = _arm_spec(tmp_path, recording_a, POSE_DATA + f'\nvalidation_bags = ["{recording_a}"]')
    with pytest.raises(DataError) as err:
        read_samples(same, ur10)
    assert str(err.value) == (
        f"{tmp_path / 'arm.toml'}: data.validation_bags: {recording_a} is also in data.bags: "
        f"a recording cannot validate its own calibration; {arm_samples.SEPARATE}")
    copy = tmp_path / "copy.bag"
    copy.write_bytes(recording_a.read_bytes())
    spec = _arm_spec(tmp_path, recording_a, POSE_DATA + f'\nvalidation_bags = ["{copy}"]')
    with pytest.raises(DataError) as err:
        arm_samples.separate_files(spec)
    assert str(err.value) == (
        f"{tmp_path / 'arm.toml'}: data.validation_bags: recorded 1700000000.000-"
        "1700000010.980 s, overlapping data.bags' 1700000000.000-1700000010.980 s (receive "
        f"times): the same recording or session, already fitted; {arm_samples.SEPARATE}")
    training, other = _part(3, 0.0, None), _part(2, 2.0, None)
    with mock.patch.object(arm_samples, "separate_files", lambda spec: None):
        with pytest.raises(DataError, match=r"its samples span 0\.000-0\.000 s, overlapping "
                           r"the training samples' 0\.000-0\.000 s \(stamps\)"):
            arm_samples.separate_recording(spec, training, other)
        arm_samples.separate_recording(spec, training, _part(2, 3.0, None))


# Recording B: 25 s, twelve 1 s moves between random configurations, 1 s stills between;
# joints and the tool at 50 Hz; the tool noise-free at T_wa T_ae(q(t - tau)) (Pinocchio's
# forward kinematics), tau = 20 ms for t < 12 s and 70 ms after (a clock that jumped).
MOVES, TAU_S = 12, (0.02, 0.07)


def _pinocchio_fk(model: Any) -> Any:
    from casadi_calib.robot.kinematics import pinocchio_pose
    return lambda q: np.stack([np.asarray(pinocchio_pose(model, "ee", x, base="arm_base"))
                               for x in np.atleast_2d(q)])


@pytest.fixture(scope="module")
def recording_b(tmp_path_factory: pytest.TempPathFactory, ur10: Any) -> Path:
    from casadi_calib.simulate.lab import T0_NS, joint_state, smooth_step, tf_msg, write_ros1
    from casadi_calib.simulate.markers import _store
    store = _store()
    rng = np.random.default_rng(1)
    Q = STILL_Q[0] + rng.uniform(-0.4, 0.4, (MOVES + 1, 6))

    def q_at(t: np.ndarray) -> np.ndarray:
        q = np.tile(Q[0], (len(t), 1))
        for k in range(MOVES):
            q += (Q[k + 1] - Q[k]) * smooth_step(t, 1 + 2 * k, 2 + 2 * k)[:, None]
        return q

    t = np.arange(0.0, 2 * MOVES + 1, 0.02)
    T_wa = lie.transform(np.eye(3), np.array([1.0, 2.0, 0.5]))
    tool = T_wa @ _pinocchio_fk(ur10)(q_at(t - np.where(t < MOVES, *TAU_S)))
    out: list[tuple[str, str, int, Any]] = []
    for t_s, q, T in zip(t, q_at(t), tool, strict=True):
        ns = T0_NS + round(t_s * 1e9)
        out.append(("/joint_states", "sensor_msgs/msg/JointState", ns + 1000,
                    joint_state(store, ns, ARM_JOINTS, q)))
        out.append(("/vicon/tool/tool", "geometry_msgs/msg/TransformStamped", ns + 1000,
                    tf_msg(store, ns, "world", "tool", T)))
    path = tmp_path_factory.mktemp("recording_b") / "b.bag"
    write_ros1(path, out, store)
    return path


@pytest.mark.parametrize("forward", [False, True])
def test_an_estimated_clock_offset_that_jumps_is_named(
        recording_b: Path, tmp_path: Path, ur10: Any, forward: bool) -> None:
    """``time_offset = "estimate"``, motion samples: the two halves' offsets (``segment_offsets``
    of the joints' 12 moves, 6 per part) near 20 and 70 ms, a warning and a note naming the
    jump at 12.5 s (midway between the 6th move's end, 12 s, and the 7th's start, 13 s). With
    the forward kinematics (``fk``: the turning of ``T_ae(q)`` against the tool's, the same
    signal here) the halves' offsets are the written ones within 0.1 ms (the grid's phase and
    the parabola's refinement); without it (joint speed against the tool's: different shapes
    along a move) within 3 of their standard errors. The whole recording's offset lies
    between the two, its standard error is the record's."""
    spec = _arm_spec(tmp_path, recording_b, POSE_DATA.replace("0.002", '"estimate"')
                     + '\nsampling = "motion"')
    record = arm_samples.ReadRecord()
    with pytest.warns(arm_samples.CalibWarning, match="the clock offset changes near 12.5 s "
                      r"into the recording \(stamp 1700000012.500000000 s\)") as caught:
        got = read_samples(spec, ur10, record, _pinocchio_fk(ur10) if forward else None)
    sampling = record.done()
    halves = sampling.time_offset_segments
    assert [(h.start_s, h.stop_s) for h in halves] == [(0.0, 12.5), (12.5, 24.98)]
    for half, tau in zip(halves, TAU_S, strict=True):
        assert half.offset_s is not None and half.std_s is not None
        bound = 1e-4 if forward else 3 * half.std_s
        assert abs(half.offset_s - tau) < bound, (half, tau)
    assert TAU_S[0] < sampling.time_offset_s < TAU_S[1]
    assert sampling.time_offset_s == got.time_offset_ns / 1e9
    assert sampling.time_offset_std_s is not None and sampling.time_offset_std_s > 0
    assert sampling.time_offset_source == "estimated" and sampling.mode == "motion"
    message = str(caught[0].message)
    assert message.startswith(f"{recording_b}: topics /joint_states and /vicon/tool/tool: ")
    assert record.notes == [message]


def test_an_inverse_tool_pose_s_given_sigmas_go_through_the_adjoint() -> None:
    """``tool_pose = "inverse"`` with given sigmas: ``Ad(M) diag(sp^2 I, sr^2 I) Ad(M)^T``,
    ``M = T_wt^-1`` (the reported pose), Ad by Pinocchio's action matrix; None otherwise."""
    T = np.stack([_pose(np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.2, 1.1])),
                  _pose(np.array([-0.3, 0.0, 0.2]), np.array([0.0, 0.9, 0.4]))])
    samples = replace(_part(2, 0.0, None), T_wt=T)
    spec: Any = SimpleNamespace(data=SimpleNamespace(tool_pose="inverse"),
                                noise=SimpleNamespace(sigma_position=2e-4, sigma_rotation=3e-3))
    got = arm_samples.hand_tool_covariance(spec, samples)
    S = np.diag([4e-8] * 3 + [9e-6] * 3)
    for T_k, C in zip(T, np.asarray(got), strict=True):
        M = np.linalg.inv(T_k)
        Ad = pin.SE3(M[:3, :3], M[:3, 3]).action
        np.testing.assert_allclose(C, Ad @ S @ Ad.T, rtol=1e-12, atol=1e-20)
    spec.data.tool_pose = "tool"
    assert arm_samples.hand_tool_covariance(spec, samples) is None


class _Solver:
    """Stands in for a calibrator: records each solve's arguments and answers with a result
    whose one correlation is ``found``."""

    def __init__(self, found: Any) -> None:
        self.calls: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
        self.found = found

    def solve(self, *args: Any, **kwargs: Any) -> Any:
        self.calls.append((args, kwargs))
        return SimpleNamespace(result=SimpleNamespace(correlation={"tool": self.found}),
                               T_ba=f"T_ba {len(self.calls)}", T_et=f"T_et {len(self.calls)}")


def _motion_part() -> ArmSamples:
    part = _part(3, 0.0, None)
    return replace(part, windows=np.array([[10**9, 10**9 + 1], [3 * 10**9, 3 * 10**9 + 1],
                                           [4 * 10**9, 4 * 10**9 + 1]]),
                   cov_T_wt=np.stack([np.eye(6)] * 3), marker=np.array([0, 1, 1]))


def test_calibrate_hands_the_samples_and_the_weights_to_the_solver() -> None:
    """Static samples: one solve with the samples' q, poses, covariances and the gate; with
    ``hand``, the given covariance and no base weights; a point calibrator the positions,
    their 3x3 covariances and the markers."""
    samples = _motion_part()
    T_wb, cov_wb = np.stack([np.eye(4)] * 3), np.stack([2 * np.eye(6)] * 3)
    solver = _Solver(None)
    cal, cov_wt, cov_b, record = arm_samples.calibrate(solver, samples, T_wb, cov_wb,
                                                        gate="upper", noise_dof=12.0)
    (args, kwargs), = solver.calls
    assert args[0] is samples.q_a and args[1] is samples.T_wt and record is None
    assert kwargs["gate"] == "upper" and kwargs["initial"] == "closed_form"
    assert kwargs["cov_T_wt"] is samples.cov_T_wt and kwargs["cov_T_wb"] is cov_wb
    assert kwargs["noise_dof"] == 12.0 and kwargs["stamps"] is None and kwargs["T_wb"] is T_wb
    assert cov_wt is samples.cov_T_wt and cov_b is cov_wb and cal.T_ba == "T_ba 1"
    hand = np.stack([3 * np.eye(6)] * 3)
    solver = _Solver(None)
    _, cov_wt, cov_b, _ = arm_samples.calibrate(solver, samples, T_wb, cov_wb, hand=True,
                                                hand_cov=hand)
    assert cov_wt is hand and cov_b is None
    assert solver.calls[0][1]["cov_T_wt"] is hand and solver.calls[0][1]["cov_T_wb"] is None

    class _Point(_Solver):
        pass

    point = _Point(None)
    with mock.patch.object(arm_samples, "PointCalibrator", _Point):
        arm_samples.calibrate(point, samples, T_wb, cov_wb, gate="upper")
    (args, kwargs), = point.calls
    np.testing.assert_array_equal(args[0], samples.q_a)
    np.testing.assert_array_equal(args[1], samples.T_wt[:, :3, 3])
    np.testing.assert_array_equal(kwargs["cov_m"], samples.cov_T_wt[:, :3, :3])
    assert kwargs["gate"] == "upper" and kwargs["marker"] is samples.marker
    assert "initial" not in kwargs


def test_motion_samples_are_solved_twice_with_the_noise_scale_found() -> None:
    """``motion``: a first solve without the gate at the samples' stamps (s from the first)
    finds rho; the covariances are scaled by ``noise_scale(rho)`` for the second, whose
    correlation is the record's; a correlation saturated at the window keeps the white scale
    and is a warning."""
    from casadi_calib.io.sampling import noise_scale
    rho = np.array([1.0, 0.5, 0.2])
    found = SimpleNamespace(rho=rho, saturated=False, window_s=2.0)
    samples = _motion_part()
    solver = _Solver(found)
    T_wb, cov_wb = np.stack([np.eye(4)] * 3), np.stack([2 * np.eye(6)] * 3)
    cal, cov_wt, cov_b, record = arm_samples.calibrate(solver, samples, T_wb, cov_wb,
                                                        motion=True, gate="upper")
    (_, first), (_, second) = solver.calls
    np.testing.assert_array_equal(first["stamps"], [0.0, 2.0, 3.0])
    assert first["gate"] == "off" and second["gate"] == "upper"
    f = noise_scale(rho)
    assert f > 1.0
    np.testing.assert_allclose(second["cov_T_wt"], f * samples.cov_T_wt, rtol=1e-15)
    np.testing.assert_allclose(second["cov_T_wb"], f * cov_wb, rtol=1e-15)
    assert cov_wt is second["cov_T_wt"] and cov_b is second["cov_T_wb"]
    assert cal.T_ba == "T_ba 2"  # the second solve is the result
    assert record is not None and record.found is found
    assert record.noise_scale == round(f, 4) and record.source.startswith("residuals at")
    saturated = SimpleNamespace(rho=rho, saturated=True, window_s=2.5)
    solver = _Solver(saturated)
    with pytest.warns(arm_samples.CalibWarning, match="correlated to the end of the 2.5 s lag"):
        _, cov_wt, _, record = arm_samples.calibrate(solver, samples, T_wb, cov_wb,
                                                     motion=True)
    assert cov_wt is samples.cov_T_wt and record is not None and record.noise_scale == 1.0
    solver = _Solver(found)
    arm_samples.calibrate(solver, samples, T_wb, cov_wb, motion=True, hand=True,
                          hand_cov=samples.cov_T_wt)
    assert len(solver.calls) == 1  # the given sigmas: no first solve, no scale


def _clock_record(**given: Any) -> Any:
    values = {"time_offset_s": 0.03, "time_offset_std_s": 0.002,
              "time_offset_source": "estimated", "time_offset_from_speeds_s": None,
              "time_offset_from_speeds_std_s": None, "time_offset_method": None}
    return SimpleNamespace(**{**values, **given})


def test_the_clock_refined_by_the_fit_replaces_the_speeds_offset() -> None:
    """The fit's correction delta: samples at ``q - q' delta``, the offset + delta (ns), the
    record keeping the speeds' offset and its sigma beside the fit's; the profile's solves
    white (gate off), from the closed form, then from the first solve's T_ba, T_et; the
    speeds' sigma as the profile's step."""
    samples = replace(_motion_part(), time_offset_ns=30_000_000)
    solver = _Solver(None)
    steps: list[float] = []

    def profile(calibrator: Any, q: Any, q_rate: Any, step_s: float, solve: Any) -> ClockFit:
        steps.append(step_s)
        first = solve(q, None)
        solve(q, first)
        return ClockFit(0.004, 0.001, {}, 2, 1.0)

    record = _clock_record()
    with mock.patch.object(arm_samples, "refine_arm", profile):
        got, clock = arm_samples.refine_clock(solver, samples, None, None, record)
    assert steps == [0.002] and clock is not None and clock.delta_s == 0.004
    (_, a), (_, b) = solver.calls
    assert a["initial"] == "closed_form" and b["initial"] == {"T_ba": "T_ba 1", "T_et": "T_et 1"}
    assert a["gate"] == b["gate"] == "off"
    np.testing.assert_allclose(got.q_a, samples.q_a - 0.004 * samples.q_rate, rtol=1e-15)
    assert got.time_offset_ns == 34_000_000
    assert record.time_offset_s == 0.034 and record.time_offset_std_s == 0.001
    assert (record.time_offset_from_speeds_s, record.time_offset_from_speeds_std_s) == (
        0.03, 0.002)
    assert record.time_offset_method == ("fit: the arm's cost profiled over the offset "
                                         "(2 solves), started from the speeds' correlation")
    flat = _clock_record()
    with mock.patch.object(arm_samples, "refine_arm",
                           lambda *a: ClockFit(0.004, None, {}, 3, 0.0)):
        got, clock = arm_samples.refine_clock(solver, samples, None, None, flat)
    assert got is samples and clock is None and flat.time_offset_s == 0.03
    assert flat.time_offset_method == ("speeds' correlation (the fit's cost does not curve "
                                       "with the offset: too little motion)")
    for record in (_clock_record(time_offset_source="problem file"),
                   _clock_record(time_offset_std_s=None)):
        assert arm_samples.refine_clock(solver, samples, None, None, record) == (samples, None)
    assert arm_samples.refine_clock(solver, replace(samples, q_rate=None), None, None,
                                    _clock_record()) == (replace(samples, q_rate=None), None)
    # a measured base: its poses and their covariance weigh the profile's solves; with hand
    # sigmas, the hand covariance of the tool alone (the base's is in it)
    T_wb, cov_T_wb = np.tile(np.eye(4), (3, 1, 1)), np.tile(2e-8 * np.eye(6), (3, 1, 1))
    hand_cov = np.tile(5e-7 * np.eye(6), (3, 1, 1))
    for hand, want_wt, want_wb in ((False, samples.cov_T_wt, cov_T_wb), (True, hand_cov, None)):
        weighed = _Solver(None)
        with mock.patch.object(arm_samples, "refine_arm", profile):
            arm_samples.refine_clock(weighed, samples, T_wb, cov_T_wb, _clock_record(),
                                     hand=hand, hand_cov=hand_cov)
        for _, kwargs in weighed.calls:
            assert kwargs["T_wb"] is T_wb and kwargs["cov_T_wb"] is want_wb
            assert kwargs["cov_T_wt"] is want_wt


def test_a_still_base_s_test_uses_the_base_noise_s_dof() -> None:
    """``base = "still"``: the windows' mean for every window, with the base noise's degrees
    of freedom in the test; the poses as given without a measured base or with hand sigmas."""
    from casadi_calib.calibrations.still_base import still_base
    rng = np.random.default_rng(3)
    cov = np.stack([PER_MESSAGE / 100] * 4)
    T_wb = _perturbed(rng, np.tile(planar_base(np.array([[1.0, 0.5, 0.2]])), (4, 1, 1)), cov)
    samples = replace(_part(4, 0.0, None), noise={"base": SimpleNamespace(dof=40.0)})
    spec: Any = SimpleNamespace(options=SimpleNamespace(base="still"), path=Path("arm.toml"),
                                noise=SimpleNamespace(sigma_position=None, sigma_rotation=None))
    T, C, still = arm_samples.still_base_poses(spec, samples, T_wb, cov)
    want = still_base(T_wb, cov, 40.0)
    assert still is not None and still.noise_dof == 40.0
    np.testing.assert_allclose(T, np.tile(want.T_wv, (4, 1, 1)), atol=1e-15)
    np.testing.assert_array_equal(C, np.zeros((4, 6, 6)))
    assert getattr(still_poses(T_wb, cov, 25.0)[2], "noise_dof", None) == 25.0
    spec.noise.sigma_position = 1e-3
    assert arm_samples.still_base_poses(spec, samples, T_wb, cov)[2] is None



def test_kind_samples_align_the_clocks_as_the_solve_does() -> None:
    """``Kind.samples`` (``check``, a lab's script) once aligned the clocks by the joints'
    speed against the tool's, the solve by the turning speed of ``T_ae(q)``: two offsets (on
    the bundled arm), two sets of samples, and a false clock-jump warning in 4 of 12 simulated
    whole_robot draws. Both now give :func:`rotation_offset` of the end effector's rotations
    by Pinocchio at the joint stamps against the tool's (relative to the base's), to the
    nanosecond, and the same windows' means."""
    from casadi_calib.kinds import kind_named
    from casadi_calib.robot.model import to_pinocchio_q

    spec: Any = load_problem(PROBLEMS / "arm.toml")
    calibrator = arm_calibrator(spec)
    model = calibrator.model
    streams: dict[str, Any] = {}
    read = common.read

    def spy_read(*args: Any, **kwargs: Any) -> Any:
        streams.update(out := read(*args, **kwargs))
        return out

    with mock.patch.object(arm_samples.common, "read", spy_read):
        scripted = kind_named("arm").samples(spec)["arm"]
    solved = read_samples(spec, model, None, calibrator.fk_poses)
    joints = streams["q"]
    data = model.createData()
    ee, base = model.getFrameId(spec.robot.ee), model.getFrameId(spec.robot.arm_base)
    quats = []
    for q in joints.position:
        pin.framesForwardKinematics(model, data, to_pinocchio_q(model, q))
        quats.append(Rotation.from_matrix((data.oMf[base].inverse() * data.oMf[ee]).rotation)
                     .as_quat())
    fk_ae = PoseStream(joints.t_ns, np.zeros((len(joints), 3)), np.array(quats))
    expected_ns, _ = rotation_offset(fk_ae, streams["tool"], streams["base"])
    # the rotations agree to 1e-15 rad; the correlation's refined peak moves by nanoseconds
    assert abs(scripted.time_offset_ns - expected_ns) <= 1000
    assert scripted.time_offset_ns == solved.time_offset_ns
    np.testing.assert_allclose(scripted.q_a, solved.q_a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(scripted.T_wt, solved.T_wt, rtol=0, atol=1e-12)


def test_a_base_without_a_zero_pose_is_an_internal_error_and_the_noise_dof_is_the_least(
        ) -> None:
    """``used_zero_pose`` of a base that exports none (the registry's roles prevent it): the
    package's internal-error line. ``pose_noise_dof``: the smallest of the tool's and each
    marker's degrees of freedom, the base's only when its poses are weighted; inf when no
    noise was estimated."""
    with pytest.raises(CalibError, match=r"^internal error \(please report\): \[uses\] base: "
                       r"the base problem exports no zero pose$"):
        arm_samples.used_zero_pose(BaseExports(status="ok"))

    def dof(value: float) -> Any:
        return SimpleNamespace(dof=value)
    samples: Any = SimpleNamespace(noise={"tool": dof(30.0), "marker a": dof(18.0),
                                          "base": dof(7.0), "joints": dof(2.0)})
    assert arm_samples.pose_noise_dof(samples, with_base=False) == 18.0
    assert arm_samples.pose_noise_dof(samples, with_base=True) == 7.0
    assert arm_samples.pose_noise_dof(SimpleNamespace(noise={}), with_base=True) == math.inf
    assert arm_samples.pose_noise_dof(SimpleNamespace(noise={"base": dof(7.0)}),
                                      with_base=False) == math.inf


def test_messages_sampling_keeps_each_joint_message_with_still_mocap_about_it(
        recording_a: Path, tmp_path: Path, ur10: Any) -> None:
    """``sampling = "messages"`` with ``[data.static] dwell_s = 0.5``: one sample per
    joint-state message whose tool poses within 0.25 s either side are still. Recording A's
    stills are 0-3, 4-7 and 8-11 s (joints at 50 Hz from 0 to 10.98 s): every message at
    least 0.35 s inside a still (its window 0.1 s clear of the move) is a sample, none whose
    window reaches 0.2 s into a move (the quintic has turned the tool by 17 mrad there, far
    above the stillness threshold) is; each sample's q is its message's (to rounding). The
    file's dwell reaches the sampler: with the default 2 s only messages 1 s inside a still
    could be."""
    data = POSE_DATA + '\nsampling = "messages"\n[data.static]\ndwell_s = 0.5\nmin_messages = 10'
    spec = _arm_spec(tmp_path, recording_a, data)
    record = arm_samples.ReadRecord()
    got = read_samples(spec, ur10, record)
    t = np.arange(550) * 0.02
    stills = [(0.0, 3.0), (4.0, 7.0), (8.0, 11.0)]
    inside = np.zeros(550, dtype=bool)
    for lo, hi in stills:
        inside |= (t >= lo + 0.35) & (t <= hi - 0.35)
    reaches_move = np.zeros(550, dtype=bool)
    for lo, hi in [(3.0, 4.0), (7.0, 8.0)]:
        reaches_move |= (t + 0.25 >= lo + 0.2) & (t - 0.25 <= hi - 0.2)
    q_true = _stills(t, STILL_Q)
    # each sample's window is its message's stamp -+ 0.25 s (stop exclusive): its index
    from casadi_calib.simulate.lab import T0_NS
    assert np.all(got.windows[:, 1] - got.windows[:, 0] == 500_000_001)
    index = np.rint((got.windows[:, 0] + 250_000_000 - T0_NS) / 2e7).astype(int)
    np.testing.assert_allclose(got.q_a, q_true[index], rtol=0, atol=1e-12)
    assert set(np.flatnonzero(inside)) <= set(index)
    assert not set(np.flatnonzero(reaches_move)) & set(index)
    assert int(inside.sum()) > 300  # the default dwell's 1 s margin would leave ~150
    sampling = record.done()
    assert (sampling.mode, sampling.samples) == ("messages", len(got.q_a))

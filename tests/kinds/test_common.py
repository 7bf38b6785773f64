"""kinds/common.py: what the kinds share, each against numbers and text worked out by hand:
the summary line's pieces (mm, deg, the clock, the correlation), result.json's residual RMS,
the noise's source and the refusal of constant poses, the declared pose as a matrix."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import ZeroPose
from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.errors import CalibWarning, DataError
from casadi_calib.io import JointTopic, PoseTopic
from casadi_calib.kinds import common
from casadi_calib.kinds.common import PoseNoise
from casadi_calib.outputs.calibration_files import vicon_zero_pose_yaml
from casadi_calib.outputs.launch import vicon_zero_pose_launch_document
from casadi_calib.problem_file.declarations import REQUIRED
from casadi_calib.records.estimates import ScalarEstimate, VectorEstimate, ZeroPoseEstimate
from casadi_calib.records.frames import ZeroPoseFrame
from casadi_calib.records.recording import (
    CorrelationRecord,
    OffsetSegment,
    SamplingRecord,
    TimeOffsetRecord,
)
from casadi_calib.records.solved import Solved


def test_the_summary_line_s_estimates_in_mm_and_deg() -> None:
    """0.01 rad = 0.5730 deg; 1-sigma None reads inf."""
    assert common.headline_yaw(None) == [] and common.headline_centre(None) == []
    assert common.headline_zero_pose(None) == []
    assert common.headline_yaw(ScalarEstimate(0.01, 0.002, "rad")) == [
        "theta_vb 0.5730 ± 0.1146 deg"]
    assert common.headline_yaw(ScalarEstimate(-0.5, None, "rad")) == [
        "theta_vb -28.6479 ± inf deg"]
    centre = VectorEstimate(("x", "y", "z"), (0.0123, -0.0456, 9.0), (1.5e-4, None, 1.0), "m")
    assert common.headline_centre(centre) == ["r_v_bv x,y +12.30, -45.60 ± 0.15/inf mm"]
    zero = ZeroPoseEstimate((1.0, -0.25, 0.00004), (0.0, 0.0, 0.0, 1.0), (None,) * 6)
    assert common.headline_zero_pose(zero) == ["zero pose xyz [+1000.0, -250.0, +0.0] mm"]


def _record(mode: str, source: str, std: float | None) -> SamplingRecord:
    return SamplingRecord(mode, 12, {"joints": 100}, 0.0021, std, source,
                          [OffsetSegment(0.0, 9.0, 0.0021, None)], "12 samples")


def test_the_summary_line_s_sampling() -> None:
    """A static recording with a given offset adds nothing; the estimated clock in ms with
    its 1-sigma when known; rho = (1, 0.5, 0.25) every 10 ms: g = 2.5, sqrt(g) = 1.5811,
    kappa = 1 + 2 (0.25 + 0.0625) = 1.625, over 2 lags = 20 ms."""
    assert common.sampling_headline({"a": _record("static", "problem file", None)}) == []
    assert common.sampling_headline({"a": _record("static", "estimated", 0.0005)}) == [
        "clock +2.10 ± 0.50 ms"]
    motion = _record("motion", "estimated", None)
    motion.correlation = CorrelationRecord(SampleCorrelation(np.array([1.0, 0.5, 0.25]), 0.01),
                                           1.0, "residuals")
    white = _record("messages", "problem file", None)
    white.correlation = CorrelationRecord(SampleCorrelation(np.array([1.0]), 0.01), 1.0, "x")
    assert common.sampling_headline({"a": motion, "b": white}) == [
        "motion: 12 samples",
        "noise correlated over 20 ms: g 2.5 (1-sigma x1.58), kappa 1.62",
        "clock +2.10 ms", "messages: 12 samples"]


def _term(components: tuple[str, ...], raw: list[list[float]], mask: list[bool]) -> Any:
    return SimpleNamespace(components=components, raw_after=np.array(raw), mask=np.array(mask))


def test_residual_rms_is_over_the_kept_samples_of_every_term() -> None:
    """Position norms^2 of the kept samples 25e-6, 1e-6 (term a) and 100e-6, 0 (term b):
    RMS sqrt(126e-6 / 4) = 5.6125 mm; rotations 0.01, 0.02 rad (term a only): RMS
    sqrt(2.5e-4) rad = 0.90593 deg; a term of other components counts for neither."""
    a = _term(("x", "y", "z", "rx", "ry", "rz"),
              [[3e-3, 4e-3, 0.0, 0.01, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
               [0.0, 0.0, 1e-3, 0.0, 0.02, 0.0]], [True, False, True])
    b = _term(("y", "x"), [[8e-3, 6e-3], [0.0, 0.0]], [True, True])
    force = _term(("fx",), [[5.0]], [True])
    result: Any = SimpleNamespace(residuals={"a": a, "b": b, "f": force})
    got = common.residual_rms(result)
    assert list(got) == ["residual_rms_mm", "residual_rms_deg"]
    assert got["residual_rms_mm"] == pytest.approx(1e3 * math.sqrt(126e-6 / 4), rel=1e-12)
    assert got["residual_rms_deg"] == pytest.approx(math.degrees(math.sqrt(2.5e-4)), rel=1e-12)
    assert common.residual_rms(SimpleNamespace(residuals={"f": force})) == {
        "residual_rms_mm": None, "residual_rms_deg": None}


def test_a_declared_pose_is_its_matrix() -> None:
    quat = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_quat()  # x, y, z, w
    T = common.pose_matrix(((0.5, -1.0, 2.0), tuple(quat)))
    np.testing.assert_allclose(T[:3, :3], Rotation.from_quat(quat).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0.5, -1.0, 2.0], rtol=0, atol=0)
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(common.pose_matrix(None), np.eye(4))


def _noise(**sigmas: float | None) -> Any:
    return SimpleNamespace(noise=SimpleNamespace(**{"sigma_position": None,
                                                    "sigma_rotation": None, **sigmas}),
                           path=Path("p.toml"))


def test_the_pose_sigmas_given_and_their_fallbacks() -> None:
    assert not common.hand_noise(_noise())
    assert common.hand_noise(_noise(sigma_rotation=1e-3))
    assert common.hand_noise(_noise(sigma_position=1e-4))
    assert common.pose_sigmas(_noise()) == (5e-4, 1e-3)
    assert common.pose_sigmas(_noise(sigma_position=2e-4, sigma_rotation=3e-3)) == (2e-4, 3e-3)


def _estimate(sd: list[float], corr: float = 0.0) -> Any:
    cov = np.diag(np.square(sd))
    cov[0, 1] = cov[1, 0] = corr * sd[0] * sd[1]
    return SimpleNamespace(cov=cov, labels=("x", "y", "z"), n=np.array([30, 40]))


def test_constant_poses_are_refused_unless_the_file_gives_the_noise() -> None:
    """A component below 1e-9 never changes; a covariance without a Cholesky factor (x and y
    perfectly correlated) moves together; the error names the topic and the file."""
    stream: Any = SimpleNamespace(topic="/vicon/tool/tool", source="rec.bag")
    spec = _noise()
    common.require_noise(spec, _estimate([1e-4, 2e-4, 3e-4]), "the tool", stream)
    common.require_noise(spec, SimpleNamespace(cov=np.full((3, 3), np.nan), labels=("x", "y", "z"),
                                               n=np.array([])), "the tool", stream)
    common.require_noise(_noise(sigma_position=1e-4), _estimate([0.0, 0.0, 0.0]), "t", stream)
    with pytest.raises(DataError) as err:
        common.require_noise(spec, _estimate([1e-4, 5e-10, 0.0]), "the tool", stream)
    assert str(err.value) == (
        "p.toml: the tool: topic /vicon/tool/tool in rec.bag: the messages averaged into each "
        "of the 2 samples are all the same (its y, z never change): a logged table of poses "
        "replayed, or a driver repeating its last value; no noise to estimate from the data: "
        "give [noise] sigma_position (m) and sigma_rotation (rad), the noise of one sample")
    with pytest.raises(DataError, match=r"topic \? in the recording: .* \(its components move "
                       r"together\)"):
        common.require_noise(spec, _estimate([1e-4, 2e-4, 3e-4], corr=1.0), "the tool",
                             SimpleNamespace())


def test_a_topic_key_says_what_is_missing() -> None:
    key = common.topic("tool_topic", ("a/msg/B",), True, "the tool")
    assert (key.name, key.default, key.missing, key.doc_default) == (
        "tool_topic", REQUIRED, "the topic name", None)
    optional = common.topic("tool_topic", ("a/msg/B",), False, "the tool")
    assert (optional.default, optional.missing, optional.doc_default) == (
        None, "the topic name", "none")


def test_the_noise_s_source_is_the_file_when_it_gives_a_sigma() -> None:
    given = SimpleNamespace(noise=PoseNoise("squared", 1.0, "two-sided", 2e-4, None))
    record = common.noise_record(given, {"tool": {"dof": 3.0}})
    assert record.to_json()["given"] == {"sigma_position": 2e-4}
    assert record.source == "problem file"
    assert common.given_sigmas(PoseNoise("squared", 1.0, "two-sided", None, 1e-3)) == {
        "sigma_rotation": 1e-3}
    none = SimpleNamespace(noise=PoseNoise("squared", 1.0, "two-sided", None, None))
    assert common.noise_record(none, {}).source == "data"


class _Recording:
    """Stands in for io.bags.Recording: what it was asked, the streams and notes it gives."""

    asked: list[tuple[Any, ...]] = []  # noqa: RUF012  (a test's record)

    def __init__(self, paths: Any) -> None:
        self.paths, self.notes = paths, ["dropped 2 messages of /joints"]

    def __enter__(self) -> _Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def read(self, requests: dict[str, Any], *, stamp: Any, stamps: str) -> Any:
        _Recording.asked.append((self.paths, requests, stamp, stamps))
        return {name: f"stream of {name}" for name in requests}


def test_the_base_s_recording_is_read_with_its_joints_and_notes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(common, "Recording", _Recording)
    _Recording.asked.clear()
    spec: Any = SimpleNamespace(
        topics={"base_topic": "/vicon/base", "joints_topic": "/joints", "stamp": "header"},
        data=SimpleNamespace(stamps="repair"), bags={"bags": ["a.bag"]})
    with pytest.warns(CalibWarning, match="dropped 2 messages of /joints"):
        streams = common.read_base(spec, "bags")
    assert streams == {"base": "stream of base", "q": "stream of q"}
    ((paths, requests, stamp, stamps),) = _Recording.asked
    assert (paths, stamp, stamps) == (["a.bag"], "header", "repair")
    assert requests == {"base": PoseTopic("/vicon/base"), "q": JointTopic("/joints")}
    notes: list[str] = []
    with pytest.warns(CalibWarning):
        common.read(spec, "bags", {"base": PoseTopic("/vicon/base")}, notes)
    assert notes == ["dropped 2 messages of /joints"]


def test_the_static_config_and_the_time_offset_record() -> None:
    config = common.static_config(SimpleNamespace(static={"min_messages": 30.0, "span_s": 0.5}))
    assert config.min_messages == 30 and type(config.min_messages) is int
    assert config.span_s == 0.5
    for given, estimated in (("estimate", True), (0.0, False)):
        solved = Solved(SimpleNamespace(time_offset=given))
        common.record_time_offset(solved, "arm", SimpleNamespace(time_offset_ns=-4_000_000))
        assert solved.time_offsets["arm"] == TimeOffsetRecord(-0.004, estimated)


def test_a_zero_pose_is_written_for_its_subject_and_segment(tmp_path: Path) -> None:
    """Both files for the named subject and segment, the frame entry, and the estimate: the
    position, the quaternion (scipy's, sign fixed by w > 0) and the sqrt of the covariance's
    diagonal, or six None when the covariance is not known."""
    C = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = C, [0.5, -1.0, 0.02]
    zero = ZeroPose(T, np.diag([1e-6, 4e-6, 9e-6, 1e-4, 4e-4, 9e-4]))
    names = SimpleNamespace(vicon_subject="robot", vicon_segment="chassis")
    spec: Any = SimpleNamespace(output_options=names,
                                outputs=("zero_pose.yaml", "zero_pose.launch"))
    solved = Solved(spec)
    estimate = common.add_zero_pose(solved, zero)
    assert solved.write(tmp_path) == (["zero_pose.yaml", "zero_pose.launch"], {})
    assert (tmp_path / "zero_pose.yaml").read_text() == vicon_zero_pose_yaml(
        zero, "robot", "chassis")
    assert (tmp_path / "zero_pose.launch").read_text() == vicon_zero_pose_launch_document(
        zero, "robot", "chassis")
    assert solved.frames["zero_pose"] == ZeroPoseFrame(
        "vicon_bridge's zero pose T_wv^0 of robot/chassis (note sec. 2)", "robot", "chassis")
    assert estimate.position == (0.5, -1.0, 0.02)
    quat = Rotation.from_matrix(C).as_quat()
    np.testing.assert_allclose(estimate.orientation_xyzw, quat * np.sign(quat[3]), atol=1e-15)
    assert estimate.std == pytest.approx((1e-3, 2e-3, 3e-3, 1e-2, 2e-2, 3e-2), rel=1e-12)
    unknown = common.add_zero_pose(Solved(spec), zero, std_known=False)
    assert unknown.std == (None,) * 6

"""Base drives from a Vicon-only recording: split at gaps and stops, never joined; a base that
does not drive is an error. Poses are generated in the test (100 Hz, 0.5 mm / 1 mrad noise)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.base_yaw import calibrate_base_yaw
from casadi_calib.errors import CalibWarning, DataError, FitQualityWarning
from casadi_calib.io import JointStream, PoseStream, base_drive_samples

SP, SR = 5e-4, 1e-3
RATE = 100.0
THETA_VB = 0.07
T_BV = lie.se3_inverse(
    lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, THETA_VB])), np.array([0.1, -0.05, 0.3]))
)


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    return lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, yaw])), np.array([x, y, 0.0]))


class Track:
    """A base trajectory in pieces: holds, straight drives along the base's x, gaps."""

    def __init__(self, x: float, y: float, psi: float) -> None:
        self.x, self.y, self.psi = x, y, psi
        self.t: list[float] = []
        self.T: list[np.ndarray] = []
        self.now = 0.0

    def hold(self, seconds: float) -> Track:
        for _ in range(int(seconds * RATE)):
            self._emit()
        return self

    def drive(self, metres: float, seconds: float) -> Track:
        x0, y0 = self.x, self.y
        n = int(seconds * RATE)
        for i in range(1, n + 1):
            s = metres * (1 - np.cos(np.pi * i / n)) / 2  # smooth start and stop
            self.x, self.y = x0 + s * np.cos(self.psi), y0 + s * np.sin(self.psi)
            self._emit()
        return self

    def gap(self, seconds: float, dx: float, dy: float, dpsi: float = 0.0) -> Track:
        """Nothing recorded for ``seconds``; the next run starts elsewhere."""
        self.now += seconds
        self.x, self.y, self.psi = self.x + dx, self.y + dy, self.psi + dpsi
        return self

    def _emit(self) -> None:
        self.t.append(self.now)
        self.T.append(planar(self.x, self.y, self.psi) @ T_BV)
        self.now += 1.0 / RATE

    def stream(self, rng: np.random.Generator) -> PoseStream:
        T = np.array(self.T)
        C = T[:, :3, :3] @ lie.so3_exp(SR * rng.normal(size=(len(T), 3)))
        return PoseStream(
            np.round(np.array(self.t) * 1e9).astype(np.int64),
            T[:, :3, 3] + SP * rng.normal(size=(len(T), 3)),
            lie.rotation_to_quat_xyzw(C),
            topic="/vicon/base/base",
            source="generated",
        )


def test_vicon_only_drives_and_a_gap_splits_the_leg() -> None:
    rng = np.random.default_rng(90)
    track = Track(0.0, 0.0, 0.3).hold(5).drive(1.0, 4).hold(5).drive(0.6, 3)
    # The recording stops and a second run is appended: the base was moved 0.4 m sideways.
    track.gap(3.0, -0.4 * np.sin(0.3), 0.4 * np.cos(0.3)).drive(0.6, 3).hold(5)
    samples = base_drive_samples(track.stream(rng))
    assert samples.joint_names == () and samples.q.shape == (samples.t_ns.size, 0)
    assert len(samples.windows) == 3 and samples.drive_legs == (0, 1, 1)
    assert "1 splits at gaps or stops" in samples.summary
    first, before_gap, after_gap = samples.drives
    np.testing.assert_array_equal(first[0], samples.static.T[0])
    np.testing.assert_array_equal(before_gap[0], samples.static.T[1])
    np.testing.assert_array_equal(after_gap[-1], samples.static.T[2])
    # no drive spans the gap: the last pose before it and the first after it are apart
    assert np.linalg.norm(before_gap[-1, :2, 3] - after_gap[0, :2, 3]) > 0.3
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibWarning)
        yaw = calibrate_base_yaw(list(samples.drives))
    assert abs(yaw.theta_vb - THETA_VB) < 4 * yaw.std and yaw.result.status == "ok"
    # Joined across the gap (what a leg between stops would give), the fit is suspect.
    joined = [first, np.concatenate([before_gap, after_gap])]
    with pytest.warns(FitQualityWarning):
        assert calibrate_base_yaw(joined).result.status == "suspect"


def test_a_short_stop_inside_a_leg_splits_it() -> None:
    rng = np.random.default_rng(91)
    track = Track(1.0, 2.0, -1.0).hold(5).drive(0.8, 3).hold(1.0).drive(0.8, 3).hold(5)
    samples = base_drive_samples(track.stream(rng))
    assert len(samples.windows) == 2 and samples.drive_legs == (0, 0)
    a, b = samples.drives
    np.testing.assert_array_equal(a[0], samples.static.T[0])
    np.testing.assert_array_equal(b[-1], samples.static.T[1])
    yaw = calibrate_base_yaw(list(samples.drives))
    assert abs(yaw.theta_vb - THETA_VB) < 4 * yaw.std


def test_a_base_that_does_not_drive_is_an_error() -> None:
    rng = np.random.default_rng(92)
    nudge = Track(0.0, 0.0, 0.0).hold(5).drive(0.008, 0.5).hold(5)  # 8 mm, quickly
    with pytest.raises(DataError, match=r"the base does not drive: .* moves [\d.]+ mm"):
        base_drive_samples(nudge.stream(rng))
    track = Track(0.0, 0.0, 0.0).hold(5).drive(0.004, 2).hold(5)  # 4 mm, too slow to see
    with pytest.raises(DataError, match=r"1 static windows found, 2 needed.*does not drive"):
        base_drive_samples(track.stream(rng))
    with pytest.raises(DataError, match="estimating a time offset needs a joint-state stream"):
        base_drive_samples(track.stream(rng), time_offset_ns="estimate")


def test_short_stops_name_the_dwell_they_allow() -> None:
    """A drive recording whose stops last 1.6 s (issue 27: a lab's 1.1 s stops): no window with
    the default 2 s dwell, whatever the settling (issue 33: a margin of 0.5 s at most); the
    error names the dwell_s the stops allow (at least the 21 messages of min_messages, at most
    a stop less the 0.5 s margin), and the samples come out with it."""
    from casadi_calib.io import StaticConfig

    rng = np.random.default_rng(94)
    track = Track(0.0, 0.0, 0.2).hold(1.6).drive(1.0, 4).hold(1.6).drive(0.8, 3).hold(1.6)
    stream = track.stream(rng)
    with pytest.raises(DataError, match=r"0 static windows found, 2 needed") as err:
        base_drive_samples(stream)
    found = re.search(r"allow \[data\.static\] dwell_s = ([\d.]+) \(with settle_s = 0.5\)",
                      str(err.value))
    assert found, str(err.value)
    dwell = float(found.group(1))
    assert 0.21 <= dwell <= 1.6 - 0.5
    samples = base_drive_samples(stream, config=StaticConfig(dwell_s=dwell))
    assert len(samples.windows) >= 2 and len(samples.drives) >= 1


def test_wheels_turning_under_a_still_base_is_not_a_drive() -> None:
    """The joints (wheels, 10 Hz) move between the stops, the Vicon base does not."""
    rng = np.random.default_rng(93)
    base = Track(0.0, 0.0, 0.0).hold(15).stream(rng)
    t = np.arange(0, 15, 0.1)
    wheel = np.clip(t - 5.0, 0.0, 4.0)  # turning from 5 s to 9 s
    joints = JointStream(
        np.round(t * 1e9).astype(np.int64), ("wheel",), wheel[:, None], topic="/joint_states"
    )
    with pytest.raises(DataError, match=r"the base does not drive.*check the mocap stream"):
        base_drive_samples(base, joints)
    # A real drive with 10 Hz joint states is one drive, not split at every joint stamp.
    moving = Track(0.0, 0.0, 0.0).hold(5).drive(1.0, 4).hold(6)
    samples = base_drive_samples(moving.stream(rng), joints)
    assert len(samples.drives) == 1 and samples.q.shape[1] == 1


def test_drive_covariances_are_the_windows_and_the_interpolated_messages() -> None:
    """Joint stamps (10 Hz) halfway between mocap messages (100 Hz): each moving pose is
    interpolated at u = 1/2, whose variance is ``(1 - u)^2 + u^2 + 2 u (1 - u) rho_1 =
    (1 + rho_1) / 2`` of a message's, times the noise's inefficiency at 0.1 s spacing; a
    drive's ends are the windows' means with their own covariance."""
    from casadi_calib.io import drive_covariances

    rng = np.random.default_rng(95)
    base = Track(0.0, 0.0, 0.0).hold(5).drive(1.0, 4).hold(6).stream(rng)
    t = np.arange(0, 15, 0.1) + 0.005
    wheel = np.clip(t - 5.0, 0.0, 4.0)  # turning while the base drives, from 5 s to 9 s
    joints = JointStream(np.round(t * 1e9).astype(np.int64), ("wheel",), wheel[:, None],
                         topic="/joint_states")
    samples = base_drive_samples(base, joints)
    np.testing.assert_allclose(samples.u, 0.5, atol=1e-6)
    (drive,) = samples.drives
    (cov,) = drive_covariances(samples)
    noise = samples.static.noise
    assert noise.rho.size > 1
    moving = noise.cov * noise.inefficiency_at(0.1) * (1.0 + float(noise.rho[1])) / 2.0
    assert cov.shape == (len(drive), 6, 6) == (samples.t_ns.size + 2, 6, 6)
    np.testing.assert_allclose(cov[0], samples.static.cov_of_mean[0], rtol=1e-12)
    np.testing.assert_allclose(cov[-1], samples.static.cov_of_mean[1], rtol=1e-12)
    # u is 1/2 to 1e-6 (stamps rounded to ns); the factor's derivative in u is 0 there
    np.testing.assert_allclose(cov[1:-1], np.broadcast_to(moving, (len(drive) - 2, 6, 6)),
                               rtol=1e-9)


def test_the_no_drive_error_says_how_far_the_base_moved() -> None:
    rng = np.random.default_rng(92)
    nudge = Track(0.0, 0.0, 0.0).hold(5).drive(0.008, 0.5).hold(5)  # 8 mm, quickly
    with pytest.raises(DataError) as info:
        base_drive_samples(nudge.stream(rng))
    message = str(info.value)
    assert message.endswith("less than 20 sigma of the position noise (10.0 mm); record "
                            "straight drives of the base between stops")
    found = re.search(r"the longest drive between stops moves ([\d.]+) mm", message)
    assert found and 6.0 < float(found.group(1)) < 10.0, message  # 8 mm, 0.5 mm noise


def test_the_summary_adds_the_splits_to_the_windows() -> None:
    rng = np.random.default_rng(91)
    track = Track(1.0, 2.0, -1.0).hold(5).drive(0.8, 3).hold(1.0).drive(0.8, 3).hold(5)
    samples = base_drive_samples(track.stream(rng))
    windows, splits = samples.summary.split("; 2 drives in 1 legs")
    assert windows.startswith("3 still stretches between motions") and splits == (
        " (1 splits at gaps or stops, 0 drives too short)")


def test_two_short_stops_make_three_drives_of_every_sample() -> None:
    rng = np.random.default_rng(96)
    track = (Track(0.0, 0.0, 0.5).hold(5).drive(0.8, 3).hold(1.0).drive(0.8, 3).hold(1.0)
             .drive(0.8, 3).hold(5))
    samples = base_drive_samples(track.stream(rng))
    assert len(samples.windows) == 2 and samples.drive_legs == (0, 0, 0)
    for d in range(3):  # no sample of a drive left out: its stamps 10 ms apart throughout
        assert set(np.diff(samples.t_ns[samples.leg == d]).tolist()) == {10_000_000}
    for d in (0, 1):  # and each 1 s stop's still samples in none
        gap = samples.t_ns[samples.leg == d + 1][0] - samples.t_ns[samples.leg == d][-1]
        assert gap > 300_000_000


def test_a_drive_too_short_is_rejected_with_its_span() -> None:
    rng = np.random.default_rng(97)
    track = Track(0.0, 0.0, 0.0).hold(5).drive(1.0, 4).hold(5).drive(0.008, 0.5).hold(5)
    stream = track.stream(rng)
    samples = base_drive_samples(stream)
    assert len(samples.windows) == 3 and samples.drive_legs == (0,)
    short = samples.rejected[-1]
    assert short.reason.startswith("drive of leg 1 moves ")
    assert short.reason.endswith(" mm (< 20 sigma = 10.0 mm)")
    # the leg's samples, from the stop of window 1 to the start of window 2 (exclusive)
    (_, stop_1), (start_2, _) = samples.windows[1], samples.windows[2]
    inside = stream.t_ns[(stream.t_ns >= stop_1) & (stream.t_ns < start_2)]
    assert (short.start_ns, short.stop_ns) == (int(inside[0]), int(inside[-1]))

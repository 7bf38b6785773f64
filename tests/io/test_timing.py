"""Interpolation (slerp, no extrapolation), clock-offset estimation, SE(3) means."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.io import (
    JointStream,
    PoseStream,
    estimate_time_offset,
    interpolate_joints,
    interpolate_poses,
    se3_mean,
)
from casadi_calib.io.timing import (
    CUBIC_CHUNK,
    _cubic_pairs,
    _Hermite,
    fft_size,
    grid_speed,
    lag_correlation,
)

T0 = 1_700_000_000_000_000_000


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    return np.column_stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)])


def test_slerp_follows_a_constant_rate_rotation_and_never_extrapolates() -> None:
    t = T0 + np.arange(0, 11) * 100_000_000
    yaw = 0.3 * np.arange(11)
    poses = PoseStream(t, np.column_stack([np.arange(11.0), 0 * yaw, 0 * yaw]), yaw_quat(yaw))
    query = T0 + np.array([-1, 0, 50_000_000, 333_000_000, 1_000_000_000, 1_000_000_001])
    out, valid = interpolate_poses(poses, query)
    assert valid.tolist() == [False, True, True, True, True, False]
    expected = 0.3 * (query[valid] - T0) / 100_000_000
    np.testing.assert_allclose(out.quat_xyzw, yaw_quat(expected), atol=1e-12)
    np.testing.assert_allclose(out.position[:, 0], (query[valid] - T0) / 100_000_000, atol=1e-12)


def test_slerp_takes_the_short_arc_across_the_quaternion_sign() -> None:
    t = T0 + np.array([0, 1_000_000_000])
    q = yaw_quat(np.array([0.1, 0.3]))
    q[1] *= -1  # same rotation, other hemisphere
    out, _ = interpolate_poses(PoseStream(t, np.zeros((2, 3)), q), T0 + np.array([500_000_000]))
    angle = 2 * np.arctan2(out.quat_xyzw[0, 2], out.quat_xyzw[0, 3])
    assert angle == pytest.approx(0.2, abs=1e-12) or angle == pytest.approx(0.2 - 2 * np.pi)


def test_no_interpolation_across_a_gap() -> None:
    t = T0 + np.array([0, 10, 20, 500, 510]) * 1_000_000
    poses = PoseStream(t, np.zeros((5, 3)), yaw_quat(np.zeros(5)))
    query = T0 + np.array([5, 15, 100, 505]) * 1_000_000
    _, valid = interpolate_poses(poses, query, max_gap_ns=50_000_000)
    assert valid.tolist() == [True, True, False, True]
    joints = JointStream(t, ("a",), np.arange(5.0)[:, None])
    out, valid = interpolate_joints(joints, query, max_gap_ns=50_000_000)
    np.testing.assert_allclose(out.position[:, 0], [0.5, 1.5, 3.5])
    assert out.t_ns.tolist() == query[valid].tolist()


def test_time_offset_recovered_from_motion() -> None:
    rng = np.random.default_rng(4)
    offset_s = 0.0137

    def motion(t: np.ndarray) -> np.ndarray:
        return np.where(np.sin(0.7 * t) > 0, np.sin(0.7 * t) ** 2, 0.0) * np.cos(1.3 * t)

    tj = np.arange(0, 40, 1 / 125)
    tv = np.arange(0, 40, 1 / 200)
    joints = JointStream(
        T0 + (tj * 1e9).astype(np.int64),
        ("a",),
        motion(tj)[:, None] + rng.normal(0, 1e-5, (tj.size, 1)),
    )
    yaw = motion(tv)
    position = np.column_stack([yaw, 0 * yaw, 0 * yaw]) + rng.normal(0, 3e-4, (tv.size, 3))
    poses = PoseStream(T0 + ((tv + offset_s) * 1e9).astype(np.int64), position, yaw_quat(yaw))
    estimate = estimate_time_offset(joints, poses)
    # grid 1 ms with parabolic refinement; the signals are sampled every 5-8 ms
    assert estimate / 1e9 == pytest.approx(offset_s, abs=1e-3)


@pytest.mark.parametrize("jump_s", [0.0, 0.08])
def test_segments_name_where_the_clock_jumps(jump_s: float) -> None:
    """The mocap stamps 80 ms later from 23 s on (the clock of issue 27 jumped by 0.3 s): the
    offset of each part (at least 6 moves each, cut between moves) is its own; the parts not
    holding the jump give 13.7 and 93.7 ms within 5 of their sigmas (and the 1 ms grid), and
    the warning names a time within one part of 23 s. A constant offset gives no warning."""
    from casadi_calib.io.timing import offset_change, segment_offsets, time_offset

    rng = np.random.default_rng(5)
    offset_s, at_s = 0.0137, 23.0

    def motion(t: np.ndarray) -> np.ndarray:
        return np.where(np.sin(0.7 * t) > 0, np.sin(0.7 * t) ** 2, 0.0) * np.cos(1.3 * t)

    tj = np.arange(0, 40, 1 / 125)
    tv = np.arange(0, 40, 1 / 200)
    joints = JointStream(T0 + (tj * 1e9).astype(np.int64), ("a",),
                         motion(tj)[:, None] + rng.normal(0, 1e-5, (tj.size, 1)))
    yaw = motion(tv)
    position = np.column_stack([yaw, 0 * yaw, 0 * yaw]) + rng.normal(0, 3e-4, (tv.size, 3))
    late = offset_s + np.where(tv >= at_s, jump_s, 0.0)
    poses = PoseStream(T0 + ((tv + late) * 1e9).astype(np.int64), position, yaw_quat(yaw))

    def estimate(lo: int, hi: int) -> tuple[int, float | None]:
        return time_offset(joints.between(lo, hi), poses.between(lo, hi))

    segments = segment_offsets(estimate, joints, int(joints.t_ns[0]), int(joints.t_ns[-1]))
    assert len(segments) >= 2
    width = max(g.stop_ns - g.start_ns for g in segments) / 1e9
    for g in segments:
        lo, hi = (g.start_ns - T0) / 1e9, (g.stop_ns - T0) / 1e9
        assert g.offset_ns is not None and g.std_s is not None, g
        if lo < at_s < hi and jump_s:
            continue  # the part holding the jump mixes both offsets
        truth = offset_s + (jump_s if lo >= at_s else 0.0)
        assert abs(g.offset_ns / 1e9 - truth) < 5 * g.std_s + 1e-3, (lo, hi, g)
    change = offset_change(segments, T0)
    if not jump_s:
        assert change is None
        return
    assert change is not None
    import re

    found = re.search(r"the clock offset changes near ([\d.]+) s into the recording", change)
    assert found, change
    assert abs(float(found.group(1)) - at_s) <= width, change
    assert change.endswith(
        "sigma apart); one offset cannot align both parts: a mocap clock that jumped (a "
        "restarted driver, a time sync)? Record again, or split the recording there and solve "
        "each part"), change


def test_se3_mean_of_noisy_poses_is_within_its_standard_error() -> None:
    rng = np.random.default_rng(7)
    T_true = lie.transform(lie.rpy_to_rotation(np.array([2.5, -0.4, 3.0])), np.array([1.0, 2, 3]))
    n, sigma = 400, np.array([1e-3] * 3 + [2e-3] * 3)
    xi = rng.normal(0, sigma, (n, 6))
    T = T_true @ lie.se3_exp(xi)
    mean, spread = se3_mean(T)
    error = lie.pose_error(T_true, mean)
    assert np.all(np.abs(error) < 4 * sigma / np.sqrt(n))
    # the spread estimates the per-message covariance: each variance within ~4 of its
    # standard error sqrt(2 / (n - 1)) relative
    np.testing.assert_allclose(np.sqrt(np.diag(spread)), sigma, rtol=4 * np.sqrt(0.5 / n))


def test_a_pose_stream_of_one_message_is_named_not_an_index_error() -> None:
    """One tool message (the issue's "cannot reshape array of size 9 into shape (3,0,3)", then
    an IndexError): a DataError naming the topic and the count, directly and relative to the
    base (whose span the one message misses)."""
    from casadi_calib.errors import DataError
    from casadi_calib.io.sampling import rotation_offset

    t = T0 + (np.arange(0, 10, 0.01) * 1e9).astype(np.int64)
    joints = JointStream(t, ("a",), np.sin(np.arange(t.size) / 50.0)[:, None])
    one = PoseStream(t[-1:] + 10**9, np.zeros((1, 3)), yaw_quat(np.zeros(1)), topic="/tool")
    with pytest.raises(DataError, match=r"topic /tool: 1 message to align clocks with "
                                        r"\(at least 3, and motion"):
        estimate_time_offset(joints, one)
    fk = PoseStream(t, np.zeros((t.size, 3)), yaw_quat(np.sin(np.arange(t.size) / 50.0)))
    base = PoseStream(t, np.zeros((t.size, 3)), yaw_quat(np.zeros(t.size)), topic="/base")
    with pytest.raises(DataError, match=r"topic /tool: 0 of its 1 messages within the base's "
                                        r"\(/base\) to align clocks with"):
        rotation_offset(fk, one, base)


def _uneven_stamps(rng: np.random.Generator, count: int) -> np.ndarray:
    """Stamps at about 100 Hz with a jitter of +-3 ms (ns)."""
    return T0 + np.cumsum(rng.integers(7_000_000, 13_000_000, count))


def test_the_interpolant_is_the_catmull_rom_hermite_spline() -> None:
    from scipy.interpolate import CubicHermiteSpline

    rng = np.random.default_rng(11)
    t_ns = _uneven_stamps(rng, 300)
    values = rng.normal(size=(300, 3))
    t = (t_ns - t_ns[0]) / 1e9
    # tangents: the neighbours' differences, one-sided at the ends
    slope = np.gradient(values, t, axis=0, edge_order=1)
    slope[1:-1] = (values[2:] - values[:-2]) / (t[2:] - t[:-2])[:, None]
    spline = CubicHermiteSpline(t, values, slope)
    # queries over several chunks, some before the first and after the last stamp (held)
    query = np.sort(rng.integers(int(t_ns[0]) - 50_000_000, int(t_ns[-1]) + 50_000_000,
                                 3 * CUBIC_CHUNK + 17))
    expected = spline(np.clip((query - t_ns[0]) / 1e9, 0.0, t[-1]))
    np.testing.assert_allclose(_Hermite.of(t_ns, values).at(query).T, expected, rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize("jitter", ["uniform", "one uneven step", "not a shift"])
def test_cubic_pairs_share_a_shifted_grid_and_equal_two_evaluations(jitter: str) -> None:
    rng = np.random.default_rng(12)
    t_ns = _uneven_stamps(rng, 400)
    values = rng.normal(size=(400, 4))
    grid = t_ns[0] + 60_000_000 + 200_000 * np.arange(CUBIC_CHUNK + 5000)
    if jitter == "one uneven step":  # a float grid's rounding: one step 1 ns short
        grid[3000:] -= 1
    half = 50_000_000 if jitter != "not a shift" else 50_000_037
    v0, v1 = _pairs(t_ns, values, grid, -half, half)
    # the same operations on the same numbers per query: equal to the last bits (a libm's
    # vector and scalar paths of u**3 may differ by one)
    spline = _Hermite.of(t_ns, values)
    np.testing.assert_allclose(v0, spline.at(grid - half), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(v1, spline.at(grid + half), rtol=1e-14, atol=1e-15)


def _pairs(t_ns: np.ndarray, values: np.ndarray, grid: np.ndarray, lo_ns: int,
           hi_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cubic_pairs`' blocks at ``grid + lo_ns`` and ``grid + hi_ns``, put together
    ((d, Q) each)."""
    v0 = np.empty((values.shape[1], grid.size))
    v1 = np.empty_like(v0)
    for c, r0, r1 in _cubic_pairs(_Hermite.of(t_ns, values), grid, lo_ns, hi_ns):
        v0[:, c], v1[:, c] = r0, r1
    return v0, v1


def _speed_two_normalisations(stream: PoseStream, t_ns: np.ndarray, span_s: float) -> np.ndarray:
    """grid_speed of a pose stream as it was written before the quaternions at ``t + span / 2``
    were taken from those at ``t - span / 2`` (each side interpolated and normalised)."""
    from casadi_calib.io.timing import _row_dot, _row_norm

    half = round(span_s * 5e8)
    quat = stream.quat_xyzw.copy()
    quat[1:] *= np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0, -1.0, 1.0))[:, None]
    turning = not stream.position.any()
    values = quat if turning else np.column_stack([stream.position, quat])
    spline = _Hermite.of(stream.t_ns, values)  # each side evaluated on its own
    v0, v1 = spline.at(t_ns - half).T, spline.at(t_ns + half).T
    out = np.empty(len(t_ns))
    for a in range(0, out.size, CUBIC_CHUNK):
        c = slice(a, a + CUBIC_CHUNK)
        move = 0.0 if turning else _row_norm(v1[c, :3] - v0[c, :3])
        r0, r1 = v0[c, -4:], v1[c, -4:]
        q0, q1 = r0 / _row_norm(r0)[:, None], r1 / _row_norm(r1)[:, None]
        out[c] = (move + 0.5 * 2.0 * np.arccos(np.clip(np.abs(_row_dot(q0, q1)), 0.0, 1.0))
                  ) / span_s
    return out


@pytest.mark.parametrize(("positions", "step_ns"), [(False, 200_000), (True, 200_000),
                                                    (True, 199_999 + 2 / 3)])
def test_grid_speed_normalises_each_quaternion_once(positions: bool, step_ns: float) -> None:
    """The quaternions at ``t + span / 2`` are those at ``t - span / 2`` m rows on when the
    grid's step divides the span (normalised once), else interpolated on their own: the
    numbers of both sides normalised apart, to the bit."""
    rng = np.random.default_rng(15)
    t_ns = _uneven_stamps(rng, 900)
    s = (t_ns - t_ns[0]) / 1e9
    turn = np.cumsum(rng.normal(0, 0.02, (900, 3)), axis=0)
    quat = np.array([lie.rotation_to_quat_xyzw(np.asarray(lie.so3_exp(w))) for w in turn])
    quat = quat.reshape(-1, 4) * np.where(rng.random(900) < 0.3, -1.0, 1.0)[:, None]
    position = np.column_stack([np.sin(s), 0.1 * s, 0 * s]) if positions else 0 * turn
    stream = PoseStream(t_ns, position, quat)
    grid = t_ns[0] + 60_000_000 + np.round(step_ns * np.arange(CUBIC_CHUNK + 3000)).astype(
        np.int64)
    assert np.array_equal(grid_speed(stream, grid, 0.1),
                          _speed_two_normalisations(stream, grid, 0.1))


def test_grid_speed_of_constant_rates_with_and_without_positions() -> None:
    # turning at 0.4 rad/s about a fixed axis, driving at 0.3 m/s: speed 0.3 + 0.5 m * 0.4
    rng = np.random.default_rng(13)
    t_ns = _uneven_stamps(rng, 2000)
    s = (t_ns - t_ns[0]) / 1e9
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    quat = np.column_stack([np.outer(np.sin(0.2 * s), axis), np.cos(0.2 * s)])
    position = np.outer(0.3 * s, [0.6, 0.0, 0.8])
    query = t_ns[0] + 1_000_000_000 + 200_000 * np.arange(40_000)
    driving = grid_speed(PoseStream(t_ns, position, quat), query, 0.1)
    turning = grid_speed(PoseStream(t_ns, np.zeros_like(position), quat), query, 0.1)
    # the cubic's error on a sinusoid of 0.2 rad/s at 100 Hz: (0.2 * 0.013)^4 / 384 per step
    np.testing.assert_allclose(driving, 0.3 + 0.5 * 0.4, rtol=0, atol=1e-8)
    np.testing.assert_allclose(turning, 0.5 * 0.4, rtol=0, atol=1e-8)


def test_fft_size_is_the_smallest_length_of_factors_two_three_five() -> None:
    def smooth(n: int) -> bool:
        for p in (2, 3, 5):
            while n % p == 0:
                n //= p
        return n == 1

    for n in [*range(1, 3000), 1_314_389, 191_599]:
        size = fft_size(n)
        assert size >= n and smooth(size), n
        assert not any(smooth(k) for k in range(n, size)), n


@pytest.mark.parametrize("n", [1000, 1001, 1024])
def test_lag_correlation_is_pearsons_r_of_the_interior_per_lag(n: int) -> None:
    # 1000 = 2^3 5^3 and 1024 are FFT lengths equal to n: no room for a lag to wrap
    rng = np.random.default_rng(n)
    b = np.convolve(rng.normal(size=n + 30), np.ones(30) / 30, mode="valid")[:n] + 2.0
    a = np.roll(b, 7) + 0.1 * rng.normal(size=n)
    max_lag = 60
    interior = a[max_lag:n - max_lag]
    scale = np.linalg.norm(interior - interior.mean())
    expected = [np.corrcoef(interior, b[max_lag + lag:n - max_lag + lag])[0, 1] * scale
                for lag in range(-max_lag, max_lag + 1)]
    values = lag_correlation(a, b, max_lag)
    np.testing.assert_allclose(values, expected, rtol=1e-10, atol=1e-10)
    assert int(np.argmax(values)) - max_lag == -7


@pytest.mark.parametrize("where", ["after", "before"])
def test_cubic_pairs_of_grids_that_share_no_query_evaluate_each(where: str) -> None:
    """``hi`` wholly after ``lo`` (its first query past lo's last) or starting before it: no
    query to share, two evaluations."""
    rng = np.random.default_rng(14)
    t_ns = _uneven_stamps(rng, 200)
    values = rng.normal(size=(200, 2))
    lo = t_ns[0] + 20_000_000 + 1_000_000 * np.arange(300)
    shift = 400_000_000 if where == "after" else -7_000_000
    v0, v1 = _pairs(t_ns, values, lo, 0, shift)
    spline = _Hermite.of(t_ns, values)
    np.testing.assert_allclose(v0, spline.at(lo), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(v1, spline.at(lo + shift), rtol=1e-14, atol=1e-15)


def _moves(t: np.ndarray, peak: float, creep: float) -> np.ndarray:
    """A joint still (or creeping at ``creep`` rad/s) but for a move of 1 s at 1-2 s and one
    of 5 s at 3-8 s, each at ``peak`` rad/s."""
    rate = np.where(((t >= 1) & (t < 2)) | ((t >= 3) & (t < 8)), peak, creep)
    return np.r_[0.0, np.cumsum(rate[1:] * np.diff(t))]


@pytest.mark.parametrize(("peak", "creep"), [(0.5, 0.0), (2.0, 0.01)])
def test_the_pieces_are_the_moves_and_two_second_blocks(peak: float, creep: float) -> None:
    """Speeds above 1 % of the peak are moves (a creep at 0.5 % of it is not): the 1 s move is
    one piece, the 5 s move three equal blocks of 5/3 s (at most 2 s each), each piece within
    its move (+- the 0.1 s span of the speed's differences)."""
    from casadi_calib.io.timing import _pieces

    t = np.arange(0.0, 9.0, 0.01)
    joints = JointStream(T0 + np.round(t * 1e9).astype(np.int64), ("a",),
                         _moves(t, peak, creep)[:, None])
    pieces = [((lo - T0) / 1e9, (hi - T0) / 1e9)
              for lo, hi in _pieces(joints, T0, T0 + 9_000_000_000)]
    assert len(pieces) == 4, pieces
    (a, b), *long = pieces
    assert 0.9 <= a <= 1.1 and 1.9 <= b <= 2.1
    assert 2.9 <= long[0][0] <= 3.1 and 7.9 <= long[-1][1] <= 8.1
    assert long[0][1] == long[1][0] and long[1][1] == long[2][0]
    widths = [hi - lo for lo, hi in long]
    # the cuts are spaced in float64 on stamps of 1.7e18 ns, whose spacing is 256 ns
    np.testing.assert_allclose(widths, widths[0], rtol=0, atol=5.2e-7)


def test_a_part_the_estimator_refuses_has_no_offset() -> None:
    """Two parts (four pieces, two a part), cut midway between the second and third pieces;
    the estimator refuses the second part: its segment keeps its bounds, without offset."""
    from casadi_calib.errors import DataError
    from casadi_calib.io.timing import Segment, _pieces, segment_offsets

    t = np.arange(0.0, 9.0, 0.01)
    joints = JointStream(T0 + np.round(t * 1e9).astype(np.int64), ("a",),
                         _moves(t, 0.5, 0.0)[:, None])
    start, stop = T0, T0 + 9_000_000_000
    pieces = _pieces(joints, start, stop)
    cut = (pieces[1][1] + pieces[2][0]) // 2

    def estimate(lo: int, hi: int) -> tuple[int, float | None]:
        if lo != start:
            raise DataError("no motion")
        return 5, 1e-3

    assert segment_offsets(estimate, joints, start, stop, min_pieces=2) == [
        Segment(start, cut, 5, 1e-3), Segment(cut, stop, None, None)]


def test_streams_that_do_not_overlap_are_one_line() -> None:
    from casadi_calib.errors import DataError
    from casadi_calib.io.timing import time_offset

    def motion(t: np.ndarray) -> np.ndarray:
        return np.where(np.sin(0.7 * t) > 0, np.sin(0.7 * t) ** 2, 0.0) * np.cos(1.3 * t)

    tj, tv = np.arange(0, 20, 1 / 125), np.arange(30, 50, 1 / 200)
    joints = JointStream(T0 + (tj * 1e9).astype(np.int64), ("a",), motion(tj)[:, None],
                         topic="/joint_states", source="arm.bag")
    yaw = motion(tv)
    poses = PoseStream(T0 + (tv * 1e9).astype(np.int64), np.column_stack([yaw, 0 * yaw, 0 * yaw]),
                       yaw_quat(yaw), topic="/mocap", source="mocap.bag")
    with pytest.raises(DataError) as err:
        time_offset(joints, poses)
    assert str(err.value) == ("mocap.bag: topics /joint_states and /mocap overlap for 0.000 s, "
                              "too short to estimate a clock offset")


def test_the_offsets_std_sums_each_move_and_two_second_block_as_one_piece() -> None:
    """_grid_offset's cluster-robust std, ``sqrt(K / (K - 1) sum_j G_j^2) / sum_i d_i^2`` with
    ``G_j = sum_{i in j} d_i n_i``, at the offset it returns: the line ``a ~ beta_0 + beta_1
    b(t + tau)`` by numpy's polyfit, ``d = a' / beta_1`` by numpy's gradient, and the pieces
    counted by hand: three moves of 1, 5 and 1 s (speed above 1 % of the peak), the 5 s one in
    blocks of 2, 2 and 1 s from its start: 5 pieces."""
    from casadi_calib.io.timing import _grid_offset

    rng = np.random.default_rng(15)
    grid_s, max_offset_s = 0.001, 0.05
    grid = np.arange(0.0, 12.0, grid_s)
    a = np.zeros(grid.size)
    for lo, hi in ((1.0, 2.0), (3.0, 8.0), (9.5, 10.5)):
        inside = (grid > lo) & (grid < hi)
        a[inside] = np.sin(np.pi * (grid[inside] - lo) / (hi - lo)) ** 2
    b = a + 0.02 * rng.normal(size=grid.size)
    offset_ns, std = _grid_offset(grid, a, b, max_offset_s, grid_s)
    assert std is not None
    tau = offset_ns / 1e9
    assert abs(tau) < 0.01
    L = round(max_offset_s / grid_s)
    a_core = a[L:grid.size - L]
    t_core = grid[L:grid.size - L]
    b_tau = np.interp(t_core + tau, grid, b)
    beta_1, beta_0 = np.polyfit(b_tau, a_core, 1)
    n = b_tau - (a_core - beta_0) / beta_1
    d = np.gradient(a_core, grid_s) / beta_1
    moving = a_core > 0.01 * a_core.max()
    G = []
    i = 0
    while i < moving.size:
        if not moving[i]:
            i += 1
            continue
        j = i
        while j < moving.size and moving[j]:
            j += 1
        for block in range(i, j, 2000):  # 2 s at 1 ms
            G.append(float(np.sum((d * n)[block:min(block + 2000, j)])))
        i = j
    assert len(G) == 5
    G_arr = np.array(G)
    expected = np.sqrt(5 / 4 * np.sum(G_arr**2)) / np.sum(d * d)
    assert std == pytest.approx(expected, rel=1e-6)


def test_one_pose_is_held_at_each_query_on_its_stamp() -> None:
    """A stream of one pose is defined at its own stamp only: each query there (two joint
    messages may share a stamp) gets that pose and its own stamp; the others are invalid."""
    pose = PoseStream(np.array([T0 + 5]), np.array([[1.0, 2.0, 3.0]]), yaw_quat(np.array([0.3])))
    out, valid = interpolate_poses(pose, np.array([T0, T0 + 5, T0 + 5, T0 + 9]))
    np.testing.assert_array_equal(valid, [False, True, True, False])
    np.testing.assert_array_equal(out.t_ns, [T0 + 5, T0 + 5])
    np.testing.assert_array_equal(out.position, [[1.0, 2.0, 3.0]] * 2)
    np.testing.assert_array_equal(out.quat_xyzw, np.repeat(pose.quat_xyzw, 2, axis=0))


def test_three_messages_are_enough_to_be_counted() -> None:
    """"At least 3" messages: three pass the count (the joints' three, far apart, then show
    no motion to align with, the next check's line); two are refused by count."""
    from casadi_calib.errors import DataError
    from casadi_calib.io.timing import time_offset

    t = T0 + (np.arange(0, 10, 0.01) * 1e9).astype(np.int64)
    yaw = np.sin(np.arange(t.size) / 50.0)
    poses = PoseStream(t, np.zeros((t.size, 3)), yaw_quat(yaw), topic="/tool")
    three = JointStream(T0 + np.array([0, 4, 9]) * 10**9, ("a",), np.array([[0.0], [1.0], [0.0]]),
                        topic="/joints")
    with pytest.raises(DataError, match=r"topic /joints: no motion to align clocks with"):
        time_offset(three, poses)
    with pytest.raises(DataError, match=r"topic /joints: 2 messages to align clocks with"):
        time_offset(three.between(T0, T0 + 5 * 10**9), poses)


def test_the_correlation_peak_is_refined_between_grid_points() -> None:
    """The poses' speed the joints' delayed by 3.4 grid steps (3.4 ms), both noise-free: the
    parabola through the correlation's three points about its peak puts the offset within 0.05
    of a step of the truth (the peak of smooth moves a second long is a parabola to far better
    than that over +-1 step); the whole step below it would be 0.4 off."""
    from casadi_calib.io.timing import _grid_offset

    grid_s, tau = 0.001, 0.0034
    grid = np.arange(0.0, 12.0, grid_s)

    def speed(t: np.ndarray) -> np.ndarray:
        out = np.zeros(t.size)
        for lo, hi in ((1.0, 2.0), (3.0, 5.5), (7.0, 8.2), (9.5, 10.5)):
            inside = (t > lo) & (t < hi)
            out[inside] = np.sin(np.pi * (t[inside] - lo) / (hi - lo)) ** 2
        return out

    offset_ns, _ = _grid_offset(grid, speed(grid), speed(grid - tau), 0.05, grid_s)
    assert abs(offset_ns / 1e9 - tau) < 0.05 * grid_s, offset_ns

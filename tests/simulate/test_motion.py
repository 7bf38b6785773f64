"""simulate/motion.py: the profiles' s(u) against the module docstring's formulas by hand,
a plan's timing (holds, moves, durations at a speed limit), its values while holding, moving
and ringing, and the sample times, occlusions and visibility."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.simulate.motion import MotionProfile, Plan, occlusions, sample_times, visible

U = np.array([0.0, 0.1, 0.25, 0.5, 0.7, 0.9, 1.0])


def test_the_quintic_and_the_trapezoid() -> None:
    quintic = MotionProfile()
    np.testing.assert_allclose(quintic.progress(U), 10 * U**3 - 15 * U**4 + 6 * U**5,
                               atol=1e-15)
    assert quintic.peak_rate == 1.875
    b = 0.2
    trapezoid = MotionProfile(shape="trapezoid", accel_fraction=b)
    c = 2 * b * (1 - b)  # 0.32
    want = [0.0, 0.01 / c, (0.25 - 0.1) / 0.8, 0.4 / 0.8, 0.6 / 0.8, 1 - 0.01 / c, 1.0]
    np.testing.assert_allclose(trapezoid.progress(U), want, atol=1e-15)
    assert trapezoid.peak_rate == pytest.approx(1.25)
    # continuous where the phases meet: u = b and u = 1 - b
    edge = trapezoid.progress(np.array([b - 1e-12, b, 1 - b, 1 - b + 1e-12]))
    np.testing.assert_allclose(edge[:2], b * b / c, atol=1e-11)
    np.testing.assert_allclose(edge[2:], 1 - b * b / c, atol=1e-11)
    assert MotionProfile(shape="trapezoid", accel_fraction=0.5).progress(
        np.array([0.5]))[0] == pytest.approx(0.5)


def test_bad_profiles_name_what_is_wrong() -> None:
    with pytest.raises(ValueError, match=r"^motion shape 'sine': expected 'quintic' or "
                       "'trapezoid'$"):
        MotionProfile(shape="sine")
    for bad in (0.0, 0.51, -0.1):
        with pytest.raises(ValueError, match=rf"^accel_fraction {bad}: expected in \(0, 0\.5\]$"):
            MotionProfile(accel_fraction=bad)


def test_a_plan_s_moves_last_long_enough_for_the_speed_limit() -> None:
    """``max(move_s, peak |dx|_inf / speed)``: steps of 1.0 and 0.2 at 0.5 units/s and
    move_s 2 s: 1.875 x 2 = 3.75 s and 2 s; holds of 5 s before, between and after."""
    profile = MotionProfile(hold_s=5.0, move_s=2.0)
    targets = [[0.0, 0.0], [1.0, -0.5], [1.2, -0.5]]
    plan = Plan.through(targets, profile, speed=0.5)
    np.testing.assert_allclose(plan.move_s, [3.75, 2.0])
    assert plan.duration_s == pytest.approx(3 * 5.0 + 5.75)
    np.testing.assert_allclose(plan.hold_intervals(), [[0.0, 5.0], [8.75, 13.75],
                                                       [15.75, 20.75]])
    np.testing.assert_allclose(Plan.through(targets, profile).move_s, [2.0, 2.0])
    one = Plan.through([1.0, 2.0], profile)
    assert one.targets.shape == (1, 2) and one.move_s.shape == (0,)
    assert one.duration_s == 5.0
    trapezoid = MotionProfile(hold_s=1.0, move_s=0.1, shape="trapezoid", accel_fraction=0.2)
    np.testing.assert_allclose(Plan.through([[0.0], [2.0]], trapezoid, speed=1.0).move_s,
                               [2.5])


def test_a_plan_holds_moves_rings_and_clamps() -> None:
    """Holding x_0 until 5 s; moving along s(u); after arrival ``x_1 + overshoot (x_1 -
    x_0) exp(-t'/decay) sin(2 pi f t')``; after the last hold, the last target."""
    profile = MotionProfile(hold_s=5.0, move_s=2.0, overshoot=0.1, ring_hz=2.0,
                            ring_decay_s=0.3)
    plan = Plan.through([[0.0, 1.0], [2.0, 0.0]], profile)
    t = np.array([0.0, 4.9, 5.0, 5.5, 6.0, 6.999, 7.0, 7.1, 7.35, 11.9, 12.0, 50.0, -1.0])
    got = plan(t)
    x0, x1 = np.array([0.0, 1.0]), np.array([2.0, 0.0])
    want = np.empty((t.size, 2))
    for k, tk in enumerate(t):
        if tk < 5.0:
            want[k] = x0
        elif tk < 7.0:
            u = (tk - 5.0) / 2.0
            want[k] = x0 + (x1 - x0) * (10 * u**3 - 15 * u**4 + 6 * u**5)
        else:
            since = tk - 7.0
            want[k] = x1 + 0.1 * (x1 - x0) * np.exp(-since / 0.3) * np.sin(4 * np.pi * since)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.abs(got[7] - x1).max() > 1e-3  # ringing 0.1 s after arrival


def test_within_scales_a_ring_to_its_speed_and_position_limits() -> None:
    """A 2.4 rad step (and a 0.1 one) with 5 % overshoot at 3 Hz, decay 0.1 s: the ring's
    speed at arrival is ``0.05 * 2.4 * 2 pi 3`` = 2.26 rad/s and its first peak ``0.05 * 2.4
    * P`` beyond the target, ``P`` the largest value of ``exp(-t/0.1) sin(2 pi 3 t)`` (found
    here on a 1 us grid, 0.497). A speed limit of 1.5 rad/s scales coordinate 0's ring by
    1.5 / 2.26; an upper limit 0.02 rad beyond the target by 0.02 / (0.12 P); the sampled plan
    (0.1 ms) then stays within both (the finite differences never exceed the true speed). The
    small step, within its limits, keeps its ring to the bit; so does a plan within all.
    (The moves are ``through``'s: at most 1 rad/s here.)"""
    profile = MotionProfile(hold_s=1.0, move_s=2.0, overshoot=0.05, ring_hz=3.0,
                            ring_decay_s=0.1)
    plan = Plan.through([[0.0, 0.0], [2.4, 0.1]], profile, speed=1.0)  # moves at 1 rad/s
    tg = np.arange(0.0, 1.0, 1e-6)
    P = float((np.exp(-tg / 0.1) * np.sin(6 * np.pi * tg)).max())
    assert abs(P - 0.497) < 1e-3
    t = np.arange(0.0, plan.duration_s, 1e-4)
    wide = (np.array([-5.0, -5.0]), np.array([5.0, 5.0]))
    assert plan.within(*wide, np.array([np.inf, np.inf])) is plan
    for upper0, rate0, gain in ((5.0, 1.5, 1.5 / (0.05 * 2.4 * 6 * np.pi)),
                                (2.42, np.inf, 0.02 / (0.05 * 2.4 * P))):
        limited = plan.within(wide[0], np.array([upper0, 5.0]), np.array([rate0, np.inf]))
        assert limited.ring_gain is not None
        np.testing.assert_allclose(limited.ring_gain, [[gain, 1.0]], rtol=1e-6)
        q, q_free = limited(t), plan(t)
        speed = np.abs(np.diff(q[:, 0])) / 1e-4
        assert speed.max() <= rate0 and q[:, 0].max() <= upper0 + 1e-9
        assert q[:, 0].max() > 2.4 and np.array_equal(q[:, 1], q_free[:, 1])


def test_sample_times_jitter_less_than_a_quarter_period() -> None:
    t = sample_times(1.0, 100.0, 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(t, np.arange(100) / 100.0, atol=1e-15)
    rng, again = np.random.default_rng(1), np.random.default_rng(1)
    jittered = sample_times(1.0, 100.0, 1.0, rng)  # capped at 0.25 / 100 s
    np.testing.assert_allclose(jittered, np.arange(100) / 100.0
                               + again.uniform(-0.0025, 0.0025, 100), atol=1e-15)
    assert np.all(np.diff(jittered) > 0)
    small = sample_times(1.0, 100.0, 1e-4, np.random.default_rng(2))
    assert np.abs(small - np.arange(100) / 100.0).max() <= 1e-4


def test_occlusions_and_what_stays_visible() -> None:
    """A Poisson count of rate x duration / 60, uniform starts (sorted) and lengths; an
    instant at an interval's start is hidden, at its end visible."""
    rng, again = np.random.default_rng(3), np.random.default_rng(3)
    got = occlusions(120.0, 3.0, (0.1, 0.5), rng)
    count = again.poisson(6.0)
    starts = np.sort(again.uniform(0.0, 120.0, count))
    lengths = again.uniform(0.1, 0.5, count)
    assert got == [(float(s), float(s + d)) for s, d in zip(starts, lengths, strict=True)]
    assert occlusions(60.0, 0.0, (0.1, 0.5), np.random.default_rng(4)) == []
    t = np.array([0.0, 1.0, 1.5, 2.0, 3.0, 3.9, 4.0])
    np.testing.assert_array_equal(visible(t, [(1.0, 2.0), (3.0, 4.0)]),
                                  [True, False, False, True, False, False, True])
    np.testing.assert_array_equal(visible(t, []), [True] * 7)

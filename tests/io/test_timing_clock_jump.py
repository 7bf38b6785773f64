"""The clock-jump check's parts: their standard errors against their offsets' real spread."""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.spatial.transform import Rotation

from casadi_calib.io import JointStream, PoseStream
from casadi_calib.io.timing import Segment, offset_change, segment_offsets, speed_grid
from casadi_calib.simulate.motion import MotionProfile, Plan

T0 = 1_700_000_000_000_000_000
OFFSET_S = 0.012
RECORDINGS = 20


def _recording(seed: int, jump: tuple[float, float] | None = None
               ) -> tuple[JointStream, PoseStream]:
    """A turning joint and its mocap rotation, as the example arm recording has them: 8
    moves of 3-6 s (the simulator's minimum-jerk moves, arriving with a 3 Hz ring of 5 %
    overshoot and 0.1 s decay), 1 s holds, joints at 25 Hz, the mocap at 50 Hz with 1 mrad of
    noise and its clock 12 ms late (``jump``: ``(t s, J s)`` later still from ``t`` on). The
    joints' and the mocap's sampling phases are drawn, so each arrival falls elsewhere
    between two joint messages."""
    rng = np.random.default_rng(seed)
    steps = rng.choice([-1.0, 1.0], 8) * rng.uniform(0.3, 0.8, 8)
    plan = Plan(np.cumsum(np.r_[0.0, steps])[:, None], rng.uniform(3.0, 6.0, 8),
                MotionProfile(hold_s=1.0, move_s=1.5))
    t_j = np.arange(0.0, plan.duration_s, 0.04) + rng.uniform(0.0, 0.04)
    t_m = np.arange(0.0, plan.duration_s, 0.02) + rng.uniform(0.0, 0.02)
    joints = JointStream(T0 + np.round(t_j * 1e9).astype(np.int64), ("yaw",), plan(t_j))
    yaw = plan(t_m)[:, 0] + rng.normal(0.0, 1e-3, t_m.size)
    quat = Rotation.from_rotvec(np.column_stack([0 * yaw, 0 * yaw, yaw])).as_quat()
    late = OFFSET_S + (0.0 if jump is None else np.where(t_m >= jump[0], jump[1], 0.0))
    poses = PoseStream(T0 + np.round((t_m + late) * 1e9).astype(np.int64),
                       np.zeros((t_m.size, 3)), quat)
    return joints, poses


def _parts(joints: JointStream, poses: PoseStream) -> dict[bool, list[Segment]]:
    """The check's parts (one grid, as the arm kinds cut it), per ``leverage``."""
    grid = speed_grid(joints, poses)
    return {leverage: segment_offsets(
        lambda lo, hi, leverage=leverage: grid.part(joints.between(lo, hi),
                                                    poses.between(lo, hi), leverage),
        joints, int(joints.t_ns[0]), int(joints.t_ns[-1])) for leverage in (False, True)}


def test_parts_errors_with_leverage_match_their_differences_spread() -> None:
    """One clock (12 ms), 20 recordings of 8 ringing arrivals at 25 Hz joints, cut into 5-6
    parts each: the z of disjoint pairs of parts (1-2, 3-4, 5-6: no part shared, so the z are
    independent), ``(tau_2 - tau_1) / sqrt(s_1^2 + s_2^2)``, are N(0, 1) when the standard
    errors are right, so ``sum z^2 ~ chi2(n)``: its two-sided 99.9 % interval bounds their
    root mean square (n = 52 pairs: 0.69 - 1.33). The cluster-robust error over the pieces
    (the check's before) gives 1.70, outside: each part's information is one or two arrivals'
    rings, whose half-periods (pieces) placed the part's offset themselves and so leave small
    residual scores. The leverage-corrected error (the jackknife's) gives 1.02, inside. With
    right errors a |z| above 5 has probability 6e-7 per pair: no part is 5 sigma from the
    next, so no warning (the cluster-robust error's |z| reaches 4.4 here, 2.4 with the
    leverage; benchmarks/bench_clock_jump.py has the false warnings of the example arm)."""
    z: dict[bool, list[float]] = {False: [], True: []}
    for seed in range(RECORDINGS):
        joints, poses = _recording(seed)
        for leverage, parts in _parts(joints, poses).items():
            assert len(parts) >= 5, parts
            offsets = [(g.offset_ns, g.std_s) for g in parts]
            for (t1, s1), (t2, s2) in zip(offsets[::2], offsets[1::2], strict=False):
                assert t1 is not None and t2 is not None and s1 and s2, parts
                z[leverage].append((t2 - t1) / 1e9 / float(np.hypot(s1, s2)))
            if leverage:
                assert offset_change(parts, T0) is None, parts
    n = len(z[True])
    lo, hi = (float(np.sqrt(stats.chi2.ppf(p, n) / n)) for p in (0.0005, 0.9995))
    rms = {leverage: float(np.sqrt(np.mean(np.square(v)))) for leverage, v in z.items()}
    assert lo < rms[True] < hi, (rms, lo, hi, n)
    assert rms[False] > hi, (rms, lo, hi, n)  # the understated error this fixes


def test_a_clock_jump_of_40_ms_is_still_named() -> None:
    """A recording of the test above with the mocap stamps 40 ms later from 30 s on (the
    smallest jump the tests simulate, tests/io/test_sampling.py): with the leverage-corrected
    errors the check still warns (the part after the jump 40 ms later, 29 of their
    combined sigmas), naming a time within one part of 30 s."""
    joints, poses = _recording(0, jump=(30.0, 0.04))
    parts = _parts(joints, poses)[True]
    change = offset_change(parts, T0)
    assert change is not None, parts
    width = max(g.stop_ns - g.start_ns for g in parts) / 1e9
    at = float(change.split("changes near ")[1].split(" s into")[0])
    assert abs(at - 30.0) <= width, change

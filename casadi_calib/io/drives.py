"""The base's drive samples (note sec. 3.2): the mocap poses while the base drives straight
between stops, split into drives at gaps and stops, and the covariance of each pose.

A *leg* is the motion between two consecutive static windows (:mod:`.windows`); a *drive* is a
piece of a leg without a gap or a stop in it. Mocap streams are moved to the joint-state clock
first, as in :mod:`.samples`. Frames: {w} the Vicon world, {v} the base's Vicon model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from casadi_calib.errors import DataError
from casadi_calib.io.averaging import PoseMeans, pose_means
from casadi_calib.io.samples import Offset, aligned, bounds
from casadi_calib.io.streams import FloatArray, IntArray, JointStream, PoseStream
from casadi_calib.io.timing import bracket, interpolate_poses
from casadi_calib.io.windows import Rejected, StaticConfig, find_static_windows


@dataclass(frozen=True)
class BaseDriveSamples:
    """The base driving straight between stops, for its yaw (eq. 3).

    A *leg* is the motion between two consecutive static windows; a *drive* is a piece of a leg
    without a gap or a stop in it: a leg is split wherever the mocap stream has a gap (longer
    than ``max(max_gap_s, 3 periods)``: an occlusion, two runs recorded into one file) or the
    base stands still between two motions (a stop too short to be a static window), so that
    separate runs are never taken as one straight drive. ``t_ns`` (M,) are the stamps of the
    moving samples (the joint-state stamps where the mocap pose could be interpolated, or,
    without a joint stream, the mocap stamps), ``T_wv`` (M, 4, 4) the poses there (slerp, never
    extrapolated, never across a gap), ``leg`` (M,) the drive of each, ``q`` (M, n) the joint
    positions at those stamps ((M, 0) without joints). ``static`` holds the mean pose of every
    static window (``windows`` their bounds); ``T_wv0``/``cov_wv0`` are the first. ``drives``
    is what a yaw fit takes: per drive, the poses in the order driven, from the mean pose of
    the window before it (when the drive starts there, without a gap), through the moving
    ones, to the mean pose after it (likewise); ``drive_legs`` the leg of each drive (to map a
    per-leg command direction). Drives that move less than ``min_drive_sigmas`` position-noise
    sigmas are among ``rejected``."""

    T_wv0: FloatArray
    cov_wv0: FloatArray
    t_ns: IntArray
    T_wv: FloatArray
    leg: IntArray
    joint_names: tuple[str, ...]
    q: FloatArray
    windows: IntArray
    static: PoseMeans
    drives: tuple[FloatArray, ...]
    time_offset_ns: int
    rejected: tuple[Rejected, ...]
    summary: str
    drive_legs: tuple[int, ...] = ()
    u: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(M,) where each moving pose lies between the two mocap messages it is interpolated from
    (0: at the first; all 0 without joints, where the poses are the messages)."""


MIN_DRIVE_SIGMAS = 20.0
"""A drive must move its base by this many position-noise sigmas to give a direction."""


def _moving(t_ns: IntArray, T: FloatArray, config: StaticConfig) -> np.ndarray:
    """Per sample, whether it lies in an interval of ``span_s`` over which the pose changes
    faster than the static thresholds (the criterion of :mod:`.windows`)."""
    n = len(t_ns)
    if n < 2:
        return np.ones(n, dtype=bool)
    j = np.searchsorted(t_ns, t_ns + int(config.span_s * 1e9), side="left")
    k = np.flatnonzero(j < n)
    j = j[k]
    dt = (t_ns[j] - t_ns[k]) / 1e9
    speed = np.linalg.norm(T[j, :3, 3] - T[k, :3, 3], axis=1) / dt
    R = np.einsum("nji,njk->nik", T[k, :3, :3], T[j, :3, :3])
    turn = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)) / dt
    fast = (speed > config.linear_speed_max) | (turn > config.angular_speed_max)
    cover = np.zeros(n + 1, dtype=int)
    np.add.at(cover, k[fast], 1)
    np.add.at(cover, j[fast] + 1, -1)
    return np.cumsum(cover)[:n] > 0


def _pieces(t_ns: IntArray, moving: np.ndarray, gap_ns: int) -> list[np.ndarray]:
    """Index runs of one leg split at time gaps and at interior stops (still runs with motion
    on both sides); a leg's still ends stay with its first and last piece."""
    if not len(t_ns):
        return []
    cut = np.r_[False, np.diff(t_ns) > gap_ns]
    runs = np.split(np.arange(len(t_ns)), np.flatnonzero(cut))
    out = []
    for run in runs:
        m = moving[run]
        if not m.any():
            out.append(run)
            continue
        first, last = np.flatnonzero(m)[[0, -1]]
        inner = run[first : last + 1]
        still = ~moving[inner]
        # an interior stop: a still run strictly inside [first, last]
        edges = np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0]))
        bounds = list(zip(edges[::2], edges[1::2], strict=True))
        pieces, begin = [], 0
        for lo, hi in bounds:
            pieces.append(inner[begin:lo])
            begin = hi
        pieces.append(inner[begin:])
        pieces[0] = np.r_[run[:first], pieces[0]]
        pieces[-1] = np.r_[pieces[-1], run[last + 1 :]]
        out.extend(p for p in pieces if len(p))
    return out


def base_drive_samples(
    base: PoseStream,
    joints: JointStream | None = None,
    *,
    config: StaticConfig | None = None,
    time_offset_ns: Offset = 0,
    max_gap_s: float = 0.05,
    min_windows: int = 2,
    sigma_position: float = 5e-4,
    min_drive_sigmas: float = MIN_DRIVE_SIGMAS,
) -> BaseDriveSamples:
    """Mocap poses while driving (paired with joint states when given), split into straight
    drives at gaps and stops, plus the static stops (see :class:`BaseDriveSamples`).

    Without ``joints`` the drives come from the mocap stream alone: the steady segments between
    its stops. Raises :class:`DataError` when no drive moves ``min_drive_sigmas`` sigmas of
    ``sigma_position`` (m): the base does not drive."""
    config = StaticConfig() if config is None else config
    if joints is not None:
        base, offset = aligned(joints, base, time_offset_ns)
    else:
        base, offset = aligned(None, base, time_offset_ns)
    streams: list[JointStream | PoseStream] = [base] + ([joints] if joints is not None else [])
    search = find_static_windows(streams, config)
    if len(search.windows) < min_windows:
        raise DataError(
            f"{base.source}: base drive on {base.topic}: {len(search.windows)} static windows "
            f"found, {min_windows} needed (a stop before and after each drive): the base does "
            f"not drive, or never stands still; {search.allowed(min_windows)}: {search.summary}"
        )
    static = pose_means(base, search.windows)
    # A gap: longer than max_gap_s and than 3 periods of the streams the moving samples use.
    periods = [float(np.median(np.diff(s.t_ns))) for s in streams if len(s) > 1]
    gap_ns = int(max([max_gap_s * 1e9] + [3 * p for p in periods]))
    width = len(joints.names) if joints is not None else 0
    t: list[IntArray] = []
    T: list[FloatArray] = []
    us: list[FloatArray] = []
    legs: list[IntArray] = []
    q: list[FloatArray] = []
    drives: list[FloatArray] = []
    drive_legs: list[int] = []
    rejected = list(search.rejected)
    splits = 0
    longest = 0.0
    pairs = zip(search.windows[:-1], search.windows[1:], strict=True)
    for k, (before, after) in enumerate(pairs):
        if joints is not None:
            moving = joints.between(before.stop_ns, after.start_ns)
            paired, valid = interpolate_poses(base, moving.t_ns, int(max_gap_s * 1e9))
            t_k, q_k = paired.t_ns, moving.position[valid]
            u_k = bracket(base.t_ns, moving.t_ns, int(max_gap_s * 1e9))[1][valid]
        else:
            paired = base.between(before.stop_ns, after.start_ns)
            t_k, q_k = paired.t_ns, np.zeros((len(paired), 0))
            u_k = np.zeros(len(paired))
        T_k = paired.matrices() if len(paired) else np.zeros((0, 4, 4))
        pieces = _pieces(t_k, _moving(t_k, T_k, config), gap_ns)
        splits += max(len(pieces) - 1, 0)
        for piece in pieces:
            head = t_k[piece[0]] - before.stop_ns <= gap_ns
            tail = after.start_ns - t_k[piece[-1]] <= gap_ns
            drive = np.concatenate(
                [static.T[k : k + 1] if head else np.zeros((0, 4, 4)), T_k[piece]]
                + [static.T[k + 1 : k + 2] if tail else np.zeros((0, 4, 4))]
            )
            length = float(np.linalg.norm(drive[-1, :2, 3] - drive[0, :2, 3]))
            longest = max(longest, length)
            if len(drive) < 2 or length < min_drive_sigmas * sigma_position:
                rejected.append(
                    Rejected(
                        int(t_k[piece[0]]),
                        int(t_k[piece[-1]]),
                        f"drive of leg {k} moves {1e3 * length:.1f} mm (< {min_drive_sigmas:g} "
                        f"sigma = {1e3 * min_drive_sigmas * sigma_position:.1f} mm)",
                    )
                )
                continue
            t.append(t_k[piece])
            T.append(T_k[piece])
            us.append(u_k[piece])
            legs.append(np.full(len(piece), len(drives), dtype=np.int64))
            q.append(q_k[piece])
            drives.append(drive)
            drive_legs.append(k)
    if not drives:
        raise DataError(
            f"{base.source}: base drive on {base.topic}: the base does not drive: the longest "
            f"drive between stops moves {1e3 * longest:.1f} mm, less than {min_drive_sigmas:g} "
            f"sigma of the position noise ({1e3 * min_drive_sigmas * sigma_position:.1f} mm); "
            "record straight drives of the base between stops"
            + ("" if joints is None else " (and check the mocap stream while driving)")
        )
    summary = search.summary
    if splits or len(rejected) > len(search.rejected):
        summary += (
            f"; {len(drives)} drives in {len(search.windows) - 1} legs ({splits} splits at gaps "
            f"or stops, {len(rejected) - len(search.rejected)} drives too short)"
        )
    return BaseDriveSamples(
        static.T[0],
        static.cov[0],
        np.concatenate(t),
        np.concatenate(T),
        np.concatenate(legs),
        joints.names if joints is not None else (),
        np.concatenate(q) if q else np.zeros((0, width)),
        bounds(search),
        static,
        tuple(drives),
        offset,
        tuple(rejected),
        summary,
        tuple(drive_legs),
        np.concatenate(us),
    )


def drive_covariances(samples: BaseDriveSamples) -> tuple[FloatArray, ...]:
    """Per drive of ``samples.drives``, the (N_k, 6, 6) covariance of each pose (right tangent;
    m^2, m rad, rad^2), for :func:`~casadi_calib.calibrations.base.calibrate_base_yaw`: a
    static window's mean has ``samples.static.cov_of_mean`` (pooled per-message covariance /
    n_eff), a pose while moving the pooled per-message covariance (an interpolation between two
    messages has at most that) times the noise's inefficiency ``g`` at the spacing of the
    joint stamps: the engine takes the samples as independent, and a run of correlated ones
    fits a line about as well as ``1 / g`` as many independent ones."""
    static = samples.static
    steps = np.diff(samples.t_ns)[np.diff(samples.leg) == 0]
    spacing = float(np.median(steps)) / 1e9 if steps.size else 0.0
    per_message = static.noise.cov * static.noise.inefficiency_at(spacing)
    # A pose interpolated a fraction u between two messages with lag-1 correlation rho_1 has
    # ((1 - u)^2 + u^2 + 2 u (1 - u) rho_1) of a message's variance (2/3 on average if white).
    rho_1 = float(static.noise.rho[1]) if static.noise.rho.size > 1 else 0.0
    u = samples.u if samples.u.size == len(samples.t_ns) else np.zeros(len(samples.t_ns))
    factor = (1.0 - u) ** 2 + u**2 + 2.0 * u * (1.0 - u) * rho_1
    out = []
    for d, drive in enumerate(samples.drives):
        cov = np.broadcast_to(per_message, (len(drive), 6, 6)).copy()
        ends = {}
        for i in (0, len(drive) - 1):
            match = np.flatnonzero(np.all(np.abs(static.T - drive[i]) < 1e-12, axis=(1, 2)))
            if match.size:
                ends[i] = static.cov_of_mean[match[0]]
        rows = np.flatnonzero(samples.leg == d)
        first = 1 if 0 in ends else 0
        cov[first : first + len(rows)] *= factor[rows][:, None, None]
        for i, c in ends.items():
            cov[i] = c
        out.append(cov)
    return tuple(out)

"""Arm samples without static windows: one per joint-state message, or one per mocap message.

``[data] sampling`` chooses how an arm recording becomes samples:

- ``"static"`` (:func:`~casadi_calib.io.samples.arm_samples`): one per static window.
- ``"messages"`` (:func:`message_samples`): one per joint-state message (a snapshot bag, one
  message per pose); the mocap poses within ``dwell_s / 2`` of the message's stamp (after the
  time offset) are averaged as a static window's are (:func:`~.averaging.pose_means`, noise
  pooled over the samples). A snapshot whose mocap moves more than ``linear_speed_max *
  dwell_s`` (or turns more than ``angular_speed_max * dwell_s``) about its mean, or has fewer
  than ``min_messages`` mocap messages, is dropped.
- ``"motion"`` (:func:`motion_samples`): every mocap message is a sample, the joints linearly
  interpolated at its stamp (after the time offset). Rules, in this order:

  1. no joint value: the stamp is outside the joint messages, or between two more than
     ``max_gap_s`` apart;
  2. the joints accelerate: linear interpolation between joint messages k and k+1 is off by
     at most ``max |q''| dt^2 / 8``, estimated as ``|q_k-1 - 2 q_k + q_k+1| / 8`` (the larger
     at k and k+1, per joint); above :data:`MAX_INTERPOLATION_ERROR` (rad or m) the sample is
     dropped;
  3. the mocap jumps: ``d_k = (log(T_k^-1 T_k-1) + log(T_k^-1 T_k+1)) / 2``, the distance of
     message k from its neighbours' midpoint, exceeds ``JUMP_SIGMAS`` robust sigmas of ``d``
     (1.4826 MAD per component) or at least :data:`JUMP_FLOOR` (m, rad), and is the
     largest of its neighbours' (a jump moves their midpoints by half as much).

  The noise of one message is estimated from the fourth difference ``u_k = d_k - (d_k-1 +
  d_k+1) / 2`` (the stencil :data:`STENCIL` on messages k-2..k+2): for white noise of sigma
  ``s``, ``Var(u) = 4.375 s^2``, so ``s = rms(u) / sqrt(4.375)`` per tangent component, the
  RMS over the messages within :data:`CLIP` robust sigmas (1.4826 MAD) of u, at least
  :data:`SIGMA_FLOOR`. ``d`` itself holds the motion's second difference ``a dt^2 /
  2`` besides the noise (the Panda's 3 m/s^2 at 100 Hz: 0.15 mm against 0.2 mm of noise, which
  overstated the variance by 5 %); ``u`` only its fourth (``~ a omega^2 dt^4``, 1e-4 of it).

  Noise correlated in time (``rho_k`` between messages k apart) changes both. ``u`` is a
  high-pass filter, blind to the slow part of the noise: ``Var(u) = s^2 c^T R c`` with ``c`` the
  stencil and ``R_ij = rho_|i-j|`` (AR(1) of lag-one correlation ``phi = 0.875``, 250 Hz and a
  30 ms correlation time: 0.05 of the white value), so the white formula underestimates ``s``
  (:func:`noise_scale` corrects it); and neighbouring samples' errors are correlated, so the
  samples are not independent messages. No function of the mocap stream alone can tell slow
  noise from motion (``d``'s autocorrelation at lag one moves only from -2/3 to -1/2 over all
  ``phi``), so ``rho`` comes from the residuals at the solution, in time order
  (:mod:`casadi_calib.engine.correlation`: the samples carry their stamps, the covariance is the
  sandwich of correlated residuals, and chi2's variance grows by ``kappa``). Residuals still
  correlated at the end of the engine's lag window are a model error along the motion, not
  noise: then ``s`` is left as ``u`` gives it and the kind warns.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import DataError
from casadi_calib.io.averaging import POSE_LABELS, pose_means
from casadi_calib.io.noise import NoiseEstimate
from casadi_calib.io.samples import ArmSamples
from casadi_calib.io.streams import FloatArray, IntArray, JointStream, PoseStream
from casadi_calib.io.timing import BoolArray, SpeedGrid, bracket, interpolate_poses, speed_grid
from casadi_calib.io.windows import StaticConfig, Window

MAX_INTERPOLATION_ERROR = 1e-4
"""rad (m for prismatic joints): the largest error of a joint's linear interpolation kept."""
JUMP_SIGMAS = 8.0
JUMP_FLOOR = (1e-4, 1e-4)
"""m, rad: a mocap message this far from its neighbours' midpoint is a jump at any noise."""
STENCIL = (-0.25, 1.0, -1.5, 1.0, -0.25)
"""The fourth difference ``u_k`` on messages k-2..k+2 whose spread gives the noise."""
CLIP = 5.0
"""Robust sigmas of ``u`` beyond which a message is left out of the noise's RMS."""
SIGMA_FLOOR = (1e-6, 1e-6)
"""m, rad: the per-message sigma never goes below (noise-free TF)."""


@dataclass(frozen=True)
class Dropped:
    """How many candidate samples each rule of the module docstring dropped."""

    no_joints: int = 0
    accelerating: int = 0
    jumps: int = 0
    moving: int = 0
    few_messages: int = 0

    def text(self) -> str:
        parts = [f"{v} {k.replace('_', ' ')}" for k, v in vars(self).items() if v]
        return ", ".join(parts) or "none"


def midpoint_deviation(poses: PoseStream) -> FloatArray:
    """``d_k`` (N, 6) of the module docstring (m, rad); zero at the first and last message."""
    T = poses.matrices()
    d = np.zeros((len(T), 6))
    if len(T) >= 3:
        inv = np.asarray(lie.se3_inverse(T[1:-1]))
        before = np.asarray(lie.se3_log(inv @ T[:-2])).reshape(-1, 6)
        after = np.asarray(lie.se3_log(inv @ T[2:])).reshape(-1, 6)
        d[1:-1] = 0.5 * (before + after)
    return d


def noise_scale(rho: FloatArray) -> float:
    """``f = s^2 / s_white^2 = c^T c / c^T R c`` (module docstring, ``c`` the
    :data:`STENCIL`): the factor by which the white formula's per-message variance falls short
    when the messages' noise has the autocorrelation ``rho`` (``rho[0] = 1``, lags in
    messages; missing lags 0); at most 1000 (a denominator near 0 is not noise)."""
    c = np.asarray(STENCIL)
    r = np.zeros(c.size)
    r[: min(c.size, np.size(rho))] = np.asarray(rho, dtype=float)[: c.size]
    lags = np.abs(np.subtract.outer(np.arange(c.size), np.arange(c.size)))
    white = float(c @ c)
    return float(white / max(float(c @ r[lags] @ c), 1e-3 * white))


def _mad(values: FloatArray) -> FloatArray:
    return np.asarray(1.4826 * np.median(np.abs(values - np.median(values, axis=0)), axis=0))


def message_noise(poses: PoseStream) -> tuple[FloatArray, BoolArray]:
    """Per-message sigma (6,) (m, rad) from the fourth differences of the messages, and the
    jump mask (N,) from their midpoint deviations (module docstring)."""
    d = midpoint_deviation(poses)
    inner = d[1:-1] if len(d) >= 3 else d
    scale = _mad(inner) if len(inner) else np.zeros(6)
    floor = np.repeat(np.asarray(SIGMA_FLOOR), 3)
    u = inner[1:-1] - 0.5 * (inner[:-2] + inner[2:])
    c = np.asarray(STENCIL)
    if len(u) >= 3:
        # the RMS of u within CLIP robust sigmas: as efficient as the variance on Gaussian
        # noise (the MAD holds 37 % of its information), a jump's few messages left out
        robust = _mad(u)
        inside = np.abs(u) <= CLIP * np.maximum(robust, 1e-300)
        spread = np.sqrt(np.sum(np.where(inside, u * u, 0.0), axis=0)
                         / np.maximum(inside.sum(axis=0), 1)) / np.sqrt(c @ c)
    else:
        spread = scale / np.sqrt(1.5)
    sigma = np.maximum(spread, floor)
    limit = np.maximum(JUMP_SIGMAS * scale, np.repeat(np.asarray(JUMP_FLOOR), 3))
    score = (np.abs(d) / limit).max(axis=1)
    # a jump at k moves its neighbours' midpoints by half as much: only the peak is the jump
    padded = np.r_[0.0, score, 0.0]
    peak = (score >= padded[:-2]) & (score >= padded[2:])
    return sigma, (score > 1.0) & peak


def _noise(sigma: FloatArray, messages: int, period_s: float) -> NoiseEstimate:
    """The per-message noise of a stream's ``messages`` as one pool (result.json's
    ``noise.estimated``: one entry, the messages the sigma came from; not a list of ones, one
    per sample)."""
    return NoiseEstimate(np.diag(sigma**2), np.array([messages], np.int64),
                         np.array([float(messages)]), np.ones(1), POSE_LABELS, period_s)


def _period(stream: PoseStream) -> float:
    return float(np.median(np.diff(stream.t_ns))) / 1e9 if len(stream) > 1 else float("nan")


def _at(
    base: PoseStream | None, t_ns: IntArray, gap_ns: int
) -> tuple[FloatArray | None, FloatArray | None, BoolArray | None]:
    """The base's interpolated poses at ``t_ns`` (N, 4, 4), their per-message covariance and
    the validity mask; ``None``s without a base."""
    if base is None:
        return None, None, None
    sigma, _ = message_noise(base)
    moved, ok = interpolate_poses(base, t_ns, gap_ns)
    T = np.full((t_ns.size, 4, 4), np.nan)
    T[ok] = moved.matrices()
    cov = np.broadcast_to(np.diag(sigma**2), (t_ns.size, 6, 6)).copy()
    return T, cov, ok


def motion_samples(
    joints: JointStream, tool: PoseStream, base: PoseStream | None, offset_ns: int,
    config: StaticConfig | None = None,
) -> ArmSamples:
    """One sample per mocap message of ``tool`` (see the module docstring); ``tool`` and
    ``base`` are on the mocap clock, moved to the joints' by ``offset_ns``."""
    config = config or StaticConfig()
    gap_ns = int(config.max_gap_s * 1e9)
    t = tool.t_ns - np.int64(offset_ns)
    k, u, valid = bracket(joints.t_ns, t, gap_ns)
    no_joints = int((~valid).sum())
    q = joints.position
    n = len(joints)
    hi = np.minimum(k + 1, n - 1)
    q_t = (1.0 - u)[:, None] * q[k] + u[:, None] * q[hi]
    second = np.zeros_like(q)
    if n >= 3:
        second[1:-1] = np.abs(q[:-2] - 2.0 * q[1:-1] + q[2:]) / 8.0
    exact = (u == 0.0) | (u == 1.0)
    bound = np.maximum(second[k], second[hi]).max(axis=1, initial=0.0)
    accelerating = valid & ~exact & (bound > MAX_INTERPOLATION_ERROR)
    sigma, jumps = message_noise(tool)
    jumps &= valid & ~accelerating
    keep = valid & ~accelerating & ~jumps
    # the base is on the mocap clock, as the tool: at the tool's own stamps
    T_b, cov_b, ok_b = _at(base, tool.t_ns, gap_ns)
    if ok_b is not None:
        no_joints += int((keep & ~ok_b).sum())
        keep &= ok_b
    dropped = Dropped(no_joints, int(accelerating.sum()), int(jumps.sum()))
    count = int(keep.sum())
    if count == 0:
        raise DataError(
            f"{tool.source}: topic {tool.topic}: no mocap message has a joint value "
            f"(dropped: {dropped.text()}); do the joint and mocap stamps overlap?"
        )
    T_wt = tool.matrices()[keep]
    cov = np.broadcast_to(np.diag(sigma**2), (count, 6, 6)).copy()
    noise = {"tool": _noise(sigma, len(tool), _period(tool))}
    T_wb = cov_wb = None
    if T_b is not None and cov_b is not None and base is not None:
        T_wb, cov_wb = T_b[keep], cov_b[keep]
        noise["base"] = _noise(np.sqrt(np.diag(cov_b[0])), len(base), _period(base))
    t_kept = t[keep]
    span_s = (joints.t_ns[hi] - joints.t_ns[k]).astype(float) / 1e9
    rate = np.divide(q[hi] - q[k], span_s[:, None], out=np.zeros((len(t), q.shape[1])),
                     where=span_s[:, None] > 0)
    summary = (f"motion: {count} of {len(tool)} mocap messages are samples (dropped: "
               f"{dropped.text()})")
    return ArmSamples(
        np.stack([t_kept, t_kept], axis=1), joints.names, q_t[keep],
        np.zeros((count, q.shape[1])), T_wt, cov, T_wb, cov_wb, np.ones(count, np.int64),
        np.ones(count, np.int64), int(offset_ns), (), summary, cov, cov_wb,
        np.zeros((count, q.shape[1], q.shape[1])), noise, rate[keep],
    )


def message_samples(
    joints: JointStream, tool: PoseStream, base: PoseStream | None, offset_ns: int,
    config: StaticConfig | None = None,
) -> ArmSamples:
    """One sample per joint-state message (see the module docstring)."""
    config = config or StaticConfig()
    half = int(0.5 * config.dwell_s * 1e9)
    tool = _shifted(tool, offset_ns)
    base = None if base is None else _shifted(base, offset_ns)
    keep, windows = [], []
    moving = few = 0
    for i, t_j in enumerate(joints.t_ns):
        window = Window(int(t_j) - half, int(t_j) + half + 1)
        ok = True
        for stream in (tool,) if base is None else (tool, base):
            part = stream.between(window.start_ns, window.stop_ns)
            if len(part) < max(config.min_messages, 2):
                few += ok
                ok = False
                break
            T = part.matrices()
            xi = np.asarray(lie.se3_log(np.asarray(lie.se3_inverse(T[0])) @ T)).reshape(-1, 6)
            if (np.ptp(np.linalg.norm(xi[:, :3], axis=1)) > config.linear_speed_max
                    * config.dwell_s or np.linalg.norm(xi[:, 3:], axis=1).max()
                    > config.angular_speed_max * config.dwell_s):
                moving += ok
                ok = False
                break
        if ok:
            keep.append(i)
            windows.append(window)
    dropped = Dropped(moving=moving, few_messages=few)
    if not keep:
        raise DataError(
            f"{tool.source}: topic {tool.topic}: no joint-state message of {joints.topic} has "
            f"still mocap within {config.dwell_s / 2:g} s (dropped: {dropped.text()})"
        )
    rows = np.asarray(keep)
    T_wt = pose_means(tool, windows)
    T_wb = pose_means(base, windows) if base is not None else None
    count = rows.size
    width = joints.position.shape[1]
    summary = (f"messages: {count} of {len(joints)} joint-state messages are samples "
               f"(dropped: {dropped.text()})")
    return ArmSamples(
        np.array([[w.start_ns, w.stop_ns] for w in windows], np.int64), joints.names,
        joints.position[rows], np.zeros((count, width)), T_wt.T, T_wt.cov,
        None if T_wb is None else T_wb.T, None if T_wb is None else T_wb.cov,
        np.ones(count, np.int64), T_wt.n, int(offset_ns), (), summary, T_wt.cov_of_mean,
        None if T_wb is None else T_wb.cov_of_mean, np.zeros((count, width, width)),
        {"tool": T_wt.noise, **({} if T_wb is None else {"base": T_wb.noise})},
    )


def _shifted(stream: PoseStream, offset_ns: int) -> PoseStream:
    return replace(stream, t_ns=stream.t_ns - np.int64(offset_ns))


def rotation_offset(
    fk_ae: PoseStream, tool: PoseStream, base: PoseStream | None = None,
    max_offset_s: float = 0.5, *, leverage: bool = False,
) -> tuple[int, float | None]:
    """Clock offset (ns, mocap minus joints) and its standard error (s) for a moving arm,
    from the turning speed alone: the end effector's ``|w|`` from the forward kinematics of
    the joints (``fk_ae``, ``T_ae(q)`` at the joint stamps) and the tool's from the mocap
    (relative to the base's, when given) are the same signal whatever ``T_ba`` and ``T_et``
    are, since ``C_bt = C_ba C_ae C_et`` with constant ends turns as ``C_ae`` does. Their
    cross-correlation (:func:`~.timing.estimate_time_offset`) is then unbiased, whether the arm
    is mostly still or mostly moving (the translation speeds, which depend on the lever arms,
    are left out). :func:`turning` and :func:`turning_offset` are its two steps;
    ``leverage``: a part's standard error (:func:`~.timing.time_offset`'s)."""
    return turning_offset(turning(fk_ae), turning(tool, base), max_offset_s,
                          leverage=leverage)


def turning(poses: PoseStream, base: PoseStream | None = None) -> PoseStream:
    """The rotations :func:`rotation_offset` correlates: ``poses`` without their positions,
    relative to ``base`` when given (``C_bt = C_wb^-1 C_wt``, the base interpolated at the
    poses' stamps; the messages outside the base's span left out). Each message's row is its
    own (the base's interpolation, the product and the quaternion per message), so the
    turning of a part of a recording is this stream's part (``between``): the clock-jump
    check's segments cut it instead of computing it again."""
    measured = poses
    if base is not None:
        on_tool, ok = interpolate_poses(base, poses.t_ns)
        if np.count_nonzero(ok) < 3:
            raise DataError(
                f"{poses.source}: topic {poses.topic}: {np.count_nonzero(ok)} of its "
                f"{len(poses)} messages within the base's ({base.topic}) to align clocks with "
                "(at least 3, and motion, are needed; a recording of the arm has hundreds)")
        T = np.asarray(lie.se3_inverse(on_tool.matrices())) @ poses.matrices()[ok]
        quat = np.asarray(lie.rotation_to_quat_xyzw(T[:, :3, :3])).reshape(-1, 4)
        measured = replace(poses, t_ns=poses.t_ns[ok], position=T[:, :3, 3], quat_xyzw=quat)
    return replace(measured, position=np.zeros_like(measured.position))


def turning_offset(
    fk_turning: PoseStream, tool_turning: PoseStream, max_offset_s: float = 0.5, *,
    leverage: bool = False,
) -> tuple[int, float | None]:
    """:func:`rotation_offset` of two :func:`turning` streams: their turning speeds'
    correlation (:func:`~.timing.time_offset` on a :data:`TURNING_GRID_S` grid; ``leverage``:
    a part's standard error)."""
    return turning_grid(fk_turning, tool_turning, max_offset_s).offset(leverage)


TURNING_GRID_S = 5e-4
"""s: the grid of :func:`turning_offset`'s correlation. The peak's parabola refines it to
well below a step: over 60 simulated arm recordings (joints at 25 Hz, Vicon at 50 Hz) the
offset on this grid is within 0.0025 of its sigma of the offset on a 0.2 ms grid, its sigma
0.3-1.0 % larger, for 0.4 of the time (the grid's interpolation and correlations scale with
its points: 526,000 for a 263 s recording). At 1 ms the offset still agrees (0.01 sigma) but
the sigma moves by -52 % to +13 %: the pieces' sums (:func:`~.timing.time_offset`) are
sampled too coarsely for the servo's ringing."""


def turning_grid(
    fk_turning: PoseStream, tool_turning: PoseStream, max_offset_s: float = 0.5,
) -> SpeedGrid:
    """The turning speeds of :func:`turning_offset` on its :data:`TURNING_GRID_S` grid
    (:func:`~.timing.speed_grid`): ``.offset()`` is :func:`turning_offset`, ``.part(fk,
    tool)`` a part's offset from the same grid (the clock-jump check's segments)."""
    first: Any = fk_turning
    return speed_grid(first, tool_turning, max_offset_s, grid_s=TURNING_GRID_S)

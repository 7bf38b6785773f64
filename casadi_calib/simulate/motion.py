"""Motion between static poses: smooth moves, overshoot and settling, evaluated at any time.

A :class:`Plan` visits targets ``x_0, x_1, ...`` (joint angles, a planar base pose, a load):
hold ``x_0`` for ``hold_s``, move to ``x_1`` in ``move_s`` along the minimum-jerk profile

    x(t) = x_i + (x_i+1 - x_i) s(u),   s(u) = 10 u^3 - 15 u^4 + 6 u^5,   u = (t - t_start) / move_s,

then hold ``x_1``, and so on; or (``shape = "trapezoid"``) along a trapezoidal velocity profile,
constant acceleration for a fraction ``b = accel_fraction`` of the move, constant speed, then
constant deceleration:

    s(u) = u^2 / (2 b (1 - b))            u < b
           (u - b / 2) / (1 - b)          b <= u <= 1 - b
           1 - (1 - u)^2 / (2 b (1 - b))  u > 1 - b,        peak ds/du = 1 / (1 - b).

Real servos overshoot and ring when they arrive (``overshoot = 0``: they do not); after each
move the held value carries the damped oscillation

    x(t) = x_i+1 + overshoot (x_i+1 - x_i) exp(-t' / ring_decay_s) sin(2 pi ring_hz t'),

``t'`` the time since arrival, so a static window must start some settle time after the motion;
:meth:`Plan.within` scales a ring down where it would leave a joint's position limits or exceed
its velocity limit (the ring's speed at arrival is ``overshoot |x_i+1 - x_i| 2 pi ring_hz``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MotionProfile:
    """How the robot moves between targets and how it settles (s, Hz, fraction of the step)."""

    hold_s: float = 5.0
    move_s: float = 2.0
    overshoot: float = 0.05
    ring_hz: float = 3.0
    ring_decay_s: float = 0.1
    shape: str = "quintic"
    """``"quintic"`` (minimum jerk) or ``"trapezoid"`` (constant acceleration phases)."""
    accel_fraction: float = 0.25
    """Trapezoid: the fraction of a move spent accelerating (and decelerating), in (0, 0.5]."""

    def __post_init__(self) -> None:
        if self.shape not in ("quintic", "trapezoid"):
            raise ValueError(f"motion shape {self.shape!r}: expected 'quintic' or 'trapezoid'")
        if not 0.0 < self.accel_fraction <= 0.5:
            raise ValueError(f"accel_fraction {self.accel_fraction}: expected in (0, 0.5]")

    @property
    def peak_rate(self) -> float:
        """The peak of ``ds/du``: 1.875 (quintic) or ``1 / (1 - b)`` (trapezoid)."""
        return 1.875 if self.shape == "quintic" else 1.0 / (1.0 - self.accel_fraction)

    def progress(self, u: FloatArray) -> FloatArray:
        """``s(u)`` of the module doc, ``u`` in [0, 1]."""
        if self.shape == "quintic":
            return np.asarray(u**3 * (10 - 15 * u + 6 * u**2))
        b = self.accel_fraction
        c = 2.0 * b * (1.0 - b)
        return np.asarray(np.where(u < b, u**2 / c, np.where(
            u > 1.0 - b, 1.0 - (1.0 - u) ** 2 / c, (u - 0.5 * b) / (1.0 - b))))


@dataclass(frozen=True)
class Plan:
    """Targets ``(K, d)`` with per-move durations; holds of ``hold_s`` before, between, after."""

    targets: FloatArray
    move_s: FloatArray
    profile: MotionProfile
    ring_gain: FloatArray | None = None
    """``(K - 1, d)``: the ring after arriving at target ``i + 1`` scaled by row ``i``, per
    coordinate (``None``: every ring the profile's); :meth:`within` sets it."""

    @classmethod
    def through(
        cls,
        targets: Sequence[Sequence[float]] | FloatArray,
        profile: MotionProfile,
        speed: float | None = None,
    ) -> Plan:
        """A plan through ``targets``; with ``speed`` (units/s), long moves take longer.

        Each move lasts ``max(profile.move_s, peak |dx|_inf / speed)``: ``peak`` is the peak
        of ``ds/du`` (1.875 minimum-jerk), so no coordinate exceeds ``speed``."""
        x = np.atleast_2d(np.asarray(targets, dtype=float))
        steps = np.abs(np.diff(x, axis=0)).max(axis=1) if len(x) > 1 else np.zeros(0)
        move = np.full(steps.shape, profile.move_s)
        if speed is not None:
            move = np.maximum(move, profile.peak_rate * steps / speed)
        return cls(x, move, profile)

    def within(self, lower: FloatArray, upper: FloatArray, rate: FloatArray) -> Plan:
        """The plan with each arrival's ring scaled down, per coordinate, where it would leave
        ``[lower, upper]`` or move faster than ``rate`` (units/s; ``inf``: no limit). The ring

            r(t') = o d exp(-t' / T) sin(w t'),   d = x_i+1 - x_i,   w = 2 pi ring_hz,

        has its peak speed ``o |d| w`` at arrival, and its peak beyond the target ``o |d| P``
        at its first maximum (the largest: the envelope decays), ``t* = atan(w T) / w``, ``P =
        exp(-t* / T) sin(w t*)``; its dips back towards ``x_i`` stay between the targets. So
        row ``i`` of the gain is ``min(1, rate / (o |d| w), room / (o |d| P))``, ``room`` the
        distance from ``x_i+1`` to the limit ``d`` points at. A plan whose rings are within
        the limits keeps every gain 1 (its values to the bit); the moves themselves (between
        targets within the limits, at :meth:`through`'s ``speed``) are not changed."""
        p = self.profile
        d = np.diff(self.targets, axis=0)
        if p.overshoot == 0.0 or p.ring_hz <= 0.0 or p.ring_decay_s <= 0.0 or not len(d):
            return self
        w = 2 * np.pi * p.ring_hz
        t_peak = np.arctan(w * p.ring_decay_s) / w
        peak = np.exp(-t_peak / p.ring_decay_s) * np.sin(w * t_peak)
        size = p.overshoot * np.abs(d)
        room = np.where(d > 0, np.asarray(upper) - self.targets[1:],
                        self.targets[1:] - np.asarray(lower))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # no limit: inf
            gain = np.minimum.reduce([np.ones_like(d), np.asarray(rate) / (size * w),
                                      np.maximum(room, 0.0) / (size * peak)])
        gain = np.where(size > 0, gain, 1.0)
        return self if np.all(gain == 1.0) else replace(self, ring_gain=gain)

    @property
    def duration_s(self) -> float:
        return float(len(self.targets) * self.profile.hold_s + self.move_s.sum())

    def hold_intervals(self) -> FloatArray:
        """``(K, 2)`` start and end (s) of the hold at each target, ringing included."""
        hold = self.profile.hold_s
        starts = np.concatenate([[0.0], np.cumsum(self.move_s + hold)])[: len(self.targets)]
        return np.stack([starts, starts + hold], axis=1)

    def __call__(self, t: FloatArray) -> FloatArray:
        """Values ``(N, d)`` at times ``t`` (s from the plan's start); clamped outside."""
        t = np.asarray(t, dtype=float)
        p = self.profile
        holds = self.hold_intervals()
        x = self.targets
        out = np.repeat(x[:1], t.size, axis=0)
        for i in range(len(x)):
            start, end = holds[i]
            inside = (t >= start) & ((t < end) if i < len(x) - 1 else np.ones_like(t, bool))
            out[inside] = x[i]
            if i > 0:
                since = t[inside] - start
                ring = np.exp(-since / p.ring_decay_s) * np.sin(2 * np.pi * p.ring_hz * since)
                step = p.overshoot * (x[i] - x[i - 1])
                if self.ring_gain is not None:
                    step = step * self.ring_gain[i - 1]
                out[inside] += step * ring[:, None]
            if i < len(x) - 1:
                moving = (t >= end) & (t < end + self.move_s[i])
                u = (t[moving] - end) / self.move_s[i]
                s = p.progress(u)
                out[moving] = x[i] + (x[i + 1] - x[i]) * s[:, None]
        return out


def sample_times(
    duration_s: float, rate_hz: float, jitter_s: float, rng: np.random.Generator
) -> FloatArray:
    """Sample instants (s) of a periodic sensor with a small uniform jitter (never reordering)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    jitter = min(jitter_s, 0.25 / rate_hz)
    return t + rng.uniform(-jitter, jitter, t.size) if jitter > 0 else t


def occlusions(
    duration_s: float,
    per_minute: float,
    length_s: tuple[float, float],
    rng: np.random.Generator,
) -> list[tuple[float, float]]:
    """Random intervals (start, end) in s during which a tracked model is not published."""
    count = rng.poisson(per_minute * duration_s / 60.0)
    starts = np.sort(rng.uniform(0.0, duration_s, count))
    lengths = rng.uniform(length_s[0], length_s[1], count)
    return [(float(s), float(s + d)) for s, d in zip(starts, lengths, strict=True)]


def visible(t: FloatArray, hidden: Sequence[tuple[float, float]]) -> NDArray[np.bool_]:
    """Which instants fall outside every occlusion interval."""
    keep = np.ones(t.shape, dtype=bool)
    for start, end in hidden:
        keep &= (t < start) | (t >= end)
    return keep

"""Timestamped streams read from a recording: poses, joint positions, wrenches.

A stream is a frozen dataclass of numpy arrays, one row per message, sorted by strictly
increasing time ``t_ns`` (int64 nanoseconds, the header stamp by default). It remembers where it
came from (``source``: file names, ``topic``) so that later errors can name them.

Frames: a :class:`PoseStream` holds ``T_pc``, the pose of frame ``child_frame_id`` {c} in frame
``frame_id`` {p}: ``position`` is ``r_p^{cp}`` (m), ``quat_xyzw`` the unit quaternion of
``C_pc`` stored (x, y, z, w) as in ROS messages.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from casadi_calib import lie
from casadi_calib.errors import DataError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

QUAT_NORM_TOLERANCE = 1e-3
"""Accepted deviation of a recorded quaternion's norm from 1 before it is normalised.

Bridges that compute in float32 publish norms off by ~1e-7; anything beyond 1e-3 is not a
rotation a tracker meant to send (a zeroed quaternion from an occluded model, a corrupt field)."""


def format_stamp(t_ns: int) -> str:
    """``sec.nanosec`` of an int64 nanosecond stamp, exact (no float rounding)."""
    sign = "-" if t_ns < 0 else ""
    sec, nsec = divmod(abs(int(t_ns)), 1_000_000_000)
    return f"{sign}{sec}.{nsec:09d} s"


def where(source: str, topic: str, index: int | None = None, t_ns: int | None = None) -> str:
    """Location prefix of an error message: ``file: topic /x: message 12 (stamp 3.000000000 s)``."""
    text = f"{source}: topic {topic}"
    if index is not None:
        text += f": message {index}"
        if t_ns is not None:
            text += f" (stamp {format_stamp(t_ns)})"
    return text


_T = TypeVar("_T", bound="TimedStream")


@dataclass(frozen=True)
class TimedStream:
    """Rows of values at strictly increasing stamps ``t_ns`` (int64 ns)."""

    t_ns: IntArray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def _value_arrays(self) -> dict[str, FloatArray]:
        return {}

    def take(self: _T, rows: slice | IntArray) -> _T:
        """The stream restricted to some rows (a slice or an index array), same metadata."""
        n = len(self)
        changes = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray) and value.shape[:1] == (n,):
                changes[f.name] = value[rows]
        return replace(self, **changes)

    def between(self: _T, start_ns: int | None = None, stop_ns: int | None = None) -> _T:
        """Messages with ``start_ns <= t_ns < stop_ns`` (either bound may be open)."""
        lo = 0 if start_ns is None else int(np.searchsorted(self.t_ns, start_ns, side="left"))
        hi = len(self) if stop_ns is None else int(np.searchsorted(self.t_ns, stop_ns, "left"))
        return self.take(slice(lo, hi))

    def repaired(self: _T) -> tuple[_T, str | None]:
        """The stream without the messages whose stamp does not exceed every earlier one (a
        duplicate or a step back in time), and a one-line note counting them (``None``: none
        dropped). For ``[data] stamps = "repair"``; :meth:`validated` then checks the rest."""
        if len(self) < 2:
            return self, None
        earlier = np.maximum.accumulate(self.t_ns)
        bad = np.r_[False, self.t_ns[1:] <= earlier[:-1]]
        if not bad.any():
            return self, None
        i = int(np.flatnonzero(bad)[0])
        duplicate = int((self.t_ns[1:][bad[1:]] == earlier[:-1][bad[1:]]).sum())
        source, topic = getattr(self, "source", ""), getattr(self, "topic", "")
        note = (
            f"{where(source, topic, i, int(self.t_ns[i]))}: stamps repaired: dropped "
            f"{int(bad.sum())} of {len(self)} messages ({duplicate} duplicate, "
            f"{int(bad.sum()) - duplicate} decreasing stamps; the first at message {i})"
        )
        return self.take(np.flatnonzero(~bad)), note

    def validated(self: _T) -> _T:
        """Check a freshly read stream; a :class:`PoseStream` comes back with unit quaternions.

        Raises :class:`DataError`, naming file, topic, message index and stamp, on non-finite
        values, a zero or non-unit quaternion (``| |q| - 1 | > QUAT_NORM_TOLERANCE``), or stamps
        that do not strictly increase (a duplicate or a step back in time)."""
        source, topic = getattr(self, "source", ""), getattr(self, "topic", "")
        for what, values in self._value_arrays().items():
            bad_rows = ~np.isfinite(values).all(axis=1)
            if bad_rows.any():
                i = int(np.flatnonzero(bad_rows)[0])
                raise DataError(
                    f"{where(source, topic, i, int(self.t_ns[i]))}: non-finite {what} "
                    f"{values[i].tolist()} ({int(bad_rows.sum())} such messages)"
                )
        if len(self) > 1:
            dt = np.diff(self.t_ns)
            bad = np.flatnonzero(dt <= 0)
            if bad.size:
                i = int(bad[0]) + 1
                kind = "duplicate" if dt[i - 1] == 0 else "decreasing"
                raise DataError(
                    f"{where(source, topic, i, int(self.t_ns[i]))}: {kind} stamp after "
                    f"{format_stamp(int(self.t_ns[i - 1]))} ({bad.size} such messages); stamps "
                    'must strictly increase: give [data] stamps = "repair" to drop those '
                    'messages (counted in a warning), or [data] stamp = "receive" if the '
                    "publisher's header stamps are unreliable"
                )
        if isinstance(self, PoseStream):
            norms = np.linalg.norm(self.quat_xyzw, axis=1)
            bad_q = np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE
            if bad_q.any():
                i = int(np.flatnonzero(bad_q)[0])
                kind = "zero" if norms[i] == 0 else "non-unit"
                raise DataError(
                    f"{where(source, topic, i, int(self.t_ns[i]))}: {kind} quaternion "
                    f"(x, y, z, w) = {self.quat_xyzw[i].tolist()} with norm {norms[i]:.6g} "
                    f"({int(bad_q.sum())} such messages; tolerance {QUAT_NORM_TOLERANCE:g})"
                )
            return cast(_T, replace(self, quat_xyzw=self.quat_xyzw / norms[:, None]))
        return self


@dataclass(frozen=True)
class PoseStream(TimedStream):
    """Poses ``T_pc`` over time; see the module docstring for frames and units."""

    position: FloatArray
    quat_xyzw: FloatArray
    frame_id: str = ""
    child_frame_id: str = ""
    topic: str = ""
    source: str = ""

    def _value_arrays(self) -> dict[str, FloatArray]:
        return {"position": self.position, "quaternion": self.quat_xyzw}

    def matrices(self) -> FloatArray:
        """``(N, 4, 4)`` homogeneous transforms ``T_pc``."""
        C = lie.quat_xyzw_to_rotation(self.quat_xyzw)
        return np.asarray(lie.transform(C, self.position)).reshape(-1, 4, 4)

    def inverted(self) -> PoseStream:
        """The stream of ``T_cp = T_pc^-1`` (``r_c_pc = -C_pc^T r_p_cp``, the conjugate
        quaternion), frames swapped: a camera's view of a fixed target as the camera's pose in
        the target's frame. Noise ``T_pc exp(xi)`` becomes ``T_cp exp(-Ad(T_pc) xi)``."""
        C = np.asarray(lie.quat_xyzw_to_rotation(self.quat_xyzw)).reshape(-1, 3, 3)
        position = -np.einsum("nji,nj->ni", C, self.position)
        quat = self.quat_xyzw * np.array([-1.0, -1.0, -1.0, 1.0])
        return replace(self, position=position, quat_xyzw=quat, frame_id=self.child_frame_id,
                       child_frame_id=self.frame_id)


@dataclass(frozen=True)
class JointStream(TimedStream):
    """Joint positions over time, columns in the order of ``names`` (rad or m per joint type).

    ``velocity`` is ``None`` unless every message carried one velocity per requested joint."""

    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray | None = None
    topic: str = ""
    source: str = ""

    def _value_arrays(self) -> dict[str, FloatArray]:
        arrays = {"joint position": self.position}
        if self.velocity is not None:
            arrays["joint velocity"] = self.velocity
        return arrays


@dataclass(frozen=True)
class WrenchStream(TimedStream):
    """Force ``f_s`` (N) and torque ``tau_s`` (N m) measured in the sensor frame ``frame_id``."""

    force: FloatArray
    torque: FloatArray
    frame_id: str = ""
    topic: str = ""
    source: str = ""

    def _value_arrays(self) -> dict[str, FloatArray]:
        return {"force": self.force, "torque": self.torque}


Stream = PoseStream | JointStream | WrenchStream


def message_sigma(values: FloatArray) -> FloatArray:
    """Per-component noise of one message, ``1.4826 MAD(x_k-1 - 2 x_k + x_k+1) / sqrt(6)``
    (white noise: a second difference has 6 sigma^2; smooth motion adds little, the moves
    between still stretches are outvoted by the median)."""
    if len(values) < 3:
        return np.zeros(np.shape(values)[1:])
    d2 = values[2:] - 2.0 * values[1:-1] + values[:-2]
    return np.asarray(1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
                      / np.sqrt(6.0))


def rotation_signal(quat_xyzw: FloatArray) -> FloatArray:
    """Twice the vector part of the quaternions made sign-continuous: near any one orientation
    a rotation vector (rad), whose differences are the orientation's changes."""
    q = np.array(quat_xyzw, dtype=float)
    flip = np.r_[False, np.sum(q[1:] * q[:-1], axis=1) < 0]
    q[np.logical_xor.accumulate(flip)] *= -1.0
    return 2.0 * q[:, :3]


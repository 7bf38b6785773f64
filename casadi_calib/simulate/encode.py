"""Bulk encoding of messages with constant strings (frame ids, joint names) into ROS1 or CDR bytes.

The inverse of :mod:`casadi_calib.io.decode`, for writing simulated and benchmark bags quickly:
when every message of a topic carries the same strings, every message has the same layout, so a
whole topic is one ``(N, size)`` byte matrix filled column block by column block. The layouts
are those of rosbags' serializers (checked byte for byte in the tests): ROS1 is packed little
endian; CDR has a 4-byte encapsulation header ``00 01 00 00`` and aligns each primitive to its
size relative to the end of that header.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Rows = NDArray[np.uint8]


@dataclass
class _Layout:
    """Column blocks of a fixed-size message; ``put`` computes offsets as fields are appended."""

    n: int
    cdr: bool
    size: int = 0
    blocks: list[tuple[int, NDArray[np.uint8]]] = field(default_factory=list)

    def _align(self, k: int) -> None:
        if self.cdr:
            self.size += (-self.size) % k

    def put(self, values: NDArray[np.generic], dtype: str) -> None:
        """One primitive per message (or ``(N, k)`` of them) of a little-endian dtype."""
        item = np.dtype(dtype).itemsize
        self._align(item)
        data = np.ascontiguousarray(np.asarray(values).astype(dtype)).reshape(self.n, -1)
        raw = data.view(np.uint8).reshape(self.n, -1)
        self.blocks.append((self.size, raw))
        self.size += raw.shape[1]

    def put_constant(self, data: bytes, align: int = 1) -> None:
        self._align(align)
        row = np.frombuffer(data, dtype=np.uint8)
        self.blocks.append((self.size, np.broadcast_to(row, (self.n, row.size))))
        self.size += row.size

    def put_u32(self, value: int) -> None:
        self.put_constant(int(value).to_bytes(4, "little"), align=4)

    def put_string(self, text: str) -> None:
        data = text.encode() + (b"\0" if self.cdr else b"")
        self.put_u32(len(data))
        self.put_constant(data)

    def put_header(self, stamp_ns: NDArray[np.int64], frame_id: str) -> None:
        if not self.cdr:
            self.put(np.arange(self.n), "<u4")  # seq
        sec, nsec = np.divmod(np.asarray(stamp_ns, dtype=np.int64), 1_000_000_000)
        self.put(sec, "<i4" if self.cdr else "<u4")
        self.put(nsec, "<u4")
        self.put_string(frame_id)

    def put_doubles(self, values: NDArray[np.float64]) -> None:
        """A variable-length float64[] that happens to have the same length in every message."""
        values = np.asarray(values, dtype=float).reshape(self.n, -1)
        self.put_u32(values.shape[1])
        if values.shape[1]:
            self.put(values, "<f8")

    def rows(self) -> Rows:
        prefix = 4 if self.cdr else 0
        out = np.zeros((self.n, prefix + self.size), dtype=np.uint8)
        if self.cdr:
            out[:, 1] = 1  # encapsulation: CDR, little endian
        for offset, raw in self.blocks:
            out[:, prefix + offset : prefix + offset + raw.shape[1]] = raw
        return out


def transform_stamped(
    stamp_ns: NDArray[np.int64],
    position: NDArray[np.float64],
    quat_xyzw: NDArray[np.float64],
    frame_id: str,
    child_frame_id: str,
    cdr: bool,
) -> Rows:
    """geometry_msgs/TransformStamped rows: ``T_pc`` with {p} = frame_id, {c} = child_frame_id."""
    layout = _Layout(len(stamp_ns), cdr)
    layout.put_header(stamp_ns, frame_id)
    layout.put_string(child_frame_id)
    layout.put(np.hstack([position, quat_xyzw]), "<f8")
    return layout.rows()


def pose_stamped(
    stamp_ns: NDArray[np.int64],
    position: NDArray[np.float64],
    quat_xyzw: NDArray[np.float64],
    frame_id: str,
    cdr: bool,
) -> Rows:
    """geometry_msgs/PoseStamped rows."""
    layout = _Layout(len(stamp_ns), cdr)
    layout.put_header(stamp_ns, frame_id)
    layout.put(np.hstack([position, quat_xyzw]), "<f8")
    return layout.rows()


def wrench_stamped(
    stamp_ns: NDArray[np.int64],
    force: NDArray[np.float64],
    torque: NDArray[np.float64],
    frame_id: str,
    cdr: bool,
) -> Rows:
    """geometry_msgs/WrenchStamped rows (N, N m in the sensor frame ``frame_id``)."""
    layout = _Layout(len(stamp_ns), cdr)
    layout.put_header(stamp_ns, frame_id)
    layout.put(np.hstack([force, torque]), "<f8")
    return layout.rows()


def joint_state(
    stamp_ns: NDArray[np.int64],
    names: Sequence[str],
    position: NDArray[np.float64],
    velocity: NDArray[np.float64] | None = None,
    effort: NDArray[np.float64] | None = None,
    frame_id: str = "",
    cdr: bool = False,
) -> Rows:
    """sensor_msgs/JointState rows, columns of ``position`` in the order of ``names``."""
    n = len(stamp_ns)
    layout = _Layout(n, cdr)
    layout.put_header(stamp_ns, frame_id)
    layout.put_u32(len(names))
    for name in names:
        layout.put_string(name)
    empty = np.zeros((n, 0))
    for values in (position, velocity, effort):
        layout.put_doubles(empty if values is None else values)
    return layout.rows()

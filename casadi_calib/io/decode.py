"""Bulk decoding of raw ROS1 and CDR message bytes with numpy.

rosbags' per-message ``deserialize`` builds a Python object per message and field (about 100k
msg/s); the fields calibration needs sit at offsets that numpy can compute for a whole batch at
once. Two layouts are handled:

- *Header + strings + doubles* (TransformStamped, PoseStamped, WrenchStamped, and the pose of an
  Odometry): the header's ``frame_id`` (and a ``child_frame_id``) are variable-length strings, so
  each message's offsets are computed from its own length fields, then the float64 block is
  gathered. ROS1: ``seq u32, sec u32, nsec u32, len u32, bytes, [len u32, bytes], f64...``,
  packed. CDR (ROS2, XCDR1 little endian): a 4-byte encapsulation header, then
  ``sec i32, nsec u32, len u32, bytes+NUL``, next string aligned to 4, doubles aligned to 8
  relative to the end of the encapsulation header.
- *Template* (JointState): names and array lengths rarely change within a topic, so every
  message whose length and non-numeric bytes equal those of a template message has the same
  layout; positions are then a fixed slice of each row. Messages matching no template are
  returned to the caller for rosbags' deserializer.

A decoder returns ``None`` for messages it cannot vouch for (big-endian CDR, lengths that do not
add up); the caller falls back to rosbags, which also produces the error for corrupt bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FIXED_LAYOUTS: dict[str, tuple[int, int, bool]] = {
    "geometry_msgs/msg/TransformStamped": (2, 7, True),
    "geometry_msgs/msg/PoseStamped": (1, 7, True),
    "geometry_msgs/msg/WrenchStamped": (1, 6, True),
    "geometry_msgs/msg/PoseWithCovarianceStamped": (1, 7, False),
    "nav_msgs/msg/Odometry": (2, 7, False),
}
"""Message type -> (strings before the doubles, doubles used, doubles end the message)."""

_PAD = 64


@dataclass(frozen=True)
class Batch:
    """Raw messages of one topic laid end to end: ``buf[starts[i] : starts[i] + sizes[i]]``."""

    buf: NDArray[np.uint8]
    starts: NDArray[np.int64]
    sizes: NDArray[np.int64]

    @classmethod
    def from_raw(cls, raws: list[bytes | memoryview]) -> Batch:
        sizes = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
        starts = np.zeros(len(raws), dtype=np.int64)
        np.cumsum(sizes[:-1], out=starts[1:])
        # Padding keeps the gathers of rows already marked bad (read at offset 0) in range.
        buf = np.frombuffer(b"".join([*raws, bytes(_PAD)]), dtype=np.uint8)
        return cls(buf, starts, sizes)

    @classmethod
    def from_parts(cls, parts: list[tuple[NDArray[np.uint8], NDArray[np.int64],
                                          NDArray[np.int64]]]) -> Batch:
        """The messages at ``starts`` (of ``sizes`` bytes) of each part's buffer, in order:
        one part's buffer itself (when it has the room of the padding), else each part's span
        of its buffer copied end to end."""
        if len(parts) == 1 and parts[0][0].size >= _PAD:
            return cls(*parts[0])
        spans, starts, offset = [], [], 0
        for buf, start, size in parts:
            lo, hi = int(start.min()), int((start + size).max())
            spans.append(buf[lo:hi])
            starts.append(start - lo + offset)
            offset += hi - lo
        joined = np.concatenate([*spans, np.zeros(_PAD, dtype=np.uint8)])
        return cls(joined, np.concatenate(starts), np.concatenate([p[2] for p in parts]))

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def raw(self, i: int) -> memoryview:
        """Message ``i``'s bytes."""
        start = int(self.starts[i])
        return self.buf[start:start + int(self.sizes[i])].data


def _gather(buf: NDArray[np.uint8], offsets: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """``(n, width)`` bytes starting at each offset (offsets already checked to lie in ``buf``).

    Messages of one topic usually have one size, so their fields sit at evenly spaced offsets:
    then a strided view copied once replaces a fancy-index gather (and its ``(n, width)``
    int64 index array), about ten times faster."""
    n = offsets.shape[0]
    if n > 1:
        stride = int(offsets[1] - offsets[0])
        if stride > 0 and np.all(np.diff(offsets) == stride):
            first = int(offsets[0])
            view = np.lib.stride_tricks.as_strided(
                buf[first:], shape=(n, width), strides=(stride, 1), writeable=False
            )
            return view.copy()
    return buf[offsets[:, None] + np.arange(width)]


def _u32(buf: NDArray[np.uint8], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Little-endian uint32 at each offset."""
    return _gather(buf, offsets, 4).view("<u4").reshape(-1).astype(np.int64)


def _f64(buf: NDArray[np.uint8], offsets: NDArray[np.int64], count: int) -> NDArray[np.float64]:
    """``count`` little-endian float64 at each offset, ``(n, count)``."""
    return _gather(buf, offsets, 8 * count).view("<f8").reshape(-1, count)


@dataclass(frozen=True)
class FixedDecoded:
    """Stamps and doubles of a batch; rows where ``ok`` is False must be deserialized instead."""

    stamp_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    ok: NDArray[np.bool_]
    frame_id: str
    child_frame_id: str


def decode_fixed(batch: Batch, msgtype: str, cdr: bool) -> FixedDecoded:
    """Header stamp and the float64 block of a fixed-layout message type, for a whole batch."""
    n_strings, n_doubles, ends = FIXED_LAYOUTS[msgtype]
    buf, starts, ends_at = batch.buf, batch.starts, batch.starts + batch.sizes
    n = len(batch)
    ok = np.ones(n, dtype=bool)
    base = starts + 4 if cdr else starts
    if cdr:
        # Encapsulation header 00 01: plain CDR, little endian; anything else goes to rosbags.
        ok &= batch.sizes >= 4
        ok &= (buf[starts] == 0) & (buf[starts + 1] == 1)
    pos = base + (0 if cdr else 4)
    fixed_min = 8 + 4 * n_strings + 8 * n_doubles
    ok &= ends_at - pos >= fixed_min
    safe = np.where(ok, pos, 0)
    sec = _u32(buf, safe)
    nsec = _u32(buf, safe + 4)
    if cdr:
        sec = np.where(sec >= 2**31, sec - 2**32, sec)
    pos = pos + 8
    names: list[tuple[int, int]] = []
    for _ in range(n_strings):
        if cdr:
            pos = base + ((pos - base + 3) & ~3)
        ok &= pos + 4 <= ends_at
        length = _u32(buf, np.where(ok, pos, 0))
        names.append((int(pos[0]) + 4, int(length[0])) if n else (0, 0))
        pos = pos + 4 + length
        ok &= pos <= ends_at
    if cdr:
        pos = base + ((pos - base + 7) & ~7)
    if ends:
        ok &= pos + 8 * n_doubles == ends_at
    else:
        ok &= pos + 8 * n_doubles <= ends_at
    values = _f64(buf, np.where(ok, pos, 0), n_doubles)
    stamp = sec * 1_000_000_000 + nsec
    frame, child = (_string(buf, names[i], cdr) if i < len(names) else "" for i in range(2))
    return FixedDecoded(stamp, values, ok, frame, child)


def _string(buf: NDArray[np.uint8], where: tuple[int, int], cdr: bool) -> str:
    start, length = where
    if cdr:
        length = max(length - 1, 0)  # CDR strings count their terminating NUL
    return bytes(buf[start : start + length]).decode("utf-8", errors="replace")


@dataclass(frozen=True)
class JointTemplate:
    """Layout of JointState messages sharing one message's names and array lengths.

    ``mask`` marks the bytes that must equal the template's (frame id, names, array lengths,
    padding); stamps and the float arrays are free. ``position_at``/``velocity_at`` are byte
    offsets of the arrays inside a message (``velocity_at`` is -1 when velocities are absent)."""

    size: int
    reference: NDArray[np.uint8]
    mask: NDArray[np.bool_]
    names: tuple[str, ...]
    position_at: int
    velocity_at: int


def joint_template(raw: bytes | memoryview, cdr: bool) -> JointTemplate | None:
    """Parse one JointState message's layout; ``None`` if it is not plainly laid out."""
    data = bytes(raw)
    size = len(data)
    free = np.zeros(size, dtype=bool)
    base = 4 if cdr else 0
    pos = base + (0 if cdr else 4)
    if size < pos + 16 or (cdr and data[:2] != b"\x00\x01"):
        return None
    free[pos : pos + 8] = True  # the stamp differs from message to message
    if not cdr:
        free[:4] = True  # and so does ROS1's header sequence number

    def align(p: int, k: int) -> int:
        return base + ((p - base + k - 1) // k) * k if cdr else p

    def u32(p: int) -> int:
        if p + 4 > size:
            raise IndexError
        return int.from_bytes(data[p : p + 4], "little")

    try:
        pos += 8
        pos += 4 + u32(pos)
        pos = align(pos, 4)
        count = u32(pos)
        pos += 4
        names = []
        for _ in range(count):
            pos = align(pos, 4)
            length = u32(pos)
            text = data[pos + 4 : pos + 4 + length]
            names.append(text[:-1] if cdr else text)
            pos += 4 + length
        offsets = []
        for _ in range(3):  # position, velocity, effort
            pos = align(pos, 4)
            n = u32(pos)
            pos = align(pos + 4, 8) if n else pos + 4  # CDR pads only before a first element
            offsets.append((pos, n))
            free[pos : pos + 8 * n] = True
            pos += 8 * n
    except IndexError:
        return None
    if pos != size or offsets[0][1] != count:
        return None
    velocity_at = offsets[1][0] if offsets[1][1] == count else -1
    return JointTemplate(
        size=size,
        reference=np.frombuffer(data, dtype=np.uint8),
        mask=~free,
        names=tuple(n.decode("utf-8", errors="replace") for n in names),
        position_at=offsets[0][0],
        velocity_at=velocity_at,
    )


def _rows_view(batch: Batch, rows: NDArray[np.int64], size: int) -> NDArray[np.uint8]:
    """``(len(rows), size)`` bytes of messages of equal ``size``: a view when they are adjacent
    in the buffer (the usual case: one layout per topic), a gather otherwise."""
    starts = batch.starts[rows]
    if rows.size and np.all(np.diff(starts) == size):
        first = int(starts[0])
        return batch.buf[first : first + rows.size * size].reshape(rows.size, size)
    return batch.buf[starts[:, None] + np.arange(size)]


def match_template(
    batch: Batch, rows: NDArray[np.int64], template: JointTemplate
) -> NDArray[np.bool_]:
    """Which of ``rows`` have exactly the template's layout."""
    same_size = batch.sizes[rows] == template.size
    candidates = rows[same_size]
    fixed = np.flatnonzero(template.mask)
    equal = np.ones(candidates.size, dtype=bool)
    for chunk in range(0, candidates.size, 4096):  # bounds the gather's temporary index arrays
        part = _rows_view(batch, candidates[chunk : chunk + 4096], template.size)
        equal[chunk : chunk + 4096] = (part[:, fixed] == template.reference[fixed]).all(axis=1)
    result = np.zeros(rows.shape[0], dtype=bool)
    result[np.flatnonzero(same_size)[equal]] = True
    return result


def decode_template(
    batch: Batch, rows: NDArray[np.int64], template: JointTemplate, cdr: bool
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64] | None]:
    """Header stamps, positions and velocities (or ``None``) of rows matching ``template``."""
    n = len(template.names)
    at = batch.starts[rows] + 4  # after ROS1's seq or CDR's encapsulation header
    sec = _u32(batch.buf, at)
    if cdr:
        sec = np.where(sec >= 2**31, sec - 2**32, sec)
    stamp = sec * 1_000_000_000 + _u32(batch.buf, at + 4)
    position = _f64(batch.buf, batch.starts[rows] + template.position_at, n) if n else None
    velocity = None
    if template.velocity_at >= 0 and n:
        velocity = _f64(batch.buf, batch.starts[rows] + template.velocity_at, n)
    if position is None:
        position = np.zeros((rows.shape[0], 0))
    return stamp, position, velocity

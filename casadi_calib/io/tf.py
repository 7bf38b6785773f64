"""The pose of one frame in another, composed along the recorded TF tree over time.

Edges come from ``/tf`` (dynamic) and ``/tf_static`` (constant); each child has one parent. For
frames {c} and {p} with nearest common ancestor {a},

    T_pc(t) = T_ap(t)^-1 @ T_ac(t),   T_ac = T_a1 @ T_12 @ ... @ T_kc  (edges down the tree).

Output times are the stamps of the dynamic edge on the path with the fewest messages; the other
dynamic edges are interpolated there (slerp), and times outside any dynamic edge's recorded span,
or inside one of its gaps longer than ``max_gap_ns``, are dropped: never extrapolated.
"""

from __future__ import annotations

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import DataError
from casadi_calib.io.collect import EdgeSeries
from casadi_calib.io.streams import FloatArray, PoseStream
from casadi_calib.io.timing import interpolate_poses

Edges = dict[tuple[str, str], EdgeSeries]


def _parents(edges: Edges, source: str) -> dict[str, str]:
    parents: dict[str, str] = {}
    for parent, child in edges:
        if child in parents and parents[child] != parent:
            raise DataError(
                f"{source}: TF frame {child!r} has two parents, {parents[child]!r} and "
                f"{parent!r}; a TF tree gives each frame one parent"
            )
        parents[child] = parent
    return parents


def _chain(parents: dict[str, str], frame: str) -> list[str]:
    """``frame``, its parent, grandparent, ... up to the root."""
    chain = [frame]
    while chain[-1] in parents:
        chain.append(parents[chain[-1]])
        if len(chain) > len(parents) + 1:
            raise DataError(f"TF tree has a cycle through frame {frame!r}")
    return chain


def tf_path(edges: Edges, frame: str, reference: str, source: str) -> tuple[list, list]:
    """Edges from the common ancestor down to ``reference`` and down to ``frame``."""
    parents = _parents(edges, source)
    known = set(parents) | set(parents.values())
    for name in (frame, reference):
        if name not in known:
            raise DataError(
                f"{source}: TF frame {name!r} not found; the recorded frames are: "
                f"{', '.join(sorted(known)) or 'none'}"
            )
    up_frame, up_reference = _chain(parents, frame), _chain(parents, reference)
    common = next((f for f in up_frame if f in up_reference), None)
    if common is None:
        raise DataError(
            f"{source}: TF frames {frame!r} (root {up_frame[-1]!r}) and {reference!r} (root "
            f"{up_reference[-1]!r}) are not connected"
        )

    def down(chain: list[str]) -> list[tuple[str, str]]:
        below = chain[: chain.index(common)]
        return [(parents[c], c) for c in reversed(below)]

    return down(up_reference), down(up_frame)


def _edge_stream(
    series: EdgeSeries, stamp: str, name: str, source: str, notes: list[str] | None = None
) -> PoseStream:
    t = np.array(series.stamp if stamp == "header" else series.recv, dtype=np.int64)
    values = np.array(series.values, dtype=float).reshape(-1, 7)
    order = np.argsort(t, kind="stable")
    t, values = t[order], values[order]
    if series.static:
        # Latched /tf_static is re-sent on reconnects: the last value of each edge holds.
        t, values = t[-1:], values[-1:]
    parent, child = name.split("->")
    topic = "/tf_static" if series.static else "/tf"
    stream = PoseStream(t, values[:, :3], values[:, 3:], parent, child, topic, source)
    if notes is not None:
        stream, note = stream.repaired()
        if note:
            notes.append(f"{note} (TF edge {name})")
    return stream.validated()


def lookup(
    edges: Edges,
    frame: str,
    reference: str,
    *,
    stamp: str = "header",
    source: str = "",
    max_gap_ns: int | None = None,
    notes: list[str] | None = None,
) -> PoseStream:
    """``T_pc`` with {c} = ``frame`` and {p} = ``reference``, over time (see the module doc).
    With ``notes`` (``stamps = "repair"``), an edge's out-of-order stamps are dropped and noted.
    A path of static edges only gives one pose (at its latest stamp): it holds throughout."""
    frame, reference = frame.lstrip("/"), reference.lstrip("/")
    to_reference, to_frame = tf_path(edges, frame, reference, source)
    path = to_reference + to_frame
    streams = {
        e: _edge_stream(edges[e], stamp, f"{e[0]}->{e[1]}", source, notes) for e in path
    }
    dynamic = [e for e in path if not edges[e].static]
    if dynamic:
        t = streams[min(dynamic, key=lambda e: len(streams[e]))].t_ns
    else:
        t = np.array([max(int(s.t_ns[-1]) for s in streams.values())] if path else [0], np.int64)
    valid = np.ones(t.shape, dtype=bool)
    matrices: dict[tuple[str, str], FloatArray] = {}
    for e in dynamic:
        _, ok = interpolate_poses(streams[e], t, max_gap_ns)
        valid &= ok
    t = t[valid]
    if t.size == 0:
        raise DataError(
            f"{source}: TF {reference} -> {frame}: the dynamic transforms on the path "
            f"({', '.join(f'{p}->{c}' for p, c in dynamic)}) never overlap in time"
        )
    for e in path:
        if edges[e].static:
            matrices[e] = np.broadcast_to(streams[e].matrices()[0], (t.size, 4, 4))
        else:
            matrices[e] = interpolate_poses(streams[e], t, max_gap_ns)[0].matrices()
    eye = np.broadcast_to(np.eye(4), (t.size, 4, 4))
    T_ar = eye.copy()
    for e in to_reference:
        T_ar = T_ar @ matrices[e]
    T_af = eye.copy()
    for e in to_frame:
        T_af = T_af @ matrices[e]
    T_rf = np.asarray(lie.se3_inverse(T_ar)) @ T_af
    quat = np.asarray(lie.rotation_to_quat_xyzw(T_rf[:, :3, :3])).reshape(-1, 4)
    return PoseStream(t, T_rf[:, :3, 3].copy(), quat, reference, frame, "/tf", source)

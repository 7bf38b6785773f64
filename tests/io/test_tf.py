"""io/tf.py: the TF tree's lookups on edges built in memory (no bag): the two-parents and
not-connected refusals line by line, frame names with ROS1's leading slash, the output times
of the sparsest dynamic edge, gaps, latched static edges and the returned stream's labels,
each against poses composed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.errors import DataError
from casadi_calib.io.collect import EdgeSeries
from casadi_calib.io.tf import lookup

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
SOURCE = "r.bag"


def _series(static: bool, stamps: list[int], x: list[float]) -> EdgeSeries:
    """An edge translated by ``x`` along its parent's x at each stamp, no rotation."""
    return EdgeSeries(static, list(stamps), [s + 1 for s in stamps],
                      [[xi, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] for xi in x])


def test_a_frame_with_two_parents_is_refused_naming_both() -> None:
    edges = {("world", "base"): _series(True, [T0], [1.0]),
             ("odom", "base"): _series(True, [T0], [2.0])}
    with pytest.raises(DataError) as info:
        lookup(edges, "base", "world", source=SOURCE)
    assert str(info.value) == ("r.bag: TF frame 'base' has two parents, 'world' and 'odom'; a "
                               "TF tree gives each frame one parent")


def test_frames_of_two_trees_name_each_root() -> None:
    edges = {("world", "base"): _series(True, [T0], [1.0]),
             ("base", "arm"): _series(True, [T0], [1.0]),
             ("map", "camera"): _series(True, [T0], [1.0]),
             ("camera", "tool"): _series(True, [T0], [1.0])}
    with pytest.raises(DataError) as info:
        lookup(edges, "arm", "tool", source=SOURCE)
    assert str(info.value) == ("r.bag: TF frames 'arm' (root 'world') and 'tool' (root 'map') "
                               "are not connected")


def test_leading_slashes_of_both_names_are_ros1_spelling() -> None:
    """Only the slashes go: a frame whose name starts with X keeps it."""
    edges = {("world", "Xbase"): _series(True, [T0], [0.25])}
    T = lookup(edges, "/Xbase", "/world", source=SOURCE)
    np.testing.assert_array_equal(T.position, [[0.25, 0.0, 0.0]])


def test_times_are_the_sparsest_dynamic_edges_and_gaps_are_dropped() -> None:
    """world -> base at 20 Hz (x = 1), base -> tool at 100 Hz (x = 1e-3 per ms of its time;
    the edge that sorts first by name, so the sparsest is not the first edge by chance); the
    tool's pose in the world at world -> base's stamps inside the tool's span, the tool
    interpolated linearly there by hand; a 30 ms gap in base -> tool drops the stamp inside
    it with ``max_gap_ns = 20 ms``."""
    fast = [T0 + 10 * MS * i for i in range(21) if i not in (10, 11)]  # a gap 90 .. 120 ms
    slow = [T0 + 50 * MS * i + 5 * MS for i in range(4)]  # 5, 55, 105, 155 ms
    edges = {("world", "base"): _series(False, slow, [1.0] * 4),
             ("base", "tool"): _series(False, fast, [1e-3 * (t - T0) / MS for t in fast])}
    T = lookup(edges, "tool", "world", source=SOURCE, max_gap_ns=20 * MS)
    kept = [slow[0], slow[1], slow[3]]  # 105 ms lies in the gap
    np.testing.assert_array_equal(T.t_ns, kept)
    np.testing.assert_allclose(T.position[:, 0], [1.0 + 1e-3 * (t - T0) / MS for t in kept],
                               rtol=0, atol=1e-12)
    assert (T.topic, T.source) == ("/tf", SOURCE)
    assert (T.frame_id, T.child_frame_id) == ("world", "tool")
    everything = lookup(edges, "tool", "world", source=SOURCE)  # no gap limit: all four
    np.testing.assert_array_equal(everything.t_ns, slow)


def test_a_latched_static_edge_holds_its_last_value() -> None:
    """/tf_static re-sent with a new value: the last one holds; a static path is one pose at
    the latest stamp."""
    edges = {("world", "base"): _series(True, [T0, T0 + 5 * MS, T0 + 9 * MS], [1.0, 2.0, 3.0]),
             ("base", "arm"): _series(True, [T0 + 2 * MS], [0.5])}
    T = lookup(edges, "arm", "world", source=SOURCE)
    np.testing.assert_array_equal(T.t_ns, [T0 + 9 * MS])
    np.testing.assert_allclose(T.position, [[3.5, 0.0, 0.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(T.matrices()[0][:3, :3], np.eye(3), rtol=0, atol=1e-15)


def test_a_frame_in_itself_is_the_identity() -> None:
    edges = {("world", "base"): _series(True, [T0], [1.0])}
    T = lookup(edges, "base", "base", source=SOURCE)
    np.testing.assert_array_equal(T.t_ns, [0])
    np.testing.assert_allclose(T.matrices()[0], np.eye(4), rtol=0, atol=0)


def test_an_edges_bad_value_and_its_repair_name_the_edge() -> None:
    """A non-finite value of /tf is refused naming the topic and the file; with ``notes``, an
    edge's duplicate stamp (the sort by stamp leaves no other repair) is dropped and noted
    with the file, the topic and the edge's name."""
    bad = _series(False, [T0, T0 + MS, T0 + 2 * MS], [0.0, float("nan"), 0.0])
    with pytest.raises(DataError, match=r"^r\.bag: topic /tf: "):
        lookup({("world", "base"): bad}, "base", "world", source=SOURCE)
    twice = EdgeSeries(False, [T0, T0 + MS, T0 + MS, T0 + 2 * MS], [1, 2, 3, 4],
                       [[float(k), 0, 0, 0, 0, 0, 1] for k in range(4)])
    notes: list[str] = []
    T = lookup({("world", "base"): twice}, "base", "world", source=SOURCE, notes=notes)
    assert len(notes) == 1 and notes[0].startswith("r.bag: topic /tf: message 2 "), notes
    assert notes[0].endswith(" (TF edge world->base)"), notes
    np.testing.assert_array_equal(T.position[:, 0], [0.0, 1.0, 3.0])

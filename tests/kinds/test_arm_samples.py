"""kinds/arm_samples.py: what an arm problem reads from its recordings (the clock offset's
segments here; the samples themselves are tested through the arm kind)."""

from __future__ import annotations

from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.io.sampling import rotation_offset
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.timing import Segment, segment_offsets
from casadi_calib.kinds import arm_samples, common
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.kinds.arm_samples import read_samples
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


class _Read(Exception):
    """Raised by a spy once the clock offsets are known: the windows are not cut."""


def test_the_bundled_arms_segments_are_their_own_grids_offsets() -> None:
    """The bundled arm recording (a base, 8 windows, the offset estimated): the whole
    recording's clock offset, as ``read_samples`` computes it, is :func:`rotation_offset` of
    ``T_ae(q)``'s turning and the tool's (relative to the base), to the bit; each of the
    clock-jump check's 6 segments, cut from that computation's grid, is within 0.1 of its
    standard error of :func:`rotation_offset` on the streams cut to the segment (the base
    interpolated again and a grid of its own: what the kind computed before). The bound as
    in ``tests/io/test_sampling.py``'s segments test: the grids' phase (under the 0.2 ms
    step) moves the refined peak by nanoseconds, and the speeds within 0.05 s of a
    segment's ends (about 1 % of a 40 s segment, cut in a still) by at most ``~sqrt(0.01)``
    = 0.1 of its sigma; measured on this recording: 7-116 ns, at most 1e-4 sigma. Spies
    keep the streams, the grid and the segments and stop the read before the windows.
    1.7-2.3 s on a 2-core machine at load 4-12 (the arm's forward kinematics built, the
    recording read, its offset and the segments twice): the kind's wiring on a real
    recording, which the simulated streams of ``tests/io/test_sampling.py`` (0.4-0.6 s) do
    not exercise."""
    spec: Any = load_problem(PROBLEMS / "arm.toml")
    calibrator = arm_calibrator(spec)
    streams: dict[str, Any] = {}
    grids: list[Any] = []
    segments: list[Segment] = []
    read = common.read
    grid_of = arm_samples.turning_grid

    def spy_read(*args: Any, **kwargs: Any) -> Any:
        streams.update(out := read(*args, **kwargs))
        return out

    def spy_grid(*args: Any, **kwargs: Any) -> Any:
        grids.append(out := grid_of(*args, **kwargs))
        return out

    def stop(found: list[Segment], origin_ns: int) -> None:
        segments.extend(found)
        raise _Read

    with (mock.patch.object(arm_samples.common, "read", spy_read),
          mock.patch.object(arm_samples, "turning_grid", spy_grid),
          mock.patch.object(arm_samples, "offset_change", stop), pytest.raises(_Read)):
        read_samples(spec, calibrator.model, None, calibrator.fk_poses)
    joints, tool, base = streams["q"], streams["tool"], streams["base"]
    C_ae = np.asarray(calibrator.fk_poses(joints.position))[:, :3, :3]
    fk_ae = PoseStream(joints.t_ns, np.zeros((len(joints), 3)), np.asarray(
        lie.rotation_to_quat_xyzw(C_ae)).reshape(-1, 4), topic=joints.topic)
    assert len(grids) == 1 and grids[0].offset() == rotation_offset(fk_ae, tool, base)
    own = segment_offsets(
        lambda lo, hi: rotation_offset(fk_ae.between(lo, hi), tool.between(lo, hi), base),
        joints, max(int(joints.t_ns[0]), int(tool.t_ns[0])),
        min(int(joints.t_ns[-1]), int(tool.t_ns[-1])))
    assert len(segments) == 6 and all(g.offset_ns is not None and g.std_s for g in segments)
    assert [(g.start_ns, g.stop_ns) for g in segments] == [(h.start_ns, h.stop_ns) for h in own]
    for g, h in zip(segments, own, strict=True):
        assert g.offset_ns is not None and g.std_s is not None
        assert h.offset_ns is not None and h.std_s is not None
        assert abs(g.offset_ns - h.offset_ns) / 1e9 <= 0.1 * h.std_s, (g, h)
        assert abs(g.std_s - h.std_s) <= 0.1 * h.std_s, (g, h)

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


def test_the_bundled_arms_clock_offsets_are_the_cut_streams() -> None:
    """The bundled arm recording (a base, 8 windows, the offset estimated): each of the
    clock-jump check's 6 segments, as ``read_samples`` computes it, is :func:`rotation_offset`
    of ``T_ae(q)``'s turning and the tool's (relative to the base) cut to that segment, to the
    bit: cutting the turning streams computed once moves no offset (the reference recomputes
    the base's interpolation per segment, as the kind did before; the whole recording's
    offset is one call either way, ``tests/io/test_sampling.py`` checks it is the same).
    Spies keep the streams and the segments and stop the read before the windows. 1.7-2 s on
    a 2-core machine at load 12 (the arm's forward kinematics built, the recording read, its
    offset and the segments twice): the kind's wiring on a real recording, which the
    simulated streams of ``tests/io/test_sampling.py`` (0.4-0.6 s) do not exercise."""
    spec: Any = load_problem(PROBLEMS / "arm.toml")
    calibrator = arm_calibrator(spec)
    streams: dict[str, Any] = {}
    segments: list[Segment] = []
    read = common.read

    def spy_read(*args: Any, **kwargs: Any) -> Any:
        streams.update(out := read(*args, **kwargs))
        return out

    def stop(found: list[Segment], origin_ns: int) -> None:
        segments.extend(found)
        raise _Read

    with (mock.patch.object(arm_samples.common, "read", spy_read),
          mock.patch.object(arm_samples, "offset_change", stop), pytest.raises(_Read)):
        read_samples(spec, calibrator.model, None, calibrator.fk_poses)
    joints, tool, base = streams["q"], streams["tool"], streams["base"]
    C_ae = np.asarray(calibrator.fk_poses(joints.position))[:, :3, :3]
    fk_ae = PoseStream(joints.t_ns, np.zeros((len(joints), 3)), np.asarray(
        lie.rotation_to_quat_xyzw(C_ae)).reshape(-1, 4), topic=joints.topic)
    expected = segment_offsets(
        lambda lo, hi: rotation_offset(fk_ae.between(lo, hi), tool.between(lo, hi), base),
        joints, max(int(joints.t_ns[0]), int(tool.t_ns[0])),
        min(int(joints.t_ns[-1]), int(tool.t_ns[-1])))
    assert segments == expected
    assert len(segments) == 6 and all(g.offset_ns is not None and g.std_s for g in segments)

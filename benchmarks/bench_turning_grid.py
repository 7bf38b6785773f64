"""The clock offset's turning grid of an arm recording: its time per step, and its numbers.

    python benchmarks/bench_turning_grid.py [--poses 30] [--seed 1] [--repeats 9]

The example arm recording with ``--poses`` stops (bench_verify.py's timing lab has 30: about
263 s, joints at 25 Hz, Vicon at 50 Hz) is simulated at ``--seed``; the end effector's and
the tool's turning streams are made as an arm problem with ``time_offset = "estimate"``
makes them (``kinds/arm_samples.py``: the forward kinematics' rotations, the tool relative to
the base). Then, ``--repeats`` times in this process, the steps that estimate the offset:
``turning_grid`` (both speeds on the 0.5 ms grid), ``grid.offset()`` (the correlation and
its standard error) and ``segment_offsets`` (the clock-jump check's parts, cut from the same
grid), after one call of each; the median, least and most of each (ms). Last, the numbers
(offset ns, sigma s, each part's), printed in full so that two trees' outputs (``PYTHONPATH``
another checkout) can be compared with ``diff``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

import numpy as np

from casadi_calib import lie
from casadi_calib.io.bags import JointTopic, PoseTopic, Recording
from casadi_calib.io.sampling import turning, turning_grid
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.timing import segment_offsets
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import coordinate_names
from casadi_calib.simulate import default_model, simulate
from casadi_calib.simulate.scenarios import _config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    model = default_model()
    names = list(coordinate_names(model))
    with tempfile.TemporaryDirectory() as tmp:
        sim = simulate("arm", tmp, config=_config("arm", args.seed, poses=args.poses))
        with Recording(sim.bag) as rec:
            s = rec.read({"q": JointTopic("/joint_states", names),
                          "tool": PoseTopic("/vicon/tool/tool"),
                          "base": PoseTopic("/vicon/base/base")})
    q, tool = s["q"], s["tool"]
    C = np.stack([pinocchio_pose(model, "ee", row, "arm_base")[:3, :3] for row in q.position])
    fk = PoseStream(q.t_ns, np.zeros((len(q), 3)),
                    np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4), topic=q.topic,
                    source=q.source)
    fk_turning, tool_turning = turning(fk), turning(tool, s["base"])
    origin = int(q.t_ns[0])
    span = (max(origin, int(tool.t_ns[0])), min(int(q.t_ns[-1]), int(tool.t_ns[-1])))
    grid = turning_grid(fk_turning, tool_turning)
    steps: dict[str, Callable[[], object]] = {
        "turning_grid": lambda: turning_grid(fk_turning, tool_turning),
        "grid.offset()": grid.offset,
        "segment_offsets": lambda: segment_offsets(
            lambda lo, hi: grid.part(fk_turning.between(lo, hi), tool_turning.between(lo, hi)),
            q, *span),
    }
    times: dict[str, list[float]] = {name: [] for name in steps}
    for step in steps.values():
        step()
    for _ in range(args.repeats):
        for name, step in steps.items():
            started = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - started)
    print(f"arm recording, seed {args.seed}, {args.poses} poses: {(q.t_ns[-1] - origin) / 1e9:.1f}"
          f" s, {len(q)} joint and {len(tool)} tool messages, {grid.grid.size} grid points")
    for name, values in times.items():
        print(f"{name:16s} median {1e3 * statistics.median(values):7.1f} ms (least "
              f"{1e3 * min(values):.1f}, most {1e3 * max(values):.1f}; {args.repeats} calls)")
    offset, std = grid.offset()
    print(f"offset {offset} ns, sigma {std!r} s")
    for part in segment_offsets(
            lambda lo, hi: grid.part(fk_turning.between(lo, hi), tool_turning.between(lo, hi)),
            q, *span):
        print(f"part {(part.start_ns - origin) / 1e9:.3f}-{(part.stop_ns - origin) / 1e9:.3f} s:"
              f" offset {part.offset_ns} ns, sigma {part.std_s!r} s")


if __name__ == "__main__":
    main()

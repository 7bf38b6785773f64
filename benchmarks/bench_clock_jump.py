"""Monte Carlo of the clock-jump check: false warnings on one clock, and jumps found.

    python benchmarks/bench_clock_jump.py --draws 200 --seed 5000 --jump-draws 50

The check (``io.timing.segment_offsets`` and ``offset_change``, as the arm kinds read a
recording with ``time_offset = "estimate"``): the recording cut into parts of at least
``MIN_PIECES`` moves, each part's clock offset from the turning speeds' correlation on the
whole recording's grid (``SpeedGrid.part``), a warning when two consecutive parts' offsets are
more than ``CHANGE_SIGMAS`` standard errors of their difference apart (and ``CHANGE_FLOOR_S``).
Both standard errors of a part are shown: ``cluster-robust`` (``K / (K - 1) sum_j G_j^2 /
I^2`` over its pieces, the check's before) and ``leverage`` (each piece's residual score
over ``1 - h_j``, ``h_j = I_j / I``: the jackknife, the check's now).

- ``constant``: the example arm recording (``scenarios``: 8 poses, joints at 25 Hz, Vicon at
  50 Hz, one 12 ms clock offset; bench_accuracy's whole_robot draws read this recording),
  seeds ``S + 4 i``. Per error: the z of consecutive parts' differences, ``(tau_2 - tau_1) /
  sqrt(s_1^2 + s_2^2)`` (N(0, 1) when the standard errors are right: std 1, ``|z|`` p99
  2.58), the share of pairs beyond 5, the recordings warned of a change.
- ``arm + J``: the same recordings with the Vicon stamps (tool and base) ``J`` later from a
  time drawn uniformly in the middle half of the recording (seeded per draw), for the jump
  sizes the tests simulate (40 ms: tests/io/test_sampling.py; 50 ms: recording_b of
  tests/kinds/test_arm_samples.py; 80 ms: tests/io/test_timing.py; 0.3 s: the clock_jump
  layout): the share of recordings warned (detection rate), first ``--jump-draws`` seeds.
- ``layout + J``: ``simulate.layouts.write_vicon`` (the clock_jump layout: a Panda's motion
  three times, 36 s, joints at 250 Hz, Vicon at 100 Hz) with the Vicon stamps ``J`` later from
  18 s on, seeds ``S + 4 i``; ``J = 0``: no jump (its false warnings).
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import DataError
from casadi_calib.io.bags import JointTopic, PoseTopic, Recording
from casadi_calib.io.sampling import turning, turning_grid
from casadi_calib.io.streams import JointStream, PoseStream
from casadi_calib.io.timing import (
    CHANGE_SIGMAS,
    Segment,
    offset_change,
    segment_offsets,
)
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import coordinate_names, load_urdf_string
from casadi_calib.simulate import default_model, simulate
from casadi_calib.simulate.layouts import write_vicon
from casadi_calib.simulate.panda import PANDA_ARM, PANDA_FINGERS, panda_urdf
from casadi_calib.simulate.scenarios import _config

JUMPS_S = (0.04, 0.05, 0.08, 0.3)
ERRORS = {"cluster-robust": False, "leverage": True}


def _fk_turning(model: object, frame: str, base: str, q: JointStream) -> PoseStream:
    """The end effector's rotations ``C_base,frame(q)`` at the joint stamps (no positions)."""
    C = np.stack([pinocchio_pose(model, frame, row, base)[:3, :3] for row in q.position])
    return PoseStream(q.t_ns, np.zeros((len(q), 3)),
                      np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4),
                      topic=q.topic, source=q.source)


def _later(stream: PoseStream, from_ns: int, jump_s: float) -> PoseStream:
    """``stream`` with the stamps from ``from_ns`` on ``jump_s`` later (a clock that jumps)."""
    late = np.where(stream.t_ns >= from_ns, round(jump_s * 1e9), 0).astype(np.int64)
    return replace(stream, t_ns=stream.t_ns + late)


def check(joints: JointStream, fk: PoseStream, tool: PoseStream,
          base: PoseStream | None) -> dict[str, list[Segment]]:
    """The parts of the clock-jump check (as ``kinds.arm_samples.read_samples`` cuts them)
    with each standard error of :data:`ERRORS`."""
    fk_turning, tool_turning = turning(fk), turning(tool, base)
    grid = turning_grid(fk_turning, tool_turning)
    span = (max(int(joints.t_ns[0]), int(tool.t_ns[0])),
            min(int(joints.t_ns[-1]), int(tool.t_ns[-1])))
    out = {}
    for name, leverage in ERRORS.items():
        def estimate(lo: int, hi: int, leverage: bool = leverage) -> tuple[int, float | None]:
            return grid.part(fk_turning.between(lo, hi), tool_turning.between(lo, hi),
                             leverage)
        out[name] = segment_offsets(estimate, joints, *span)
    return out


def arm_streams(seed: int, model: object,
                names: list[str]) -> tuple[JointStream, PoseStream, PoseStream, PoseStream]:
    """The example arm recording of ``seed``: joints, forward kinematics, tool, base."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = simulate("arm", tmp, config=_config("arm", seed))
        with Recording(sim.bag) as rec:
            s = rec.read({"q": JointTopic("/joint_states", names),
                          "tool": PoseTopic("/vicon/tool/tool"),
                          "base": PoseTopic("/vicon/base/base")})
    return s["q"], _fk_turning(model, "ee", "arm_base", s["q"]), s["tool"], s["base"]


def layout_streams(seed: int, jump_s: float) -> tuple[JointStream, PoseStream, PoseStream]:
    """The clock_jump layout's recording (``jump_s`` from 18 s on; 0: none)."""
    model = load_urdf_string(panda_urdf())
    with tempfile.TemporaryDirectory() as tmp:
        write_vicon(Path(tmp), seed=seed, name="jump",
                    jump=(18.0, jump_s) if jump_s else None, motions=3)
        with Recording(Path(tmp) / "jump.bag") as rec:
            s = rec.read({"q": JointTopic("/joint_states", (*PANDA_ARM, *PANDA_FINGERS)),
                          "tool": PoseTopic("/vicon/hand/hand")})
    return s["q"], _fk_turning(model, "panda_link8", "panda_link0", s["q"]), s["tool"]


def pair_z(segments: list[Segment]) -> list[float]:
    """The z of consecutive parts' offset differences (parts with an offset and an error)."""
    known = [g for g in segments if g.offset_ns is not None and g.std_s is not None]
    return [(b.offset_ns - a.offset_ns) / 1e9 / float(np.hypot(a.std_s, b.std_s))
            for a, b in itertools.pairwise(known)
            if a.offset_ns is not None and b.offset_ns is not None
            and a.std_s is not None and b.std_s is not None]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200, help="constant-offset recordings")
    parser.add_argument("--seed", type=int, default=5000, help="draw i uses seed S + 4 i")
    parser.add_argument("--jump-draws", type=int, default=50,
                        help="recordings per jump size (arm and layout)")
    args = parser.parse_args()
    started = time.time()
    model = default_model()
    names = list(coordinate_names(model))
    z: dict[str, list[float]] = {name: [] for name in ERRORS}
    warned = {name: 0 for name in ERRORS}
    found = {(kind, jump): {name: 0 for name in ERRORS}
             for kind in ("arm", "layout") for jump in JUMPS_S}
    found.update({("layout", 0.0): {name: 0 for name in ERRORS}})
    for i in range(args.draws):
        seed = args.seed + 4 * i
        joints, fk, tool, base = arm_streams(seed, model, names)
        origin = int(joints.t_ns[0])
        for name, segments in check(joints, fk, tool, base).items():
            z[name] += pair_z(segments)
            warned[name] += offset_change(segments, origin) is not None
        if i >= args.jump_draws:
            continue
        rng = np.random.default_rng([seed, 27])
        at_ns = origin + round(rng.uniform(0.25, 0.75) * (joints.t_ns[-1] - origin))
        for jump in JUMPS_S:
            try:
                parts = check(joints, fk, _later(tool, at_ns, jump), _later(base, at_ns, jump))
            except DataError:
                continue  # counted as not found
            for name, segments in parts.items():
                found["arm", jump][name] += offset_change(segments, origin) is not None
    for i in range(args.jump_draws):
        for jump in (0.0, *JUMPS_S):
            joints, fk, tool = layout_streams(args.seed + 4 * i, jump)
            for name, segments in check(joints, fk, tool, None).items():
                found["layout", jump][name] += offset_change(segments,
                                                             int(joints.t_ns[0])) is not None
    print(f"{args.draws} constant-offset arm recordings, seeds {args.seed} + 4 i; jumps: the "
          f"first {args.jump_draws}; CHANGE_SIGMAS {CHANGE_SIGMAS:g}; "
          f"{time.time() - started:.0f} s")
    print("\n| part's standard error | pairs | z std | |z| p99 | pairs |z| > 5 | "
          "recordings warned | " + " | ".join(
              f"{kind} + {1e3 * jump:g} ms found" if jump else f"{kind}, no jump: warned"
              for kind, jump in found) + " |")
    print("|---|---:|---:|---:|---:|---:|" + "---:|" * len(found))
    for name in ERRORS:
        values = np.array(z[name])
        cells = [f"{found[key][name]}/{args.jump_draws}" for key in found]
        print(f"| {name} | {values.size} | {values.std():.2f} | "
              f"{np.quantile(np.abs(values), 0.99):.2f} | "
              f"{100 * np.mean(np.abs(values) > 5):.2f} % | "
              f"{warned[name]}/{args.draws} ({100 * warned[name] / args.draws:.1f} %) | "
              + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

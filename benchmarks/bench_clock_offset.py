"""Monte Carlo of the arm recording's estimated clock offset and its reported sigma.

    python benchmarks/bench_clock_offset.py --draws 200 --seed 1000

Each draw simulates the example arm recording (``scenarios`` sensors and motion: 8 static
poses, joints at 25 Hz, Vicon at 50 Hz, 12 ms vicon_bridge latency) with seed ``S + 4 i`` and
estimates the clock offset as an arm problem with ``time_offset = "estimate"`` does:
``turning`` (the end effector's turning speed from the forward kinematics of the joints
against the tool's relative to the base, ``io.sampling.rotation_offset``; what the arm kinds
use), and ``joints`` (the joint speed against the tool's speed, ``io.timing.time_offset``;
without forward kinematics). Printed per method: the error's mean and spread, the reported
sigma (root mean square over the draws), ``mean(e^2) / mean(sigma^2)`` and the coverage of the
1- and 2-sigma intervals (68.3 % and 95.4 % for ``e / sigma ~ N(0, 1)``).
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from casadi_calib import lie
from casadi_calib.io.bags import JointTopic, PoseTopic, Recording
from casadi_calib.io.sampling import rotation_offset
from casadi_calib.io.streams import PoseStream
from casadi_calib.io.timing import time_offset
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import coordinate_names
from casadi_calib.simulate import default_model, simulate
from casadi_calib.simulate.scenarios import _config


def draw(seed: int, model: object, names: list[str]) -> dict[str, tuple[float, float]]:
    with tempfile.TemporaryDirectory() as tmp:
        sim = simulate("arm", tmp, config=_config("arm", seed))
        with Recording(sim.bag) as rec:
            s = rec.read({"q": JointTopic("/joint_states", names),
                          "tool": PoseTopic("/vicon/tool/tool"),
                          "base": PoseTopic("/vicon/base/base")})
    truth = float(sim.truth["time_offset_s"])
    q, tool, base = s["q"], s["tool"], s["base"]
    C = np.stack([pinocchio_pose(model, "ee", row, "arm_base")[:3, :3] for row in q.position])
    fk = PoseStream(q.t_ns, np.zeros((len(q), 3)),
                    np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4), topic=q.topic,
                    source=q.source)
    out = {}
    for method, (offset, std) in (("turning", rotation_offset(fk, tool, base)),
                                  ("joints", time_offset(q, tool))):
        out[method] = (offset / 1e9 - truth, np.nan if std is None else std)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1000, help="draw i uses seed S + 4 i")
    args = parser.parse_args()
    model = default_model()
    names = list(coordinate_names(model))
    rows = [draw(args.seed + 4 * i, model, names) for i in range(args.draws)]
    print(f"{args.draws} draws, seeds {args.seed} + 4 i")
    for method in ("turning", "joints"):
        e, s = (np.array([r[method][k] for r in rows]) for k in (0, 1))
        z = e / s
        print(f"{method}: error mean {1e3 * e.mean():+.3f} ms, spread {1e3 * e.std(ddof=1):.3f} "
              f"ms, reported sigma {1e3 * np.sqrt(np.nanmean(s**2)):.3f} ms, mean(e^2) / "
              f"mean(sigma^2) {np.mean(e**2) / np.nanmean(s**2):.2f}, within 1 sigma "
              f"{100 * np.mean(np.abs(z) < 1):.1f} %, within 2 sigma "
              f"{100 * np.mean(np.abs(z) < 2):.1f} %")


if __name__ == "__main__":
    main()

"""Planned poses against random ones, and the planner's time and memory.

    python benchmarks/bench_plan.py [--draws 200] [--random 200]

The mocap arm problem of the bundled mobile UR10 (frames arm_base, ee, tool; T_ba and T_et both
unknown, no priors or constraints, 0.5 mm / 1 mrad Vicon noise), joints within +-0.5 rad of a
home configuration (and, for comparison, within the URDF's full ranges about it): the planned K
poses (``casadi-calib plan``, A-optimal) against ``--random`` random K-pose sets drawn from the
same candidates. Sigma of a block's position is the RMS over x, y, z of the 1-sigma (mm),
predicted from the engine's covariance, and measured as the RMS error of ``--draws`` Monte
Carlo solves of the arm calibration (Pinocchio FK, closed-form start) on the planned set and
on the random set whose predicted sigma is the median one. Then the time of a plan of 2,000
candidates, K = 8 (in one process after a first run; and ``casadi-calib plan`` as a fresh
process, compile cache warm) and the command's peak resident memory.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from casadi_calib.errors import CalibError
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.kinds.arm_plan import span_vector
from casadi_calib.pipeline import load_problem
from casadi_calib.plan.arm import information, plan_arm, sample_candidates, summary_rows
from casadi_calib.plan.check import monte_carlo

HOME = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
FULL = "{ shoulder_pan_joint = 3.1, shoulder_lift_joint = 3.1, elbow_joint = 1.5, " \
       "wrist_1_joint = 3.1, wrist_2_joint = 3.1, wrist_3_joint = 3.1 }"


def problem_text(poses: int, span: str, candidates: int = 2000) -> str:
    return f"""kind = "arm"
[robot]
urdf = "bundled:mobile_ur10"
[noise]
sigma_position = 0.0005
sigma_rotation = 0.001
[plan]
poses = {poses}
home = {HOME}
span = {span}
candidates = {candidates}
"""


def _positions(labels: tuple[str, ...], units: tuple[str, ...], std: np.ndarray) -> tuple:
    rows = summary_rows(labels, units, std)
    return rows["T_ba xyz"], rows["T_et xyz"]


def _mc_positions(cal, q, draws, seed) -> tuple[float, float, int]:
    """Monte Carlo RMS position error (mm) of T_ba and T_et; failed solves are counted."""
    try:
        mc = monte_carlo(cal, q, draws, seed, 5e-4, 1e-3)
    except CalibError:
        return float("nan"), float("nan"), draws
    units = tuple("m" if c.split(".")[1] in "xyz" else "rad" for c in mc.labels)
    ba, et = _positions(mc.labels, units, mc.rms)
    return ba, et, 0


def compare(folder: Path, name: str, span: str, k: int, n_random: int, draws: int) -> list[str]:
    path = folder / f"{name.split()[0]}.toml"
    path.write_text(problem_text(k, span))
    spec = load_problem(path)
    cal = arm_calibrator(spec)
    plan = plan_arm(spec, cal)
    q_all = sample_candidates(np.asarray(HOME), span_vector(spec.plan, list(plan.joints)),
                              2000, 0)
    info = information(cal, q_all)
    rng = np.random.default_rng(1)
    sets = [rng.choice(len(q_all), k, replace=False) for _ in range(n_random)]
    predicted = np.array([_positions(info.labels, plan.units, info.std(s)) for s in sets])
    finite = np.all(np.isfinite(predicted), axis=1)
    score = np.where(finite, predicted.mean(axis=1), np.inf)
    median_set = sets[int(np.argsort(score)[len(score) // 2])]
    med = np.median(predicted, axis=0)
    planned = _positions(plan.labels, plan.units, plan.std)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mc_plan = _mc_positions(cal, plan.q, draws, 2)
        mc_rand = _mc_positions(cal, q_all[median_set], draws, 2)
    rows = []
    for j, block in enumerate(("T_ba", "T_et")):
        rows.append(
            f"| {name} | {block} | {planned[j]:.3f} | {med[j]:.3f} | {planned[j] / med[j]:.2f} | "
            f"{mc_plan[j]:.3f} | {mc_rand[j]:.3f} | {mc_plan[j] / mc_rand[j]:.2f} |"
        )
    print(f"  {name}: {int((~finite).sum())} of {n_random} random sets leave a direction "
          f"undetermined; Monte Carlo failures: plan {mc_plan[2]}, random {mc_rand[2]}")
    return rows


def timing(folder: Path, repeats: int) -> list[str]:
    path = folder / "time.toml"
    path.write_text(problem_text(8, "0.5"))
    spec = load_problem(path)
    plan_arm(spec)  # builds, compiles (or loads) the Jacobian
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        plan_arm(spec)
        times.append(time.perf_counter() - started)
    in_process = statistics.median(times)
    cmd = [sys.executable, "-m", "casadi_calib.cli", "plan", str(path), "--out",
           str(folder / "out")]
    walls = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        walls.append(time.perf_counter() - started)
    rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return [
        f"| plan, in one process (after a first run) | {in_process:.2f} s |",
        f"| `casadi-calib plan` fresh process, wall (imports included) | "
        f"{statistics.median(walls):.2f} s |",
        f"| `casadi-calib plan` peak RSS | {rss_mb:.0f} MB |",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--random", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--poses", type=int, default=6)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"K = {args.poses}, 2,000 candidates, {args.random} random sets, "
              f"{args.draws} Monte Carlo draws; position sigma, RMS over x, y, z (mm)")
        rows = [
            "| joints | block | planned, predicted | random median, predicted | ratio | "
            "planned, MC | median random set, MC | ratio |",
            "|---|---|--:|--:|--:|--:|--:|--:|",
        ]
        rows += compare(folder, "home +- 0.5 rad", "0.5", args.poses, args.random, args.draws)
        rows += compare(folder, "full ranges", FULL, args.poses, args.random, args.draws)
        print("\n".join(rows))
        print()
        print("| 2,000 candidates, K = 8 (curve to 16) | median of "
              f"{args.repeats} |\n|---|--:|")
        print("\n".join(timing(folder, args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

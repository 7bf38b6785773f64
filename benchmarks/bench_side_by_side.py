"""The default arm path and the compiled-cache load, two versions of the package side by side.

Run: ``python benchmarks/bench_side_by_side.py BEFORE AFTER [--n 10000] [--rounds 7]
[--solves 3]``, BEFORE and AFTER each a folder holding a ``casadi_calib`` package (e.g. an
export of main, ``git archive main | tar -x -C /tmp/before``, and this checkout).

Each round runs one fresh process per version, in alternating order so that both see the same
load: the process loads the compiled functions of the arm problem from its warm cache (its own
``$XDG_CACHE_HOME``, filled by a first process that is not counted) and then solves the default
path as a user calls it, ``ArmCalibrator(model).solve(q, T_wt, q_b=q_b)`` (closed-form start
included), once untimed and ``--solves`` times timed, on the samples of ``bench_arm.simulate``
(seed ``(0, N)``), then ``calibrate_arm`` twice on the same samples, the second call timed
(a user calling the one-shot function repeatedly). Printed: the median over all rounds of
each version's solve time (wall, and the process's CPU time over all threads, which a loaded
machine inflates less), cache load and second ``calibrate_arm``, their ratios, and the load
average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[3])
import numpy as np
import bench_arm
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.robot.model import bundled_urdf, load_urdf
try:  # both versions with the allocator the command sets (older ones set it on their own)
    from casadi_calib.engine.memory import keep_freed_memory
    keep_freed_memory()
except ImportError:
    pass
n, solves = int(sys.argv[1]), int(sys.argv[2])
model = load_urdf(bundled_urdf("mobile_ur10"))
sample = bench_arm.simulate(model, n, np.random.default_rng([0, n]))
cal = ArmCalibrator(model, backend="compiled")
data = {"tool": bench_arm.samples_matrix(sample)}
shape = cal.problem.sample(data).shape
t0 = time.perf_counter()
cal.problem.mapped_functions(shape)
load = time.perf_counter() - t0
cal.solve(sample["q"], sample["T_wt"], q_b=sample["q_b"])
times, cpu = [], []
for _ in range(solves):
    t0, c0 = time.perf_counter(), time.process_time()
    out = cal.solve(sample["q"], sample["T_wt"], q_b=sample["q_b"])
    times.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
from casadi_calib.calibrations.arm import calibrate_arm
args = (sample["q"], sample["T_wt"])
calibrate_arm(model, *args, q_b=sample["q_b"], backend="compiled")
t0 = time.perf_counter()
calibrate_arm(model, *args, q_b=sample["q_b"], backend="compiled")
again = time.perf_counter() - t0
print(json.dumps({"load": load, "solves": times, "cpu": cpu, "iterations": out.result.iterations,
                  "again": again}))
"""


def run(package: Path, cache: Path, n: int, solves: int) -> dict[str, object]:
    env = dict(os.environ, PYTHONPATH=str(package), XDG_CACHE_HOME=str(cache))
    bench = Path(__file__).resolve().parent
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(solves), str(bench)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tempfile.gettempdir(),
    )
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ")[0]
    except OSError:
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--n", type=int, default=10000)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--solves", type=int, default=3)
    args = parser.parse_args()
    versions = {"before": args.before.resolve(), "after": args.after.resolve()}
    caches = {k: Path(tempfile.mkdtemp(prefix=f"side-by-side-{k}-")) for k in versions}
    for k, package in versions.items():  # compiles into the version's cache; not counted
        run(package, caches[k], args.n, 1)
    start = loadavg()
    solves: dict[str, list[float]] = {k: [] for k in versions}
    cpu: dict[str, list[float]] = {k: [] for k in versions}
    loads: dict[str, list[float]] = {k: [] for k in versions}
    again: dict[str, list[float]] = {k: [] for k in versions}
    for r in range(args.rounds):
        order = list(versions) if r % 2 == 0 else list(versions)[::-1]
        for k in order:
            out = run(versions[k], caches[k], args.n, args.solves)
            solves[k].extend(out["solves"])  # type: ignore[arg-type]
            cpu[k].extend(out["cpu"])  # type: ignore[arg-type]
            loads[k].append(out["load"])  # type: ignore[arg-type]
            again[k].append(out["again"])  # type: ignore[arg-type]
        print(f"round {r + 1}: load average {loadavg()}", flush=True)
    med = {k: statistics.median(v) for k, v in solves.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    med_load = {k: statistics.median(v) for k, v in loads.items()}
    med_again = {k: statistics.median(v) for k, v in again.items()}
    print(
        f"N = {args.n}, {args.rounds} rounds x {args.solves} solves; load average {start} "
        f"at the start, {loadavg()} at the end"
    )
    for k in versions:
        print(
            f"{k:>6}: default path median {med[k] * 1e3:.1f} ms "
            f"(min {min(solves[k]) * 1e3:.1f}; CPU, all threads, {med_cpu[k] * 1e3:.1f}), "
            f"cache load median {med_load[k] * 1e3:.1f} ms "
            f"(min {min(loads[k]) * 1e3:.1f}), calibrate_arm called again median "
            f"{med_again[k] * 1e3:.1f} ms"
        )
    print(
        f"after / before: default path {med['after'] / med['before']:.2f} "
        f"(CPU {med_cpu['after'] / med_cpu['before']:.2f}), "
        f"cache load {med_load['after'] / med_load['before']:.2f}, "
        f"calibrate_arm again {med_again['after'] / med_again['before']:.2f}"
    )


if __name__ == "__main__":
    main()

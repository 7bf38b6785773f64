"""What report.html costs a batch: 100 copies of a small bundled problem solved with and without
reports, side by side in one process, median of several runs (the machines are shared).

    python benchmarks/bench_report.py                  # 100 copies of force.toml, 3 runs
    python benchmarks/bench_report.py --problem base_yaw --copies 100 --runs 5

Prints the batch time with and without reports, the reports' share, and the time spent in
the report builder itself (build_report + write per problem).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from casadi_calib.batch import run_batch
from casadi_calib.outputs import report as report_module

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def copies(problem: str, n: int, folder: Path) -> list[Path]:
    """``n`` copies of a bundled problem (its recordings by absolute path), named apart."""
    text = (PROBLEMS / f"{problem}.toml").read_text(encoding="utf-8")
    text = text.replace('"recordings/', f'"{PROBLEMS}/recordings/')
    out = []
    for k in range(n):
        path = folder / f"{problem}_{k:03d}.toml"
        path.write_text(text, encoding="utf-8")
        out.append(path)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="force", help="a bundled problem without [uses]")
    parser.add_argument("--copies", type=int, default=100)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    built: list[float] = []
    original = report_module.write_report

    def timed(*a: object, **k: object) -> Path:
        t = time.perf_counter()
        try:
            return original(*a, **k)  # type: ignore[arg-type]
        finally:
            built.append(time.perf_counter() - t)

    import casadi_calib.batch as batch

    batch.write_report = timed  # type: ignore[assignment]
    times: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        files = copies(args.problem, args.copies, Path(tmp))
        run_batch(files[:2], Path(tmp) / "warm")  # imports, compiled-code cache
        for _ in range(args.runs):
            for with_report in (False, True):
                out = Path(tmp) / f"out_{with_report}"
                t = time.perf_counter()
                outcomes = run_batch(files, out, report=with_report)
                times[with_report].append(time.perf_counter() - t)
                if not all(o.status == "ok" for o in outcomes):
                    raise SystemExit("a problem failed: " + next(
                        o.error for o in outcomes if o.status != "ok"))
                shutil.rmtree(out)
    without, with_ = statistics.median(times[False]), statistics.median(times[True])
    per_report = statistics.median(built) if built else float("nan")
    print(f"{args.copies} x {args.problem}.toml, median of {args.runs} runs")
    print(f"  batch without reports: {without:8.2f} s")
    print(f"  batch with reports:    {with_:8.2f} s   (+{100 * (with_ / without - 1):.1f} %)")
    print(f"  one report (build and write): {1e3 * per_report:.1f} ms "
          f"= {100 * per_report * args.copies / without:.1f} % of the batch without reports")


if __name__ == "__main__":
    main()

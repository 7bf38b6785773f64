"""Build and solve time of the engine on the two-transform chain problem.

    T_wt,i = T_wb,i @ T_ba @ T_ae,i @ T_et      (T_wb,i, T_ae,i known; T_ba, T_et estimated)

Run: ``python benchmarks/bench_engine.py [--sizes 1000 10000] [--repeats 5]``.
Prints, per N and backend (compiled C, CasADi VM), the time to build the problem (one-sample SX
functions), to build the IPOPT instance (one for every N) and the mapped functions for that N
(with compiling, or loading from the cache),
and the median IPOPT solve time over the repeats (from a start 0.1 m / 6 degrees
off), with IPOPT's iteration count and the error against the truth in units of the reported sigma.
"""

from __future__ import annotations

import argparse
import statistics
import time

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.engine.memory import keep_freed_memory
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual

SIGMA = np.array([5e-4, 5e-4, 5e-4, 1e-3, 1e-3, 1e-3])


def _pose(rng: np.random.Generator, scale: float) -> np.ndarray:
    return lie.se3_exp(np.r_[scale * rng.normal(size=3), rng.uniform(-2, 2, size=3)])


def _data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    T_ba, T_et = _pose(rng, 0.5), _pose(rng, 0.1)
    T_wb = lie.se3_exp(np.column_stack([rng.normal(size=(n, 3)), rng.uniform(-2, 2, (n, 3))]))
    T_ae = lie.se3_exp(np.column_stack([0.5 * rng.normal(size=(n, 3)), rng.uniform(-2, 2, (n, 3))]))
    noise = lie.se3_exp(SIGMA * rng.normal(size=(n, 6)))
    T_wt = T_wb @ T_ba @ T_ae @ T_et @ noise

    def flat(T: np.ndarray) -> np.ndarray:
        return T.transpose(0, 2, 1).reshape(n, 16)

    return np.hstack([flat(T_wb), flat(T_ae), flat(T_wt)]), {"T_ba": T_ba, "T_et": T_et}


def _residual(v: dict, d: ca.SX) -> ca.SX:
    wb, ae, wt = (ca.reshape(d[16 * k : 16 * (k + 1)], 4, 4) for k in range(3))
    return lie.pose_error(ca.mtimes([wb, v["T_ba"], ae, v["T_et"]]), wt)


def main() -> None:
    keep_freed_memory()  # as the command does: repeated solves keep their freed arrays
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(
        f"{'N':>7} {'backend':>9} {'build problem':>14} {'build IPOPT':>12} "
        f"{'solve (median)':>15} {'iters':>6} {'max |err|/sigma':>16}"
    )
    for n in args.sizes:
        data, truth = _data(n, rng)
        start = {k: v @ lie.se3_exp(np.r_[0.1, 0, 0, 0, 0, 0.1]) for k, v in truth.items()}
        for backend in ("compiled", "vm"):
            t0 = time.perf_counter()
            term = Residual("tool", ("T_ba", "T_et"), 48, 6, _residual, Noise(sigma=SIGMA))
            problem = Problem(
                [SE3Block("T_ba", start["T_ba"]), SE3Block("T_et", start["T_et"])],
                [term],
                backend=backend,
            )
            t1 = time.perf_counter()
            problem.gauss_newton_solver()
            problem.evaluator(problem.sample({"tool": data}))
            t2 = time.perf_counter()
            times, result = [], None
            for _ in range(args.repeats):
                result = problem.solve({"tool": data})
                times.append(result.solve_time)
            assert result is not None
            err = max(
                float(np.max(np.abs(lie.pose_error(result[k].value, truth[k])) / result[k].std))
                for k in truth
            )
            print(
                f"{n:>7} {backend:>9} {t1 - t0:>13.3f}s {t2 - t1:>11.3f}s "
                f"{statistics.median(times):>14.4f}s {result.iterations:>6} {err:>16.2f}"
            )


if __name__ == "__main__":
    main()

"""Arm calibration (T_ba, T_et) of a UR10 on a planar base: casadi_calib against the alternatives.

Run: ``pip install -e '.[bench]' && python benchmarks/bench_arm.py`` (options: ``--sizes``,
``--repeats``, ``--max-exact N`` and ``--max-scipy N`` to leave out methods 3 and 4 above N;
method 3 is left out above 10,000 by default: building its exact Hessian over 100,000 samples
took more than 14 GB of memory here).

All methods get the same simulated samples (bundled mobile_ur10 model; random arm
configurations and planar base poses; tool poses with 0.5 mm / 1 mrad noise; the generator seeded
with ``(--seed, N)``, so each row can be reproduced alone) and, but for 0, the same start (truth
moved by 3 cm and 3 degrees on every axis of both transforms):

0. casadi_calib as users call it: ``ArmCalibrator(model).solve(q, T_wt, q_b=q_b)``, the
   closed-form start included (compiled, warm cache, every core);
1. casadi_calib, compiled C (warm cache): Gauss-Newton Hessian through IPOPT's hess_lag, chunks
   of samples on every core the process may use (the default; 1b: the same on one thread);
2. casadi_calib, CasADi virtual machine, same formulation;
3. the plain formulation: IPOPT with its exact Hessian of the same mapped residual (VM);
4. scipy.optimize.least_squares(method="lm") on a residual written with Pinocchio's numeric
   forward kinematics (computed once per sample, as a careful user would) and pinocchio.log6,
   Jacobian by finite differences: what a user writes without this package.

Printed per N and method: median wall time of the solve over the repeats (every method, scipy
too, as often), iterations (scipy: every call of its residual, the finite differences included),
max error against the truth in units of casadi_calib's reported sigma, and the ratio to method 0.
Then, for
method 1: time per Gauss-Newton iteration against one compiled evaluation of the residual's
gradient and J^T J over the N samples (one pass, as the solver makes it); the cold build
(symbolic + C generation + compile) and the cache load time.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.calibrations.chain import planar_base
from casadi_calib.engine.evaluation import available_cores
from casadi_calib.engine.memory import keep_freed_memory
from casadi_calib.engine.native import codegen
from casadi_calib.robot.model import bundled_urdf, load_urdf

SIGMA = np.array([5e-4, 5e-4, 5e-4, 1e-3, 1e-3, 1e-3])
OFFSET = np.r_[0.03, 0.03, 0.03, np.radians([3.0, 3.0, 3.0])]


def simulate(model: Any, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    T_ba = lie.se3_exp(np.r_[0.25, -0.05, 0.65, 0.02, -0.03, 1.2])
    T_et = lie.se3_exp(np.r_[0.01, 0.02, 0.15, 0.1, -0.2, 0.3])
    q = rng.uniform(-np.pi, np.pi, size=(n, model.nv))
    q_b = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    data = model.createData()
    ee = model.getFrameId("ee")
    arm = model.getFrameId("arm_base")
    T_ae = np.empty((n, 4, 4))
    for i in range(n):
        pin.framesForwardKinematics(model, data, q[i])
        T_ae[i] = (data.oMf[arm].inverse() * data.oMf[ee]).homogeneous
    T_wb = planar_base(q_b)
    noise = lie.se3_exp(SIGMA * rng.normal(size=(n, 6)))
    T_wt = T_wb @ T_ba @ T_ae @ T_et @ noise
    return {"q": q, "q_b": q_b, "T_wb": T_wb, "T_wt": T_wt, "T_ba": T_ba, "T_et": T_et}


def scipy_lm(
    model: Any, sample: dict[str, np.ndarray], start: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], int]:
    """Method 4: least_squares 'lm' with numeric Pinocchio FK and log6, FD Jacobian."""
    data = model.createData()
    ee, arm = model.getFrameId("ee"), model.getFrameId("arm_base")
    T_ae = []
    for q in sample["q"]:
        pin.framesForwardKinematics(model, data, q)
        T_ae.append(data.oMf[arm].inverse() * data.oMf[ee])
    T_wb = [pin.SE3(T) for T in sample["T_wb"]]
    T_wt = [pin.SE3(T) for T in sample["T_wt"]]
    ba0, et0 = pin.SE3(start["T_ba"]), pin.SE3(start["T_et"])
    calls = 0

    def residual(x: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += 1
        ba = ba0 * pin.exp6(x[:6])
        et = et0 * pin.exp6(x[6:])
        out = np.empty((len(T_ae), 6))
        for i, (wb, ae, wt) in enumerate(zip(T_wb, T_ae, T_wt, strict=True)):
            out[i] = pin.log6((wb * ba * ae * et).inverse() * wt).vector
        return (out / SIGMA).ravel()

    sol = least_squares(residual, np.zeros(12), method="lm", x_scale="jac")
    return (
        {
            "T_ba": (ba0 * pin.exp6(sol.x[:6])).homogeneous,
            "T_et": (et0 * pin.exp6(sol.x[6:])).homogeneous,
        },
        calls,
    )


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def samples_matrix(sample: dict[str, np.ndarray]) -> np.ndarray:
    n = len(sample["q"])
    return np.hstack(
        [
            sample["T_wb"].transpose(0, 2, 1).reshape(n, 16),
            sample["q"],
            sample["T_wt"].transpose(0, 2, 1).reshape(n, 16),
        ]
    )


def evaluation_time(
    cal: ArmCalibrator, sample: dict[str, np.ndarray], start: dict[str, np.ndarray]
) -> float:
    """Median time of one compiled pass over all samples: residual, Jacobian, cost, gradient
    and J^T J (what one Gauss-Newton iteration needs), on the samples as the solver holds them."""
    problem = cal.problem
    evaluator = problem.evaluator(problem.sample({"tool": samples_matrix(sample)}))
    fns, arr = evaluator.terms["tool"]
    V = np.asarray(
        problem._tangent_map(np.zeros(problem.layout.nx), problem.layout.nominal_vector(start))[0]
    ).ravel()
    t, _ = timed(lambda: fns.gauss_newton(V, arr.data, arr.whitening, arr.mask), 5)
    return t


def run_size(
    model: Any, n: int, repeats: int, max_exact: int, max_scipy: int, rng: np.random.Generator
) -> dict[str, float]:
    """The rows of one N; returns the median times by label."""
    sample = simulate(model, n, rng)
    truth = {k: sample[k] for k in ("T_ba", "T_et")}
    start = {k: v @ lie.se3_exp(OFFSET) for k, v in truth.items()}
    rows: list[tuple[str, float, int, float]] = []
    sigma: dict[str, np.ndarray] = {}
    per_iteration = t_eval = float("nan")

    def solve(cal: ArmCalibrator, exact: bool) -> Any:
        return cal.solve(
            sample["q"], sample["T_wt"], q_b=sample["q_b"], initial=start, exact_hessian=exact
        )

    cores = available_cores()
    default = ArmCalibrator(model, backend="compiled")

    def solve_default() -> Any:
        return default.solve(sample["q"], sample["T_wt"], q_b=sample["q_b"])

    solve_default()  # builds (and compiles) outside the timing
    t, out = timed(solve_default, repeats)
    sigma = {k: out.result[k].std for k in truth}
    err = max(
        float(np.max(np.abs(lie.pose_error(getattr(out, k), truth[k])) / sigma[k])) for k in truth
    )
    rows.append((f"0 default: closed-form start {cores}t", t, out.result.iterations, err))
    for label, backend, exact, threads in (
        (f"1 casadi_calib compiled {cores}t", "compiled", False, None),
        ("1b compiled, 1 thread", "compiled", False, 1),
        ("2 casadi_calib VM", "vm", False, None),
        ("3 IPOPT exact Hessian", "vm", True, None),
    ):
        if exact and n > max_exact:
            continue
        cal = ArmCalibrator(model, backend=backend, threads=threads)
        solve(cal, exact)  # builds (and compiles) outside the timing
        t, out = timed(lambda cal=cal, exact=exact: solve(cal, exact), repeats)
        if not sigma:
            sigma = {k: out.result[k].std for k in truth}
        err = max(
            float(np.max(np.abs(lie.pose_error(getattr(out, k), truth[k])) / sigma[k]))
            for k in truth
        )
        rows.append((label, t, out.result.iterations, err))
        if backend == "compiled" and threads is None:
            per_iteration = out.result.solve_time / max(1, out.result.iterations)
            t_eval = evaluation_time(cal, sample, start)
    if n <= max_scipy:
        t, (est, nfev) = timed(lambda: scipy_lm(model, sample, start), repeats)
        err = max(float(np.max(np.abs(lie.pose_error(est[k], truth[k])) / sigma[k])) for k in truth)
        rows.append(("4 scipy lm + pinocchio FD", t, nfev, err))
    base = rows[0][1]
    for label, t, iters, err in rows:
        print(
            f"{n:>7} {label:<32} {t:>8.4f}s {iters:>6} {err:>15.2f} {t / base:>10.1f}x", flush=True
        )
    print(
        f"{n:>7}   per Gauss-Newton iteration {per_iteration * 1e3:.2f} ms; one compiled "
        f"gradient + J^T J evaluation {t_eval * 1e3:.2f} ms "
        f"(ratio {per_iteration / t_eval:.2f})",
        flush=True,
    )
    return {label: t for label, t, _, _ in rows}


def cold_and_cached(model: Any, n: int, rng: np.random.Generator) -> None:
    """A fresh cache and calibrator (symbolic build, C generation, compile), then a new
    calibrator loading the same entries from the cache."""
    data = {"tool": samples_matrix(simulate(model, n, rng))}
    os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="bench-cold-")
    t0 = time.perf_counter()
    cal = ArmCalibrator(model, backend="compiled")
    cal.problem.mapped_functions(cal.problem.sample(data).shape)
    cold = time.perf_counter() - t0
    fresh = ArmCalibrator(model, backend="compiled")
    shape = fresh.problem.sample(data).shape
    t0 = time.perf_counter()
    fresh.problem.mapped_functions(shape)
    load = time.perf_counter() - t0
    print(
        f"cold build + C generation + compile (N={n}): {cold:.2f} s; "
        f"cache load of the same {len(codegen.LAST_BUILD.loaded_from_cache)} functions: "
        f"{load * 1e3:.1f} ms "
        f"(compiled {len(codegen.LAST_BUILD.compiled)}, "
        f"from cache {len(codegen.LAST_BUILD.loaded_from_cache)})"
    )
    for kinematics in ("offsets", "placements"):  # issue 16: <= 2 s with offsets; 17: <= 3 s
        os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="bench-cold-")
        t0 = time.perf_counter()
        cal = ArmCalibrator(model, backend="compiled", kinematics=kinematics)  # type: ignore[arg-type]
        cal.problem.mapped_functions(cal.problem.sample(data).shape)
        print(f"cold build + C generation + compile, kinematics={kinematics!r} (N={n}): "
              f"{time.perf_counter() - t0:.2f} s", flush=True)


def main() -> None:
    keep_freed_memory()  # as the command does: repeated solves keep their freed arrays
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0, help="samples of N: rng (seed, N)")
    parser.add_argument(
        "--max-exact",
        type=int,
        default=10000,
        help="largest N for method 3 (its exact Hessian took over 14 GB at N=100,000)",
    )
    parser.add_argument(
        "--max-scipy",
        type=int,
        default=100000,
        help="largest N for method 4",
    )
    args = parser.parse_args()
    os.environ.setdefault("XDG_CACHE_HOME", tempfile.mkdtemp(prefix="bench-cache-"))
    model = load_urdf(bundled_urdf("mobile_ur10"))
    print(
        f"compiler: {codegen.find_compiler()}; cache: {codegen.cache_dir()}; "
        f"cores: {available_cores()}"
    )
    print("iters: IPOPT iterations for 1-3, residual evaluations (nfev) for 4")
    print(
        f"{'N':>7} {'method':<32} {'time':>9} {'iters':>6} {'max|err|/sigma':>15} "
        f"{'x default':>11}"
    )
    times = {
        n: run_size(
            model, n, args.repeats, args.max_exact, args.max_scipy,
            np.random.default_rng([args.seed, n]),
        )
        for n in args.sizes
    }
    default = next(iter(next(iter(times.values()))))
    sizes = sorted(times)
    for small, large in itertools.pairwise(sizes):
        print(
            f"default path, N = {large} against N = {small}: "
            f"{times[large][default] / times[small][default]:.1f}x the time"
        )
    for n in sizes:
        scipy = [t for label, t in times[n].items() if label.startswith("4 ")]
        if scipy:
            print(f"N = {n}: default path {scipy[0] / times[n][default]:.0f}x faster than scipy")
    cold_and_cached(model, args.sizes[0], np.random.default_rng([args.seed, 0]))


if __name__ == "__main__":
    main()

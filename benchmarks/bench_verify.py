"""``casadi-calib verify`` against the issue's must-reach figures (issue 31).

    python benchmarks/bench_verify.py [--draws 200] [--timing-windows 30] [--repeats 5]
    python benchmarks/bench_verify.py --skip-draws [--command-only | --in-process]   # timing
    python benchmarks/bench_verify.py --skip-draws --pairs 20 --against-tree OTHER_CHECKOUT

The bundled example lab (``casadi-calib simulate arm``: the mobile UR10, base rotation and
drive recordings, 8 arm windows, Vicon at 50 Hz with 0.3 mm / 1 mrad noise per message) is
solved once at seed 0: the old calibration. Then, per draw ``k = 1 .. draws``, a new lab is
simulated at seed ``k`` and verified against it (``verify_problem``, as the command does):

- ``same``: the same robot; verify of the arm and of the base must hold;
- ``same, base shared``: the new arm recording with the old lab's base recordings (its
  ``[uses] base`` the old ``base.toml``): verify of the arm must hold, with the base's
  zero-pose error, common to the old and the new T_ba, left out of the combined sigma;
- ``tool 1 mm``: the tool remounted by 1 mm (a direction drawn from the seed); the arm must
  be ``drifted`` with a ``T_et`` component among those moved (and no ``T_ba`` one);
- ``tool 0.2 deg``: the tool remounted by 0.2 deg; the same;
- ``zero 2 mm``: the base's Vicon model re-created 2 mm off; the base must be ``drifted``
  with ``zero_pose`` moved.

For ``same`` and ``same, base shared``, per T_ba and T_et component, the spread of the
change over the draws against the new result's 1-sigma without the error it shares with the
old one (``_spread``): 1 when the combined sigma's new part is honest.

Default tolerance (0.5 mm, 0.1 deg). Then the time of a verify of an arm problem with
``--timing-windows`` windows (old and new labs at that many windows), warm, the median of
``--repeats`` (wall clock and CPU time: the machines are shared), in two senses of warm:

- (a) the whole command, ``python -m casadi_calib.cli verify FILE --against DIR``, a new
  process per run after a first one: the compiled residual libraries are in the cache and the
  package's bytecode is written (to a private ``PYTHONPYCACHEPREFIX``, as an installed
  package has it), but every run starts Python and imports casadi, numpy, Pinocchio, rosbags
  and the package again; the process's own CPU time (user + system, from ``os.wait4``)
  beside its wall time (``--in-process`` leaves it out);
- (b) ``verify_problem`` (the library's call) in this process after one verify of the same
  files: modules imported, compiled libraries loaded, the calibrators kept; what a lab's
  script or a service verifying one recording after another pays (``--command-only`` leaves
  it out).

``--against-tree OTHER_CHECKOUT --pairs N``: instead, the whole command of this checkout and
of another (a worktree of an earlier commit), on the same files, ``N`` times each in turn
(A B B A ...: each pair's order alternates), after one run of each: per tree the median and
the least wall time, and the pairs' ratio this / other (median and range) of wall and CPU
time; the host's speed drifts within minutes, and a pair's two runs see the same host.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from casadi_calib.batch import run_batch
from casadi_calib.errors import CalibError
from casadi_calib.pipeline import load_problem
from casadi_calib.simulate import scenarios
from casadi_calib.simulate.faults import Fault
from casadi_calib.simulate.scenarios import write_examples
from casadi_calib.verify.compare import SE3_COMPONENTS
from casadi_calib.verify.run import Verification, verify_problem

SCENARIOS = {
    "same": None,
    "same, base shared": None,
    "tool 1 mm": ("tool_remounted", 1e-3, 0.0),
    "tool 0.2 deg": ("tool_remounted", 0.0, 0.0034906585039886592),
    "zero 2 mm": ("vicon_model_recreated", 2e-3, 0.0),
}


def _old(root: Path, seed: int = 0) -> Path:
    write_examples(["arm"], root / "old", seed=seed)
    outcomes = run_batch([root / "old" / "arm.toml"], root / "results", report=False)
    if any(o.status != "ok" for o in outcomes):
        sys.exit(f"the old calibration did not solve: {[o.error for o in outcomes]}")
    return root / "results"


def _draw(root: Path, results: Path, name: str, seed: int) -> bool | None:
    """One draw of a scenario: whether verify decided as it must; None when the simulated
    recording cannot be solved at all (an occlusion cost a window the base needs: verify then
    exits 1 with the recording's error, as solve does)."""
    spec = SCENARIOS[name]
    fault = None if spec is None else Fault(spec[0], spec[1], spec[2], seed=seed)
    lab = root / f"{name.replace(' ', '_')}_{seed}"
    write_examples(["arm"], lab, seed=seed, fault=fault)
    try:
        return _decide(lab, results, name, seed)
    except CalibError as err:
        print(f"    {name} seed {seed}: error: {' '.join(str(err).split())[:160]}")
        return None
    finally:
        shutil.rmtree(lab, ignore_errors=True)


Z: dict[str, list[dict[str, tuple[float, float]]]] = {}
"""Per scenario, per draw, each T_ba / T_et component's change and the new result's 1-sigma
without the error it shares with the old one (``sqrt(sigma_new^2 - common)``)."""


def _z(name: str, v: Verification) -> None:
    Z.setdefault(name, []).append({
        c.label: (c.change, math.sqrt(max((c.sigma_new or 0.0) ** 2 - c.common, 0.0)))
        for c in v.changes if c.sigma and c.component in SE3_COMPONENTS})


def _decide(lab: Path, results: Path, name: str, seed: int) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if name == "same, base shared":
            # the new arm recording with the old lab's base recordings: one base solve, its
            # zero pose's error common to the old and the new T_ba
            arm = lab / "arm_shared.toml"
            arm.write_text((lab / "arm.toml").read_text().replace(
                'base = "base.toml"', f'base = "{results.parent / "old" / "base.toml"}"'))
            a = verify_problem(load_problem(arm), results / "arm")
            _z(name, a)
            ok = a.status == "holds" and a.shared_uses == {"base": True}
            if not ok:
                print(f"    {name} seed {seed}: arm {a.status} {a.reasons[:1]}, shared "
                      f"{a.shared_uses}")
            return ok
        if name == "same":
            a = verify_problem(load_problem(lab / "arm.toml"), results / "arm")
            _z(name, a)
            b = verify_problem(load_problem(lab / "base.toml"), results / "base")
            ok = a.status == "holds" and b.status == "holds"
            if not ok:
                print(f"    {name} seed {seed}: arm {a.status} {a.reasons[:1]}, base "
                      f"{b.status} {b.reasons[:1]}")
            return ok
        if name.startswith("tool"):
            v = verify_problem(load_problem(lab / "arm.toml"), results / "arm")
            moved = [c.label for c in v.moved]
            ok = (v.status == "drifted" and any(m.startswith("T_et") for m in moved)
                  and not any(m.startswith("T_ba") for m in moved))
        else:
            v = verify_problem(load_problem(lab / "base.toml"), results / "base")
            moved = [c.label for c in v.moved]
            ok = v.status == "drifted" and any(m.startswith("zero_pose") for m in moved)
        if not ok:
            print(f"    {name} seed {seed}: {v.status}, moved {moved}, {v.reasons[:1]}")
        return ok


def _spread() -> None:
    """Per scenario that holds, each component's spread of the change over the draws against
    the new result's 1-sigma without the error in common (root mean square over the draws):
    with the old calibration one fixed draw, the change varies by the new result's own error
    alone, so the ratio is 1 when that part of the combined sigma is honest (0.90-1.10 is the
    95 % interval of a standard deviation from 200 draws, chi-square with 199 dof; 0.80-1.20
    from 50). Without the common error left out, ``same, base shared`` would give
    ``sqrt(sigma_new^2 - c) / sigma_new`` instead (T_ba.rz: about 0.45)."""
    for name, rows in Z.items():
        labels = [label for label in rows[0] if all(label in r for r in rows)]
        if len(rows) < 2 or not labels:
            continue
        ratio = {label: statistics.stdev(r[label][0] for r in rows)
                 / math.sqrt(statistics.fmean(r[label][1] ** 2 for r in rows))
                 for label in labels}
        print(f"{name}: spread of the change / the new 1-sigma without the common error, "
              f"{len(rows)} draws: " + ", ".join(f"{label} {value:.2f}"
                                                 for label, value in ratio.items()))


CHECKOUT = Path(__file__).resolve().parent.parent
"""The checkout whose package the whole-command runs import (first on ``PYTHONPATH``)."""


def _labs(root: Path, windows: int) -> tuple[Path, dict[str, Path]]:
    """The old result (seed 0) and the new files per variant (seed 1): as simulated (clock
    offset estimated from the recording) and with ``time_offset`` given."""
    poses = dict(scenarios.POSES)
    scenarios.POSES["arm"] = windows
    try:
        results = _old(root, seed=0)
        write_examples(["arm"], root / "new", seed=1)
    finally:
        scenarios.POSES.clear()
        scenarios.POSES.update(poses)
    new = root / "new"
    given = new / "arm_offset.toml"
    given.write_text((new / "arm.toml").read_text().replace(
        'time_offset = "estimate"', "time_offset = 0.012"))
    return results, {"clock offset estimated": new / "arm.toml",
                     "time_offset = 0.012 given": given}


def _command(path: Path, against: Path, env: dict[str, str],
             cwd: Path = CHECKOUT) -> tuple[float, float, int]:
    """One run of the whole command: wall s, CPU s (user + system of the process), exit.
    ``cwd`` is the checkout whose package runs (``python -m`` puts it first on the path)."""
    started = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "casadi_calib.cli", "verify", str(path), "--against",
         str(against)], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - started
    child.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_utime + usage.ru_stime, child.returncode


def _command_timing(root: Path, results: Path, files: dict[str, Path],
                    repeats: int) -> dict[str, tuple[float, float, list[int]]]:
    """Per variant, the median wall and CPU time of the whole command, warm (module doc), and
    the exit codes of the counted runs."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = os.pathsep.join(
        [str(CHECKOUT), *filter(None, [os.environ.get("PYTHONPATH")])])
    env["PYTHONPYCACHEPREFIX"] = str(root / "pycache")
    out = {}
    for label, path in files.items():
        runs = [_command(path, results / "arm", env) for _ in range(repeats + 1)][1:]
        out[label] = (statistics.median(r[0] for r in runs),
                      statistics.median(r[1] for r in runs), [r[2] for r in runs])
    return out


def _paired(root: Path, results: Path, files: dict[str, Path], other: Path,
            pairs: int) -> None:
    """Per variant, the whole command of this checkout against ``other``'s, ``pairs`` runs of
    each in turn (module doc); prints the medians, the least and the paired ratios."""
    base = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    base["PYTHONPYCACHEPREFIX"] = str(root / "pycache")
    trees = {"this": CHECKOUT, "other": other.resolve()}
    for label, path in files.items():
        runs: dict[str, list[tuple[float, float, int]]] = {name: [] for name in trees}
        for i in range(pairs + 1):
            order = list(trees) if i % 2 == 0 else list(reversed(trees))
            for name in order:
                env = dict(base, PYTHONPATH=str(trees[name]))
                run = _command(path, results / "arm", env, cwd=trees[name])
                if i:  # the first pair writes the bytecode
                    runs[name].append(run)
        wall = [a[0] / b[0] for a, b in zip(runs["this"], runs["other"], strict=True)]
        cpu = [a[1] / b[1] for a, b in zip(runs["this"], runs["other"], strict=True)]
        print(f"(a) {label}, {pairs} pairs, whole command: this "
              f"{statistics.median(r[0] for r in runs['this']):.3f} s median "
              f"({min(r[0] for r in runs['this']):.3f} least), {other} "
              f"{statistics.median(r[0] for r in runs['other']):.3f} s "
              f"({min(r[0] for r in runs['other']):.3f}); paired this / other: wall "
              f"{statistics.median(wall):.3f} ({min(wall):.2f}-{max(wall):.2f}), CPU "
              f"{statistics.median(cpu):.3f}; exit codes "
              f"{sorted({r[2] for rs in runs.values() for r in rs})}", flush=True)


def _timing(results: Path, files: dict[str, Path],
            repeats: int) -> dict[str, tuple[float, float, str]]:
    """Per variant of the new file the median wall and CPU time of a warm ``verify_problem``
    in this process, and where the last one spent it."""
    out = {}
    for label, path in files.items():
        spec = load_problem(path)
        times, cpu = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(repeats + 1):
                t, c = time.perf_counter(), time.process_time()
                v = verify_problem(spec, results / "arm")
                times.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
        split = (f"{v.status}, arm solve {v.solved.time_s:.3f} s wall of {v.time_s:.3f} s (the "
                 "rest: the base solve, the old result, the comparison, the evaluation)")
        out[label] = (statistics.median(times[1:]), statistics.median(cpu[1:]), split)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--first-seed", type=int, default=1,
                        help="the first draw's seed (to extend an earlier run)")
    parser.add_argument("--timing-windows", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS,
                        metavar="NAME", help=f"of {', '.join(map(repr, SCENARIOS))}")
    parser.add_argument("--skip-draws", action="store_true")
    parser.add_argument("--skip-timing", action="store_true")
    parser.add_argument("--command-only", action="store_true",
                        help="time the whole command only, not verify_problem in-process")
    parser.add_argument("--against-tree", type=Path, default=None, metavar="CHECKOUT",
                        help="time the whole command against another checkout's, in pairs")
    parser.add_argument("--pairs", type=int, default=20,
                        help="with --against-tree: runs of each (default 20)")
    parser.add_argument("--in-process", action="store_true",
                        help="time verify_problem in-process only, not the whole command")
    args = parser.parse_args()
    if args.command_only and args.in_process:
        parser.error("--command-only and --in-process leave nothing to time")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if not args.skip_draws:
            results = _old(root)
            seeds = range(args.first_seed, args.first_seed + args.draws)
            print(f"{args.draws} draws per scenario (seeds {seeds[0]}..{seeds[-1]}), old "
                  "calibration at seed 0")
            print("| scenario | must | passed / decided | rate | errors (not solvable) | "
                  "time per draw |")
            print("| --- | --- | --- | --- | --- | --- |")
            for name in args.scenarios:
                t = time.perf_counter()
                outcomes = [_draw(root, results, name, k) for k in seeds]
                passed = sum(o is True for o in outcomes)
                decided = sum(o is not None for o in outcomes)
                per = (time.perf_counter() - t) / args.draws
                must = {"same": "holds (arm, base)", "same, base shared": "holds (arm)"}.get(
                    name, "drifted, T_et" if name.startswith("tool") else "drifted, zero_pose")
                print(f"| {name} | {must} | {passed}/{decided} | "
                      f"{100 * passed / max(decided, 1):.1f} % | {args.draws - decided} | "
                      f"{per:.2f} s |", flush=True)
            _spread()
        if args.skip_timing:
            return
        results, files = _labs(root / "timing", args.timing_windows)
        if args.against_tree is not None:
            _paired(root, results, files, args.against_tree, args.pairs)
            return
        if not args.in_process:
            for label, (median, cpu, codes) in _command_timing(root, results, files,
                                                               args.repeats).items():
                print(f"(a) casadi-calib verify, arm problem with {args.timing_windows} windows, "
                      f"{label}, whole command, compile cache warm: median {median:.3f} s wall, "
                      f"{cpu:.3f} s CPU of {args.repeats} runs (exit codes {codes})", flush=True)
        if args.command_only:
            return
        for label, (median, cpu, split) in _timing(results, files, args.repeats).items():
            print(f"(b) verify_problem in a process that ran one, {args.timing_windows} windows, "
                  f"{label}: median {median:.3f} s wall, {cpu:.3f} s CPU of {args.repeats} "
                  f"runs; of the last: {split}", flush=True)


if __name__ == "__main__":
    main()

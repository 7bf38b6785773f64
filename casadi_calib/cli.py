"""The ``casadi-calib`` command.

    casadi-calib solve FILE... [--out DIR] [--jobs N] [--json] [--no-report] [--verbose]
    casadi-calib check FILE...
    casadi-calib simulate KIND --out DIR [--seed N] [--format ros1|sqlite3|mcap] [--joint-errors]
    casadi-calib simulate --layout tf|vicon|snapshot|repair|markers|marker_cluster|table|
        wrist_camera|clock_jump|flange
        --out DIR [--seed N]
    casadi-calib plan FILE --out DIR [--verify [--against DIR]]
    casadi-calib verify FILE --against DIR [--out DIR] [--json]
    casadi-calib demo

Exit codes: 0 every problem solved and passed its fit-quality gate; 1 a calibration or its data
failed; 2 usage error; 3 every problem solved but at least one is suspect (its weighted residuals
are outside the 99.9 % range of their chi-square distribution, or it uses a suspect problem:
the warnings say why); 5 every problem solved but some output file of one could not be written
(a warning names each and why; result.json and the other files are written; 5 is said before
3, 1 before both; ``check`` says 5 when an output file could not be written whatever the
solve finds). A ``weak`` problem (a component above its weak threshold, or fixed only by a
prior: named in the table and result.json's ``weak``) exits 0 like ``ok``: its fit is not in
doubt, and what it determines well is usable; a script that needs every component reads
``status`` or ``weak`` from ``--json`` or result.json. Bad input is one line on stderr naming
the file and key or topic at fault, never a traceback. verify: 0 the old calibration
holds, 4 it drifted, 3 the new recording's fit is suspect.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from casadi_calib.engine.memory import keep_freed_memory
from casadi_calib.errors import CalibError, SpecError
from casadi_calib.kinds import KINDS, kind_named
from casadi_calib.outputs.json_data import dumps
from casadi_calib.pipeline import export_problem, load_problem
from casadi_calib.verify.run import load_old, shared_uses, verify_problem
from casadi_calib.verify.write import document, table, write

if TYPE_CHECKING:
    from casadi_calib.batch import Outcome

# The imports in functions ("see top"): the other commands' modules (batch, check, demo, plan,
# simulate, verify.plan) are imported in their handlers. A command imports what it runs, and
# verify, the command a lab runs after every recording, does not pay for the simulator's and
# planner's imports (about 25 ms); the package's version is looked up in its metadata when
# --version asks, not for every parser built.

EXIT_FAILED = 1
"""A problem failed (bad input, bad data, no convergence)."""
EXIT_SUSPECT = 3
"""Every problem solved, but one or more failed the fit-quality gate."""
EXIT_NOT_WRITTEN = 5
"""Every problem solved, but an output file of one or more could not be written (its
result.json and other files were); said before :data:`EXIT_SUSPECT`."""
EXIT_DRIFTED = 4
"""verify: a component of the old calibration moved beyond its threshold."""


def _simulated_kinds() -> tuple[str, ...]:
    """The kinds whose example ``simulate`` records (a zero_pose example reads no recording)."""
    return tuple(n for n, k in KINDS.items() if k.example is not None and k.example.recordings)


def _jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return value


class _Version(argparse.Action):
    """``--version``: the package's version, read from its metadata when asked."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        from casadi_calib import __version__  # see top

        print(f"casadi-calib {__version__}")  # on stdout, as argparse's own "version" action
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="casadi-calib",
        description="Calibrate a mobile manipulator tracked by motion capture.",
    )
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="show the program's version number and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    solve = sub.add_parser(
        "solve",
        help="solve problem files (dependencies first); one result folder per problem",
        description="Solve problem files. Writes DIR/<name>/ per problem: its output files and "
        "result.json. Exit code 0 when every problem solved and passed its fit-quality gate, 1 "
        "when one failed, 5 when all solved but an output file of one could not be written, 3 "
        "when all solved but one is suspect.",
    )
    solve.add_argument("files", nargs="+", metavar="FILE", help="problem files (.toml)")
    solve.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        metavar="DIR",
        help="where the result folders go (default: ./results)",
    )
    solve.add_argument(
        "--jobs", type=_jobs, default=1, metavar="N", help="problems solved in parallel (default 1)"
    )
    solve.add_argument(
        "--no-report", action="store_true",
        help="skip report.html per problem and the batch's index.html",
    )
    solve.add_argument(
        "--verbose", action="store_true", help="also print each result's summary",
    )
    solve.add_argument(
        "--json",
        action="store_true",
        help="print the outcome of every problem as JSON instead of a table",
    )
    check = sub.add_parser(
        "check", help="validate problem files and open their recordings, without solving",
        description="Validate problem files, open and cut their recordings as solve does, and "
        "warn of output files solve would not be able to write. Exit code 0 when all is well, "
        "1 when a file or its data are bad, 5 when an output file would not be written.",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help="problem files (.toml)")
    simulate = sub.add_parser(
        "simulate",
        help="simulate a recording and write the problem file that solves it, with its truth",
    )
    kinds = _simulated_kinds()
    simulate.add_argument("kind", choices=kinds, metavar="KIND", help=", ".join(kinds),
                          nargs="?")
    simulate.add_argument(
        "--layout", default=None, metavar="NAME",
        help="instead of a KIND's example: a recording laid out as labs record them "
        "(tf: poses only on /tf and /tf_static; vicon: a continuously moving arm seen by "
        "Vicon; snapshot: one JointState per pose; repair: "
        "out-of-order stamps; markers: one unlabelled Vicon marker; marker_cluster: four "
        "labelled markers on the tool; table: one logged pose "
        "replayed per stop; wrist_camera: a camera on the wrist seeing a fixed target; "
        "clock_jump: Vicon stamps 0.3 s later from 18 s on; flange: the controller's flange "
        "poses and Vicon, no joints or URDF), with its problem file",
    )
    simulate.add_argument("--out", type=Path, required=True, metavar="DIR",
                          help="folder for the recordings, problem file and truth files "
                          "(created if missing)")
    simulate.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    simulate.add_argument(
        "--joint-errors", action="store_true",
        help="the true arm's joint origins and encoder offsets differ from the URDF by a few "
        "tenths of a mm and mrad (drawn from the seed, written into the truth files; the "
        "problem file written does not estimate them)",
    )
    simulate.add_argument(
        "--fault", default=None, metavar="NAME",
        help="the robot after a fault verify is for: tool_remounted, mount_shifted, "
        "vicon_model_recreated, base_yaw_changed (its size "
        "--fault-mm / --fault-deg, its direction drawn from --seed; in the truth files)",
    )
    simulate.add_argument("--fault-mm", type=float, default=None, metavar="MM",
                          help="the fault's translation (mm; default 1, vicon_model_recreated 2)")
    simulate.add_argument("--fault-deg", type=float, default=None, metavar="DEG",
                          help="the fault's rotation (deg; default 0, base_yaw_changed 0.2)")
    simulate.add_argument(
        "--format",
        default="ros1",
        choices=("ros1", "sqlite3", "mcap"),
        help="bag format (default ros1)",
    )
    export = sub.add_parser(
        "export",
        help="write the C code, header, library and description of a problem's residuals",
        description="Generate and compile a problem file's residual functions (one sample, and "
        "mapped over a chunk of samples) into DIR: NAME.c, NAME.h, libNAME.so, NAME.txt.",
    )
    export.add_argument("file", metavar="FILE", help="problem file (.toml), arm or force kind")
    export.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="folder for NAME.c, NAME.h, libNAME.so and NAME.txt (created if "
                        "missing)")
    plan = sub.add_parser(
        "plan",
        help="choose the configurations to record for a problem file's [plan]",
        description="Choose the poses to record (the file's [plan]; its [data] may be absent) "
        "that determine the file's parameters best, and write DIR/poses.yaml (joints, poses, "
        "predicted 1-sigma, and against the number of poses), poses.csv, and the poses as "
        "sensor_msgs/JointState messages in poses.bag (ROS1) and poses_ros2/ (ROS2).",
    )
    plan.add_argument("file", metavar="FILE", help="problem file (.toml) with a [plan] table")
    plan.add_argument("--out", type=Path, required=True, metavar="DIR",
                      help="folder for poses.yaml, poses.csv, poses.bag and poses_ros2/ "
                      "(created if missing)")
    plan.add_argument("--verify", action="store_true",
                      help="plan a verification recording: the fewest poses (up to twice "
                      "[plan] poses) whose re-estimate detects the file's [verify] tolerance "
                      "on T_ba and T_et at 3 combined sigma")
    plan.add_argument("--against", type=Path, default=None, metavar="DIR",
                      help="with --verify: the old result folder, whose 1-sigma count in the "
                      "combined sigma (default: taken equal to the new one's)")
    verify = sub.add_parser(
        "verify",
        help="check an earlier calibration against a new recording",
        description="Solve FILE (a problem file of a new recording), evaluate its recording "
        "under the result in DIR (what casadi-calib solve wrote for the same problem) and "
        "compare every component; writes verify.json and verify.html (into DIR unless --out). "
        "Exit code 0 the old calibration holds, 4 a component drifted (named, with the files to "
        "replace), 3 the new recording's own fit is suspect, 1 an error.",
    )
    verify.add_argument("file", metavar="FILE", help="problem file (.toml) of the new recording")
    verify.add_argument("--against", type=Path, required=True, metavar="DIR",
                        help="the old result folder (holding its result.json)")
    verify.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="where verify.json and verify.html go (default: the --against "
                        "folder, beside its report; made if missing)")
    verify.add_argument("--json", action="store_true",
                        help="print verify.json instead of the table")
    demo = sub.add_parser(
        "demo",
        help="build forward kinematics of the bundled robot and check it against Pinocchio",
    )
    demo.add_argument("--samples", type=int, default=100,
                      help="random configurations to check (default 100)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return parser


def _solve(args: argparse.Namespace) -> int:
    from casadi_calib.batch import print_progress, run_batch, summary_table  # see top

    outcomes = run_batch(args.files, args.out, jobs=args.jobs, progress=print_progress,
                         report=not args.no_report)
    ok = all(o.status in ("ok", "weak") and not o.unwritten for o in outcomes)
    for o in outcomes:
        if o.status == "failed":
            print(f"casadi-calib: error: {o.error}", file=sys.stderr)
        elif o.status == "suspect":
            print(f"casadi-calib: suspect: {o.file}: {o.name} solved, but its fit is doubtful "
                  "(see its warnings)", file=sys.stderr)
        for name, why in o.unwritten.items():
            print(f"casadi-calib: warning: {o.file}: {o.name} solved, but {name} was not "
                  f"written: {why}", file=sys.stderr)
    folders, index = _written(args.out, outcomes, report=not args.no_report)
    if args.json:
        print(dumps({"ok": ok, "results": str(args.out) if folders else None,
                     "index": None if index is None else str(index),
                     "problems": [o.as_dict() for o in outcomes]}))
    else:
        print(summary_table(outcomes))
        if args.verbose:
            for o in outcomes:
                if o.summary:
                    print(f"\n== {o.name} ({o.kind})\n{o.summary}")
        print(_where(args.out, folders, index))
    if any(o.status == "failed" for o in outcomes):
        return EXIT_FAILED
    if any(o.unwritten for o in outcomes):
        return EXIT_NOT_WRITTEN
    return EXIT_SUSPECT if not ok else 0


def _written(out: Path, outcomes: Sequence[Outcome], report: bool
             ) -> tuple[list[Path], Path | None]:
    """The result folders a batch wrote under ``out``, and its ``index.html`` when written
    (:func:`casadi_calib.batch.run_batch` writes it when a problem solved and reports are on,
    or names it among the files not written)."""
    from casadi_calib.batch import SOLVED  # see top

    folders = [o.folder for o in outcomes if o.status in SOLVED and o.folder is not None]
    index = out / "index.html"
    unwritten = {name for o in outcomes for name in o.unwritten}
    return folders, index if report and folders and str(index) not in unwritten else None


def _where(out: Path, folders: Sequence[Path], index: Path | None) -> str:
    """The summary's last lines: where the result folders and the batch's index are."""
    if not folders:
        return f"results: none written to {out}"
    names = ", ".join(f.name for f in folders)
    lines = [f"results: {out}{os.sep} ({names})"]
    if index is not None:
        lines.append(f"report:  {index}")
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    from casadi_calib.batch import load_batch  # see top
    from casadi_calib.check import check_data  # see top

    specs, failed = load_batch(args.files)
    for outcome in failed:
        print(f"casadi-calib: error: {outcome.error}", file=sys.stderr)
    bad = len(failed)
    unwritable = 0
    for spec in specs:
        try:
            print(f"{spec.path}: ok ({spec.kind}; {check_data(spec)})")
        except CalibError as err:
            bad += 1
            print(f"casadi-calib: error: {' '.join(str(err).split())}", file=sys.stderr)
            continue
        for name, why in kind_named(spec.kind).unwritable_outputs(spec).items():
            unwritable += 1
            print(f"casadi-calib: warning: {spec.path}: solve would not write {name}: {why}",
                  file=sys.stderr)
    return EXIT_FAILED if bad else EXIT_NOT_WRITTEN if unwritable else 0


def _simulate(args: argparse.Namespace) -> int:
    from casadi_calib.simulate.faults import fault as make_fault  # see top
    from casadi_calib.simulate.layouts import write_layout  # see top
    from casadi_calib.simulate.scenarios import write_examples  # see top

    if args.layout is not None:
        problem = write_layout(args.layout, args.out, seed=args.seed)
        print(problem)
        print(f"solve with: casadi-calib solve {problem}")
        return 0

    fault = None
    if args.fault is not None:
        fault = make_fault(args.fault, args.fault_mm, args.fault_deg, seed=args.seed)
    written = write_examples([args.kind], args.out, seed=args.seed, fmt=args.format,
                             joint_errors=args.joint_errors, fault=fault)
    for path in written:
        print(path)
    print(f"solve with: casadi-calib solve {written[-1]}")
    return 0


def _export(args: argparse.Namespace) -> int:
    written = export_problem(load_problem(args.file), args.out)
    for path in written.values():
        print(path)
    return 0


def _plan(args: argparse.Namespace) -> int:
    from casadi_calib.plan.arm import describe, plan_arm  # see top
    from casadi_calib.plan.write import write_plan  # see top
    from casadi_calib.verify.plan import describe as describe_verification  # see top
    from casadi_calib.verify.plan import fewest_poses, old_sigmas  # see top

    spec = load_problem(args.file)
    planners = [name for name, kind in KINDS.items() if kind.table_keys("plan")]
    if spec.kind not in planners:
        raise SpecError(f"{spec.path}: plan: a {spec.kind} problem has no [plan] (problems "
                        f"that do: {', '.join(planners)})", path=spec.path, key="plan")
    if args.against is not None and not args.verify:
        raise SpecError(f"{spec.path}: plan: --against needs --verify", path=spec.path)
    plan = plan_arm(spec)
    if args.verify:
        old = None
        if args.against is not None:
            against = load_old(args.against, spec)
            old = old_sigmas(against.document, spec.uses, shared_uses(spec, against))
        found = fewest_poses(plan.labels, plan.units, plan.curve, spec.verify.tolerance, old)
        print(describe_verification(found))
        if found.poses is None:
            last = max(found.detectable)
            raise SpecError(f"{spec.path}: plan --verify: no set of up to {last} poses detects "
                            f"the tolerance ({found.limiting[last]} the farthest over it): "
                            "raise [plan] poses, widen the span, or loosen [verify] tolerance",
                            path=spec.path, key="plan.poses")
        k = found.poses
        while k != len(plan.q):  # the set planned for k poses must detect it too
            candidate = plan_arm(dataclasses.replace(
                spec, plan=dataclasses.replace(spec.plan, poses=k)))
            if fewest_poses(candidate.labels, candidate.units, {k: candidate.std},
                            spec.verify.tolerance, old).poses == k:
                plan = candidate
                break
            k += 1
    topic = spec.topics.get("joints_topic", "/joint_states")
    written = write_plan(args.out, plan, spec.path.name, topic)
    print(f"{spec.path}: {len(plan.q)} poses from {plan.candidates} candidates "
          f"({plan.criterion}-optimal, {plan.time_s:.2f} s); predicted 1-sigma (RMS per block):")
    print(describe(plan))
    for path in written:
        print(path)
    return 0


def _verify(args: argparse.Namespace) -> int:
    v = verify_problem(load_problem(args.file), args.against)
    out = args.against if args.out is None else args.out
    failed = False
    try:
        written = write(v, out)
    except (OSError, CalibError) as err:
        failed = True
        written = []
        print(f"casadi-calib: error: verify.json and verify.html not written to {out}: "
              f"{' '.join(str(err).split())}", file=sys.stderr)
    if args.json:
        print(dumps(document(v)))
    else:
        print(table(v))
        for path in written:
            print(path)
    return EXIT_FAILED if failed else v.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if args.command == "simulate" and (args.kind is None) == (args.layout is None):
        parser.error("simulate: give a KIND or --layout NAME, one of them")
    if args.command == "simulate" and args.fault is None and (
            args.fault_mm is not None or args.fault_deg is not None):
        parser.error("simulate: --fault-mm / --fault-deg need --fault NAME")
    if args.command == "simulate" and args.layout is not None and args.fault is not None:
        parser.error("simulate: --fault applies to a KIND's example, not to --layout")
    if args.command == "simulate" and args.layout is not None and args.joint_errors:
        parser.error("simulate: --joint-errors applies to a KIND's example, not to --layout")
    keep_freed_memory()  # the allocator is the application's to tune (engine/memory.py)
    with warnings.catch_warnings():  # the command's own process: warnings as one line each
        warnings.showwarning = _one_line_warning
        return _run(parser, args)


def _one_line_warning(message: Warning | str, category: type[Warning], filename: str,
                      lineno: int, file: TextIO | None = None, line: str | None = None) -> None:
    """A warning as ``casadi-calib: warning: MESSAGE`` on stderr, without Python's source
    line (a package's notice, not a program's)."""
    with contextlib.suppress(OSError):
        print(f"casadi-calib: warning: {' '.join(str(message).split())}",
              file=file or sys.stderr)


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    try:
        if args.command == "solve":
            return _solve(args)
        if args.command == "check":
            return _check(args)
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "export":
            return _export(args)
        if args.command == "plan":
            return _plan(args)
        if args.command == "verify":
            return _verify(args)
        if args.command == "demo":
            from casadi_calib.demo import run_demo  # see top

            return run_demo(samples=args.samples, seed=args.seed)
    except CalibError as err:
        print(f"casadi-calib: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("casadi-calib: interrupted", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())

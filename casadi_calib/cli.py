"""The ``casadi-calib`` command.

Exit codes: 0 success, 1 a calibration or its data failed, 2 usage error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from casadi_calib import __version__
from casadi_calib.errors import CalibError


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="casadi-calib",
        description="Calibrate a mobile manipulator tracked by motion capture.",
    )
    parser.add_argument("--version", action="version", version=f"casadi-calib {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser(
        "demo",
        help="build forward kinematics of the bundled robot and check it against Pinocchio",
    )
    demo.add_argument("--samples", type=int, default=100, help="random configurations to check")
    demo.add_argument("--seed", type=int, default=0, help="random seed")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        if args.command == "demo":
            from casadi_calib.demo import run_demo

            return run_demo(samples=args.samples, seed=args.seed)
    except CalibError as err:
        print(f"casadi-calib: error: {err}", file=sys.stderr)
        return 1
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())

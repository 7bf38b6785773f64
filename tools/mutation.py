"""Mutation score per module: mutmut on a scratch copy of the repository, one module at a time,
with only the tests that exercise that module.

    python tools/mutation.py                      # every module below
    python tools/mutation.py lie/expressions io/windows   # some of them (package paths)
    python tools/mutation.py --list               # modules and their tests
    python tools/mutation.py --sample 200 lie/expressions # a seeded random sample
    python tools/mutation.py --tests tests/calibrations/test_base_statistics.py \
        calibrations/planar                       # other tests
    nice -n 19 python tools/mutation.py ... &     # it takes long: in the background

Needs the ``dev`` extra (``pip install -e '.[dev]'``); not part of CI. The repository itself is
never modified: each module gets ``.mutation/<module>/`` (``<module>-other-tests/`` with
``--tests``; a copy of casadi_calib/, tests/, problems/, docs/, benchmarks/, README.md,
CONTRIBUTING.md and pyproject.toml with a ``[tool.mutmut]`` section) and mutmut runs there.
Prints ``module: killed/total = score`` and writes the surviving mutants' diffs to
``.mutation/<module>/survivors.txt``.
"""

from __future__ import annotations

import argparse
import json
import random
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCRATCH = ROOT / ".mutation"

MODULES: dict[str, tuple[str, ...]] = {
    # every module of the package (``tests/test_mutation_modules.py`` checks it), each with the
    # tests that exercise it: its own first, cheap targeted ones where they exist
    "__init__": ("tests/test_api.py", "tests/test_batch.py"),
    "batch": ("tests/test_batch_summary.py", "tests/test_batch.py",
              "tests/outputs/test_report.py"),
    # test_cli.py (the command on whole problems, 70 s a mutant) left out
    "check": ("tests/test_check.py",),
    "cli": ("tests/test_cli_parser.py", "tests/test_cli.py", "tests/plan/test_plan.py",
            "tests/simulate/test_layouts.py"),
    "demo": ("tests/test_demo.py",),
    "errors": ("tests/test_errors.py", "tests/problem_file/test_spec.py",
               "tests/io/test_bag_errors.py", "tests/engine/test_solve.py"),
    # test_batch.py (whole solves) left out: test_folders.py writes the folders itself
    "outputs/folders": ("tests/outputs/test_folders.py",),
    "outputs/json_data": ("tests/outputs/test_json_data.py", "tests/test_batch.py"),
    "robot/kinematics": ("tests/robot/test_kinematics.py", "tests/test_readme.py"),
    "robot/gravity": ("tests/robot/test_gravity.py",
                      "tests/calibrations/test_kinematic_calibration.py"),
    "pipeline": ("tests/test_pipeline.py", "tests/kinds/test_registry.py", "tests/test_batch.py",
                 "tests/simulate/test_layouts.py"),
    # test_batch.py and test_report.py (whole solves) left out: test_provenance.py's stand-ins
    "outputs/provenance": ("tests/outputs/test_provenance.py",
                           "tests/engine/test_quality_estimated_noise.py"),
    "outputs/report": ("tests/outputs/test_report_sections.py", "tests/outputs/test_report.py",
                       "tests/test_cli.py"),
    "outputs/report_calibration": ("tests/outputs/test_report_calibration.py",
                                   "tests/outputs/test_report.py"),
    "robot/__init__": ("tests/robot/test_kinematics.py",),
    "outputs/__init__": ("tests/outputs/test_outputs.py",),
    "robot/model": ("tests/robot/test_model.py", "tests/robot/test_kinematics.py",
                    "tests/test_readme.py", "tests/calibrations/test_arm.py"),
    "simulate/scenarios": ("tests/simulate/test_scenarios.py", "tests/test_batch.py",
                           "tests/kinds/test_arm_kind_kinematics.py",
                           "tests/simulate/test_joint_errors.py"),
    "outputs/svg": ("tests/outputs/test_svg.py", "tests/outputs/test_report.py"),
    "outputs/numbers": ("tests/outputs/test_numbers.py",),
    "outputs/summary": ("tests/outputs/test_summary.py", "tests/outputs/test_provenance.py"),
    "records/__init__": ("tests/records/test_solved.py",),
    "records/estimates": ("tests/records/test_estimates.py", "tests/records/test_solved.py",
                          "tests/records/test_recording.py", "tests/records/test_no_any.py"),
    "records/exports": ("tests/records/test_solved.py",),
    "records/frames": ("tests/records/test_recording.py",),
    "records/json_types": ("tests/records/test_estimates.py",),
    "records/recording": ("tests/records/test_recording.py",),
    "records/solved": ("tests/records/test_solved.py", "tests/records/test_estimates.py"),
    "verify/__init__": ("tests/verify/test_verify.py",),
    # test_verify.py solves an old calibration first (a minute a run)
    "verify/compare": ("tests/verify/test_compare.py",),
    "verify/plan": ("tests/verify/test_verify_plan.py", "tests/verify/test_verify.py"),
    "verify/run": ("tests/verify/test_verify_decide.py", "tests/verify/test_verify.py"),
    "verify/write": ("tests/verify/test_verify_write.py", "tests/verify/test_verify.py"),
    "calibrations/validation": ("tests/calibrations/test_validation.py",
                                "tests/calibrations/test_kinematic_calibration.py"),
    "lie/__init__": ("tests/lie/test_lie.py", "tests/lie/test_expressions.py",
                     "tests/lie/test_numeric.py"),
    "lie/expressions": ("tests/lie/test_expressions.py", "tests/lie/test_shared_angle.py"),
    "lie/numeric": ("tests/lie/test_numeric.py", "tests/lie/test_lie.py",
                    "tests/lie/test_expressions.py"),
    "calibrations/__init__": ("tests/calibrations/test_arm.py",),
    "calibrations/force": (
        "tests/calibrations/test_force.py",
        "tests/calibrations/test_force_sigma.py",
        "tests/calibrations/test_force_decisions.py",
    ),
    # cheap targeted tests (no Monte Carlo, one small solve per case): seconds per mutant
    "calibrations/base": ("tests/calibrations/test_zero_pose.py",),
    "calibrations/base_centre": ("tests/calibrations/test_base_fits.py",),
    "calibrations/robot": ("tests/calibrations/test_robot.py",),
    "calibrations/still_base": ("tests/calibrations/test_still_base.py",
                                "tests/calibrations/test_robot.py"),
    "calibrations/base_yaw": ("tests/calibrations/test_base_fits.py",
                              "tests/calibrations/test_base_yaw_shared_stops.py"),
    "calibrations/planar": ("tests/calibrations/test_planar.py",
                            "tests/calibrations/test_base_fits.py"),
    "calibrations/zero_pose": ("tests/calibrations/test_zero_pose.py",),
    "calibrations/chain": ("tests/calibrations/test_chain.py",),
    "calibrations/hand_eye": ("tests/calibrations/test_chain.py",
                              "tests/calibrations/test_arm_point.py"),
    "calibrations/arm_point": ("tests/calibrations/test_arm_point.py",),
    "calibrations/arm_point_kinematics": ("tests/calibrations/test_arm_point.py",
                                          "tests/simulate/test_layouts.py"),
    "calibrations/arm": (
        "tests/calibrations/test_arm.py",
        "tests/calibrations/test_kinematic_calibration.py",
        "tests/calibrations/test_arm_configurations.py",
        "tests/calibrations/test_arm_calibrator.py",
        "tests/calibrations/test_arm_kinematics.py",
    ),
    "calibrations/identifiable": (
        "tests/calibrations/test_identifiable.py",
        "tests/calibrations/test_kinematic_calibration.py",
    ),
    "calibrations/arm_kinematics": (
        "tests/calibrations/test_arm_kinematics.py",
        "tests/calibrations/test_kinematic_calibration.py",
    ),
    "calibrations/clock": ("tests/calibrations/test_clock.py",),
    "outputs/urdf": (
        "tests/outputs/test_urdf.py",
        "tests/outputs/test_urdf_placements.py",
        "tests/outputs/test_urdf_kinematic.py",
        "tests/outputs/test_urdf_small.py",
    ),
    "outputs/calibration_files": (
        "tests/outputs/test_outputs.py",
        "tests/outputs/test_files_parsed.py",
        "tests/outputs/test_writers.py",
        "tests/outputs/test_number_text.py",
    ),
    "outputs/launch": ("tests/outputs/test_urdf.py", "tests/outputs/test_launch.py"),
    "engine/__init__": ("tests/engine/test_solve.py",),
    "engine/blas": ("tests/engine/test_blas.py",),
    "engine/chi2": ("tests/engine/test_chi2.py", "tests/engine/test_quality.py"),
    "engine/special": ("tests/engine/test_special.py", "tests/engine/test_chi2.py"),
    "engine/chunks": ("tests/engine/test_chunks.py", "tests/engine/test_evaluation.py"),
    "engine/native/codegen": ("tests/engine/native/test_codegen_cache.py",
                              "tests/engine/native/test_codegen.py",
                              "tests/engine/native/test_maploop.py"),
    "engine/native/__init__": ("tests/engine/native/test_switch.py",),
    "engine/native/switch": ("tests/engine/native/test_switch.py",),
    "engine/constraints": ("tests/engine/test_constraints.py", "tests/engine/test_solve.py",
                           "tests/engine/test_quality.py"),
    "engine/correlation": ("tests/engine/test_correlation.py",),
    "engine/evaluation": ("tests/engine/test_evaluation_hessian.py",
                          "tests/engine/test_evaluation.py",
                          "tests/engine/native/test_maploop.py"),
    "engine/ipopt": ("tests/engine/test_ipopt.py", "tests/engine/test_solve.py",
                     "tests/engine/test_quality.py"),
    "engine/layout": ("tests/engine/test_layout.py",),
    "engine/native/entry": ("tests/engine/native/test_entry.py",
                            "tests/engine/native/test_maploop.py"),
    "engine/native/maploop": ("tests/engine/native/test_maploop.py",
                              "tests/engine/native/test_codegen.py"),
    "engine/memory": ("tests/engine/test_memory.py",),
    "engine/parameters": ("tests/engine/test_parameters.py", "tests/engine/test_solve.py",
                          "tests/engine/test_whitening.py"),
    "engine/problem": ("tests/engine/test_problem.py", "tests/engine/test_solve.py",
                       "tests/engine/test_whitening.py", "tests/engine/test_evaluation.py"),
    "engine/quality": ("tests/engine/test_quality.py",
                       "tests/engine/test_quality_estimated_noise.py"),
    "engine/residuals": ("tests/engine/test_residuals.py", "tests/engine/test_solve.py",
                         "tests/engine/test_whitening.py", "tests/engine/test_robust_loss.py"),
    "engine/result": ("tests/engine/test_result.py", "tests/outputs/test_number_text.py"),
    "engine/native/simd": ("tests/engine/native/test_simd.py",),
    "engine/solve": ("tests/engine/test_solve.py", "tests/test_api.py",
                     "tests/engine/test_quality.py"),
    "engine/terms": ("tests/engine/test_terms.py",),
    "engine/uncertainty": ("tests/engine/test_solve.py", "tests/engine/test_whitening.py"),
    "engine/variance": ("tests/engine/test_variance.py",),
    "io/__init__": ("tests/io/test_bags.py",),
    "io/averaging": ("tests/io/test_averaging.py", "tests/io/test_timing.py",
                     "tests/io/test_samples.py"),
    "io/bags": ("tests/io/test_bags.py", "tests/io/test_bag_errors.py"),
    "io/collect": ("tests/io/test_collect.py", "tests/io/test_bags.py",
                   "tests/io/test_bag_errors.py"),
    "problem_file/declarations": ("tests/problem_file/test_declarations.py",
                                  "tests/problem_file/test_spec.py",
                                  "tests/kinds/test_registry.py"),
    "io/decode": ("tests/io/test_decode.py",),
    "io/drives": ("tests/io/test_drives.py",),
    "io/markers": ("tests/io/test_markers.py", "tests/simulate/test_layouts.py"),
    "io/noise": ("tests/io/test_noise.py",),
    "io/flange": ("tests/io/test_flange.py", "tests/kinds/test_arm_kind_flange.py"),
    "io/paths": ("tests/io/test_paths.py", "tests/problem_file/test_spec.py",
                 "tests/io/test_bag_errors.py"),
    "problem_file/verify_keys": ("tests/problem_file/test_verify_keys.py",
                                 "tests/problem_file/test_spec.py",
                                 "tests/verify/test_verify.py"),
    "problem_file/__init__": ("tests/problem_file/test_spec.py",),
    "io/progress": ("tests/io/test_progress.py", "tests/io/test_bags.py"),
    "io/ros1": ("tests/io/test_ros1.py", "tests/io/test_bags.py"),
    "io/ros1_reader": ("tests/io/test_ros1_reader.py", "tests/io/test_bag_errors.py"),
    "io/requests": ("tests/io/test_requests.py", "tests/io/test_bags.py",
                    "tests/io/test_bag_errors.py"),
    "io/samples": ("tests/io/test_samples.py", "tests/io/test_samples_thresholds.py"),
    "io/sampling": ("tests/io/test_sampling.py", "tests/io/test_timing_clock_std.py"),
    "problem_file/spec": ("tests/problem_file/test_spec.py",
                          "tests/problem_file/test_spec_fuzz.py"),
    "io/streams": ("tests/io/test_streams.py", "tests/io/test_bags.py",
                   "tests/io/test_bag_errors.py",
                   "tests/io/test_windows.py"),
    "problem_file/tables": ("tests/problem_file/test_tables.py",
                            "tests/problem_file/test_spec.py",
                            "tests/problem_file/test_spec_fuzz.py"),
    "io/tf": ("tests/io/test_tf.py", "tests/io/test_bags.py", "tests/simulate/test_layouts.py"),
    "io/timing": ("tests/io/test_timing_clock_jump.py", "tests/io/test_timing.py",
                  "tests/io/test_sampling.py"),
    "io/windows": (
        "tests/io/test_windows.py",
        "tests/io/test_windows_thresholds.py",
        "tests/io/test_windows_rules.py",
        "tests/io/test_windows_streams.py",
    ),
    "kinds/__init__": ("tests/kinds/test_registry.py",),
    "kinds/arm": ("tests/kinds/test_arm_kind_frames.py",
                  "tests/kinds/test_arm_kind_flange_small.py", "tests/simulate/test_layouts.py",
                  "tests/kinds/test_arm_kind_kinematics.py",
                  "tests/kinds/test_arm_kind_validation_bags.py"),
    "kinds/arm_flange": ("tests/kinds/test_arm_kind_flange_small.py",
                         "tests/kinds/test_arm_kind_flange.py", "tests/calibrations/test_arm.py"),
    "kinds/arm_records": ("tests/kinds/test_arm_records.py", "tests/records/test_no_any.py"),
    "kinds/arm_plan": ("tests/kinds/test_arm_plan.py", "tests/plan/test_plan.py"),
    "kinds/arm_verify": ("tests/kinds/test_arm_verify.py", "tests/verify/test_verify.py"),
    "kinds/arm_settings": ("tests/kinds/test_registry.py", "tests/problem_file/test_spec.py"),
    "kinds/arm_limits": ("tests/kinds/test_arm_limits.py", "tests/kinds/test_arm_samples.py"),
    # test_layouts.py (the pipeline on simulated labs, 2 min a run) left out: the small bags of
    # test_arm_samples.py read every path of read_samples
    "kinds/arm_samples": ("tests/kinds/test_arm_shared_base.py", "tests/kinds/test_arm_samples.py",
                           "tests/kinds/test_arm_kind_motion_correlated.py"),
    "kinds/base": ("tests/kinds/test_base.py", "tests/test_batch.py",
                   "tests/problem_file/test_spec.py"),
    "kinds/whole_robot": ("tests/kinds/test_whole_robot_gate.py",
                          "tests/kinds/test_whole_robot_kind.py",
                          "tests/kinds/test_whole_robot.py"),
    # test_base.py solves base_yaw.toml and base_centre.toml in process (test_batch.py's
    # solves run in a subprocess, which mutmut does not see)
    "kinds/base_centre": ("tests/kinds/test_base_centre.py", "tests/kinds/test_base.py",
                          "tests/test_batch.py",
                          "tests/problem_file/test_spec.py", "tests/outputs/test_report.py"),
    "kinds/base_yaw": ("tests/kinds/test_base_yaw.py", "tests/kinds/test_base.py",
                       "tests/test_batch.py",
                       "tests/calibrations/test_base_yaw_shared_stops.py"),
    "kinds/common": ("tests/kinds/test_common.py", "tests/kinds/test_registry.py"),
    "kinds/docs": ("tests/kinds/test_docs.py", "tests/kinds/test_registry.py"),
    "kinds/force": ("tests/kinds/test_force_kind.py", "tests/test_batch.py",
                    "tests/problem_file/test_spec.py"),
    "kinds/kind": ("tests/kinds/test_kind.py", "tests/kinds/test_registry.py"),
    "kinds/zero_pose": ("tests/kinds/test_zero_pose_kind.py", "tests/test_batch.py",
                        "tests/problem_file/test_spec.py"),
    "plan/__init__": ("tests/plan/test_plan.py",),
    "plan/arm": ("tests/plan/test_plan_arm.py", "tests/plan/test_plan.py"),
    "plan/check": ("tests/plan/test_plan.py",),
    # test_plan.py plans the bundled arm (about 40 s a mutant)
    "plan/design": ("tests/plan/test_design.py",),
    "plan/write": ("tests/plan/test_write.py",),  # test_plan.py: 40 s a mutant
    "simulate/__init__": ("tests/simulate/test_simulate.py",),
    "simulate/config": ("tests/simulate/test_simulate.py",),
    "simulate/encode": ("tests/io/test_decode.py",),
    "simulate/flange": ("tests/simulate/test_flange_layout.py",
                        "tests/kinds/test_arm_kind_flange.py", "tests/simulate/test_layouts.py"),
    "simulate/panda": ("tests/simulate/test_panda.py", "tests/simulate/test_layouts.py",
                       "tests/outputs/test_urdf_placements.py"),
    "simulate/faults": ("tests/simulate/test_faults.py", "tests/simulate/test_simulate.py",
                        "tests/verify/test_verify.py"),
    "simulate/joint_errors": ("tests/simulate/test_joint_errors.py",),
    "simulate/lab": ("tests/simulate/test_lab.py", "tests/simulate/test_layouts.py"),
    "simulate/layouts": ("tests/simulate/test_sim_joint_limits.py",
                         "tests/simulate/test_layouts_parts.py",
                         "tests/simulate/test_layouts.py"),
    "simulate/markers": ("tests/simulate/test_marker_layouts.py", "tests/simulate/test_layouts.py"),
    "simulate/motion": ("tests/simulate/test_motion.py", "tests/simulate/test_simulate.py"),
    "simulate/procedures": ("tests/simulate/test_procedures.py", "tests/simulate/test_simulate.py",
                            "tests/simulate/test_joint_errors.py"),
    "simulate/sensors": ("tests/simulate/test_sensors.py", "tests/simulate/test_simulate.py",
                         "tests/io/test_noise.py"),
    "simulate/write": ("tests/simulate/test_simulate.py",),
}


TOP_FILES = ("README.md", "CONTRIBUTING.md")
"""The repository's files outside the copied folders that tests read."""


def prepare(module: str, tests: tuple[str, ...], suffix: str = "") -> Path:
    """A fresh scratch copy configured to mutate ``casadi_calib/<module>.py`` only."""
    work = SCRATCH / (module.replace("/", "_") + suffix)
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
    # benchmarks/: tests import its reference computations (bench_motion.exact_sandwich)
    for name in ("casadi_calib", "tests", "problems", "docs", "benchmarks"):
        shutil.copytree(ROOT / name, work / name, ignore=ignore)
    # tests read these (test_readme.py runs README's examples, test_layers.py CONTRIBUTING's)
    for name in TOP_FILES:
        shutil.copy2(ROOT / name, work / name)
    # tests find the shared recordings at <repo>/../shared; mutmut runs them from <work>/mutants
    shared = ROOT.parent / "shared"
    if shared.is_dir():
        (work / "shared").symlink_to(shared)
    selection = ", ".join(f'"{t}"' for t in tests if (ROOT / t).is_file())
    config = (
        "\n[tool.mutmut]\n"
        'source_paths = ["casadi_calib"]\n'
        f'only_mutate = ["casadi_calib/{module}.py"]\n'
        f'also_copy = ["problems", "docs", "benchmarks", {", ".join(map(repr, TOP_FILES))}]\n'
        f"pytest_add_cli_args_test_selection = [{selection}]\n"
        # "-n 0": pyproject's addopts start two xdist workers, whose coverage of the mutated
        # functions mutmut's stats do not see (every mutant "not covered"), and one run per
        # mutant is what --max-children parallelizes
        'pytest_add_cli_args = ["-q", "-p", "no:cacheprovider", "-x", "-n", "0"]\n'
        # The package caches CasADi Functions built from its own code (lru_cache): a worker
        # forked from a process that ran the tests would evaluate the unmutated cached
        # Functions. Workers come from a server that imported only the third-party modules.
        'process_isolation = "forkserver"\n'
        'forkserver_warmup = "import"\n'
        'preload_modules = ["numpy", "casadi", "pinocchio", "yaml", "pytest", "hypothesis"]\n'
    )
    (work / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text() + config)
    return work


def score(work: Path, only: set[str] | None = None) -> tuple[int, int, list[str]]:
    """(killed, total, survivor names) from ``mutmut results --all true``."""
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=work, capture_output=True, text=True, check=False,
    ).stdout
    status = dict(re.findall(r"^\s*(\S+): (\S.*)$", out, flags=re.M))
    if only is not None:
        status = {k: v for k, v in status.items() if k in only}
    survivors = [name for name, s in status.items() if s.strip() in ("survived", "no tests")]
    killed = sum(s.strip() in ("killed", "timeout", "segfault") for s in status.values())
    total = sum(s.strip() not in ("skipped", "not checked") for s in status.values())
    return killed, total, survivors


def mutant_names(work: Path, module: str) -> list[str]:
    """Every mutant generated for the module (from mutmut's metadata)."""
    meta = work / "mutants" / "casadi_calib" / f"{module}.py.meta"
    return sorted(json.loads(meta.read_text())["exit_code_by_key"])


_DIFFS = """
import sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
for name in sys.argv[2:]:
    print(f"# {name}")
    print(get_diff_for_mutant(name, path=sys.argv[1]))
"""


def diffs(work: Path, module: str, names: list[str]) -> str:
    """The diff of each named mutant (one process: ``mutmut show`` per mutant is slow)."""
    if not names:
        return ""
    return subprocess.run(
        [sys.executable, "-c", _DIFFS, f"casadi_calib/{module}.py", *names],
        cwd=work, capture_output=True, text=True, check=False,
    ).stdout


def run(module: str, max_children: int, sample: int | None, seed: int,
        tests: tuple[str, ...] | None = None) -> str:
    # other tests get their own scratch copy: a run with the listed ones may be under way
    work = prepare(module, tests or MODULES[module], "-other-tests" if tests else "")
    mutmut = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)]
    quiet: dict[str, Any] = {"cwd": work, "check": False, "stdout": subprocess.DEVNULL,
                             "stderr": subprocess.STDOUT}
    chosen: list[str] = []
    if sample is not None:
        # generate the mutants and the test statistics only (a filter matching nothing stops
        # mutmut after both), then test a seeded random sample of them
        subprocess.run([*mutmut, "casadi_calib.no_such_mutant"], **quiet)
        every = mutant_names(work, module)
        chosen = sorted(random.Random(seed).sample(every, min(sample, len(every))))
    subprocess.run([*mutmut, *chosen], **quiet)
    killed, total, survivors = score(work, set(chosen) or None)
    (work / "survivors.txt").write_text(diffs(work, module, survivors))
    if not total:
        return (f"{module}: no mutant tested: do its tests pass on the unmutated copy? (run "
                f"`python -m mutmut run` in {work.relative_to(ROOT)} to see)")
    pct = 100.0 * killed / total
    of = f" (random sample of {len(chosen)}, seed {seed})" if chosen else ""
    return f"{module}: {killed}/{total} killed = {pct:.1f} %{of}, {len(survivors)} survivors"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"of {', '.join(MODULES)} (default: all)")
    parser.add_argument("--list", action="store_true", help="print the modules and their tests")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutants (cores)")
    parser.add_argument("--sample", type=int, help="test only this many mutants, drawn at random")
    parser.add_argument("--seed", type=int, default=0, help="of the random sample")
    parser.add_argument("--tests", action="append", help="a test file to run instead of the "
                        "listed ones (repeatable; e.g. a module's older tests, for 'before')")
    args = parser.parse_args(argv)
    if args.list:
        for module, tests in MODULES.items():
            print(f"{module}: {' '.join(tests)}")
        return 0
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown modules {unknown}; choose from {list(MODULES)}")
    for module in args.modules or list(MODULES):
        other = tuple(args.tests) if args.tests else None
        print(run(module, args.max_children, args.sample, args.seed, other), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

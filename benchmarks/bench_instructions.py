"""Instructions a sample of the arm's compiled pass functions, counted by callgrind (repeatable
on a loaded machine, unlike times).

Run: ``python benchmarks/bench_instructions.py [--kinematics offsets]`` (needs valgrind and a C
compiler). The frames-only ``ArmCalibrator`` of bench_arm's UR10 builds (or loads from the cache)
its three 512-sample libraries; a small C program loads each with ``dlopen`` and calls it over
chunks of bench_arm's samples (seed (0, 3072), prepared as the solver prepares them, at its
given start), once under callgrind with 2 chunks and once with 6: the difference over 2,048
samples is the count a sample, the library and libm (sqrt, atan2, sin, cos) included, the
program's own reading and start-up excluded.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_arm

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.engine.native import codegen

DRIVER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
typedef long long int ci;
typedef int (*fn_t)(const double**, double**, ci*, double*, int);
typedef int (*work_t)(ci*, ci*, ci*, ci*);
static double *load(const char *path, long n) {
  FILE *f = fopen(path, "rb"); double *x = malloc(8 * n);
  if (!f || fread(x, 8, n, f) != (size_t)n) exit(2);
  fclose(f); return x;
}
int main(int argc, char **argv) {  /* LIB SYM N_IN SIZES... CHUNKS FILES... */
  void *h = dlopen(argv[1], RTLD_NOW); if (!h) return 3;
  char name[300]; snprintf(name, sizeof name, "%s_work", argv[2]);
  fn_t fn = (fn_t)dlsym(h, argv[2]); work_t work = (work_t)dlsym(h, name);
  int n_in = atoi(argv[3]); long chunks = atol(argv[4 + 2 * n_in]);
  const double *arg[64] = {0}; double *res[64] = {0}; double *in[16]; long step[16];
  for (int i = 0; i < n_in; i++) {
    long size = atol(argv[4 + 2 * i]); step[i] = atol(argv[5 + 2 * i]);
    in[i] = load(argv[5 + 2 * n_in + i], size);
  }
  ci sa, sr, si, sw; work(&sa, &sr, &si, &sw);
  ci *iw = malloc(8 * (si + 1)); double *w = malloc(8 * (sw + 1));
  for (int j = 0; j < 8; j++) res[j] = malloc(8 * 512 * 64);
  for (long c = 0; c < chunks; c++) {
    for (int i = 0; i < n_in; i++) arg[i] = in[i] + step[i] * c;
    if (fn(arg, res, iw, w, 0)) return 4;
  }
  printf("%.17g\n", res[0][0]);
  return 0;
}
"""


def instructions(program: Path, args: list[str]) -> int:
    out = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", str(program), *args],
        capture_output=True, text=True, check=True,
    ).stderr
    return int(re.search(r"Collected : (\d+)", out)[1])  # type: ignore[index]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinematics", default=None, help="none (default), offsets, placements")
    args = parser.parse_args()
    compiler = codegen.find_compiler()
    if shutil.which("valgrind") is None or compiler is None:
        raise SystemExit("needs valgrind and a C compiler")
    n = 3072
    model = bench_arm.load_urdf(bench_arm.bundled_urdf("mobile_ur10"))
    sample = bench_arm.simulate(model, n, np.random.default_rng([0, n]))
    start = {k: sample[k] @ lie.se3_exp(bench_arm.OFFSET) for k in ("T_ba", "T_et")}
    cal = ArmCalibrator(model, threads=1, kinematics=args.kinematics)
    problem = cal.problem
    raw = bench_arm.samples_matrix(sample)
    evaluator = problem.evaluator(problem.sample({"tool": raw}))
    problem.mapped_functions(problem.sample({"tool": raw}).shape)
    libraries = dict(codegen.LAST_BUILD.libraries)
    _, arrays = evaluator.terms["tool"]
    V = np.asarray(
        problem._tangent_map(np.zeros(problem.layout.nx), problem.layout.nominal_vector(start))[0]
    ).ravel()
    work = Path(tempfile.mkdtemp(prefix="bench-instructions-"))
    try:
        files = {
            "V": V, "d": np.asarray(arrays.data), "W": np.asarray(arrays.whitening)[0],
            "mask": np.ones(n), "raw": raw,
        }
        for key, value in files.items():
            np.ascontiguousarray(value, dtype="<f8").tofile(work / f"{key}.bin")
        (work / "driver.c").write_text(DRIVER)
        program = work / "driver"
        subprocess.run([compiler, "-O2", "-o", str(program), str(work / "driver.c"), "-ldl"],
                       check=True)
        per = {"V": 0, "d": 512 * arrays.data.shape[1], "W": 0, "mask": 512,
               "raw": 512 * raw.shape[1]}
        inputs = {"gauss_newton": ("V", "d", "W", "mask"), "evaluate": ("V", "d", "W"),
                  "prepare": ("raw",)}
        print(f"kinematics {args.kinematics or 'none'}; instructions a sample "
              "(callgrind, (6 - 2 chunks of 512) / 2,048):")
        for name, path in libraries.items():
            used = inputs[next(k for k in inputs if f"_{k}_" in name)]
            sizes = [str(x) for key in used for x in (files[key].size, per[key])]
            paths = [str(work / f"{key}.bin") for key in used]
            counts = [
                instructions(program, [str(path), name, str(len(used)), *sizes, str(c), *paths])
                for c in (2, 6)
            ]
            print(f"  {name:<28} {(counts[1] - counts[0]) / 2048:7.0f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Monte Carlo of the clock offset refined by the arm's fit (motion sampling).

    python benchmarks/bench_clock_fit.py --draws 30 --seed 100

Each draw writes the ``vicon`` layout (``casadi_calib.simulate.layouts.write_vicon``: a Panda
moving continuously for 12 s, joints at 250 Hz, its hand tracked by Vicon at 100 Hz with
0.2 mm / 0.5 mrad white noise and stamps 12.3 ms late) with seed ``S + i`` and solves its
problem file (``sampling = "motion"``, ``time_offset = "estimate"``) through ``load_problem`` +
``solve_problem``. Printed: the offset's error (RMS) and reported sigma (mean) and
``rms(error / sigma)`` for the fit's offset (``calibrations/clock.py``) and for the speeds'
correlation it started from (``time_offset_from_speeds_s``), the share of fits the gate calls
suspect, and the mean NEES / 6 of T_ba and T_et (1 when honest; 95 % band
``chi2(6 N) / (6 N)``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
from scipy import stats

import casadi_calib
from casadi_calib import lie
from casadi_calib.simulate.layouts import write_layout


def draw(seed: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        problem = write_layout("vicon", Path(tmp) / "vicon", seed=seed)
        truth = json.loads((problem.parent / "vicon.truth.json").read_text())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solved = casadi_calib.solve_problem(casadi_calib.load_problem(problem))
    result = solved.results["arm"]
    sampling = solved.sampling["arm"].to_json()
    row: dict[str, object] = {
        "tau": sampling["time_offset_s"], "std": sampling["time_offset_std_s"],
        "tau0": sampling.get("time_offset_from_speeds_s", sampling["time_offset_s"]),
        "std0": sampling.get("time_offset_from_speeds_std_s", sampling["time_offset_std_s"]),
        "truth": truth["time_offset_s"], "status": result.status,
    }
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        row[name] = float(np.sum((xi / np.asarray(result[name].std)) ** 2))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--draws", type=int, default=30)
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()
    rows = []
    for i in range(args.draws):
        rows.append(draw(args.seed + i))
        print(f"draw {i + 1}/{args.draws} (seed {args.seed + i}) done", flush=True)
    n = len(rows)
    for label, tau, std in (("fit (calibrations/clock.py)", "tau", "std"),
                            ("speeds' correlation", "tau0", "std0")):
        e = np.array([float(r[tau]) - float(r["truth"]) for r in rows])  # type: ignore[arg-type]
        s = np.array([float(r[std]) for r in rows])  # type: ignore[arg-type]
        print(f"{label:30s} error RMS {1e6 * np.sqrt(np.mean(e**2)):6.2f} us, mean sigma "
              f"{1e6 * np.mean(s):6.2f} us, rms(error / sigma) {np.sqrt(np.mean((e / s)**2)):.2f}")
    suspect = sum(r["status"] == "suspect" for r in rows)
    lo, hi = (stats.chi2.ppf(q, 6 * n) / (6 * n) for q in (0.025, 0.975))
    print(f"suspect: {suspect} of {n}")
    for name in ("T_ba", "T_et"):
        nees = np.mean([float(r[name]) for r in rows]) / 6  # type: ignore[arg-type]
        print(f"{name} mean NEES / 6: {nees:.2f} (95 % band {lo:.2f} - {hi:.2f})")


if __name__ == "__main__":
    main()

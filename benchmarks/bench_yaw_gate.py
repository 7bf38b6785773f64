"""Monte Carlo of the base yaw's fit-quality gate and reported sigma on clean recordings.

    python benchmarks/bench_yaw_gate.py --draws 200 --seed 1000

Each draw simulates the ``base_yaw`` example (``scenarios.write_examples``: three stops, two
forward drives) with seed ``S + 4 i``, removes its ``[noise]`` table so the package's
noise-from-the-data applies, and solves it through ``load_problem`` + ``solve_problem``. Printed:

- the gate's false alarms (``suspect``) against the 0.1 % a chi-square at its dof gives, with
  the binomial probability of seeing at least that many;
- the fraction of ``chi2`` beyond the chi-square(dof) 5 % and 95 % quantiles (each 5 % if the
  statistic is chi-square distributed; binomial standard error ``sqrt(0.05 0.95 / N)``), and
  beyond those of the distribution the gate uses (``dof F(dof / kappa, nu)`` with the noise's
  degrees of freedom ``nu``, ``engine/quality.py``; chi-square(dof) when the noise is given);
- the mean chi2/dof (1 +- sqrt(2 / dof) / sqrt(N) expected);
- the Monte Carlo spread of ``theta_vb`` over the mean reported sigma, and the mean NEES
  ``e^2 / sigma^2`` (1 expected, 95 % band ``chi2(N) / N``).

The simulated lab can be varied (``--vicon-hz``, ``--position-noise-mm``,
``--rotation-noise-mrad``, ``--vicon-correlation-s``: AR(1) Vicon noise).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
from scipy import stats

import casadi_calib
from casadi_calib.errors import CalibError
from casadi_calib.simulate.scenarios import SMALL, write_examples


def draw(seed: int, root: Path, sensors: object) -> dict[str, float] | None:
    (path,) = [p for p in write_examples(["base_yaw"], root, seed=seed, sensors=sensors)
               if p.stem == "base_yaw"]
    path.write_text(re.sub(r"^\[noise\]\n(?:(?!\[)[^\n]*\n)*", "", path.read_text(), flags=re.M))
    spec = casadi_calib.load_problem(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solved = casadi_calib.solve_problem(spec, {})
    except CalibError as err:
        print(f"  seed {seed}: {type(err).__name__}: {str(err).splitlines()[0][:160]}")
        return None
    truth = json.loads((root / "recordings" / "base_drive.truth.json").read_text())
    T_vb = np.linalg.inv(np.asarray(truth["T_bv"]))
    theta_true = float(np.arctan2(T_vb[1, 0], T_vb[0, 0]))
    result = solved.results["yaw"]
    est = result["theta"]
    return {
        "e": float(np.angle(np.exp(1j * (float(est.value[0]) - theta_true)))),
        "std": float(est.std[0]),
        "chi2": float(result.chi2),
        "dof": float(result.dof),
        "suspect": float(result.status != "ok"),
        "n_eff": float(sum(solved.noise["drive"]["estimated"]["base"]["n_eff"])),
        "nu": float(getattr(result, "gate_noise_dof", np.inf)),
        "kappa": float(getattr(result, "gate_correlation", 1.0)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1000, help="draw i uses seed S + 4 i")
    parser.add_argument("--vicon-hz", type=float, default=SMALL.vicon_hz)
    parser.add_argument("--position-noise-mm", type=float, default=1e3 * SMALL.position_noise_m)
    parser.add_argument("--rotation-noise-mrad", type=float,
                        default=1e3 * SMALL.rotation_noise_rad)
    parser.add_argument("--save", type=Path, help="write every draw's figures to this .npz")
    parser.add_argument("--vicon-correlation-s", type=float, default=SMALL.vicon_correlation_s)
    args = parser.parse_args()
    sensors = dataclasses.replace(
        SMALL, vicon_hz=args.vicon_hz, position_noise_m=args.position_noise_mm / 1e3,
        rotation_noise_rad=args.rotation_noise_mrad / 1e3,
        vicon_correlation_s=args.vicon_correlation_s)
    rows = []
    for i in range(args.draws):
        with tempfile.TemporaryDirectory() as tmp:
            row = draw(args.seed + 4 * i, Path(tmp), sensors)
        if row is not None:
            rows.append(row)
    n = len(rows)
    if args.save:
        np.savez(args.save, **{k: np.array([r[k] for r in rows]) for k in rows[0]})
    e, std, chi2, dof, suspect = (np.array([r[k] for r in rows])
                                  for k in ("e", "std", "chi2", "dof", "suspect"))
    alarms = int(suspect.sum())
    p_tail = float(stats.binom.sf(alarms - 1, n, 0.001))
    low = float(np.mean(chi2 < stats.chi2.ppf(0.05, dof)))
    high = float(np.mean(chi2 > stats.chi2.ppf(0.95, dof)))
    se = float(np.sqrt(0.05 * 0.95 / n))
    nu, kappa = (np.array([r[k] for r in rows]) for k in ("nu", "kappa"))

    def gate_quantile(p: float) -> np.ndarray:
        known = np.isinf(nu)
        f = stats.f.ppf(p, dof / kappa, np.where(known, 1.0, nu)) * dof
        return np.where(known, kappa * stats.chi2.ppf(p, dof / kappa), f)

    gate_low = float(np.mean(chi2 < gate_quantile(0.05)))
    gate_high = float(np.mean(chi2 > gate_quantile(0.95)))
    nees = e**2 / std**2
    band = stats.chi2.ppf([0.025, 0.975], n) / n
    print(f"draws solved: {n} of {args.draws} (seeds {args.seed} + 4 i)")
    print(f"dof: {int(dof.min())}-{int(dof.max())}")
    print(f"suspect: {alarms} of {n} = {100 * alarms / n:.1f} % (0.1 % expected; "
          f"P(>= {alarms} | 0.1 %) = {p_tail:.2g})")
    print(f"chi2 below its 5 % quantile: {100 * low:.1f} %, above its 95 %: {100 * high:.1f} % "
          f"(5 +- {100 * se:.1f} % each)")
    print(f"chi2 below the gate's distribution's 5 % quantile: {100 * gate_low:.1f} %, above its "
          f"95 %: {100 * gate_high:.1f} % (noise dof {np.nanmin(nu):.0f}-{np.nanmax(nu):.0f}, "
          f"kappa {kappa.min():.3g}-{kappa.max():.3g})")
    print(f"mean chi2/dof: {np.mean(chi2 / dof):.4f} "
          f"(1 +- {np.sqrt(2 / dof.mean()) / np.sqrt(n):.4f})")
    print(f"theta_vb: MC spread {1e3 * e.std(ddof=1):.4f} mrad, RMSE "
          f"{1e3 * np.sqrt(np.mean(e**2)):.4f} mrad, mean reported sigma "
          f"{1e3 * np.sqrt(np.mean(std**2)):.4f} mrad, spread / "
          f"reported {e.std(ddof=1) / np.sqrt(np.mean(std**2)):.3f}")
    print(f"mean NEES {nees.mean():.3f} (95 % band {band[0]:.3f} - {band[1]:.3f})")


if __name__ == "__main__":
    main()

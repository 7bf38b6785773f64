"""Motion sampling with Vicon noise correlated in time: reported 1-sigma against the spread.

    python benchmarks/bench_motion.py [RECORDINGS] [SECONDS] [FIRST_SEED]

Each recording is a Panda (the ``vicon`` layout's model and motion, :mod:`casadi_calib.
simulate.layouts`) moving continuously for SECONDS (default 8), its joints at 250 Hz and its
hand tracked by Vicon at 100 or 250 Hz with AR(1) noise (0.2 mm, 0.5 mrad per message,
correlation time 0, 10 or 30 ms: ``simulate.sensors.correlated``), seeds FIRST_SEED (0) on,
RECORDINGS (50) of them; every setting filters the same white draws, so the rows of one run
are not independent. It becomes samples by ``sampling = "motion"`` (``io.sampling.motion_samples``:
every message a sample, the per-message noise from the midpoint deviations) and is calibrated
(T_ba, T_et) twice on the same samples: "before", weighted as independent messages, and
"after", by the arm kind's path (``kinds.arm_samples.calibrate``: stamps, the residuals'
autocorrelation, the noise scale and the correlated-residual sandwich).

Printed per setting: the mean NEES of the 12 components (12 when honest; its Monte Carlo
standard error is given), the reported sigma's shortfall ``rms(error / sigma)`` over the
recordings (min-max over the 12 components; 1 when honest, +-10 % at 50 recordings), the
share of fits the engine's gate calls suspect, the share a gate with ``Var(chi2) = 2 dof kappa``
would (chi2 / kappa against chi-square(dof / kappa)'s 99.9 % range, the gate helper's input),
and the means of chi2/dof, g, kappa and the noise scale applied. Then, on one recording per
correlated setting, the engine's per-sample inflation against the exact model-based sandwich
(the double sum over sample pairs, :func:`exact_sandwich`).
"""

from __future__ import annotations

import sys
import time
import warnings
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.engine.chi2 import chi2_interval
from casadi_calib.io.sampling import motion_samples
from casadi_calib.io.streams import JointStream, PoseStream

try:
    from casadi_calib.kinds.arm_samples import calibrate
except ImportError:  # an older checkout: "before" only (PYTHONPATH=/work/main)
    calibrate = None  # type: ignore[assignment]
from casadi_calib.robot.model import load_urdf_string
from casadi_calib.simulate.layouts import PANDA_ARM, PANDA_FINGERS, panda_motion, panda_urdf
from casadi_calib.simulate.sensors import correlated

T0_NS = 1_700_000_000 * 10**9
T_BA = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.01, -0.02, 0.5])),
                                np.array([1.2, -0.4, 0.75])))
T_ET = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.1, -0.2, 0.3])),
                                np.array([0.03, -0.02, 0.11])))
SIGMA = (2e-4, 5e-4)
SETTINGS = tuple((hz, tau) for hz in (100.0, 250.0) for tau in (0.0, 0.01, 0.03))


def calibrator() -> ArmCalibrator:
    model = load_urdf_string(panda_urdf())
    return ArmCalibrator(model, arm_base="panda_link0", ee="panda_link8", T_ba=T_BA, T_et=T_ET)


def recording(arm: ArmCalibrator, seed: int, hz: float, tau: float, seconds: float = 8.0
              ) -> Any:
    """The motion samples of one simulated recording (module docstring)."""
    rng = np.random.default_rng(seed)
    t_j = np.arange(1.5, 1.5 + seconds, 0.004)
    fingers = np.full((t_j.size, 2), 0.04)
    joints = JointStream(T0_NS + np.round(t_j * 1e9).astype(np.int64),
                         (*PANDA_ARM, *PANDA_FINGERS), np.c_[panda_motion(t_j), fingers])
    t_v = np.arange(1.55, 1.45 + seconds, 1.0 / hz) + rng.uniform(0.0, 1.0 / hz)
    q_v = np.c_[panda_motion(t_v), np.full((t_v.size, 2), 0.04)]
    noise = np.c_[correlated(rng.normal(0.0, SIGMA[0], (t_v.size, 3)), t_v, tau),
                  correlated(rng.normal(0.0, SIGMA[1], (t_v.size, 3)), t_v, tau)]
    T = T_BA @ arm.fk_poses(q_v) @ T_ET @ np.asarray(lie.se3_exp(noise)).reshape(-1, 4, 4)
    quat = np.asarray(lie.rotation_to_quat_xyzw(T[:, :3, :3])).reshape(-1, 4)
    tool = PoseStream(T0_NS + np.round(t_v * 1e9).astype(np.int64), T[:, :3, 3], quat)
    return motion_samples(joints, tool, None, 0)


def error(cal: Any) -> np.ndarray:
    """The estimate's error (12,): ``log(T_true^-1 T_hat)`` of T_ba and T_et (m, rad)."""
    return np.r_[np.asarray(lie.se3_log(np.linalg.inv(T_BA) @ cal.T_ba)).ravel(),
                 np.asarray(lie.se3_log(np.linalg.inv(T_ET) @ cal.T_et)).ravel()]


def kappa_suspect(chi2: float, dof: int, kappa: float) -> bool:
    lo, hi = chi2_interval(dof / kappa, 0.999)
    return not lo <= chi2 / kappa <= hi


def run(arm: ArmCalibrator, seeds: int, seconds: float, first: int = 0) -> None:
    print(f"{'Hz':>4} {'tau ms':>6} {'N':>5} | {'NEES':>13} {'spread/sigma':>11} {'suspect':>7} "
          f"{'chi2/dof':>8} | {'NEES':>13} {'spread/sigma':>11} {'suspect':>7} {'kappa gate':>10} "
          f"{'chi2/dof':>8} {'g':>6} {'kappa':>6} {'scale':>6}")
    se = np.sqrt(2 * 12 / seeds)
    for hz, tau in SETTINGS:
        rows: dict[str, list[Any]] = {"before": [], "after": []}
        n = 0
        for seed in range(first, first + seeds):
            s = recording(arm, seed, hz, tau, seconds)
            n = len(s.q_a)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                before = arm.solve(s.q_a, s.T_wt, cov_T_wt=s.cov_T_wt)
                after, record = before, None
                if calibrate is not None:
                    after, _, _, record = calibrate(arm, s, None, None, motion=True)
            found = None if record is None else record.to_json()  # a CorrelationRecord
            for name, cal, rec in (("before", before, None), ("after", after, found)):
                r = cal.result
                e = error(cal)
                kappa = 1.0 if rec is None else rec["kappa"]
                rows[name].append((e, r.covariance, r.status == "suspect",
                                   kappa_suspect(r.chi2, r.degrees_of_freedom, kappa),
                                   r.chi2 / r.degrees_of_freedom,
                                   1.0 if rec is None else rec["inefficiency_g"], kappa,
                                   1.0 if rec is None else rec["noise_scale"]))
        line = f"{hz:4.0f} {1e3 * tau:6.0f} {n:5d} |"
        for name in ("before", "after"):
            E = np.array([x[0] for x in rows[name]])
            S = np.array([np.sqrt(np.diag(x[1])) for x in rows[name]])
            nees = np.mean([e @ np.linalg.solve(P, e) for e, P, *_ in rows[name]])
            ratio = np.sqrt(np.mean((E / S) ** 2, axis=0))
            m = np.mean([x[2:] for x in rows[name]], axis=0)
            line += (f" {nees:7.1f} ± {se * nees / 12:4.1f} {ratio.min():5.2f}-{ratio.max():5.2f}"
                     f" {m[0]:7.2f}")
            if name == "after":
                line += f" {m[1]:10.2f}"
            line += f" {m[2]:8.3f}"
            if name == "after":
                line += f" {m[3]:6.2f} {m[4]:6.2f} {m[5]:6.2f}"
            else:
                line += " |"
        print(line, flush=True)


def exact_sandwich(arm: ArmCalibrator, cal: Any, samples: Any, cov_T_wt: np.ndarray) -> Any:
    """The model-based sandwich with the double sum ``B = sum_{i,k} rho_ik J_i^T J_k`` (per-sample
    whitened Jacobians from ``Problem.sample_functions``) against which the engine's per-sample
    inflation ``sum_i g_i J_i^T J_i`` is checked: ``(reported 1-sigma, exact 1-sigma)``."""
    jac = arm.problem.sample_functions()[1][0]
    n = len(samples.q_a)
    data = np.empty((n, 32 + arm.nv))
    data[:, :16].reshape(n, 4, 4)[:] = np.eye(4)
    data[:, 16:16 + arm.nv] = samples.q_a
    data[:, 16 + arm.nv:].reshape(n, 4, 4)[:] = samples.T_wt.transpose(0, 2, 1)
    nominal = arm.problem.layout.nominal_vector({"T_ba": cal.T_ba, "T_et": cal.T_et})
    W = np.linalg.cholesky(np.linalg.inv(cov_T_wt)).transpose(0, 2, 1)
    nx = arm.problem.layout.nx
    J = np.stack([np.asarray(jac(np.zeros(nx), nominal, data[i], W[i])) for i in range(n)])
    c = cal.result.correlation["tool"]
    t = (samples.windows[:, 0] - samples.windows[0, 0]) / 1e9
    H = np.einsum("nij,nik->jk", J, J)
    B = H.copy()
    K = c.rho.size - 1
    for offset in range(1, K + 1):
        lag = (t[offset:] - t[:-offset]) / c.period_s
        w = np.where(lag > K, 0.0, np.interp(lag, np.arange(K + 1), c.rho, right=0.0))
        X = np.einsum("n,nij,nik->jk", w, J[:-offset], J[offset:])
        B += X + X.T
    H_inv = np.linalg.inv(H)
    return (np.sqrt(np.diag(cal.result.covariance)),
            np.sqrt(np.diag(H_inv @ B @ H_inv)))


def exactness(arm: ArmCalibrator, seconds: float) -> None:
    print("per-sample inflation against the double-sum B (seed 0): max |sigma / exact - 1|")
    for hz, tau in SETTINGS:
        if tau == 0.0 or calibrate is None:
            continue
        s = recording(arm, 0, hz, tau, seconds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal, cov_T_wt, _, _ = calibrate(arm, s, None, None, motion=True)
        reported, exact = exact_sandwich(arm, cal, s, cov_T_wt)
        print(f"{hz:4.0f} Hz {1e3 * tau:3.0f} ms: {np.max(np.abs(reported / exact - 1)):.2%}")


def main() -> None:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 8.0
    first = int(sys.argv[3]) if len(sys.argv) > 3 else 0
    started = time.perf_counter()
    arm = calibrator()
    run(arm, seeds, seconds, first)
    exactness(arm, seconds)
    print(f"{seeds} recordings of {seconds:g} s per setting (seeds {first}..{first + seeds - 1}); "
          f"{time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()

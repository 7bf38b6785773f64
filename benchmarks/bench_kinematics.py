"""Kinematic calibration of a UR10 (joint placements, offsets and frames): casadi_calib and FIGAROH.

Run: ``pip install -e '.[bench]' && python benchmarks/bench_kinematics.py`` (options:
``--poses``, ``--held-out``, ``--repeats``, ``--seed``, ``--mc N``). Without FIGAROH installed
it says so and runs casadi_calib alone.

The samples, the same for every tool: the bundled ``ur10`` URDF; a true robot whose joint
origins are the URDF's right-perturbed by a few tenths of a mm and mrad per joint and whose
encoders are offset by ~1 mrad (:func:`casadi_calib.simulate.random_joint_errors`, 3e-4 m,
5e-4 rad, 1e-3 rad), mounted at ``T_ba = exp(xi_ba)`` in the world (the measurement frame) and
carrying its tool at ``T_et = Trans(0, 0, 0.1) exp(xi_et)`` (the simulator's default frame
errors: 8 mm / 12 mrad and 5 mm / 20 mrad at most); ``--poses`` configurations drawn uniformly
in [-pi, pi] per joint, the measured tool pose ``T_bt = T_ba T_ae(q + dq) T_et`` from
Pinocchio's kinematics of the true model, with noise ``r + n_p`` (world frame, 0.5 mm per
axis) and ``C exp(n_r)`` (1 mrad per axis); and ``--held-out`` more poses, drawn the same way,
used by no fit.

Tools (each told the same noise, each starting from the URDF, identity mount and nominal tool):

- FIGAROH ``full_params``: figaroh's ``BaseCalibration`` with the unified config written into a
  temporary folder (``calibration_level: full_params``, ``base_frame: universe``,
  ``tool_frame: ee``, one 6-D marker, the samples as its CSV). Its own base-parameter
  selection (QR of the kinematic regressor at random configurations, then the parameters the
  unknown base and tool frames absorb on the data) and its Levenberg-Marquardt fit
  (``scipy.optimize.least_squares``, finite-difference Jacobian) of the SE(3) log residual,
  weighted by 1/sigma like ours (the UR10 example's ``cost_function`` with
  ``pos_weight = 1 / 0.5 mm``, ``orient_weight = 1 / 1 mrad``), no outlier threshold.
  Setup: the robot, the config, the data and ``initialize()`` (parameter selection); solve:
  ``solve_optimisation()`` (the fit), without its report.
- casadi_calib ``placements``: ``ArmCalibrator(kinematics="placements")``: T_ba, T_et, every
  joint's origin and offset, reduced to the base parameters.
- casadi_calib ``frames only``: T_ba and T_et with the URDF's geometry.
- casadi_calib ``offsets``: T_ba, T_et and the joint offsets (the absorbed ones held).

For each: wall time (median of ``--repeats``; ours: the solve of a built calibrator; its setup:
building the calibrator with its compiled functions in the cache; the cold build separately:
the first solve in an empty compiled-function cache less a warm solve),
the parameters estimated, and the held-out residual RMS per axis, position (mm, world frame)
and rotation (mrad, ``log(C_pred^T C_meas)``), against the measurement noise (0.5 mm, 1 mrad:
what a perfect model leaves). Ours predicts with the calibrated URDF it writes
(:func:`casadi_calib.outputs.urdf.calibrated_urdf`), FIGAROH with its ``calc_updated_fkm``.
Then the ratios of times measured side by side in this run, and the issue's targets, met or
missed: held-out RMS within 10 % of the noise, >= 10x faster than FIGAROH full_params, cold
build <= 3 s. ``--mc N``: N more noise draws on the same configurations, the spread of
casadi_calib's placements estimates against their reported sigma (within 10 %).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import inspect
import io
import logging
import os
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.outputs.urdf import calibrated_urdf
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf, load_urdf_string
from casadi_calib.simulate import RobotTruth, random_joint_errors
from casadi_calib.simulate.joint_errors import offsets_by_index, perturbed_model

SIGMA_P = 5e-4
SIGMA_R = 1e-3
TOOL_NOMINAL = np.asarray(lie.transform(np.eye(3), np.array([0.0, 0.0, 0.1])))
ARM_BASE, EE = "base_link", "ee"


@dataclass(frozen=True)
class Truth:
    """The true robot: Pinocchio model with the perturbed origins (``placement_xi``), offsets
    (nv), frames."""

    model: Any
    dq: np.ndarray
    T_ba: np.ndarray
    T_et: np.ndarray
    placement_xi: tuple[tuple[str, tuple[float, ...]], ...] = ()


@dataclass(frozen=True)
class Samples:
    q: np.ndarray
    T_bt: np.ndarray


@dataclass
class Row:
    tool: str
    solve_s: list[float]
    setup_s: float | None
    parameters: int
    position_rms_mm: float
    rotation_rms_mrad: float
    note: str = ""


def make_truth(model: Any, rng: np.random.Generator) -> Truth:
    joints = list(coordinate_names(model))
    xi, offsets = random_joint_errors(model, joints, rng)
    default = RobotTruth()
    return Truth(
        perturbed_model(model, xi, joints),
        offsets_by_index(offsets, joints),
        np.asarray(lie.se3_exp(np.array(default.T_ba_xi))),
        TOOL_NOMINAL @ lie.se3_exp(np.array(default.T_et_xi)),
        xi,
    )


def fk(model: Any, q: np.ndarray) -> np.ndarray:
    """``T_ae(q)`` (N, 4, 4), Pinocchio's, from {a} = base_link to {e} = ee."""
    data = model.createData()
    a, e = model.getFrameId(ARM_BASE), model.getFrameId(EE)
    out = np.empty((len(q), 4, 4))
    for i, row in enumerate(q):
        pin.framesForwardKinematics(model, data, row)
        out[i] = (data.oMf[a].inverse() * data.oMf[e]).homogeneous
    return out


def sample(truth: Truth, n: int, rng: np.random.Generator) -> Samples:
    q = rng.uniform(-np.pi, np.pi, (n, truth.model.nq))
    T = truth.T_ba @ fk(truth.model, q + truth.dq) @ truth.T_et
    T[:, :3, 3] += rng.normal(0.0, SIGMA_P, (n, 3))
    T[:, :3, :3] = T[:, :3, :3] @ lie.so3_exp(rng.normal(0.0, SIGMA_R, (n, 3)))
    return Samples(q, T)


def held_out_rms(T_pred: np.ndarray, held: Samples) -> tuple[float, float]:
    """Per-axis RMS of the world-frame position error (mm) and of ``log(C_pred^T C_meas)``
    (mrad) over the held-out poses."""
    dp = held.T_bt[:, :3, 3] - T_pred[:, :3, 3]
    dr = lie.so3_log(np.swapaxes(T_pred[:, :3, :3], 1, 2) @ held.T_bt[:, :3, :3])
    return float(np.sqrt(np.mean(dp**2)) * 1e3), float(np.sqrt(np.mean(np.square(dr))) * 1e3)


# --- FIGAROH -----------------------------------------------------------------------------------


def figaroh_available() -> bool:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ndcurves' converters registered twice
            import figaroh  # noqa: F401
    except ImportError:
        return False
    return True


def _write_figaroh_csv(path: Path, joints: list[str], s: Samples) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "y1", "z1", "phix1", "phiy1", "phiz1", *joints])
        for q, T in zip(s.q, s.T_bt, strict=True):
            values = [*T[:3, 3], *pin.rpy.matrixToRpy(T[:3, :3]), *q]
            w.writerow([repr(float(v)) for v in values])


def _figaroh_config(folder: Path, joints: list[str], n: int) -> Path:
    import yaml

    config = {
        "robot": {"name": "ur10", "properties": {"joints": {"active_joints": joints}}},
        "tasks": {"calibration": {
            "enabled": True,
            "type": "kinematic_calibration",
            "parameters": {"calibration_level": "full_params", "include_non_geometric": False,
                           "outlier_threshold": None},
            "kinematics": {"base_frame": "universe", "tool_frame": EE},
            "measurements": {
                "markers": [{"name": "tool", "reference_joint": joints[-1],
                             "measurable_dof": [True] * 6, "sensor_type": "mocap"}],
                "poses": {"base_pose": None, "tool_pose": None},
            },
            "data": {"source_file": str(folder / "train.csv"), "validation_data_file": "",
                     "number_of_samples": n},
        }},
    }
    path = folder / "ur10_calibration.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def run_figaroh(urdf: Path, train: Samples, held: Samples, repeats: int) -> Row:
    logging.getLogger("figaroh").setLevel(logging.ERROR)
    logging.getLogger("calibration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from figaroh.calibration.base_calibration import BaseCalibration
        from figaroh.calibration.calibration_tools import calc_updated_fkm
        from figaroh.tools.robot import Robot

    class WeightedCalibration(BaseCalibration):  # type: ignore[misc]
        """The UR10 example's cost: SE(3) log residual, here weighted by 1 / sigma."""

        def cost_function(self, var: np.ndarray) -> np.ndarray:
            pee = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
            raw = self._compute_logmap_residuals(self.PEE_measured, pee)
            return np.asarray(self.apply_measurement_weighting(
                raw, pos_weight=1.0 / SIGMA_P, orient_weight=1.0 / SIGMA_R))

    folder = Path(tempfile.mkdtemp(prefix="bench-figaroh-"))
    model = pin.buildModelFromUrdf(str(urdf))
    joints = [model.names[j] for j in range(1, model.njoints)]
    _write_figaroh_csv(folder / "train.csv", joints, train)
    config = _figaroh_config(folder, joints, len(train.q))
    setups, solves = [], []
    calib: Any = None
    result: Any = None
    for _ in range(repeats):
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            robot = Robot(str(urdf), package_dirs=str(folder))
            calib = WeightedCalibration(robot, str(config))
            # calib_config's frame flags are not read from the unified config (figaroh 1.0.2):
            # both frames are unknown here, as for the other tools
            calib.calib_config["known_baseframe"] = False
            calib.calib_config["known_tipframe"] = False
            calib.initialize()
            t1 = time.perf_counter()
            result, _ = calib.solve_optimisation(enable_logging=False)
            t2 = time.perf_counter()
        setups.append(t1 - t0)
        solves.append(t2 - t1)
    cfg = dict(calib.calib_config, NbSample=len(held.q))
    pee = calc_updated_fkm(calib.model, calib.data, result.x, held.q, cfg).reshape(6, -1)
    T_pred = np.tile(np.eye(4), (len(held.q), 1, 1))
    T_pred[:, :3, 3] = pee[:3].T
    T_pred[:, :3, :3] = [pin.rpy.rpyToMatrix(r) for r in pee[3:].T]
    p, r = held_out_rms(T_pred, held)
    note = "" if result.success else f"not converged: {result.message}"
    return Row("FIGAROH full_params", solves, statistics.median(setups),
               len(calib.calib_config["param_name"]), p, r, note)


# --- casadi_calib ------------------------------------------------------------------------------


def _has_kinematics() -> bool:
    return "kinematics" in inspect.signature(ArmCalibrator.__init__).parameters


def calibrator(model: Any, mode: str) -> ArmCalibrator:
    """The arm calibrator of one of our tools: ``none`` (frames only), ``offsets`` or
    ``placements``."""
    options: dict[str, Any] = {"arm_base": ARM_BASE, "ee": EE, "T_ba": np.eye(4),
                               "T_et": TOOL_NOMINAL, "sigma_position": SIGMA_P,
                               "sigma_rotation": SIGMA_R}
    if _has_kinematics():
        options["kinematics"] = mode
    elif mode == "offsets":
        options["joint_offsets"] = True
    elif mode == "placements":
        raise NotImplementedError("ArmCalibrator(kinematics=...) is not on this branch yet")
    return ArmCalibrator(model, **options)


def _solve(cal: ArmCalibrator, s: Samples) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the gauge note on the absorbed offsets
        return cal.solve(s.q, s.T_bt)


def predict(urdf_text: str, cal: Any, model: Any, q: np.ndarray) -> np.ndarray:
    """Held-out predictions through the calibrated URDF (T_ba, T_et applied outside it)."""
    names = list(coordinate_names(model))
    dq = {} if cal.joint_offsets is None else {
        n: float(v) for n, v in zip(names, np.ravel(cal.joint_offsets), strict=True)}
    placements = dict(getattr(cal, "placements", None) or {})
    text, _ = calibrated_urdf(urdf_text, {}, dq, placements=placements)
    return np.asarray(cal.T_ba @ fk(load_urdf_string(text), q) @ cal.T_et)


def run_ours(mode: str, label: str, urdf: Path, train: Samples, held: Samples,
             repeats: int) -> tuple[Row, float, Any, ArmCalibrator]:
    model = load_urdf(urdf)
    cache = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="bench-cold-")
    t0 = time.perf_counter()
    cal = calibrator(model, mode)
    _solve(cal, train)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibrator(model, mode)  # setup: a calibrator built again, its functions from the cache
    setup = time.perf_counter() - t0
    if cache is not None:
        os.environ["XDG_CACHE_HOME"] = cache
    solves = []
    result: Any = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = _solve(cal, train)
        solves.append(time.perf_counter() - t0)
    p, r = held_out_rms(predict(urdf.read_text(), result, model, held.q), held)
    cold = first - statistics.median(solves)
    row = Row(label, solves, setup, len(result.result.labels), p, r,
              "" if result.result.status == "ok" else f"status {result.result.status}")
    return row, cold, result, cal


def monte_carlo(cal: ArmCalibrator, truth: Truth, q: np.ndarray, draws: int,
                rng: np.random.Generator) -> None:
    """Spread of the free parameters over noise draws against their mean reported sigma."""
    estimates, sigmas = [], []
    labels: tuple[str, ...] = ()
    for _ in range(draws):
        T = truth.T_ba @ fk(truth.model, q + truth.dq) @ truth.T_et
        T[:, :3, 3] += rng.normal(0.0, SIGMA_P, (len(q), 3))
        T[:, :3, :3] = T[:, :3, :3] @ lie.so3_exp(rng.normal(0.0, SIGMA_R, (len(q), 3)))
        res = _solve(cal, Samples(q, T)).result
        labels = res.labels
        x = []
        for label in res.labels:
            block, _, comp = label.partition(".")
            est = res[block]
            value = np.asarray(est.value)
            if value.shape == (4, 4):  # a pose: its tangent about the first draw's estimate
                x.append((block, est.components.index(comp), value))
            else:
                x.append((block, est.components.index(comp), value.ravel()))
        estimates.append(x)
        sigmas.append(np.sqrt(np.diag(res.covariance)))
    ref = {b: v for b, _, v in estimates[0]}
    flat = []
    for x in estimates:
        row = []
        for block, k, v in x:
            if v.shape == (4, 4):
                row.append(float(lie.se3_log(lie.se3_inverse(ref[block]) @ v)[k]))
            else:
                row.append(float(v[k]))
        flat.append(row)
    spread = np.std(np.array(flat), axis=0, ddof=1)
    sigma = np.mean(np.array(sigmas), axis=0)
    ratio = sigma / spread
    band = 1.0 / np.sqrt(2.0 * (draws - 1))  # relative standard error of a std of `draws`
    worst = int(np.argmax(np.abs(ratio - 1)))
    within = int(np.sum(np.abs(ratio - 1) <= 0.10))
    print(f"Monte Carlo, {draws} noise draws: reported sigma / spread over {len(labels)} free "
          f"parameters: median {np.median(ratio):.3f}, range {ratio.min():.3f}-"
          f"{ratio.max():.3f} (worst {labels[worst]}), {within} within 10 %; the spread's own "
          f"relative standard error is {band:.3f}")
    verdict = "met" if np.all(np.abs(ratio - 1) <= 0.10 + 3 * band) else "missed"
    print(f"  target sigma within 10 % of the Monte Carlo spread (+- 3 standard errors of "
          f"the spread): {verdict}")


def _table(rows: list[Row]) -> None:
    print(f"{'tool':<28} {'solve s':>9} {'setup s':>9} {'params':>7} {'pos mm':>8} "
          f"{'rot mrad':>9}  note")
    for r in rows:
        setup = "" if r.setup_s is None else f"{r.setup_s:.3f}"
        print(f"{r.tool:<28} {statistics.median(r.solve_s):>9.3f} {setup:>9} "
              f"{r.parameters:>7} {r.position_rms_mm:>8.3f} {r.rotation_rms_mrad:>9.3f}  "
              f"{r.note}")
    print(f"{'noise (a perfect model)':<28} {'':>9} {'':>9} {'':>7} {SIGMA_P * 1e3:>8.3f} "
          f"{SIGMA_R * 1e3:>9.3f}")


def _target(name: str, ok: bool, detail: str) -> None:
    print(f"  {'met   ' if ok else 'MISSED'} {name}: {detail}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--poses", type=int, default=300)
    parser.add_argument("--held-out", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mc", type=int, default=0, metavar="N",
                        help="Monte Carlo noise draws for sigma against the spread (0: none)")
    args = parser.parse_args(argv)
    os.environ.setdefault("XDG_CACHE_HOME", tempfile.mkdtemp(prefix="bench-cache-"))
    urdf = bundled_urdf("ur10")
    model = load_urdf(urdf)
    rng = np.random.default_rng(args.seed)
    truth = make_truth(model, rng)
    train, held = sample(truth, args.poses, rng), sample(truth, args.held_out, rng)
    print(f"UR10, {args.poses} poses, {args.held_out} held out, noise {SIGMA_P * 1e3} mm / "
          f"{SIGMA_R * 1e3} mrad per axis; median of {args.repeats} runs; {os.cpu_count()} "
          "cores (shared: times are of a loaded machine, ratios are side by side)")
    rows: list[Row] = []
    colds: dict[str, float] = {}
    placed: tuple[Any, ArmCalibrator] | None = None
    modes: list[tuple[str, str]] = [("none", "casadi_calib frames only"),
                                    ("offsets", "casadi_calib offsets")]
    if _has_kinematics():
        modes.insert(0, ("placements", "casadi_calib placements"))
    else:
        print("casadi_calib placements: ArmCalibrator(kinematics=...) is not on this branch; "
              "left out")
    for mode, label in modes:
        row, cold, result, cal = run_ours(mode, label, urdf, train, held, args.repeats)
        rows.append(row)
        colds[label] = cold
        if mode == "placements":
            placed = (result, cal)
    figaroh: Row | None = None
    if figaroh_available():
        figaroh = run_figaroh(urdf, train, held, args.repeats)
        rows.insert(0, figaroh)
    else:
        print("FIGAROH is not installed (pip install figaroh): casadi_calib alone")
    _table(rows)
    for label, cold in colds.items():
        print(f"{label}: cold build {cold:.2f} s (first solve in an empty cache less a warm one)")
    ours = next((r for r in rows if r.tool == "casadi_calib placements"), None)
    if figaroh is not None:
        fig_solve = statistics.median(figaroh.solve_s)
        for r in rows[1:]:
            print(f"FIGAROH full_params solve / {r.tool} solve: "
                  f"{fig_solve / statistics.median(r.solve_s):.1f}x")
        for r in rows[1:]:
            if figaroh.setup_s is not None and r.setup_s is not None:
                ratio = (figaroh.setup_s + fig_solve) / (r.setup_s + statistics.median(r.solve_s))
                print(f"FIGAROH setup + solve / {r.tool} setup + solve: {ratio:.1f}x")
    print("targets (issue 17):")
    if ours is None:
        print("  not checked: casadi_calib placements left out")
        return 0
    p_ok = ours.position_rms_mm <= 1.1 * SIGMA_P * 1e3
    r_ok = ours.rotation_rms_mrad <= 1.1 * SIGMA_R * 1e3
    _target("held-out RMS within 10 % of the noise", p_ok and r_ok,
            f"{ours.position_rms_mm:.3f} mm (<= {1.1 * SIGMA_P * 1e3:.3f}), "
            f"{ours.rotation_rms_mrad:.3f} mrad (<= {1.1 * SIGMA_R * 1e3:.3f})")
    if figaroh is not None:
        speed = statistics.median(figaroh.solve_s) / statistics.median(ours.solve_s)
        _target(">= 10x faster than FIGAROH full_params", speed >= 10, f"{speed:.1f}x")
    _target("cold build <= 3 s", colds[ours.tool] <= 3.0, f"{colds[ours.tool]:.2f} s")
    if args.mc and placed is not None:
        monte_carlo(placed[1], truth, train.q, args.mc, np.random.default_rng([args.seed, 1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

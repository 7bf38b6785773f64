"""Reported 1-sigma against the spread over independent simulated recordings (issue 12).

    python benchmarks/bench_noise.py arm|centre|yaw [RECORDINGS] [VICON_CORRELATION_S]

Each recording is simulated (a bag, default sensors: 200 Hz Vicon, 0.3 mm, 1 mrad per message
on the base and the tool), read, cut into static windows (io/samples) and calibrated twice:
"before" with fixed per-message sigmas (0.5 mm, 1 mrad, as the bundled problems' [noise]) on
the window means, "after" with each window's covariance of the mean from the data (the arm's
base covariance carried through the known zero pose). Prints, per component, the reported
sigma over the spread, ``1 / rms(error / reported sigma)`` over the recordings (1 when honest;
100 recordings give it to about 7 %), and the RMSE.
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.calibrations.base_centre import calibrate_base_centre
from casadi_calib.calibrations.base_yaw import calibrate_base_yaw
from casadi_calib.calibrations.planar import wrap
from casadi_calib.calibrations.zero_pose import rezeroed_covariance
from casadi_calib.errors import DataError
from casadi_calib.io import (
    JointTopic,
    PoseTopic,
    Recording,
    arm_samples,
    base_drive_samples,
    base_rotation_samples,
)
from casadi_calib.io.drives import drive_covariances
from casadi_calib.robot.model import bundled_urdf, coordinate_names, load_urdf
from casadi_calib.simulate import MotionProfile, SensorModel, SimConfig, simulate

PROCEDURE = {"arm": ("arm", 8), "centre": ("base_rotation", 6), "yaw": ("base_drive", 4)}
Row = tuple[np.ndarray, np.ndarray]


def calibrate(kind: str, streams: dict[str, Any], truth: dict[str, Any], arm: Any) -> list[Row]:
    """(error, reported sigma) before and after, for one recording."""
    T_bv = np.asarray(truth["T_bv"])
    T_vb = np.asarray(lie.se3_inverse(T_bv))
    rows = []
    if kind == "arm":
        s = arm_samples(streams["q"], streams["tool"], streams["base"], time_offset_ns="estimate")
        if s.T_wb is None or s.cov_T_wb is None:
            raise DataError("the arm recording has no base stream")
        T_wb = s.T_wb @ T_vb
        cov_T_wb = rezeroed_covariance(s.cov_T_wb, T_bv)
        for cov in ({}, {"cov_T_wt": s.cov_T_wt, "cov_T_wb": cov_T_wb}):
            r = arm.solve(s.q_a, s.T_wt, T_wb=T_wb, **cov)
            e = np.r_[
                lie.pose_error(np.asarray(truth["T_ba"]), r.T_ba),
                lie.pose_error(np.asarray(truth["T_et"]), r.T_et),
            ]
            rows.append((e, np.sqrt(np.diag(r.result.covariance))))
    elif kind == "centre":
        s = base_rotation_samples(streams["base"], streams["q"])
        for cov in (None, s.cov_T_wv):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                c = calibrate_base_centre(s.T_wv, height=T_vb[2, 3], covariance=cov)
            rows.append((c.r_v_bv[:2] - T_vb[:2, 3], np.sqrt(np.diag(c.covariance)[:2])))
    else:
        d = base_drive_samples(streams["base"], streams["q"])
        theta = float(np.arctan2(T_vb[1, 0], T_vb[0, 0]))
        for covs in (None, drive_covariances(d)):
            y = calibrate_base_yaw(list(d.drives), covariances=covs)
            rows.append((np.array([wrap(y.theta_vb - theta)]), np.array([y.std])))
    return rows


def main(kind: str, count: int, tau: float) -> None:
    procedure, poses = PROCEDURE[kind]
    sensors = SensorModel(vicon_correlation_s=tau)
    motion = MotionProfile(hold_s=4.0, move_s=1.5)
    model = load_urdf(bundled_urdf("mobile_ur10"))
    arm = ArmCalibrator(model) if kind == "arm" else None
    names = coordinate_names(model) if kind == "arm" else None
    results: list[list[Row]] = []
    skipped = 0
    start = time.perf_counter()
    for seed in range(count):
        config = SimConfig(seed=1000 + seed, poses=poses, motion=motion, sensors=sensors)
        with tempfile.TemporaryDirectory() as tmp:
            sim = simulate(procedure, tmp, config=config)
            requests: dict[str, Any] = {
                "base": PoseTopic("/vicon/base/base"),
                "q": JointTopic("/joint_states", names),
            }
            if kind == "arm":
                requests["tool"] = PoseTopic("/vicon/tool/tool")
            with Recording(sim.bag) as rec:
                streams = rec.read(requests)
        try:
            results.append(calibrate(kind, streams, sim.truth, arm))
        except DataError:  # an occlusion left too few static windows
            skipped += 1
    print(
        f"{kind}: {len(results)} recordings ({skipped} without enough windows), Vicon noise "
        f"correlation time {tau} s, {time.perf_counter() - start:.0f} s"
    )
    for i, label in enumerate(("before", "after")):
        e = np.array([r[i][0] for r in results])
        s = np.array([r[i][1] for r in results])
        ratio = 1 / np.sqrt(np.mean((e / s) ** 2, axis=0))
        print(f"  {label:6s} reported / spread {np.round(ratio, 2)}")
        print(f"  {label:6s} RMSE             {np.sqrt(np.mean(e**2, 0))}")


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "arm",
        int(sys.argv[2]) if len(sys.argv) > 2 else 100,
        float(sys.argv[3]) if len(sys.argv) > 3 else 0.0,
    )

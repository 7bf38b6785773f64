"""benchmarks/bench_kinematics.py's samples and its FIGAROH input (the benchmark is run by hand)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from benchmarks import bench_kinematics as bench
from casadi_calib.robot.model import bundled_urdf, load_urdf
from tests.stats import variance_ratio_band


def test_the_true_robot_predicts_the_held_out_poses_to_the_noise() -> None:
    """Through the calibrated URDF written from the true geometry (a path independent of the
    simulator's perturbed Pinocchio model), the held-out residual is the noise alone."""
    model = load_urdf(bundled_urdf("ur10"))
    rng = np.random.default_rng(5)
    truth = bench.make_truth(model, rng)
    held = bench.sample(truth, 400, rng)
    # the bundled UR10 has no fixed joint between its arm joints: URDF origin = placement
    origins = {name: model.jointPlacements[model.getJointId(name)].homogeneous
               @ pin.exp6(pin.Motion(np.array(xi))).homogeneous
               for name, xi in truth.placement_xi}
    cal = SimpleNamespace(T_ba=truth.T_ba, T_et=truth.T_et, joint_offsets=truth.dq,
                          placements=origins)
    T_pred = bench.predict(bundled_urdf("ur10").read_text(), cal, model, held.q)
    p_mm, r_mrad = bench.held_out_rms(T_pred, held)
    lo, hi = variance_ratio_band(3 * len(held.q), 1e-4)
    assert lo < (p_mm / 0.5) ** 2 < hi
    assert lo < (r_mrad / 1.0) ** 2 < hi
    # without the joint errors the residual is well above the noise
    nominal = SimpleNamespace(T_ba=truth.T_ba, T_et=truth.T_et, joint_offsets=None,
                              placements={})
    p_nom, _ = bench.held_out_rms(
        bench.predict(bundled_urdf("ur10").read_text(), nominal, model, held.q), held)
    assert (p_nom / 0.5) ** 2 > 2 * hi


def test_figaroh_reads_the_samples_as_written(tmp_path: Path) -> None:
    pytest.importorskip("figaroh")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from figaroh.calibration.base_calibration import BaseCalibration
        from figaroh.tools.robot import Robot
    urdf = bundled_urdf("ur10")
    model = load_urdf(urdf)
    rng = np.random.default_rng(1)
    s = bench.sample(bench.make_truth(model, rng), 7, rng)
    joints = [model.names[j] for j in range(1, model.njoints)]
    bench._write_figaroh_csv(tmp_path / "train.csv", joints, s)
    calib = BaseCalibration(Robot(str(urdf), package_dirs=str(tmp_path)),
                            str(bench._figaroh_config(tmp_path, joints, 7)))
    calib.load_data_set()
    np.testing.assert_array_equal(calib.q_measured, s.q)
    pee = calib.PEE_measured.reshape(6, -1)  # component-major: x over samples, then y, ...
    for k, T in enumerate(s.T_bt):
        np.testing.assert_allclose(pee[:3, k], T[:3, 3], atol=0)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(pee[3:, k]), T[:3, :3], atol=1e-12)
    assert calib.calib_config["calib_model"] == "full_params"
    assert calib.calib_config["measurability"] == [True] * 6

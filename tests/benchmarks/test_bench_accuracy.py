"""benchmarks/bench_accuracy.py's bounds against the package's own covariances (the benchmark
is run by hand)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import casadi_calib
from benchmarks import bench_accuracy as bench
from casadi_calib.simulate.scenarios import write_examples
from tests.stats import variance_ratio_band


def test_the_joint_bound_takes_the_base_fits_information_on_its_three_parameters(
        tmp_path: Path) -> None:
    """The joint bound's base information on ``(theta_vb, r_v_bv x, y)`` is the information
    the base problem's own fit has on them: its reported covariance (the package's Gauss-Newton
    at its estimate, an independent computation) inverts it, up to the per-message noise the
    fit estimated from the data (``dof`` degrees of freedom; each window's ``n_eff`` of white
    noise estimated within a few % of its count). The simulated drive is one straight line at
    one heading, and the fit makes collinear drives joined by a stop one line: the bound of a
    heading and an offset per leg gave the yaw 1.8 x the fit's variance."""
    write_examples(["base"], tmp_path, seed=1)
    path = tmp_path / "base.toml"
    solved = casadi_calib.solve_problem(casadi_calib.load_problem(path), {})
    truth = bench._json(tmp_path / "recordings" / "base_drive.truth.json")
    info = bench.base_information(path, bench.inv(np.asarray(truth["T_bv"])))
    lo, hi = variance_ratio_band(min(solved.noise[r].to_json()["estimated"]["base"]["dof"]
                                     for r in ("drive", "rotation")), 1e-4)
    lo, hi = lo / 1.1, hi * 1.1  # the windows' n_eff
    var_theta = float(np.asarray(solved.results["yaw"]["theta"].covariance)[0, 0])
    assert lo < 1.0 / info[0, 0] / var_theta < hi
    P_r = np.asarray(solved.results["centre"]["r_v_bv"].covariance)[:2, :2]
    ratios = np.linalg.eigvals(np.linalg.solve(info[1:, 1:], np.linalg.inv(P_r))).real
    assert np.all((lo < ratios) & (ratios < hi))


def test_the_joint_bound_is_its_arm_part_plus_the_base_information_through_T_ba() -> None:
    """``T_ba = T_vb^-1 T_va``: the arm's windows inform ``T_va`` alone (a still base), the
    base's recordings ``T_vb``, so the joint bound of ``T_ba`` is its bound with the base known
    plus ``G I_base^-1 G^T``, ``G`` the derivative of ``T_ba``'s right perturbation with
    respect to ``(theta_vb, r_v_bv x, y)`` at fixed ``T_va`` (central differences here)."""
    joints = [f"{j}_joint" for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1",
                                     "wrist_2", "wrist_3")]
    # poses of the bundled example's size (m, rad)
    T_ba = bench.exp6(np.array([0.306, -0.042, 0.554, 0.004, -0.003, 1.583]))
    T_et = bench.exp6(np.array([0.003, 0.022, 0.175, 0.01, -0.008, 0.02]))
    T_vb = bench.exp6(np.array([-0.039, 0.026, -0.32, 0.0, 0.0, -0.035]))
    T_wv = bench.exp6(np.array([1.5, -0.8, 0.32, 0.0, 0.0, 0.435]))
    rng = np.random.default_rng(3)
    holds = [{"joints": dict(zip(joints, rng.uniform(-1.2, 1.2, len(joints)), strict=True)),
              "T_wv": T_wv} for _ in range(6)]
    n = np.full(len(holds), 150)
    info = np.diag([1 / 4e-5**2, 1 / 2e-5**2, 1 / 1.5e-5**2])
    args = (bench.ArmModel(joints), T_ba, T_et, T_vb, holds, joints, n, n, n // 2,
            np.full(12, np.inf), None)
    total = bench.joint_bound(*args, info)
    arm = bench.joint_bound(*args, None)
    theta = np.arctan2(T_vb[1, 0], T_vb[0, 0])

    def T_ba_of(d: np.ndarray) -> np.ndarray:
        c, s = np.cos(theta + d[0]), np.sin(theta + d[0])
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = T_vb[:3, 3] + np.r_[d[1], d[2], 0.0]
        return bench.log6(bench.inv(T_ba) @ bench.inv(T) @ T_vb @ T_ba)

    G = bench.jacobian(T_ba_of, 3)
    base = G @ np.linalg.inv(info) @ G.T
    assert np.trace(base[:3, :3]) > 0.3 * np.trace(arm[:3, :3])  # a part of its size
    expected = arm[:6, :6] + base
    np.testing.assert_allclose(total[:6, :6], expected, rtol=1e-5,
                               atol=1e-6 * np.abs(total[:6, :6]).max())
    # T_et is seen from the tool alone: the base's information leaves it as it is
    np.testing.assert_allclose(total[6:, 6:], arm[6:, 6:], rtol=1e-5,
                               atol=1e-6 * np.abs(total[6:, 6:]).max())

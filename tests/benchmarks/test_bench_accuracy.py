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

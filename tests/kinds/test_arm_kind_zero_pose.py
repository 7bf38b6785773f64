"""The arm problem composes the base's active zero pose (public API: load_problem, solve_problem).

The bundled recordings are raw Vicon poses. Declaring in the base problem that they were recorded
under a vicon_bridge zero pose Z_0 makes the base's zero pose Z Z_0 (tests/test_batch.py); the arm
reads the base's poses as recorded under the same Z_0, so the base frame it uses is
T_rec Z_0 (Z Z_0)^-1 = T_rec Z^-1, the same as without Z_0: T_ba and T_et must not move. An arm
that ignored Z_0 would use T_rec Z_0^-1 Z^-1 and move T_ba by Z_0 (here 17 cm and 0.3 rad)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import casadi_calib
from casadi_calib import lie

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
Z0_XYZ = (0.1, -0.13, 0.05)
Z0_YAW = 0.3


@pytest.mark.slow
def test_arm_result_does_not_depend_on_the_declared_active_zero_pose(tmp_path: Path) -> None:
    """Guards: the arm pipeline ignoring the base's active zero pose."""
    quat = (0.0, 0.0, np.sin(Z0_YAW / 2), np.cos(Z0_YAW / 2))
    text = (PROBLEMS / "base.toml").read_text().replace('"recordings/', f'"{PROBLEMS}/recordings/')
    text += (
        "\n[options.active_zero_pose]\n"
        f"xyz = [{', '.join(repr(v) for v in Z0_XYZ)}]\n"
        f"quat_xyzw = [{', '.join(repr(float(v)) for v in quat)}]\n"
    )
    (tmp_path / "base_z0.toml").write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = casadi_calib.solve_problem(casadi_calib.load_problem(PROBLEMS / "base.toml"))
        active = casadi_calib.solve_problem(casadi_calib.load_problem(tmp_path / "base_z0.toml"))
        arm = casadi_calib.load_problem(PROBLEMS / "arm.toml")
        ref = casadi_calib.solve_problem(arm, {"base": plain}).results["arm"]
        got = casadi_calib.solve_problem(arm, {"base": active}).results["arm"]
    # the declaration changed the base's zero pose by Z_0 (else this test would prove nothing)
    Z0 = lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, Z0_YAW])), np.array(Z0_XYZ))
    np.testing.assert_allclose(
        active.exports.zero_pose.T, plain.exports.zero_pose.T @ Z0,
        atol=1e-12,
    )
    truth = json.loads((PROBLEMS / "arm.truth.json").read_text())["expected"]
    for name in ("T_ba", "T_et"):
        moved = lie.pose_error(got[name].value, ref[name].value)
        # the same data and base frames: the same solution, to the solver's tolerance
        assert np.all(np.abs(moved) < 1e-3 * ref[name].std + 1e-9), (name, moved)
        xi = lie.pose_error(got[name].value, np.asarray(truth[name]))
        # T_ba.z is held by the constraint (std ~0), met to 1e-9 m
        assert np.all(np.abs(xi) < 4 * got[name].std + 1e-6), (name, xi / got[name].std)

"""The faults' directions and sizes: the distributions the module doc gives, over many seeds.

The doc: a tool remount moves by ``p u`` and turns by ``r w``, ``u`` and ``w`` uniform unit
vectors; the planar faults move by ``p`` in a uniform horizontal direction and turn by ``+-r``
about z, either sign equally likely; a yaw change does not move the model. Each component of a
unit vector uniform on the sphere is uniform on [-1, 1] (Archimedes), which scipy's
Kolmogorov-Smirnov test checks; the seeds are fixed, so the tests are deterministic, and the
p-value floor (1e-3) is what a correct sampler passes 999 times in 1000.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from casadi_calib.errors import InputError
from casadi_calib.simulate.faults import Fault, fault

SEEDS = range(400)
P, R = 1e-3, 2e-3


def test_a_tool_remount_moves_and_turns_in_any_direction() -> None:
    d = np.array([Fault("tool_remounted", P, R, seed=s).delta() for s in SEEDS])
    np.testing.assert_allclose(np.linalg.norm(d[:, :3], axis=1), P, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d[:, 3:], axis=1), R, rtol=1e-12)
    for col, size in enumerate((P, P, P, R, R, R)):
        assert stats.kstest(d[:, col] / size, stats.uniform(-1.0, 2.0).cdf).pvalue > 1e-3, col


@pytest.mark.parametrize("name", ["mount_shifted", "vicon_model_recreated"])
def test_a_planar_fault_moves_horizontally_anywhere_and_turns_either_way(name: str) -> None:
    d = np.array([Fault(name, P, R, seed=s).delta() for s in SEEDS])
    assert not d[:, 2:5].any()
    np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), P, rtol=1e-12)
    np.testing.assert_allclose(np.abs(d[:, 5]), R, rtol=1e-12)
    angle = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi) / (2 * np.pi)
    assert stats.kstest(angle, stats.uniform.cdf).pvalue > 1e-3
    assert stats.binomtest(int(np.sum(d[:, 5] > 0)), len(d)).pvalue > 1e-3


def test_a_yaw_change_turns_the_model_and_does_not_move_it() -> None:
    for seed in range(5):
        d = Fault("base_yaw_changed", P, R, seed=seed).delta()
        np.testing.assert_array_equal(d[:5], np.zeros(5))
        assert abs(d[5]) == R


def test_a_fault_from_command_line_units_and_its_record() -> None:
    f = fault("mount_shifted", position_mm=1.5, rotation_deg=0.1, seed=9)
    assert f.name == "mount_shifted" and f.seed == 9
    assert f.position_m == pytest.approx(1.5e-3, rel=1e-15)
    assert f.rotation_rad == pytest.approx(0.1 * np.pi / 180, rel=1e-15)
    record = f.as_dict()
    assert set(record) == {"name", "position_m", "rotation_rad", "seed", "delta"}
    rebuilt = Fault(record["name"], record["position_m"], record["rotation_rad"], record["seed"])
    assert rebuilt == f
    np.testing.assert_array_equal(record["delta"], f.delta())


def test_an_unknown_fault_names_the_known_ones() -> None:
    known = "tool_remounted, mount_shifted, vicon_model_recreated, base_yaw_changed"
    for make in (lambda: Fault("bent", 0.0, 0.0), lambda: fault("bent")):
        with pytest.raises(InputError) as raised:
            make()
        assert str(raised.value) == f"unknown fault 'bent'; expected one of {known}"

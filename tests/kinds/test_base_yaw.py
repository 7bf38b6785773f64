"""kinds/base_yaw.py in process on the bundled drive recording (two drives): theta_vb against
the simulator's truth within its sigma, in rad; the headline in deg; the drives kept for the
joint problem; the picture's base orientation ``C_wv Rz(theta)`` by scipy at the first pose;
the leave-one-drive-out validation, whose two errors are one difference with both signs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.kinds import base_yaw
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture
def solved() -> Any:
    """Solved for each test (0.3 s): mutmut runs only the test it attributes a call to."""
    return base_yaw.KIND.solve(load_problem(PROBLEMS / "base_yaw.toml"), {}, [])


def test_the_yaw_is_the_truth_within_its_sigma_in_rad(solved: Any) -> None:
    truth = json.loads((PROBLEMS / "base_yaw.truth.json").read_text())["expected"]["theta_vb"]
    est = solved.estimates.theta_vb
    assert est.unit == "rad" and est.std is not None and 0 < est.std < 1e-3
    assert abs(est.value - truth) < 4 * est.std, (est.value, truth, est.std)
    assert solved.exports.yaw.theta_vb == est.value and solved.exports.yaw.std == est.std
    headline = solved.estimates.headline()
    assert headline.startswith(f"theta_vb {math.degrees(est.value):+.4f}".replace("+", ""))
    assert headline.endswith(" deg")


def test_the_drives_are_kept_and_drawn_with_the_yaw(solved: Any) -> None:
    samples = base_yaw.KIND.samples(load_problem(PROBLEMS / "base_yaw.toml"))["drive"]
    kept = solved.arrays["yaw"]
    assert isinstance(kept, base_yaw.YawArrays) and len(kept.drives) == len(samples.drives) == 2
    for a, b in zip(kept.drives, samples.drives, strict=True):
        assert a.dtype == np.float64
        np.testing.assert_array_equal(a, b)
    picture = solved.estimates.picture(solved.arrays)
    assert picture is not None
    ((name, T_wb),) = picture.frames
    first = kept.drives[0][0]
    theta = solved.estimates.theta_vb.value
    C_want = first[:3, :3] @ Rotation.from_euler("z", theta).as_matrix()
    assert name == "{b}"
    np.testing.assert_allclose(T_wb[:3, :3], C_want, atol=1e-12)
    np.testing.assert_array_equal(T_wb[:3, 3], first[:3, 3])
    ((label, origins),) = picture.points
    assert label == "{v} origins"
    np.testing.assert_array_equal(origins, np.concatenate([d[:, :3, 3] for d in kept.drives]))


def test_each_drive_is_held_out_once(solved: Any) -> None:
    """Two drives: drive k's own yaw less the other's, so the two errors are one difference
    with both signs (equal norms), in deg."""
    held = solved.validation["yaw"]
    assert isinstance(held, HeldOut) and held.method == "leave-one-drive-out"
    ((group_name, unit),) = [(g.name, g.unit) for g in held.groups]
    assert (group_name, unit) == ("direction", "deg")
    norms = [s.norms[0] for s in held.per_sample]
    assert len(norms) == 2 and norms[0] is not None and norms[0] > 0
    assert norms[1] == pytest.approx(norms[0], rel=1e-9)
    assert held.groups[0].rms == pytest.approx(norms[0], rel=1e-9)

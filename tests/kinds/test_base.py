"""kinds/base.py in process on the bundled base recordings: the base problem is the base_yaw
and base_centre problems together (the same recordings, the same numbers), with the zero
pose, each solve validated, its engine fits kept for the joint problem, and the headline, the
picture and the samples wired to its own estimates."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.kinds import base, base_centre, base_yaw, common
from casadi_calib.kinds.base_centre import centre_picture
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture
def solved() -> Any:
    """The base problem solved for each test (0.5 s): mutmut attributes a module fixture's
    calls to its first test only, and would run no other test against a mutant."""
    return base.KIND.solve(load_problem(PROBLEMS / "base.toml"), {}, [])


def test_the_base_is_the_yaw_and_the_centre_solved_on_their_recordings(solved: Any) -> None:
    """theta_vb as base_yaw.toml's, r_v_bv and r_w_bw as base_centre.toml's (which uses that
    yaw), to rounding; the zero pose and the yaw exported."""
    yaw = base_yaw.KIND.solve(load_problem(PROBLEMS / "base_yaw.toml"), {}, [])
    centre = base_centre.KIND.solve(load_problem(PROBLEMS / "base_centre.toml"),
                                    {"yaw": yaw}, [])
    est = solved.estimates
    assert isinstance(est, base.BaseEstimates)
    assert est.theta_vb.value == pytest.approx(yaw.estimates.theta_vb.value, abs=1e-12)
    assert est.theta_vb.std == pytest.approx(yaw.estimates.theta_vb.std, rel=1e-9)
    for name in ("r_v_bv", "r_w_bw"):
        np.testing.assert_allclose(getattr(est, name).value,
                                   getattr(centre.estimates, name).value, atol=1e-12)
    assert est.zero_pose is not None and solved.exports.yaw is not None


def test_each_solve_is_validated_and_its_fit_kept(solved: Any) -> None:
    assert list(solved.validation) == ["yaw", "centre"]
    assert all(isinstance(v, HeldOut) for v in solved.validation.values())
    arrays = solved.arrays["base"]
    assert isinstance(arrays, base.BaseArrays)
    # the yaw's fit (theta, the drive line) and the centre's (r_v_bv, r_w_bw), each its own
    assert set(arrays.yaw.nominal) == {"theta", "offset", "heading"}
    assert set(arrays.centre.nominal) == {"r_v_bv", "r_w_bw"}


def test_the_headline_picture_and_samples_are_the_base_s_own(solved: Any) -> None:
    est = solved.estimates
    assert est.headline() == "; ".join(common.headline_yaw(est.theta_vb)
                                       + common.headline_centre(est.r_v_bv))
    assert "r_v_bv x,y" in est.headline() and est.headline().startswith("theta_vb ")
    picture = est.picture(solved.arrays)
    want = centre_picture(est.r_v_bv, est.r_w_bw, solved.arrays, est.theta_vb.value)
    assert picture is not None and repr(picture) == repr(want)  # numpy arrays inside
    samples = base.KIND.samples(load_problem(PROBLEMS / "base.toml"))
    assert list(samples) == ["drive", "rotation"]
    assert type(samples["drive"]).__name__ == "BaseDriveSamples"
    assert type(samples["rotation"]).__name__ == "BaseRotationSamples"

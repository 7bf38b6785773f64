"""``calibrate_arm`` keeps the calibrators it built: the same model and options (by content)
reuse one, anything different builds its own, and so does a call while another uses it."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.calibrations import arm
from casadi_calib.robot.model import bundled_urdf, load_urdf
from tests.calibrations.test_arm import T_ET, simulate, within


@pytest.fixture(scope="module")
def model() -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"))


def test_the_same_model_and_options_reuse_one_calibrator(
    model: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(arm, "_KEPT", type(arm._KEPT)())
    first, lock = arm._calibrator(model, {"sigma_position": 1e-3, "backend": "vm"})
    assert lock is not None and lock.locked()
    # In use: another caller gets a calibrator of its own, not kept.
    busy, none = arm._calibrator(model, {"sigma_position": 1e-3, "backend": "vm"})
    assert busy is not first and none is None
    lock.release()
    again, lock = arm._calibrator(copy.deepcopy(model), {"sigma_position": 1e-3, "backend": "vm"})
    assert again is first and lock is not None
    lock.release()
    other, lock = arm._calibrator(model, {"sigma_position": 2e-3, "backend": "vm"})
    assert other is not first and lock is not None
    lock.release()
    moved = copy.deepcopy(model)
    joint = moved.getJointId("shoulder_lift_joint")
    moved.jointPlacements[joint] = moved.jointPlacements[joint] * pin.SE3(
        np.eye(3), np.array([1e-3, 0.0, 0.0])
    )
    changed, lock = arm._calibrator(moved, {"sigma_position": 1e-3, "backend": "vm"})
    assert changed is not first and lock is not None
    lock.release()
    assert len(arm._KEPT) == 3


def test_calibrate_arm_twice_gives_the_same_numbers(
    model: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(arm, "_KEPT", type(arm._KEPT)())
    rng = np.random.default_rng(5)
    q, q_b, T_wt = simulate(rng, arm.ArmCalibrator(model, backend="vm"), n=40)
    one = arm.calibrate_arm(model, q, T_wt, q_b=q_b, backend="vm")
    two = arm.calibrate_arm(model, q, T_wt, q_b=q_b, backend="vm")
    assert len(arm._KEPT) == 1 and not next(iter(arm._KEPT.values()))[1].locked()
    within(two.result, "T_et", T_ET)
    assert np.array_equal(one.T_et, two.T_et) and np.array_equal(one.T_ba, two.T_ba)
    assert np.array_equal(one.result.covariance, two.result.covariance)
    assert one.result.chi2 == two.result.chi2

"""ArmCalibrator's checks of the recorded configurations (no solve): what they leave
undetermined, with the frames pivoted first, and the cap on the configurations checked."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg

from casadi_calib.calibrations import ArmCalibrator
from casadi_calib.calibrations import arm as arm_module
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q


@pytest.fixture(scope="module")
def calibrator() -> ArmCalibrator:
    return ArmCalibrator(load_urdf(bundled_urdf("ur10")), arm_base="base_link", ee="ee",
                         kinematics="placements", backend="vm")


def _frozen(model: Any, rng: np.random.Generator, n: int, joints: tuple[int, ...]
            ) -> np.ndarray:
    q = np.stack([random_q(model, rng) for _ in range(n)])
    for j in joints:
        q[:, j] = 0.1 * (j + 1)
    return q


@pytest.mark.parametrize("frozen", [(3,), (0, 3)])
def test_the_frames_are_never_the_undetermined_ones(calibrator: ArmCalibrator,
                                                    frozen: tuple[int, ...]) -> None:
    """With joints that never move, the frames' own columns are still well determined (their
    relative pivots, scipy's QR of the unit columns, far above the tolerance), so the frames,
    pivoted first, are never named; what is named is the joints' (a frozen shoulder pan makes
    T_ba's rx, ry compete with the shoulder's placement if the frames are not taken first)."""
    rng = np.random.default_rng(2)
    q = _frozen(calibrator.model, rng, 100, frozen)
    labels = calibrator._labels()
    W = calibrator._whitened(q)
    frames = [i for i, c in enumerate(labels) if c.startswith(("T_ba.", "T_et."))]
    assert len(frames) == 12
    A = W[:, frames] / np.linalg.norm(W[:, frames], axis=0)
    R = scipy.linalg.qr(A, mode="r", pivoting=True)[0]
    assert np.abs(np.diag(R)).min() > 100 * arm_module.POOR_TOLERANCE
    poor = calibrator.poorly_determined(q)
    assert poor
    assert not [c for c in poor if c.startswith(("T_ba.", "T_et."))]
    # and the named ones are as many as W's numerically null directions (SVD)
    s = np.linalg.svd(W / np.linalg.norm(W, axis=0), compute_uv=False)
    assert len(poor) == int(np.sum(s < 1e-6 * s[0]))


def test_more_configurations_than_the_cap_are_thinned(calibrator: ArmCalibrator,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Above DATA_CONFIGURATIONS (here lowered to 40) an evenly spaced subset is checked
    (first and last included): as many named for configurations all alike (wrist 1 frozen),
    none for random ones."""
    rng = np.random.default_rng(3)
    bad = _frozen(calibrator.model, rng, 90, (3,))
    good = _frozen(calibrator.model, rng, 90, ())
    expected = calibrator.poorly_determined(bad)
    assert expected and calibrator.poorly_determined(good) == ()
    monkeypatch.setattr(arm_module, "DATA_CONFIGURATIONS", 40)
    thinned = calibrator.poorly_determined(bad)
    assert len(thinned) == len(expected)
    assert thinned == calibrator.poorly_determined(bad[np.round(np.linspace(0, 89, 40))
                                                       .astype(int)])
    assert calibrator.poorly_determined(good) == ()

"""calibrations/planar.py's helpers against hand-derived values (cheap: no solve)."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import planar
from casadi_calib.errors import DataError, IdentifiabilityError, IdentifiabilityWarning, InputError


def _pose(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    T[:3, 3] = [1.0, -2.0, 0.5]
    return T


def test_the_noise_defaults_and_thresholds_are_the_documented_numbers() -> None:
    """Vicon noise 0.5 mm / 1 mrad; a 20 deg span; 10 and 20 sigma (module docstrings)."""
    assert planar.SIGMA_POSITION == 0.0005
    assert planar.SIGMA_ROTATION == 0.001
    assert pytest.approx(20 * np.pi / 180, rel=1e-15) == planar.MIN_YAW_SPAN
    assert planar.ROTATION_SIGMAS == 10.0
    assert planar.DRIVE_SIGMAS == 20.0


def test_checked_poses_needs_the_minimum_number() -> None:
    T = np.stack([_pose(0.1 * k) for k in range(3)])
    assert planar.checked_poses(T, "T_wv", 3).shape == (3, 4, 4)
    with pytest.raises(DataError, match=r"^T_wv: needs at least 4 poses, got 3$"):
        planar.checked_poses(T, "T_wv", 4)


def test_yaw_of_is_the_urdf_yaw_even_when_tilted() -> None:
    """R = Rz(yaw) Ry(pitch) Rx(roll): atan2(C_10, C_00) = yaw for |pitch| < pi / 2."""
    yaws = np.array([0.3, -2.9, 3.1, -0.01])
    T = np.stack([_pose(y, 0.4, -0.7) for y in yaws])
    np.testing.assert_allclose(planar.yaw_of(T), yaws, atol=1e-12)
    np.testing.assert_allclose(planar.yaw_of(T[:, :3, :3]), yaws, atol=1e-12)
    assert planar.yaw_of(T[1]) == pytest.approx(-2.9, abs=1e-12)


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [(0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi), (1.5 * np.pi, -0.5 * np.pi),
     (-1.5 * np.pi, 0.5 * np.pi), (0.1 + 4 * np.pi, 0.1), (-3.0, -3.0)],
)
def test_wrap_is_to_minus_pi_excluded_pi_included(angle: float, wrapped: float) -> None:
    assert planar.wrap(angle) == pytest.approx(wrapped, abs=1e-12)


def test_yaw_span_is_the_smallest_arc_across_the_cut() -> None:
    assert planar.yaw_span(np.array([0.1, 0.5, -0.2])) == pytest.approx(0.7, abs=1e-12)
    # 3.0 and -3.0 are 2 pi - 6 apart across +-pi, not 6
    assert planar.yaw_span(np.array([3.0, -3.0])) == pytest.approx(2 * np.pi - 6.0, abs=1e-12)
    assert planar.yaw_span(np.array([2.0, 2.0 + 2 * np.pi])) == pytest.approx(0.0, abs=1e-12)
    # four quarters: the largest gap is pi / 2, the span 3 pi / 2
    quarters = np.array([0.0, 0.5, 1.0, 1.5]) * np.pi
    assert planar.yaw_span(quarters) == pytest.approx(1.5 * np.pi, abs=1e-12)
    assert isinstance(planar.yaw_span(quarters), float)


def test_flat_poses_are_column_major() -> None:
    T = np.arange(32.0).reshape(2, 4, 4)
    flat = planar.flat_poses(T)
    assert flat.shape == (2, 16)
    np.testing.assert_array_equal(flat[1], T[1].ravel(order="F"))
    assert flat[0, 1] == T[0, 1, 0]


def test_pose_covariances_broadcast_or_refuse() -> None:
    S = np.diag(np.arange(1.0, 7.0))
    out = planar.pose_covariances(S, 3)
    assert out.shape == (3, 6, 6)
    np.testing.assert_array_equal(out[2], S)
    many = np.stack([S, 2 * S])
    np.testing.assert_array_equal(planar.pose_covariances(many, 2), many)
    assert planar.pose_covariances([[0] * 6] * 6, 1).dtype == float  # integers read as floats
    with pytest.raises(InputError, match=r"^cov_x must be finite \(6, 6\) or \(3, 6, 6\); got "
                                         r"shape \(2, 6, 6\)$"):
        planar.pose_covariances(many, 3, "cov_x")
    with pytest.raises(InputError, match=r"^covariance must be finite"):
        planar.pose_covariances(np.full((6, 6), np.nan), 2)
    bad = many.copy()
    bad[1, 0, 0] = np.inf
    with pytest.raises(InputError, match="finite"):
        planar.pose_covariances(bad, 2)


def _caller() -> None:
    planar.report_unidentifiable("the base cannot say", strict=False)


def test_report_unidentifiable_warns_at_the_callers_caller_or_raises() -> None:
    with pytest.raises(IdentifiabilityError, match=r"^the base cannot say$"):
        planar.report_unidentifiable("the base cannot say", strict=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        line = inspect.currentframe().f_lineno + 1  # type: ignore[union-attr]
        _caller()
    assert len(caught) == 1
    assert caught[0].category is IdentifiabilityWarning
    assert str(caught[0].message) == "the base cannot say"
    # stacklevel 3: the user's call of the calibration, not the calibration's own line (under
    # tools/mutation.py a mutmut trampoline frame sits in between: not checkable there)
    if "mutmut" not in caught[0].filename:
        assert (caught[0].filename, caught[0].lineno) == (__file__, line)

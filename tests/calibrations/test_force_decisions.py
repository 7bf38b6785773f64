"""Force calibration at its decision edges: when the yaw counts as determined (both sides of
YAW_SPREAD_SIGMAS), the orientation mode's magnitude ratio, an undetermined tilt sigma
(mutmut survivors of calibrations/force.py)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.calibrations.force import (
    YAW_SPREAD_SIGMAS,
    ForceMagnitudeWarning,
    calibrate_force_orientation,
)
from casadi_calib.errors import IdentifiabilityWarning

MASS = 2.225
G = np.array([0.0, 0.0, -9.81])
SIGMA = 0.1


def two_orientations(angle: float, n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Half the samples at identity, half turned by ``angle`` about x; noise-free forces.
    The gravity directions in {f} then spread sin(angle / 2) RMS about their mean."""
    C = np.concatenate([np.repeat(np.eye(3)[None], n, 0),
                        np.repeat(lie.so3_exp(np.array([angle, 0.0, 0.0]))[None], n, 0)])
    f = np.einsum("nij,j->ni", C.transpose(0, 2, 1), MASS * G)
    return f, C


@pytest.mark.parametrize(("factor", "determined"), [(2.0, True), (0.5, False)])
def test_yaw_is_determined_above_ten_sigmas_of_spread(factor: float, determined: bool) -> None:
    """The yaw counts as determined when spread * m |g| > 10 sigma (hand-derived spread)."""
    spread = factor * YAW_SPREAD_SIGMAS * SIGMA / (MASS * 9.81)
    f, C = two_orientations(2 * np.arcsin(spread))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = calibrate_force_orientation(f, C, MASS, sigma=SIGMA)
    assert cal.yaw_determined is determined
    said = [w for w in caught if issubclass(w.category, IdentifiabilityWarning)
            and "about gravity" in str(w.message)]
    assert bool(said) is not determined
    if said:
        assert f"spread {np.degrees(spread):.2f} deg RMS" in str(said[0].message)


def test_the_warning_names_the_bias_when_it_is_estimated() -> None:
    f, C = two_orientations(0.0)
    with warnings.catch_warnings(record=True) as caught:
        # also the engine's own warning, and NaN covariances of the undetermined directions
        warnings.simplefilter("always")
        calibrate_force_orientation(f, C, MASS, sigma=SIGMA, bias=True)
    texts = [str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)]
    assert any("the sensor about gravity (dC yaw) and the bias are not determined" in t
               for t in texts), texts


def test_orientation_mode_magnitude_ratio_is_mean_force_over_weight() -> None:
    """mean |f| / (m |g|) by hand: forces 6 % low at several orientations."""
    rng = np.random.default_rng(5)
    C = np.stack([lie.so3_exp(v) for v in rng.uniform(-2, 2, (6, 3))])
    f = 0.94 * np.einsum("nij,j->ni", C.transpose(0, 2, 1), MASS * G)
    with pytest.warns(ForceMagnitudeWarning, match=r"-6\.0 %"):
        cal = calibrate_force_orientation(f, C, MASS, sigma=SIGMA)
    hand = np.mean(np.linalg.norm(f, axis=1)) / (MASS * 9.81)
    assert cal.magnitude_ratio == pytest.approx(hand, rel=1e-12)
    assert cal.magnitude_mismatch == pytest.approx(-0.06, abs=1e-9)


def test_an_undetermined_yaw_gives_an_infinite_tilt_sigma_not_nan() -> None:
    """With one orientation the yaw's variance is infinite and its covariances undefined: the
    tilt's sigma says so (inf), it is never NaN."""
    f, C = two_orientations(0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        cal = calibrate_force_orientation(f, C, MASS, sigma=SIGMA)
    assert not cal.yaw_determined
    assert not np.isnan(cal.tilt_std) and cal.tilt_std == np.inf


def test_a_force_that_is_not_finite_is_named_by_its_sample() -> None:
    """The first non-finite sample is named by its index (a NaN in sample 3's fy)."""
    from casadi_calib.calibrations.force import calibrate_force_tilt
    from casadi_calib.errors import InputError

    f, C = two_orientations(0.0, 4)
    f[3, 1] = np.nan
    with pytest.raises(InputError) as caught:
        calibrate_force_tilt(f, C, MASS)
    assert str(caught.value) == "forces_f: sample 3 is not finite"


def test_a_correction_beyond_its_limit_says_what_to_check() -> None:
    """A nominal orientation wrong by 0.8 rad about y (noise-free forces of a level sensor):
    one warning, whole, its angle the tilt by hand (45.8 deg) and its limit MAX_CORRECTION."""
    from casadi_calib.calibrations.force import MAX_CORRECTION, calibrate_force_tilt
    from casadi_calib.errors import PlausibilityWarning

    f, C = two_orientations(0.0)
    wrong = lie.so3_exp(np.array([0.0, 0.8, 0.0]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        calibrate_force_tilt(f, np.asarray(C) @ wrong, MASS)
    plausibility = [str(w.message) for w in caught if issubclass(w.category, PlausibilityWarning)]
    assert plausibility == [
        f"the force sensor's tilt from its nominal orientation is {np.degrees(0.8):.1f} deg "
        f"(more than {np.degrees(MAX_CORRECTION):.0f} deg): is sensor_rpy right? The nominal "
        "orientation C_bf (the sensor's frame in the robot model, or sensor_rpy) is likely "
        "missing or wrong; the correction is not a mounting tolerance"]


def test_an_orientation_fit_weighed_by_covariances_is_the_fit_by_their_sigma() -> None:
    """Each sample's covariance sigma^2 I given instead of sigma: the same estimate and 1-sigma
    (relative 1e-9: the same weights, another path), and the force term's residuals in N."""
    rng = np.random.default_rng(4)
    f, C = two_orientations(0.8)
    f = f + SIGMA * rng.normal(size=f.shape)
    by_sigma = calibrate_force_orientation(f, C, MASS, sigma=SIGMA)
    by_cov = calibrate_force_orientation(
        f, C, MASS, covariance=np.broadcast_to(SIGMA**2 * np.eye(3), (len(f), 3, 3)))
    np.testing.assert_allclose(by_cov.delta_C, by_sigma.delta_C, rtol=0, atol=1e-12)
    np.testing.assert_allclose(by_cov.result.covariance, by_sigma.result.covariance, rtol=1e-9)
    assert by_cov.result.worst_samples
    assert all(w.units == ("N",) * 3 for w in by_cov.result.worst_samples)

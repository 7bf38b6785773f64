"""calibrations/base_centre.py and base_yaw.py on noise-free poses (cheap: one small solve per
case). The truth is known exactly; each covariance is the Gauss-Newton ``(J^T W J)^-1`` with
``J`` the central-difference Jacobian of the residual written out here from the note (eqs. 2
and 3), and each sample's noise from the central-difference Jacobian of the measured quantity
in its pose's right perturbation (Pinocchio's exp6): nothing from the modules under test."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import base_centre as bc
from casadi_calib.calibrations import base_yaw as by
from casadi_calib.engine.residuals import Loss
from casadi_calib.errors import (
    DataError,
    FitQualityWarning,
    IdentifiabilityError,
    IdentifiabilityWarning,
    InputError,
)

SP, SR = 5e-4, 1e-3  # the modules' default sigmas (tests/calibrations/test_planar.py pins them)
H = 1e-6
THETA_VB = 0.07
R_V_BV = np.array([0.12, -0.07, 0.3])


def _pose(yaw: float, xyz: tuple[float, float, float], tilt: tuple[float, float] = (0, 0)
          ) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [yaw, tilt[0], tilt[1]]).as_matrix()
    T[:3, 3] = xyz
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.SE3(T[:3, :3], T[:3, 3]).inverse().homogeneous)


def _exp(xi: np.ndarray) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(np.asarray(xi, float))).homogeneous)


T_BV = _inv(_pose(THETA_VB, tuple(R_V_BV)))  # type: ignore[arg-type]


def _fd(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = H
        cols.append((f(x + e) - f(x - e)) / (2 * H))
    return np.column_stack(cols)


def _pose_jacobian(T: np.ndarray, g: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """d g(T exp(xi)) / d xi at 0 (m x 6)."""
    return _fd(lambda xi: g(T @ _exp(xi)), np.zeros(6))


def _gauss_newton_cov(J: np.ndarray, cov_rows: np.ndarray) -> np.ndarray:
    """(sum J_i^T S_i^-1 J_i)^-1 for J (N, m, p) and S (N, m, m)."""
    info = np.einsum("nmp,nmk,nkq->pq", J, np.linalg.inv(cov_rows), J)
    return np.asarray(np.linalg.inv(info))


def _turns(yaws: np.ndarray, tilts: list[tuple[float, float]] | None = None) -> np.ndarray:
    tilts = tilts or [(0.0, 0.0)] * len(yaws)
    return np.stack([_pose(y, (1.0, 2.0, 0.0), t) @ T_BV for y, t in zip(yaws, tilts, strict=True)])


def _quiet(fn: Callable[..., object], *args: object, **kwargs: object) -> object:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitQualityWarning)  # noise-free: chi2 = 0
        return fn(*args, **kwargs)


# --- centre of rotation -------------------------------------------------------------------


@pytest.mark.parametrize("given", [False, True])
def test_centre_is_exact_and_its_covariance_gauss_newton(given: bool) -> None:
    """e_i = (C_i r + t_i - c)_xy; the sample's covariance is that of the point C_i r + t_i
    under the pose's noise S (sigma_p^2 I, sigma_r^2 I by default, or the given S_i)."""
    yaws = np.array([0.0, 0.4, 0.9, 1.3, 2.0])
    T = _turns(yaws)
    rng = np.random.default_rng(0)
    S = (np.stack([np.diag(rng.uniform(0.5, 2, 6) * 1e-6) for _ in yaws]) if given
         else np.broadcast_to(np.diag([SP**2] * 3 + [SR**2] * 3), (len(yaws), 6, 6)))
    c = _quiet(bc.calibrate_base_centre, T, height=0.3, covariance=S if given else None)
    assert isinstance(c, bc.BaseCentre)
    np.testing.assert_allclose(c.r_v_bv, R_V_BV, atol=1e-9)
    np.testing.assert_allclose(c.r_w_bw, [1.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(c.r_v_bv_note[:2], R_V_BV[:2], atol=1e-12)
    assert c.yaw_span == pytest.approx(2.0, abs=1e-12)
    assert c.determined
    # Gauss-Newton on x = (r_x, r_y, c_x, c_y)
    J = np.stack([_fd(lambda x, Ti=Ti: (Ti[:3, :3] @ np.r_[x[:2], 0.3] + Ti[:3, 3])[:2] - x[2:],
                      np.r_[R_V_BV[:2], 1.0, 2.0]) for Ti in T])
    rows = np.stack([_pose_jacobian(Ti, lambda U: (U[:3, :3] @ R_V_BV + U[:3, 3])[:2])
                     for Ti in T])
    cov_rows = rows @ S @ rows.transpose(0, 2, 1)
    expected = _gauss_newton_cov(J, cov_rows)
    np.testing.assert_allclose(c.covariance[:2, :2], expected[:2, :2], rtol=1e-5)
    np.testing.assert_allclose(c.result["r_w_bw"].covariance, expected[2:, 2:], rtol=1e-5)
    np.testing.assert_array_equal(c.covariance[2], 0.0)  # the height is given
    C_bv = Rotation.from_euler("z", -THETA_VB).as_matrix()
    np.testing.assert_allclose(c.r_b_vb(C_bv), -C_bv @ R_V_BV, atol=1e-9)


def test_centre_default_sigmas_and_given_sigmas_scale_the_covariance() -> None:
    """Lever 0 (r_v_bv at {v}'s origin): each sample's covariance is sigma_p^2 I, and the
    centre's covariance scales with sigma_p^2."""
    T = np.stack([_pose(y, (1.0, 2.0, 0.0)) for y in (0.0, 0.5, 1.0, 1.5)])
    c1 = _quiet(bc.calibrate_base_centre, T)
    c2 = _quiet(bc.calibrate_base_centre, T, sigma_position=2 * SP, sigma_rotation=3 * SR)
    np.testing.assert_allclose(c2.covariance, 4 * c1.covariance, rtol=1e-6, atol=1e-18)
    J = np.stack([_fd(lambda x, Ti=Ti: (Ti[:3, :3] @ np.r_[x[:2], 0] + Ti[:3, 3])[:2] - x[2:],
                      np.array([0.0, 0.0, 1.0, 2.0])) for Ti in T])
    expected = _gauss_newton_cov(J, np.broadcast_to(SP**2 * np.eye(2), (4, 2, 2)))
    np.testing.assert_allclose(c1.covariance[:2, :2], expected[:2, :2], rtol=1e-5,
                               atol=1e-9 * SP**2)


def test_centre_in_3d_from_tilted_poses() -> None:
    yaws = np.array([0.0, 0.8, 1.6, 2.4, 3.0, -1.0])
    tilts = [(0.0, 0.0), (0.3, 0.0), (0.0, 0.3), (-0.2, 0.2), (0.1, -0.3), (0.25, 0.25)]
    T = _turns(yaws, tilts)
    # the base tilts about its centre: T_wb = [R, (1, 2, 0)] and T_wv = T_wb T_bv
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        c = _quiet(bc.calibrate_base_centre, T, planar=False)
    np.testing.assert_allclose(c.r_v_bv, R_V_BV, atol=1e-9)
    np.testing.assert_allclose(c.r_w_bw, [1.0, 2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(c.r_v_bv_note, R_V_BV, atol=1e-9)
    assert c.determined
    # Gauss-Newton on x = (r (3), c (3)), each sample's noise at the lever r_v_bv
    J = np.stack([_fd(lambda x, Ti=Ti: Ti[:3, :3] @ x[:3] + Ti[:3, 3] - x[3:],
                      np.r_[R_V_BV, 1.0, 2.0, 0.0]) for Ti in T])
    rows = np.stack([_pose_jacobian(Ti, lambda U: U[:3, :3] @ R_V_BV + U[:3, 3]) for Ti in T])
    S = np.diag([SP**2] * 3 + [SR**2] * 3)
    expected = _gauss_newton_cov(J, rows @ S @ rows.transpose(0, 2, 1))
    np.testing.assert_allclose(c.covariance, expected[:3, :3], rtol=1e-5)


def test_centre_in_3d_about_one_axis_names_the_axis() -> None:
    T = _turns(np.array([0.0, 0.5, 1.0, 1.5]))
    axis = (r"^the rotations are all about one axis: r_v_bv along "
            r"\([+-]0\.000, [+-]0\.000, [+-]1\.000\)")
    with pytest.warns(IdentifiabilityWarning, match=axis):
        c = _quiet(bc.calibrate_base_centre, T, planar=False)
    assert not c.determined
    with pytest.raises(IdentifiabilityError, match="about one axis"):
        _quiet(bc.calibrate_base_centre, T, planar=False, strict=True)
    assert bc.LEVER_SIGMAS == 10.0
    # about a tilted axis (0.6, 0, 0.8): the axis is named in {v}, each component its own
    a = np.array([0.6, 0.0, 0.8])
    T = np.stack([np.eye(4)] * 4)
    T[:, :3, :3] = Rotation.from_rotvec(np.outer([0.0, 0.5, 1.0, 1.5], a)).as_matrix()
    with pytest.warns(IdentifiabilityWarning, match=r"along \((\+0\.600, [+-]0\.000, \+0\.800|"
                                                    r"-0\.600, [+-]0\.000, -0\.800)\) in \{v\}"):
        _quiet(bc.calibrate_base_centre, T, planar=False)


def test_centre_lever_threshold_counts_tilts_in_orientation_sigmas() -> None:
    """Tilts of +-t about x on alternate samples move z by an RMS of sin(t) (about t): below
    LEVER_SIGMAS sigma_rotation the height is named undetermined, well above it is not."""
    yaws = np.linspace(0.0, 2.0, 6)
    for t, named in ((5 * SR, True), (30 * SR, False)):
        T = _turns(yaws, [(0.0, t * (-1) ** k) for k in range(6)])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            c = bc.calibrate_base_centre(T, planar=False)
        said = any("about one axis" in str(w.message) for w in caught)
        assert said is named and c.determined is not named


def test_centre_note_is_the_linear_least_squares_of_eq_2() -> None:
    """Eq. (2), min sum_i |C_i r + r_i - C_0 r - r_0|^2 (x, y rows and r_z = 0 when planar),
    minimised by scipy's least_squares on noisy tilted poses (where x-only rows or the 3D
    solution would differ)."""
    rng = np.random.default_rng(3)
    T = _turns(np.array([0.0, 0.7, 1.4, 2.1]), [(0.0, 0.0), (0.1, 0.0), (0.0, -0.1), (0.1, 0.1)])
    T[:, :3, 3] += 1e-3 * rng.normal(size=(4, 3))

    def eq2(r: np.ndarray, rows: slice) -> np.ndarray:
        p = T[:, :3, :3] @ r + T[:, :3, 3]
        return (p[1:] - p[0])[:, rows].ravel()

    planar = least_squares(lambda x: eq2(np.r_[x, 0.0], slice(0, 2)), np.zeros(2)).x
    full = least_squares(lambda x: eq2(x, slice(0, 3)), np.zeros(3)).x
    np.testing.assert_allclose(bc.centre_note(T), np.r_[planar, 0.0], atol=1e-9)
    np.testing.assert_allclose(bc.centre_note(T, planar=False), full, atol=1e-9)
    assert np.linalg.norm(planar - full[:2]) > 1e-3  # the two differ here


def test_centre_refuses_bad_sigmas_and_a_base_that_does_not_turn() -> None:
    T = _turns(np.array([0.0, 0.5, 1.0]))
    for key in ("sigma_position", "sigma_rotation"):
        for value in (0.0, -1e-3, np.nan, np.inf):
            with pytest.raises(InputError, match=rf"^{key} must be > 0, got {value}$"):
                bc.calibrate_base_centre(T, **{key: value})
    with pytest.raises(DataError, match="T_wv: needs at least 3 poses, got 2"):
        bc.calibrate_base_centre(T[:2])
    # 10 sigma of a yaw difference (sqrt(2) sigma_r): 14.14 mrad at the default sigma
    threshold = 10 * np.sqrt(2) * SR
    for span, refused in ((0.97 * threshold, True), (1.03 * threshold, False)):
        Ts = _turns(np.array([0.0, 0.5 * span, span]))
        if refused:
            with pytest.raises(DataError, match=r"^the base does not rotate: its yaws span "
                                                r"0\.786 deg, less than 10 sigma of a yaw "
                                                r"difference \(0\.081 deg\): .* or check that "
                                                r"the base topic is the base's model$"):
                bc.calibrate_base_centre(Ts)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                bc.calibrate_base_centre(Ts)


def test_centre_warns_below_the_minimum_span() -> None:
    for deg, warned in ((19.0, True), (21.0, False)):
        T = _turns(np.radians([0.0, deg / 2, deg]))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            c = bc.calibrate_base_centre(T)
        messages = [str(w.message) for w in caught if w.category is IdentifiabilityWarning]
        assert c.determined is not warned
        if warned:
            assert messages == [f"the base yaws span only {deg:.1f} deg (< 20 deg): the centre "
                                "of rotation is poorly determined; rotate the base further"]
        else:
            assert messages == []
    with pytest.raises(IdentifiabilityError, match=r"span only 10\.0 deg"):
        bc.calibrate_base_centre(_turns(np.radians([0.0, 5.0, 10.0])), strict=True)
    c = _quiet(bc.calibrate_base_centre, _turns(np.radians([0.0, 5.0, 10.0])),
               min_yaw_span=np.radians(5.0))
    assert c.determined


def test_centre_default_gate_is_two_sided_and_the_loss_is_used() -> None:
    """Noise-free data: chi2 = 0 is below its range, which only the two-sided gate says."""
    T = _turns(np.array([0.0, 0.5, 1.0, 1.5]))
    with pytest.warns(FitQualityWarning, match="below its 99.9 % range"):
        bc.calibrate_base_centre(T)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        bc.calibrate_base_centre(T, gate="upper")
    # an outlier 5 cm off: a Huber loss keeps the others' centre to a fraction of it
    T_out = _turns(np.linspace(0.0, 2.0, 9))
    T_out[4, 0, 3] += 0.05
    plain = _quiet(bc.calibrate_base_centre, T_out, gate="off")
    robust = _quiet(bc.calibrate_base_centre, T_out, gate="off", loss=Loss("huber", 1.0))
    err = np.linalg.norm(plain.r_v_bv[:2] - R_V_BV[:2])
    assert np.linalg.norm(robust.r_v_bv[:2] - R_V_BV[:2]) < 0.2 * err


# --- forward direction ----------------------------------------------------------------------


def _drive(heading_b: float, x0: tuple[float, float], alpha: float = 0.0, n: int = 6,
           length: float = 1.0, direction: float | None = None) -> np.ndarray:
    """The base at yaw heading_b moving along heading_b + alpha (or along ``direction``)."""
    phi = heading_b + alpha if direction is None else direction
    s = np.linspace(0.0, length, n)
    return np.stack([_pose(heading_b, (x0[0] + si * np.cos(phi), x0[1] + si * np.sin(phi), 0.0))
                     @ T_BV for si in s])


def _yaw_rows(x: np.ndarray, T: np.ndarray, k: int, K: int, alpha: float) -> np.ndarray:
    """Eq. (3)'s rows for one pose of drive k; x = (theta, heading_0..K-1, offset_0..K-1)."""
    theta, heading, offset = x[0], x[1 + k], x[1 + K + k]
    phi = heading + theta + alpha
    psi = np.arctan2(T[1, 0], T[0, 0])
    d = psi - heading
    return np.array([-np.sin(phi) * T[0, 3] + np.cos(phi) * T[1, 3] - offset,
                     np.arctan2(np.sin(d), np.cos(d))])


@pytest.mark.parametrize("given", [False, True])
def test_yaw_is_exact_and_its_std_gauss_newton(given: bool) -> None:
    headings_b = [0.3, 2.0, -2.5]
    alphas = [0.0, np.pi / 2, 0.0]  # the second drive sideways
    drives = [_drive(h, (0.5 * k, -0.3 * k), a) for k, (h, a) in enumerate(zip(headings_b, alphas,
                                                                                  strict=True))]
    rng = np.random.default_rng(1)
    covs = [np.stack([np.diag(rng.uniform(0.5, 2, 6) * 1e-6) for _ in D]) for D in drives]
    y = _quiet(by.calibrate_base_yaw, drives, command_direction=alphas,
               covariances=covs if given else None)
    assert isinstance(y, by.BaseYaw)
    assert y.theta_vb == pytest.approx(THETA_VB, abs=1e-9)
    assert y.theta_note == pytest.approx(THETA_VB, abs=1e-9)
    for angles in y.drive_angles:
        np.testing.assert_allclose(angles, THETA_VB, atol=1e-9)
    K = 3
    headings_v = np.array(headings_b) - THETA_VB
    phis = np.array(headings_b) + np.array(alphas)
    offsets = [-np.sin(p) * D[0, 0, 3] + np.cos(p) * D[0, 1, 3] for p, D in zip(phis, drives,
                                                                                strict=True)]
    x = np.r_[THETA_VB, headings_v, offsets]
    J, S_rows = [], []
    for k, D in enumerate(drives):
        for i, Ti in enumerate(D):
            J.append(_fd(lambda v, Ti=Ti, k=k: _yaw_rows(v, Ti, k, K, alphas[k]), x))
            if given:
                G = _pose_jacobian(Ti, lambda U, k=k: _yaw_rows(x, U, k, K, alphas[k]))
                S_rows.append(G @ covs[k][i] @ G.T)
            else:
                S_rows.append(np.diag([SP**2, SR**2]))
    expected = _gauss_newton_cov(np.stack(J), np.stack(S_rows))
    assert y.std == pytest.approx(np.sqrt(expected[0, 0]), rel=1e-5)
    np.testing.assert_allclose(y.C_bv, Rotation.from_euler("z", -THETA_VB).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(y.C_vb, Rotation.from_euler("z", THETA_VB).as_matrix(), atol=1e-9)


def test_yaw_given_sigmas_scale_the_std() -> None:
    drives = [_drive(0.3, (0.0, 0.0)), _drive(1.9, (1.0, 0.0))]
    y1 = _quiet(by.calibrate_base_yaw, drives)
    y2 = _quiet(by.calibrate_base_yaw, drives, sigma_position=3 * SP, sigma_rotation=3 * SR)
    assert y2.std == pytest.approx(3 * y1.std, rel=1e-6)
    y3 = _quiet(by.calibrate_base_yaw, drives, sigma_rotation=1e3 * SR)  # headings from the line
    assert y3.std > y1.std


def test_yaw_in_the_world_frame_moves_along_the_command() -> None:
    """World-frame commands: the base moves along alpha + theta_vb whatever its yaw; one row
    (the perpendicular), so the std is that of a line's direction through the positions."""
    alphas = [0.0, 1.0]
    drives = [_drive(h, (k, 0.0), direction=a + THETA_VB, length=0.5)
              for k, (h, a) in enumerate(zip([0.4, -1.2], alphas, strict=True))]
    y = _quiet(by.calibrate_base_yaw, drives, frame="world", command_direction=alphas)
    assert y.theta_vb == pytest.approx(THETA_VB, abs=1e-9)
    x = np.r_[THETA_VB, [-np.sin(a + THETA_VB) * D[0, 0, 3] + np.cos(a + THETA_VB) * D[0, 1, 3]
                         for a, D in zip(alphas, drives, strict=True)]]
    J = []
    for k, D in enumerate(drives):
        for Ti in D:
            def row(v: np.ndarray, Ti: np.ndarray = Ti, k: int = k) -> np.ndarray:
                phi = v[0] + alphas[k]
                return np.array([-np.sin(phi) * Ti[0, 3] + np.cos(phi) * Ti[1, 3] - v[1 + k]])
            J.append(_fd(row, x))
    expected = _gauss_newton_cov(np.stack(J), np.broadcast_to([[SP**2]], (len(J), 1, 1)))
    assert y.std == pytest.approx(np.sqrt(expected[0, 0]), rel=1e-5)
    rng = np.random.default_rng(2)
    covs = [np.stack([np.diag(rng.uniform(0.5, 2, 6) * 1e-6) for _ in D]) for D in drives]
    yc = _quiet(by.calibrate_base_yaw, drives, frame="world", command_direction=alphas,
                covariances=covs)
    S = []
    for k, D in enumerate(drives):
        for i, Ti in enumerate(D):
            phi = alphas[k] + THETA_VB
            G = _pose_jacobian(Ti, lambda U, phi=phi: np.array([-np.sin(phi) * U[0, 3]
                                                                + np.cos(phi) * U[1, 3]]))
            S.append(G @ covs[k][i] @ G.T)
    expected = _gauss_newton_cov(np.stack(J), np.stack(S))
    assert yc.std == pytest.approx(np.sqrt(expected[0, 0]), rel=1e-5)


@pytest.mark.parametrize("theta", [3.1, -3.1])
def test_yaw_near_pi_is_wrapped(theta: float) -> None:
    T_bv = _inv(_pose(theta, tuple(R_V_BV)))  # type: ignore[arg-type]
    drives = [np.stack([_pose(0.5, (s * np.cos(0.5), s * np.sin(0.5), 0.0)) @ T_bv
                        for s in np.linspace(0, 1, 5)])]
    y = _quiet(by.calibrate_base_yaw, drives[0])  # one (N, 4, 4) array is one drive
    assert y.theta_vb == pytest.approx(theta, abs=1e-9)


def test_drive_angles_and_circular_mean_by_hand() -> None:
    D = _drive(0.3, (0.0, 0.0), alpha=0.2)
    np.testing.assert_allclose(by.drive_angles(D, 0.2, "body"), THETA_VB, atol=1e-12)
    np.testing.assert_allclose(by.drive_angles(D, 0.0, "world"), 0.5, atol=1e-12)
    np.testing.assert_allclose(by.drive_angles(D, 0.6, "world"), -0.1, atol=1e-12)
    back = _drive(np.pi - 0.05, (0.0, 0.0), alpha=0.0)  # angle wrapped across pi
    # moving along pi - 0.05 in {w}: less -pi + 0.1 is 2 pi - 0.15, wrapped to -0.15
    np.testing.assert_allclose(by.drive_angles(back, -np.pi + 0.1, "world"), -0.15, atol=1e-12)
    assert by.circular_mean(np.array([np.pi - 0.1, -np.pi + 0.1])) == pytest.approx(np.pi)
    assert by.circular_mean(np.array([0.1, 0.3, 0.5])) == pytest.approx(0.3, abs=1e-12)


def test_yaw_refuses_bad_input_with_one_line() -> None:
    D = _drive(0.3, (0.0, 0.0))
    with pytest.raises(InputError, match=r"^frame must be 'body' or 'world', got 'robot'$"):
        by.calibrate_base_yaw([D], frame="robot")  # type: ignore[arg-type]
    with pytest.raises(DataError, match=r"^calibrate_base_yaw needs at least one drive$"):
        by.calibrate_base_yaw([])
    with pytest.raises(DataError, match=r"^drive 1: needs at least 2 poses, got 1$"):
        by.calibrate_base_yaw([D, D[:1]])
    with pytest.raises(InputError, match=r"^command_direction must be one angle or 2, got "):
        by.calibrate_base_yaw([D, D], command_direction=[0.0, 1.0, 2.0])
    with pytest.raises(InputError, match="command_direction"):
        by.calibrate_base_yaw([D, D], command_direction=[0.0, np.nan])
    with pytest.raises(InputError, match="command_direction"):
        by.calibrate_base_yaw([D], command_direction=np.inf)
    with pytest.raises(InputError, match=r"^covariances: 1 arrays for 2 drives$"):
        by.calibrate_base_yaw([D, D], covariances=[np.eye(6)])
    with pytest.raises(InputError, match=r"^covariances\[0\] must be finite"):
        by.calibrate_base_yaw([D], covariances=[np.eye(5)])


def test_yaw_drive_length_threshold_is_twenty_position_sigmas() -> None:
    """20 sigma of 0.5 mm: 10 mm. 9.9 mm is refused with its length, 10.1 mm is a drive."""
    long_one = _drive(0.3, (0.0, 0.0))
    with pytest.raises(DataError, match=r"^drive 1 moves only 9\.90 mm \(< 20 sigma of the "
                                        r"position noise, 10\.0 mm\): the base does not drive"):
        by.calibrate_base_yaw([long_one, _drive(0.3, (0.0, 0.0), length=9.9e-3)])
    _quiet(by.calibrate_base_yaw, [long_one, _drive(0.3, (0.0, 0.0), length=10.1e-3)])
    with pytest.raises(DataError, match=r"moves only 9\.90 mm \(< 20 sigma .* 20\.0 mm\)"):
        by.calibrate_base_yaw([_drive(0.3, (0.0, 0.0), length=9.9e-3)], sigma_position=1e-3)


def test_yaw_default_gate_is_two_sided_and_the_loss_is_used() -> None:
    drives = [_drive(0.3, (0.0, 0.0), n=12), _drive(1.9, (1.0, 0.0), n=12)]
    with pytest.warns(FitQualityWarning, match="below its 99.9 % range"):
        by.calibrate_base_yaw(drives)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        by.calibrate_base_yaw(drives, gate="upper")
    bad = [d.copy() for d in drives]
    bad[0][5, 1, 3] += 0.05  # one pose 5 cm off its line
    plain = _quiet(by.calibrate_base_yaw, bad, gate="off")
    robust = _quiet(by.calibrate_base_yaw, bad, gate="off", loss=Loss("huber", 1.0))
    assert abs(robust.theta_vb - THETA_VB) < 0.2 * abs(plain.theta_vb - THETA_VB)

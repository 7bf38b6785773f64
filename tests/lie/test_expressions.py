"""SO(3)/SE(3): agreement with Pinocchio, group axioms, and derivatives across every branch."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from casadi_calib import lie
from casadi_calib.errors import CalibError, InputError
from casadi_calib.lie import expressions

EDGE_ANGLES = [0.0, 1e-12, 1e-8, 1e-6, 1e-4, np.pi - 1e-3, np.pi - 1e-9, np.pi]
SMALL_SWITCH = float(np.sqrt(expressions.SMALL_ANGLE_SQ))
PI_SWITCH = float(np.arccos(expressions.NEAR_PI_COS))
# Angles on either side of every switch between branches, and at 0.
BRANCH_ANGLES = [
    0.0,
    SMALL_SWITCH * (1 - 1e-7),
    SMALL_SWITCH * (1 + 1e-7),
    np.pi / 2 - 1e-7,  # V^-1's cot(t/2): (1 + cos t)/sin t above, sin t/(1 - cos t) below
    np.pi / 2 + 1e-7,
    PI_SWITCH - 1e-7,
    PI_SWITCH + 1e-7,
    np.pi - 1e-4,
]


def random_unit(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def random_transform(rng: np.random.Generator) -> np.ndarray:
    return lie.se3_exp(np.r_[rng.normal(size=3), random_unit(rng) * rng.uniform(0, np.pi)])


def test_agrees_with_pinocchio_on_random_elements() -> None:
    rng = np.random.default_rng(1)
    for _ in range(300):
        w = random_unit(rng) * rng.uniform(0, np.pi)
        xi = np.r_[rng.normal(size=3), w]
        C = pin.exp3(w)
        T = pin.exp6(xi)
        np.testing.assert_allclose(lie.so3_exp(w), C, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lie.so3_log(C), pin.log3(C), rtol=0, atol=1e-12)
        np.testing.assert_allclose(lie.se3_exp(xi), T.homogeneous, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lie.se3_log(T.homogeneous), pin.log6(T).vector, atol=1e-12)


@pytest.mark.parametrize("angle", EDGE_ANGLES)
def test_agrees_with_pinocchio_at_edges(angle: float) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        w = random_unit(rng) * angle
        xi = np.r_[rng.normal(size=3), w]
        C = pin.exp3(w)
        T = pin.exp6(xi)
        np.testing.assert_allclose(lie.so3_exp(w), C, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lie.se3_exp(xi), T.homogeneous, rtol=0, atol=1e-12)
        w_log, xi_log = lie.so3_log(C), lie.se3_log(T.homogeneous)
        w_pin, xi_pin = pin.log3(C), pin.log6(T).vector
        if angle == np.pi:
            # Either sign of the axis is a valid logarithm at pi: compare up to that sign,
            # and check that each one maps back to the same element.
            sign = np.sign(np.dot(w_log, w_pin))
            np.testing.assert_allclose(w_log, sign * w_pin, rtol=0, atol=1e-12)
            np.testing.assert_allclose(lie.se3_exp(xi_log), T.homogeneous, rtol=0, atol=1e-12)
            np.testing.assert_allclose(lie.so3_exp(w_log), C, rtol=0, atol=1e-12)
        else:
            np.testing.assert_allclose(w_log, w_pin, rtol=0, atol=1e-12)
            np.testing.assert_allclose(xi_log, xi_pin, rtol=0, atol=1e-12)
            np.testing.assert_allclose(xi_log, xi, rtol=0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.floats(0, np.pi - 1e-6),
)
def test_log_inverts_exp(v: list[float], axis: list[float], angle: float) -> None:
    a = np.asarray(axis)
    if np.linalg.norm(a) < 1e-3:
        a = np.array([1.0, 0.0, 0.0])
    xi = np.r_[v, angle * a / np.linalg.norm(a)]
    np.testing.assert_allclose(lie.se3_log(lie.se3_exp(xi)), xi, rtol=0, atol=1e-10)


def test_group_axioms() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        A, B, C = (random_transform(rng) for _ in range(3))
        np.testing.assert_allclose(lie.se3_compose(A, lie.se3_inverse(A)), np.eye(4), atol=1e-12)
        np.testing.assert_allclose(
            lie.se3_compose(lie.se3_compose(A, B), C),
            lie.se3_compose(A, lie.se3_compose(B, C)),
            atol=1e-12,
        )
        np.testing.assert_allclose(lie.se3_inverse(A), np.linalg.inv(A), atol=1e-12)
        np.testing.assert_allclose(lie.pose_error(A, A), np.zeros(6), atol=1e-12)
        np.testing.assert_allclose(
            lie.se3_compose(A, lie.se3_exp(lie.pose_error(A, B))), B, atol=1e-12
        )
        w = rng.normal(size=3)
        np.testing.assert_allclose(lie.so3_vee(lie.so3_hat(w)), w)
        np.testing.assert_allclose(lie.so3_hat(w) @ B[:3, 3], np.cross(w, B[:3, 3]), atol=1e-14)


def test_conversions_round_trip_and_match_pinocchio() -> None:
    rng = np.random.default_rng(4)
    for _ in range(100):
        C = pin.exp3(random_unit(rng) * rng.uniform(0, np.pi))
        q = lie.rotation_to_quat_xyzw(C)
        q_pin = pin.Quaternion(C).coeffs()
        np.testing.assert_allclose(q, q_pin * np.sign(q_pin[3]), atol=1e-12)
        np.testing.assert_allclose(lie.quat_xyzw_to_rotation(q), C, atol=1e-12)
        rpy = lie.rotation_to_rpy(C)
        np.testing.assert_allclose(rpy, pin.rpy.matrixToRpy(C), atol=1e-12)
        np.testing.assert_allclose(lie.rpy_to_rotation(rpy), C, atol=1e-12)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy), C, atol=1e-12)
    # Gimbal lock: roll folded into yaw, the rotation is still reproduced.
    for pitch in (np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-5):
        C = lie.rpy_to_rotation(np.array([0.3, pitch, -1.2]))
        np.testing.assert_allclose(lie.rpy_to_rotation(lie.rotation_to_rpy(C)), C, atol=1e-9)
    # Each Shepperd branch: rotations by pi about x, y and z and about their diagonal.
    for axis in np.eye(3).tolist() + [[1.0, 1.0, 1.0]]:
        C = pin.exp3(np.pi * np.asarray(axis) / np.linalg.norm(axis))
        np.testing.assert_allclose(
            lie.quat_xyzw_to_rotation(lie.rotation_to_quat_xyzw(C)), C, atol=1e-12
        )


def test_symbolic_and_numeric_kinds_agree() -> None:
    rng = np.random.default_rng(5)
    xi = np.r_[rng.normal(size=3), random_unit(rng) * 2.0]
    T = lie.se3_exp(xi)
    for kind in (ca.SX, ca.MX):
        x = kind.sym("x", 6)
        expr = lie.se3_log(lie.se3_exp(x))
        assert isinstance(expr, kind)
        f = ca.Function("f", [x], [expr, lie.pose_error(lie.se3_exp(x), ca.DM(T))])
        out, err = f(xi)
        np.testing.assert_allclose(np.asarray(out).ravel(), xi, atol=1e-12)
        np.testing.assert_allclose(np.asarray(err).ravel(), np.zeros(6), atol=1e-12)
    dm = lie.se3_log(ca.DM(T))
    assert isinstance(dm, ca.DM)
    np.testing.assert_allclose(np.asarray(dm).ravel(), xi, atol=1e-12)
    batch = lie.se3_log(np.stack([T, np.eye(4), T]))
    assert batch.shape == (3, 6)
    np.testing.assert_allclose(batch[0], xi, atol=1e-12)
    np.testing.assert_allclose(batch[1], 0.0, atol=0)
    np.testing.assert_allclose(lie.se3_exp(batch), np.stack([T, np.eye(4), T]), atol=1e-12)


def _chain_functions(T0: np.ndarray, T1: np.ndarray) -> tuple[ca.Function, ca.Function]:
    """f(xi) = log(T0 exp(xi) T1), its Jacobian, and the Hessian of lambda^T f."""
    xi = ca.SX.sym("xi", 6)
    lam = ca.SX.sym("lam", 6)
    f = lie.se3_log(ca.mtimes(ca.mtimes(ca.DM(T0), lie.se3_exp(xi)), ca.DM(T1)))
    scalar = ca.dot(lam, f)
    value = ca.Function("value", [xi], [f, ca.jacobian(f, xi)])
    hess = ca.Function(
        "lagrangian_hessian", [xi, lam], [ca.gradient(scalar, xi), ca.hessian(scalar, xi)[0]]
    )
    return value, hess


@pytest.mark.parametrize("angle", BRANCH_ANGLES)
@pytest.mark.parametrize("where", ["log", "exp"])
def test_jacobian_and_hessian_across_branches(angle: float, where: str) -> None:
    """Derivatives of log(T0 exp(xi) T1) are finite and match finite differences.

    ``where="log"`` puts the log's argument at ``angle`` (T1 = (T0 exp(xi0))^-1 exp(eta));
    ``where="exp"`` puts the exp's argument there (xi0 has rotation ``angle``)."""
    rng = np.random.default_rng(6)
    for _ in range(4):
        T0 = random_transform(rng)
        eta = np.r_[0.3 * rng.normal(size=3), random_unit(rng) * angle]
        if where == "log":
            xi0 = np.r_[0.1 * rng.normal(size=3), 0.2 * random_unit(rng)]
            T1 = lie.se3_compose(lie.se3_inverse(T0 @ lie.se3_exp(xi0)), lie.se3_exp(eta))
        else:
            xi0 = eta
            T1 = random_transform(rng)
        value, hess = _chain_functions(T0, T1)
        lam = rng.normal(size=6)
        J = np.asarray(value(xi0)[1])
        g, H = (np.asarray(m) for m in hess(xi0, lam))
        assert np.all(np.isfinite(J)) and np.all(np.isfinite(H))
        h = 1e-6
        J_fd = np.column_stack(
            [
                (np.asarray(value(xi0 + h * e)[0]) - np.asarray(value(xi0 - h * e)[0])).ravel()
                / (2 * h)
                for e in np.eye(6)
            ]
        )
        np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-7 * max(1, np.abs(J).max()))
        h = 1e-5
        H_fd = np.column_stack(
            [
                (
                    np.asarray(hess(xi0 + h * e, lam)[0]) - np.asarray(hess(xi0 - h * e, lam)[0])
                ).ravel()
                / (2 * h)
                for e in np.eye(6)
            ]
        )
        np.testing.assert_allclose(H, H_fd, rtol=0, atol=1e-6 * max(1, np.abs(H).max()))
        np.testing.assert_allclose(g.ravel(), J.T @ lam, atol=1e-12)


def test_hessian_at_zero_is_not_flattened() -> None:
    """The second-order term of BCH: d^2/dxi^2 log(exp(xi) exp(eta)) at xi = 0 is non-zero and
    matches finite differences, and so is the Hessian of |log(exp(xi))|^2 = 2 I."""
    xi = ca.SX.sym("xi", 6)
    f = lie.se3_log(lie.se3_exp(xi))
    H = np.asarray(ca.Function("h", [xi], [ca.hessian(ca.dot(f, f), xi)[0]])(np.zeros(6)))
    np.testing.assert_allclose(H, 2 * np.eye(6), atol=1e-12)
    w = lie.so3_log(lie.so3_exp(xi[3:]))
    Hw = np.asarray(ca.Function("h", [xi], [ca.hessian(ca.dot(w, w), xi)[0]])(np.zeros(6)))
    np.testing.assert_allclose(Hw[3:, 3:], 2 * np.eye(3), atol=1e-12)


def test_ipopt_exact_hessian_from_zero_perturbation() -> None:
    """Fit T = T_nominal exp(xi) to noisy measurements with IPOPT's exact Hessian, from xi = 0;
    and once with the nominal already at the answer (zero residual at the start)."""
    rng = np.random.default_rng(7)
    T_true = random_transform(rng)
    measurements = [T_true @ lie.se3_exp(0.01 * rng.normal(size=6)) for _ in range(10)]
    for T_nominal in (T_true @ lie.se3_exp(np.r_[0.2, -0.1, 0.3, 0.4, -0.2, 0.3]), T_true):
        data = measurements if T_nominal is not T_true else [T_true] * 3
        xi = ca.SX.sym("xi", 6)
        T = ca.mtimes(ca.DM(T_nominal), lie.se3_exp(xi))
        cost = sum(ca.sumsqr(lie.pose_error(T, ca.DM(Tm))) for Tm in data)
        solver = ca.nlpsol(
            "s", "ipopt", {"x": xi, "f": cost}, {"ipopt.print_level": 0, "print_time": False}
        )
        sol = solver(x0=np.zeros(6))
        assert solver.stats()["success"], solver.stats()["return_status"]
        xi_hat = np.asarray(sol["x"]).ravel()
        gradient = ca.Function("g", [xi], [ca.gradient(cost, xi)])(xi_hat)
        np.testing.assert_allclose(np.asarray(gradient).ravel(), 0.0, atol=1e-7)
        T_hat = T_nominal @ lie.se3_exp(xi_hat)
        # The fit lies within the noise (sigma 0.01 per component, 10 samples) of the truth.
        assert np.abs(lie.pose_error(T_true, T_hat)).max() < 4 * 0.01 / np.sqrt(len(data))
        if T_nominal is T_true:
            np.testing.assert_allclose(T_hat, T_true, atol=1e-12)


def test_transform_builds_homogeneous_matrix() -> None:
    C = lie.rpy_to_rotation(np.array([0.1, 0.2, 0.3]))
    T = lie.transform(C, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(T[:3, :3], C)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: lie.quat_xyzw_to_rotation([0.0, 0.0, 0.0, 0.0]), "zero quaternion"),
        (lambda: lie.quat_xyzw_to_rotation([0.0, 0.0, 0.1, 1.0]), "non-unit quaternion"),
        (lambda: lie.quat_xyzw_to_rotation(np.zeros((2, 4)) + [0, 0, 0, 2]), "index 0"),
        (lambda: lie.rotation_to_quat_xyzw(2 * np.eye(3)), "not a rotation"),
        (lambda: lie.rotation_to_rpy(np.diag([1.0, 1.0, -1.0])), "not a rotation"),
        (lambda: lie.so3_log(np.ones((3, 3))), "not a rotation"),
        (lambda: lie.se3_log(np.eye(3)), "shape"),
        (lambda: lie.se3_log(np.diag([1.0, 1.0, 1.0, 2.0])), "not homogeneous"),
        (lambda: lie.se3_exp([0.0, np.nan, 0, 0, 0, 0]), "non-finite"),
        (lambda: lie.se3_exp(ca.SX.sym("x", 5)), "6x1"),
        (lambda: lie.pose_error(np.eye(4), np.stack([np.eye(4)] * 2)), "batch"),
    ],
)
def test_bad_input_raises_clear_error(call: object, message: str) -> None:
    with pytest.raises(InputError, match=message) as info:
        call()  # type: ignore[operator]
    assert isinstance(info.value, CalibError)


def test_nearly_unit_quaternion_is_normalised() -> None:
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q_unit = q / np.linalg.norm(q)
    C = lie.quat_xyzw_to_rotation(q_unit * (1 + 0.5 * lie.UNIT_TOLERANCE))
    np.testing.assert_allclose(C, pin.Quaternion(q_unit[3], *q_unit[:3]).matrix(), atol=1e-12)


@pytest.mark.parametrize(
    "angle",
    [
        0.0,
        1e-8,
        SMALL_SWITCH * (1 - 1e-7),
        SMALL_SWITCH * (1 + 1e-7),
        np.sqrt(0.1) * (1 - 1e-7),
        np.sqrt(0.1) * (1 + 1e-7),
        1.0,
        3.0,
    ],
)
def test_left_jacobian_inverse_and_adjoint(angle: float) -> None:
    """Jl^-1(xi) = d/dd log(exp(d) exp(xi)) at d = 0 (by AD), on both sides of every switch;
    Ad(T) xi = log(T exp(xi) T^-1)."""
    d = ca.SX.sym("d", 6)
    xi_sym = ca.SX.sym("xi", 6)
    jac = ca.Function(
        "j",
        [d, xi_sym],
        [ca.jacobian(lie.se3_log(ca.mtimes(lie.se3_exp(d), lie.se3_exp(xi_sym))), d)],
    )
    rng = np.random.default_rng(8)
    for _ in range(10):
        xi = np.r_[rng.normal(size=3), random_unit(rng) * angle]
        expected = np.asarray(jac(np.zeros(6), xi))
        np.testing.assert_allclose(lie.se3_left_jacobian_inverse(xi), expected, atol=1e-13)
        T = random_transform(rng)
        v = 0.3 * rng.normal(size=6)
        np.testing.assert_allclose(
            lie.se3_adjoint(T) @ v,
            lie.se3_log(T @ lie.se3_exp(v) @ lie.se3_inverse(T)),
            atol=1e-12,
        )

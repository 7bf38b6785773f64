"""Gravity torques against independent computations: the simulator's ``J_p^T m g`` of a
point payload, and minus the finite-difference gradient of the payload's potential energy."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.errors import InputError, ModelError
from casadi_calib.robot.gravity import GravityTorques, Payload
from casadi_calib.robot.kinematics import pinocchio_pose
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q
from casadi_calib.simulate.procedures import Arm


def test_a_payload_at_the_flange_gives_the_simulators_deflection_per_compliance() -> None:
    model = load_urdf(bundled_urdf("mobile_ur10"))
    arm = Arm.of(model, (0.0, 0.0, 0.1), arm_base="arm_base", ee="ee")
    torques = GravityTorques(model, "ee", Payload(5.0))
    rng = np.random.default_rng(3)
    Q = np.stack([random_q(model, rng) for _ in range(20)])
    c = 1e-5
    expected = arm.deflection(Q[:, list(arm.q_index)], c, 5.0, 9.81) / c
    tau = torques(Q)
    # 5 kg at <= 1.7 m: torques <= 85 N m, the two computations agree to rounding
    np.testing.assert_allclose(tau[:, list(arm.q_index)], expected, rtol=0, atol=1e-9)
    assert np.all(tau[:, 0] == 0.0)  # the base joint's axis is along gravity: exactly 0
    assert np.abs(tau[:, 1]).max() > 10.0  # the shoulder carries the payload


def test_an_offset_centre_of_mass_is_minus_the_gradient_of_its_potential() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    com_e = np.array([0.03, -0.02, 0.12])
    mass, g = 2.5, 9.81
    torques = GravityTorques(model, "ee", Payload(mass, tuple(com_e)))
    rng = np.random.default_rng(4)

    def potential(q: np.ndarray) -> float:
        T_0e = pinocchio_pose(model, "ee", q)
        return mass * g * float((T_0e[:3, :3] @ com_e + T_0e[:3, 3])[2])

    h = 1e-6
    for _ in range(5):
        q = random_q(model, rng)
        grad = np.array([(potential(q + h * e) - potential(q - h * e)) / (2 * h)
                         for e in np.eye(model.nv)])
        # central difference of a smooth V ~ 30 J: truncation ~ V h^2, rounding ~ 1e-16 V / h
        np.testing.assert_allclose(torques(q[None])[0], -grad, rtol=0, atol=1e-7)


def test_the_model_is_left_as_it_is_and_a_massless_one_has_no_torque() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    bodies = len(model.inertias)
    torques = GravityTorques(model, "ee", None)
    assert torques.mass_kg == 0.0
    assert np.all(torques(np.zeros((2, model.nv))) == 0.0)
    GravityTorques(model, "ee", Payload(3.0))
    assert len(model.inertias) == bodies
    assert sum(i.mass for i in model.inertias) == 0.0


@pytest.mark.parametrize("payload", [Payload(-1.0), Payload(float("nan")),
                                     Payload(1.0, (0.0, float("inf"), 0.0))])
def test_a_bad_payload_is_named(payload: Payload) -> None:
    with pytest.raises(InputError, match="payload"):
        GravityTorques(load_urdf(bundled_urdf("ur10")), "ee", payload)


@pytest.mark.parametrize(("payload", "message"), [
    (Payload(-1.0), "payload mass_kg must be finite and >= 0, got -1.0"),
    (Payload(float("nan")), "payload mass_kg must be finite and >= 0, got nan"),
    (Payload(1.0, (0.0, float("inf"), 0.0)),
     "payload com_m must be 3 finite numbers (m), got (0.0, inf, 0.0)"),
    (Payload(1.0, (0.0, 0.0)),  # type: ignore[arg-type]
     "payload com_m must be 3 finite numbers (m), got (0.0, 0.0)"),
])
def test_a_bad_payload_is_named_exactly(payload: Payload, message: str) -> None:
    with pytest.raises(InputError) as info:
        payload.check()
    assert str(info.value) == message


def test_a_zero_payload_adds_no_body_and_a_missing_frame_is_named() -> None:
    model = load_urdf(bundled_urdf("ur10"))
    torques = GravityTorques(model, "ee", Payload(0.0))
    assert len(torques.model.inertias) == len(model.inertias) and torques.mass_kg == 0.0
    with pytest.raises(ModelError) as info:
        GravityTorques(model, "nope", Payload(1.0))
    assert str(info.value) == "robot model has no frame 'nope' to carry the payload"


def test_integer_coordinates_and_centre_are_read_as_floats() -> None:
    """``q`` and ``com_m`` given as integers (a shoulder at 1 rad, the centre 1 m along z):
    the torques are those of the same floats, not truncated to integers."""
    model = load_urdf(bundled_urdf("ur10"))
    by_int = GravityTorques(model, "ee", Payload(2.0, (0, 0, 1)))  # type: ignore[arg-type]
    by_float = GravityTorques(model, "ee", Payload(2.0, (0.0, 0.0, 1.0)))
    q = np.zeros((1, model.nv), dtype=int)
    q[0, 1] = 1
    expected = by_float(q.astype(float))
    assert np.abs(expected).max() > 10.0 and np.any(expected % 1.0 != 0.0)
    np.testing.assert_array_equal(by_int(q), expected)

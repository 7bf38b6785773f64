"""Simulated sensors: sample a true signal, add noise, stamp and deliver like the lab's drivers.

Each function returns one topic's messages as a :class:`Recorded`: header stamps, bag receive
times (stamp + transport + an exponential delay) and the encoded bytes (ROS1 or CDR).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casadi_calib import lie
from casadi_calib.simulate import encode
from casadi_calib.simulate.config import SensorModel
from casadi_calib.simulate.motion import occlusions, sample_times, visible

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Recorded:
    """One topic's messages in publishing order."""

    topic: str
    msgtype: str
    stamp_ns: IntArray
    recv_ns: IntArray
    rows: NDArray[np.uint8]


def _stamps(t: FloatArray, start_ns: int, delay_s: float) -> IntArray:
    return start_ns + np.round((t + delay_s) * 1e9).astype(np.int64)


def _received(stamp_ns: IntArray, sensors: SensorModel, rng: np.random.Generator) -> IntArray:
    delay = sensors.transport_s + rng.exponential(sensors.jitter_s, stamp_ns.size)
    recv = stamp_ns + np.round(delay * 1e9).astype(np.int64)
    # A bag's receive times never go backwards within one subscription.
    return np.maximum.accumulate(recv)


def correlated(white: FloatArray, t: FloatArray, tau_s: float) -> FloatArray:
    """AR(1) noise from white noise ``white`` (N, d) of unit-free sigma at times ``t`` (s):
    ``x_i = rho_i x_i-1 + sqrt(1 - rho_i^2) w_i``, ``rho_i = exp(-(t_i - t_i-1) / tau_s)``,
    so every message keeps the white noise's sigma; ``tau_s <= 0`` returns ``white``."""
    if tau_s <= 0 or len(white) < 2:
        return white
    rho = np.exp(-np.diff(t) / tau_s)
    gain = np.sqrt(1.0 - rho**2)
    out = np.empty_like(white)
    out[0] = white[0]
    for i in range(1, len(white)):
        out[i] = rho[i - 1] * out[i - 1] + gain[i - 1] * white[i]
    return out


def vicon(
    name: str,
    T_w: Callable[[FloatArray], FloatArray],
    duration_s: float,
    sensors: SensorModel,
    start_ns: int,
    rng: np.random.Generator,
    cdr: bool,
) -> tuple[Recorded, list[tuple[float, float]]]:
    """vicon_bridge's ``/vicon/<name>/<name>`` TransformStamped of ``T_w(t)`` (N, 4, 4).

    Frames are observed at ``vicon_hz``; none is published while the model is occluded. Returns
    the recording and the occlusion intervals (s from the start)."""
    t = sample_times(duration_s, sensors.vicon_hz, sensors.jitter_s, rng)
    hidden = occlusions(duration_s, sensors.occlusions_per_minute, sensors.occlusion_s, rng)
    hidden += [(s, e) for obj, s, e in sensors.extra_occlusions if obj == name]
    t = t[visible(t, hidden)]
    T = T_w(t)
    sigma_p, sigma_r = sensors.position_noise_m, sensors.rotation_noise_rad
    for obj, p, r in sensors.object_noise:
        if obj == name:
            sigma_p, sigma_r = p, r
    tau = sensors.vicon_correlation_s
    n_p = correlated(rng.normal(0.0, sigma_p, (t.size, 3)), t, tau)
    n_r = correlated(rng.normal(0.0, sigma_r, (t.size, 3)), t, tau)
    C = T[:, :3, :3] @ np.asarray(lie.so3_exp(n_r)).reshape(-1, 3, 3)
    quat = np.asarray(lie.rotation_to_quat_xyzw(C)).reshape(-1, 4)
    position = T[:, :3, 3] + n_p
    if sensors.hold_still:
        last = 0
        for k in range(1, t.size):
            turn = np.linalg.norm(np.asarray(lie.so3_log(T[last, :3, :3].T @ T[k, :3, :3])))
            if np.linalg.norm(T[k, :3, 3] - T[last, :3, 3]) < 1e-6 and turn < 1e-6:
                position[k], quat[k] = position[last], quat[last]
            else:
                last = k
    stamp = _stamps(t, start_ns, sensors.vicon_latency_s)
    topic = f"/vicon/{name}/{name}"
    rows = encode.transform_stamped(
        stamp, position, quat, "world", f"vicon/{name}/{name}", cdr
    )
    recorded = Recorded(
        topic, "geometry_msgs/msg/TransformStamped", stamp, _received(stamp, sensors, rng), rows
    )
    return recorded, hidden


def joint_states(
    names: Sequence[str],
    q: Callable[[FloatArray], FloatArray],
    duration_s: float,
    sensors: SensorModel,
    start_ns: int,
    rng: np.random.Generator,
    cdr: bool,
    topic: str = "/joint_states",
) -> Recorded:
    """sensor_msgs/JointState of ``q(t)`` (N, n) at ``joint_hz``, encoder noise on positions.

    Velocities are the noise-free central differences of ``q`` over 1 ms, as a driver's
    filtered velocity estimate would be."""
    t = sample_times(duration_s, sensors.joint_hz, sensors.jitter_s, rng)
    position = q(t) + rng.normal(0.0, sensors.joint_noise_rad, (t.size, len(names)))
    velocity = (q(t + 5e-4) - q(t - 5e-4)) / 1e-3
    stamp = _stamps(t, start_ns, 0.0)
    rows = encode.joint_state(stamp, names, position, velocity, None, "", cdr)
    return Recorded(
        topic, "sensor_msgs/msg/JointState", stamp, _received(stamp, sensors, rng), rows
    )


def wrench(
    force_f: Callable[[FloatArray], FloatArray],
    lever_f: FloatArray,
    duration_s: float,
    sensors: SensorModel,
    start_ns: int,
    rng: np.random.Generator,
    cdr: bool,
    topic: str = "/ft_sensor/wrench",
    frame_id: str = "ft_sensor",
) -> Recorded:
    """geometry_msgs/WrenchStamped of ``f_f(t)`` (N, 3) in the sensor frame, torque ``r x f``."""
    t = sample_times(duration_s, sensors.wrench_hz, sensors.jitter_s, rng)
    f = force_f(t)
    tau = np.cross(np.broadcast_to(lever_f, f.shape), f)
    corr = sensors.force_correlation_s
    f = f + correlated(rng.normal(0.0, sensors.force_noise_n, f.shape), t, corr)
    tau = tau + correlated(rng.normal(0.0, sensors.torque_noise_nm, tau.shape), t, corr)
    stamp = _stamps(t, start_ns, 0.0)
    rows = encode.wrench_stamped(stamp, f, tau, frame_id, cdr)
    return Recorded(
        topic, "geometry_msgs/msg/WrenchStamped", stamp, _received(stamp, sensors, rng), rows
    )

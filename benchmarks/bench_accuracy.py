"""Monte Carlo accuracy of the calibrations against the Cramer-Rao bound (issue 12, item 6).

    python benchmarks/bench_accuracy.py --draws 100 --seed 0 --kinds arm,base_centre,base_yaw,force

Each draw simulates the example recordings (``casadi_calib.simulate.scenarios.write_examples``, the
recordings and problem files ``casadi-calib simulate`` writes) with its own seed, removes the
problem files' ``[noise]`` tables so the package's defaults apply, and solves them through the
public pipeline (``load_problem`` + ``solve_problem``). Draw ``i`` uses seed ``S + 4 i``:
``write_examples`` gives its four procedures the seeds ``s .. s + 3``, so no two draws share a
recording.

Per group of parameters it prints, over the draws that solved:

- RMSE / sqrt(CRLB): ``sqrt(mean_d |e_d|^2) / sqrt(mean_d trace CRLB_d)``, ``e_d`` the error of
  draw ``d`` (``log(T_hat^-1 T_true)`` for transforms), the bound computed here from the
  simulator's true noise (``scenarios.SMALL``) and the windows the package found, never from the
  package's solver (functions ``*_bound``), with a 95 % interval from the draws resampled;
- MC spread / reported sigma: ``sqrt(sum_c var_d(e_dc)) / sqrt(mean_d trace P_d)`` with ``P_d``
  the covariance the package reported;
- NEES ``e^T P^-1 e`` averaged over the draws, against the chi2 95 % band of that mean;
- for the arm with an estimated unmodelled error (issue 28), the spread over the reported
  sigma and the NEES also without the t factor of that estimate's own uncertainty
  (``P_kl / sqrt(f_k f_l)``, ``f`` the record's ``variance_factors``): both sides on the same
  draws;
- for the arm, the same errors of OpenCV's closed-form robot-world/hand-eye and hand-eye
  solutions on the same windows and inputs, and the bound with one base pose for all windows;
- for the arm (issue 33), the share of still messages used: tool messages inside the
  package's windows over those recorded while the robot stands still per the simulator's
  truth (its holds, ``static_poses``), and RMSE over the bound on ALL still messages (every
  message of each matched hold, instead of the windows' counts).

The robot's moves (``--motion quintic|trapezoid``), their ringing after arrival
(``--overshoot``, 0: none), the stops' length (``--hold-s``) and the arm's number of stops
(``--arm-poses``) can be varied: e.g. the issue's lab, ``--arm-poses 30 --hold-s 2.5
--vicon-hz 60 --overshoot 0``.

The arm is solved twice: as the files run it (``T_wb`` from ``base.toml``'s zero pose) and with
the true zero pose passed as the ``[uses] base`` exports, which is what its bound is for.

Bounds (white noise, window means of the messages the package averaged):

- arm: ``F = sum_i J_th^T (J_m Sigma_m J_m^T)^-1 J_th + priors``, ``r_i =
  log((T_wb T_ba T_ae(q) T_et)^-1 T_wt)``, ``J_th`` wrt the right perturbations of ``T_ba``,
  ``T_et`` and ``J_m`` wrt the simulator's noise on the tool pose, the base pose and the joints,
  each averaged over the window's messages; central differences at the truth (numpy,
  Pinocchio); the file's equality constraints reduce ``F`` to their null space;
- base centre: window means of the base poses at each heading, unknowns ``r_v_bv`` (x, y;
  z = the file's height), the centre ``r_w_bw`` and every window's orientation;
- base yaw: every base message from the first static window to the last; the perpendicular
  position and the yaw of each message, on one straight line of heading ``psi`` and offset
  ``o``, or on one per leg (a stop between two legs split at its midpoint);
- force: window means of the loaded windows; ``f = C_bf^T m g`` with the sensor's tilt
  ``C_bf = exp([wx, wy, 0])``; torques are not used (the lever is unknown).
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import re
import shutil
import tempfile
import warnings
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy import stats

import casadi_calib
from casadi_calib.calibrations.zero_pose import ZeroPose, apply_zero_pose, recorded_to_raw
from casadi_calib.errors import CalibError
from casadi_calib.io import JointTopic, PoseTopic, Recording
from casadi_calib.kinds import kind_named
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.simulate import MotionProfile, default_model
from casadi_calib.simulate.config import RobotTruth
from casadi_calib.simulate.scenarios import MOTION, POSES, SMALL, write_examples

KINDS = ("arm", "base_centre", "base_yaw", "force", "whole_robot")
SEED_STRIDE = 4
"""write_examples seeds its four procedures s, s + 1, s + 2, s + 3."""
TRUE = SMALL
"""The sensors of the simulated examples: the noise the bounds are computed from."""
MOVES: dict[str, MotionProfile] = {}
"""How the simulated robot moves and settles per procedure (``--motion``, ``--overshoot``;
``--hold-s`` the arm's only, the base's procedures keep ``scenarios.MOTION``'s stops)."""
STOPS: dict[str, int] = {}
"""Stops per procedure other than ``scenarios.POSES`` (``--arm-poses``)."""


def exp6(xi: np.ndarray) -> np.ndarray:
    return np.asarray(pin.exp6(np.asarray(xi, float)).homogeneous)


def log6(T: np.ndarray) -> np.ndarray:
    return np.asarray(pin.log6(pin.SE3(T[:3, :3], T[:3, 3])).vector)


def inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def with_noise(T: np.ndarray, n_p: np.ndarray, n_r: np.ndarray) -> np.ndarray:
    """The simulator's Vicon noise (``SensorModel``): ``[C exp(n_r), r + n_p]``."""
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ pin.exp3(np.asarray(n_r, float))
    out[:3, 3] = T[:3, 3] + n_p
    return out


def jacobian(f: Callable[[np.ndarray], np.ndarray], n: int, h: float = 1e-6) -> np.ndarray:
    """Central differences of ``f`` at zero."""
    cols = []
    for k in range(n):
        dx = np.zeros(n)
        dx[k] = h
        cols.append((f(dx) - f(-dx)) / (2 * h))
    return np.column_stack(cols)


def reduced_inverse(F: np.ndarray, A: np.ndarray | None) -> np.ndarray:
    """``U (U^T F U)^-1 U^T``, ``U`` a basis of the null space of the constraint rows ``A``."""
    if A is None or not len(A):
        return np.linalg.inv(F)
    _, s, Vt = np.linalg.svd(A)
    U = Vt[int((s > 1e-12 * s.max()).sum()) :].T
    return U @ np.linalg.inv(U.T @ F @ U) @ U.T


def match(windows: np.ndarray, static: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The simulator's static pose whose hold contains each window's midpoint."""
    out = []
    for start, stop in windows:
        mid = (int(start) + int(stop)) // 2
        hits = [s for s in static if s["start_ns"] <= mid < s["stop_ns"]]
        if len(hits) != 1:
            raise RuntimeError(f"window {start}-{stop} ns matches {len(hits)} simulated holds")
        out.append(hits[0])
    return out


def counts(stamps: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Messages in each ``[start, stop)`` window, as the package's averaging takes them."""
    lo = np.searchsorted(stamps, windows[:, 0], side="left")
    hi = np.searchsorted(stamps, windows[:, 1], side="left")
    return np.asarray(hi - lo)


@lru_cache(maxsize=8)
def pose_stream(path: Path, bag_key: str, topic_key: str) -> Any:
    """One pose topic of a problem's recording, read as the package reads it."""
    spec = casadi_calib.load_problem(path)
    with Recording(spec.bags[bag_key]) as rec:
        return rec.read({"p": PoseTopic(spec.topics[topic_key])}, stamp=spec.topics["stamp"])["p"]


@lru_cache(maxsize=8)
def joint_stamps(path: Path) -> np.ndarray:
    """The stamps of a problem's joint states, as the package reads them."""
    spec = casadi_calib.load_problem(path)
    with Recording(spec.bags["bags"]) as rec:
        q = rec.read({"q": JointTopic(spec.topics["joints_topic"])}, stamp=spec.topics["stamp"])
    return np.asarray(q["q"].t_ns)


def hold_bounds(holds: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """``(K, 2)`` ``[start, stop)`` of the simulator's holds (ns, the joints' clock)."""
    return np.array([[h["start_ns"], h["stop_ns"]] for h in holds], dtype=np.int64)


def still_share(stamps: np.ndarray, windows: np.ndarray, holds: np.ndarray) -> float:
    """Messages inside both a window and a hold, over the messages inside a hold."""
    def inside(bounds: np.ndarray) -> np.ndarray:
        hit = np.zeros(stamps.size, bool)
        for start, stop in bounds:
            hit |= (stamps >= start) & (stamps < stop)
        return hit

    still = inside(holds)
    return float((still & inside(windows)).sum() / still.sum())


@lru_cache(maxsize=8)
def samples_of(path: Path, name: str) -> Any:
    """The calibration samples the package cuts from a problem's recording (``Kind.samples``)."""
    spec = casadi_calib.load_problem(path)
    return kind_named(spec.kind).samples(spec)[name]


class ArmModel:
    """Pinocchio's numeric forward kinematics ``T_ae(q)`` of the simulated robot."""

    def __init__(self, joints: Sequence[str]) -> None:
        self.model = default_model()
        self.data = self.model.createData()
        self.q_index = [self.model.joints[self.model.getJointId(j)].idx_q for j in joints]
        self.fa = self.model.getFrameId("arm_base")
        self.fe = self.model.getFrameId("ee")

    def T_ae(self, q_arm: np.ndarray) -> np.ndarray:
        q = pin.neutral(self.model)
        q[self.q_index] = q_arm
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.asarray((self.data.oMf[self.fa].inverse() * self.data.oMf[self.fe]).homogeneous)


# --- Cramer-Rao bounds, from the true noise -------------------------------------------------


def arm_bound(
    arm: ArmModel, T_ba: np.ndarray, T_et: np.ndarray, T_vb: np.ndarray,
    holds: Sequence[Mapping[str, Any]], joints: Sequence[str], n_tool: np.ndarray,
    n_base: np.ndarray, n_joint: np.ndarray, prior_sigma: np.ndarray, A: np.ndarray | None,
    shared_base: bool = False,
) -> np.ndarray:
    """CRLB (12, 12) of the right perturbations of ``T_ba`` and ``T_et`` (module docstring).

    ``shared_base``: one unknown base pose for all windows (the base stands still), measured
    by the base messages of every window, instead of one per window."""
    nb = 6 if shared_base else 0
    F = np.zeros((12 + nb, 12 + nb))
    F[:12, :12] = np.diag(1.0 / np.asarray(prior_sigma) ** 2)
    sp, sr, sq = TRUE.position_noise_m, TRUE.rotation_noise_rad, TRUE.joint_noise_rad
    if shared_base:
        F[12:, 12:] = np.diag([n_base.sum() / sp**2] * 3 + [n_base.sum() / sr**2] * 3)
    for hold, nt, n_b, nq in zip(holds, n_tool, n_base, n_joint, strict=True):
        q = np.array([hold["joints"][j] for j in joints])
        T_wv = np.asarray(hold["T_wv"])
        T_wt = T_wv @ T_vb @ T_ba @ arm.T_ae(q) @ T_et

        def r(th: np.ndarray, m: np.ndarray, q: np.ndarray = q, T_wv: np.ndarray = T_wv,
              T_wt: np.ndarray = T_wt) -> np.ndarray:
            T_wb = with_noise(T_wv, m[6:9], m[9:12]) @ T_vb
            model = T_wb @ T_ba @ exp6(th[:6]) @ arm.T_ae(q + m[12:]) @ T_et @ exp6(th[6:])
            return log6(inv(model) @ with_noise(T_wt, m[:3], m[3:6]))

        J_th = jacobian(lambda th: r(th, np.zeros(18)), 12)
        J_m = jacobian(lambda m: r(np.zeros(12), m), 18)
        var_m = np.r_[[sp**2 / nt] * 3, [sr**2 / nt] * 3, [sp**2 / n_b] * 3, [sr**2 / n_b] * 3,
                      [sq**2 / nq] * len(joints)]
        if shared_base:
            # the base noise variables become the shared unknown's perturbation
            J_th = np.hstack([J_th, J_m[:, 6:12]])
            var_m[6:12] = 0.0
        F += J_th.T @ np.linalg.solve(J_m @ np.diag(var_m) @ J_m.T, J_th)
    A_full = None if A is None else np.hstack([A, np.zeros((len(A), nb))])
    return reduced_inverse(F, A_full)[:12, :12]


def joint_bound(
    arm: ArmModel, T_ba: np.ndarray, T_et: np.ndarray, T_vb: np.ndarray,
    holds: Sequence[Mapping[str, Any]], joints: Sequence[str], n_tool: np.ndarray,
    n_base: np.ndarray, n_joint: np.ndarray, prior_sigma: np.ndarray, A: np.ndarray | None,
    base_information: np.ndarray | None, shared_base: bool = True,
) -> np.ndarray:
    """CRLB (12, 12) of ``T_ba``, ``T_et`` when the base's ``theta_vb``, ``r_v_bv`` x, y are
    unknown too: the arm's windows as :func:`arm_bound` (``T_vb = [C_z(theta), r]`` perturbed
    by ``(dtheta, dx, dy)``), plus the base recordings' information on those three
    (``base_information``, 3x3: ``1 / yaw CRLB`` and ``inv(centre CRLB)``: the two recordings
    share no unknown with the arm's but these).

    ``shared_base`` (the simulator's model: the base stands still at one true pose through the
    arm's recording, each base message that pose with white noise): the base's Vicon pose is
    one unknown ``T_wv exp(d)`` (the simulator's noise convention, :func:`with_noise`) for
    every window, its messages in the windows its data (``n_base.sum() / sigma^2`` per axis),
    each window's tool residual through it. False: each window's base mean taken as a measured
    input whose noise enters that window's residual only (the per-window model the sequential
    arm and issue 32's first joint solve use; a looser bound, not the generative model's).
    ``base_information`` None: the three base parameters known (the arm recording's part of
    the bound: through ``T_va = T_vb T_ba``, all the arm's data see, the arm's windows and the
    base's recordings share no unknown, so the bound is this part plus the base's)."""
    nb = 6 if shared_base else 0
    F = np.zeros((15 + nb, 15 + nb))
    F[:12, :12] = np.diag(1.0 / np.asarray(prior_sigma) ** 2)
    F[12:15, 12:15] = 0.0 if base_information is None else base_information
    sp, sr, sq = TRUE.position_noise_m, TRUE.rotation_noise_rad, TRUE.joint_noise_rad
    if shared_base:
        F[15:, 15:] = np.diag([n_base.sum() / sp**2] * 3 + [n_base.sum() / sr**2] * 3)
    theta = float(np.arctan2(T_vb[1, 0], T_vb[0, 0]))

    def base_of(d: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        c, s_ = np.cos(theta + d[0]), np.sin(theta + d[0])
        T[:2, :2] = [[c, -s_], [s_, c]]
        T[:3, 3] = T_vb[:3, 3] + np.r_[d[1], d[2], 0.0]
        return T

    for hold, nt, n_b, nq in zip(holds, n_tool, n_base, n_joint, strict=True):
        q = np.array([hold["joints"][j] for j in joints])
        T_wv = np.asarray(hold["T_wv"])
        T_wt = T_wv @ T_vb @ T_ba @ arm.T_ae(q) @ T_et

        def r(th: np.ndarray, m: np.ndarray, q: np.ndarray = q, T_wv: np.ndarray = T_wv,
              T_wt: np.ndarray = T_wt) -> np.ndarray:
            T_wb = with_noise(T_wv, m[6:9], m[9:12]) @ base_of(th[12:])
            model = T_wb @ T_ba @ exp6(th[:6]) @ arm.T_ae(q + m[12:]) @ T_et @ exp6(th[6:12])
            return log6(inv(model) @ with_noise(T_wt, m[:3], m[3:6]))

        J_th = jacobian(lambda th: r(th, np.zeros(12 + len(joints))), 15)
        J_m = jacobian(lambda m: r(np.zeros(15), m), 12 + len(joints))
        var_m = np.r_[[sp**2 / nt] * 3, [sr**2 / nt] * 3, [sp**2 / n_b] * 3, [sr**2 / n_b] * 3,
                      [sq**2 / nq] * len(joints)]
        if shared_base:
            J_th = np.hstack([J_th, J_m[:, 6:12]])
            var_m[6:12] = 0.0
        F += J_th.T @ np.linalg.solve(J_m @ np.diag(var_m) @ J_m.T, J_th)
    A_full = None if A is None else np.hstack([A, np.zeros((len(A), 3 + nb))])
    if base_information is None:
        keep = np.r_[0:12, 15 : 15 + nb]
        F = F[np.ix_(keep, keep)]
        A_full = None if A_full is None else A_full[:, keep]
    return reduced_inverse(F, A_full)[:12, :12]


def centre_bound(T_wv: Sequence[np.ndarray], n: np.ndarray, r_v_bv: np.ndarray) -> np.ndarray:
    """CRLB (2, 2) of ``r_v_bv`` x, y; unknowns also ``r_w_bw`` and each window's rotation."""
    W = len(T_wv)
    P = 2 + 3 + 3 * W
    F = np.zeros((P, P))
    sp, sr = TRUE.position_noise_m, TRUE.rotation_noise_rad
    for i, (T, ni) in enumerate(zip(T_wv, n, strict=True)):
        C = T[:3, :3]
        # r_wv,i = r_w_bw - C_i exp(d_i) r_v_bv; the window's mean rotation measures d_i.
        J_p = np.zeros((3, P))
        J_p[:, :2] = -C[:, :2]
        J_p[:, 2:5] = np.eye(3)
        J_p[:, 5 + 3 * i : 8 + 3 * i] = C @ pin.skew(r_v_bv)
        J_r = np.zeros((3, P))
        J_r[:, 5 + 3 * i : 8 + 3 * i] = np.eye(3)
        F += ni * (J_p.T @ J_p / sp**2 + J_r.T @ J_r / sr**2)
    return np.linalg.inv(F)[:2, :2]


def yaw_bound(xy: np.ndarray, heading: float, leg: np.ndarray | None = None) -> float:
    """CRLB of ``theta_vb`` from base messages ``xy`` on straight lines of direction
    ``heading``: one line (``leg`` None), or one line, heading and offset per leg (``leg``:
    each message's)."""
    leg = np.zeros(len(xy), int) if leg is None else leg
    L = int(leg.max()) + 1
    s = xy @ np.array([np.cos(heading), np.sin(heading)])
    F = np.zeros((1 + 2 * L, 1 + 2 * L))
    for k in range(L):
        sk = s[leg == k] - s[leg == k].mean()
        # perpendicular n(psi_k + theta) . r - o_k: d/dtheta = d/dpsi_k = -s, d/do_k = -1;
        # the measured yaw: d/dpsi_k = 1
        J = np.zeros((len(sk), 1 + 2 * L))
        J[:, 0] = J[:, 1 + k] = -sk
        J[:, 1 + L + k] = -1.0
        F += J.T @ J / TRUE.position_noise_m**2
        F[1 + k, 1 + k] += len(sk) / TRUE.rotation_noise_rad**2
    return float(np.linalg.inv(F)[0, 0])


def legs_of(t: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """The leg of each message: the motion after window k is leg k; the first and last
    windows belong to the first and last legs, a stop between two legs half to each."""
    leg = np.searchsorted(windows[1:, 0], t, side="right")  # legs start at the stops
    for k in range(1, len(windows) - 1):
        start, stop = windows[k]
        before = (t >= start) & (t < (start + stop) // 2)
        leg[before] = k - 1
    return np.minimum(leg, len(windows) - 2)


def tilt_bound(C_bf: np.ndarray, weight_b: np.ndarray, n: np.ndarray) -> float:
    """CRLB of the tilt ``|w|``, ``C_bf = exp([wx, wy, 0])``, from ``f = C_bf^T m g``."""
    u = C_bf.T @ np.array([0.0, 0.0, 1.0])
    axis = np.cross(u, [0.0, 0.0, 1.0])
    w = np.arccos(np.clip(u[2], -1, 1)) * axis[:2] / np.linalg.norm(axis)

    def f(dw: np.ndarray) -> np.ndarray:
        return pin.exp3(np.r_[w + dw, 0.0]).T @ weight_b

    J = jacobian(f, 2)
    cov_w = np.linalg.inv(n.sum() * J.T @ J / TRUE.force_noise_n**2)
    g = w / np.linalg.norm(w)
    return float(g @ cov_w @ g)


# --- one draw --------------------------------------------------------------------------------


@dataclass
class Draw:
    """One calibration of one draw: errors, reported covariance and bound by group."""

    error: np.ndarray
    reported: np.ndarray
    bound: np.ndarray
    nees: float
    dof: int
    status: str
    peers: dict[str, np.ndarray] = field(default_factory=dict)
    shared_bound: np.ndarray | None = None
    """Arm: the bound with one base pose for all windows."""
    model_error: np.ndarray | None = None
    """Arm: the unmodelled error estimated (m, rad), its variance's 1-sigma (m^2, rad^2) and
    the simulated one (m, rad), rows of 2."""
    heldout: tuple[float, float] | None = None
    """Arm: held-out RMS over predicted RMS, position and rotation."""
    per_window_bound: np.ndarray | None = None
    """whole_robot: the joint bound with each window's base mean a measured input
    (:func:`joint_bound`'s ``shared_base=False``), beside ``bound``, the still base's."""
    still_bound: np.ndarray | None = None
    """Arm: the bound on every message of each matched hold (all the still messages)."""
    still_share: float | None = None
    """Arm: tool messages used over those recorded while the robot stands still."""
    arm_part_bound: np.ndarray | None = None
    """whole_robot: ``bound``'s part from the arm's recording (the base's three parameters
    known, :func:`joint_bound`); the rest is the base recordings'."""
    plain: np.ndarray | None = None
    """Arm: the reported covariance without the unmodelled error's t factor (issue 28)."""
    plain_nees: float | None = None


ARM_GIVEN = "arm, true base zero pose given"
SOLVED_AS = {ARM_GIVEN: "arm_given_base"}
ARM_GROUPS = {"T_ba position": (slice(0, 3), "mm"), "T_ba rotation": (slice(3, 6), "mrad"),
            "T_et position": (slice(6, 9), "mm"), "T_et rotation": (slice(9, 12), "mrad")}
GROUPS = {
    "arm": ARM_GROUPS,
    ARM_GIVEN: ARM_GROUPS,
    "base_centre": {"r_v_bv x, y": (slice(0, 2), "mm")},
    "base_yaw": {"theta_vb": (slice(0, 1), "mrad"),
                 "theta_vb, bound of per-leg lines": (slice(1, 2), "mrad")},
    "force": {"tilt": (slice(0, 1), "mrad")},
    "whole_robot": ARM_GROUPS,
}


LAB: dict[str, Any] = {"name": "noise", "estimate_compliance": False, "light": False}
"""The simulated lab: ``noise`` (the sensors' noise alone) or ``model-error`` (the robot's own
error too: a pose error per posture of a size drawn per draw, and joint compliance)."""
POSTURE_MM, POSTURE_DEG = (0.5, 3.0), (0.05, 0.3)


def lab_truth(seed: int) -> RobotTruth | None:
    """The true robot of a draw: the package's default, or (model-error lab) with a pose error
    per posture of 1-sigma per axis drawn uniformly in POSTURE_MM / POSTURE_DEG and the joints'
    compliance ``LAB["compliance"]`` (rad / (N m)) under a 5 kg payload."""
    if LAB["name"] != "model-error":
        return None
    rng = np.random.default_rng([seed, 2800])
    return RobotTruth(posture_error=(1e-3 * rng.uniform(*POSTURE_MM),
                                     np.radians(rng.uniform(*POSTURE_DEG))),
                      compliance_rad_per_nm=LAB["compliance"])


def simulate_draw(seed: int, kinds: Sequence[str], root: Path) -> list[Path]:
    """The example problems of ``kinds`` with their ``[noise]`` tables removed."""
    files = write_examples(list(kinds), root, seed=seed, sensors=TRUE, truth=lab_truth(seed),
                           motion=MOVES, poses=STOPS)
    for path in files:
        text = path.read_text()
        text = re.sub(r"^\[noise\]\n(?:(?!\[)[^\n]*\n)*", "", text, flags=re.M)
        if LAB["estimate_compliance"] and path.stem == "arm":
            # the payload the simulator deflects the joints with (RobotTruth.payload_kg, at
            # the flange's origin), and a compliance per joint estimated
            mass = RobotTruth().payload_kg
            text = re.sub(r"^\[robot\]\n", f"[robot]\npayload = {{ mass_kg = {mass} }}\n",
                          text, count=1, flags=re.M)
            text = text.rstrip("\n") + '\n\n[options]\ncompliance = "estimate"\n'
            if text.count("[options]") != 1:
                raise RuntimeError("bench: the arm example has an [options] table already")
        path.write_text(text)
    return files


def solve_all(files: Sequence[Path]) -> dict[str, Any]:
    """Every problem solved once, dependencies first (they come first in ``files``)."""
    solved: dict[str, Any] = {}
    for path in files:
        spec = casadi_calib.load_problem(path)
        uses = {role: solved[Path(p).stem] for role, p in spec.uses.items()}
        if any(u is None for u in uses.values()):
            solved[path.stem] = None
            continue
        solved[path.stem] = _solve(spec, uses)
        if spec.kind == "arm" and not LAB["light"]:
            solved["arm_given_base"] = _solve(spec, {"base": true_base(path.parent)})
    return solved


def _solve(spec: Any, uses: Mapping[str, Any]) -> Any:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return casadi_calib.solve_problem(spec, uses)
    except CalibError as err:
        print(f"  {spec.path.stem}: {type(err).__name__}: {str(err).splitlines()[0][:160]}")
        return None


def status(result: Any) -> str:
    return str(getattr(result, "status", "?"))


def nees_projected(e: np.ndarray, P: np.ndarray, A: np.ndarray | None) -> tuple[float, int]:
    """``e^T P^-1 e`` in the directions the constraints ``A`` leave free, and their count."""
    U = np.eye(len(e))
    if A is not None and len(A):
        _, s, Vt = np.linalg.svd(A)
        U = Vt[int((s > 1e-12 * s.max()).sum()) :].T
    eu, Pu = U.T @ e, U.T @ P @ U
    return float(eu @ np.linalg.solve(Pu, eu)), U.shape[1]


def constraint_rows(spec: Any, T_ba: np.ndarray, T_et: np.ndarray) -> np.ndarray | None:
    """Rows of the equality constraints on translations, wrt the right perturbations."""
    rows = []
    for c in spec.constraints:
        block, comp = c.target.split(".")
        if c.lower != c.upper:
            continue
        if comp not in "xyz" or block not in ("T_ba", "T_et"):
            raise RuntimeError(f"bench: constraint {c.target} is not handled")
        T = T_ba if block == "T_ba" else T_et
        row = np.zeros(12)
        k = 0 if block == "T_ba" else 6
        row[k : k + 3] = T[:3, :3][("xyz").index(comp)]  # d r = C v
        rows.append(row)
    return np.array(rows) if rows else None


def true_base(root: Path) -> BaseExports:
    """The exports of a perfect base calibration: the zero pose ``Z = T_vb^-1 = T_bv``."""
    T_bv = np.asarray(_json(root / "recordings" / "arm.truth.json")["T_bv"], dtype=float)
    return BaseExports(zero_pose=ZeroPose(T_bv, np.zeros((6, 6))), active_zero_pose=np.eye(4))


@dataclass(frozen=True)
class ArmLab:
    """What the arm's bounds take of the lab at a root: its problem, the truth and its
    transforms, the package's samples, the tool's and the base's message stamps on the joints'
    clock (ns) and counts per window, the still poses matched to the windows, the priors'
    sigmas (12: T_ba then T_et, inf where none) and the constraints' rows."""

    spec: Any
    truth: dict[str, Any]
    T_ba: np.ndarray
    T_et: np.ndarray
    T_vb: np.ndarray
    joints: list[str]
    samples: Any
    tool_t: np.ndarray
    n_base: np.ndarray
    holds: list[Any]
    prior: np.ndarray
    A: np.ndarray


def arm_lab(root: Path) -> ArmLab:
    """:class:`ArmLab` of ``root/arm.toml``; the tool's message counts per window checked
    against the package's."""
    spec = casadi_calib.load_problem(root / "arm.toml")
    truth = _json(root / "recordings" / "arm.truth.json")
    T_ba, T_et = np.asarray(truth["T_ba"]), np.asarray(truth["T_et"])
    T_vb = inv(np.asarray(truth["T_bv"]))
    joints = truth["arm_joints"]
    samples = samples_of(spec.path, "arm")
    offset = samples.time_offset_ns
    tool = pose_stream(spec.path, "bags", "tool_topic")
    if not np.array_equal(counts(tool.t_ns - offset, samples.windows), samples.n_tool):
        raise RuntimeError("bench: tool message counts differ from the package's")
    n_base = counts(pose_stream(spec.path, "bags", "base_topic").t_ns - offset, samples.windows)
    holds = match(samples.windows, truth["static_poses"])
    prior = np.full(12, np.inf)
    for k, block in enumerate(("T_ba", "T_et")):
        p = spec.parameters.get(block)
        for c, name in enumerate(("x", "y", "z", "rx", "ry", "rz")):
            if p is not None and name in p.prior_sigma:
                prior[6 * k + c] = p.prior_sigma[name]
    A = constraint_rows(spec, T_ba, T_et)
    return ArmLab(spec, truth, T_ba, T_et, T_vb, joints, samples, tool.t_ns - offset, n_base,
                  holds, prior, A)


def arm_draw(root: Path, solved: Mapping[str, Any], given: bool = False) -> Draw:
    """The arm as the files solve it, or (``given``) with the true base zero pose given."""
    s = solved["arm_given_base" if given else "arm"]
    base = true_base(root) if given else solved["base"].exports
    result = s.results["arm"]
    lab = arm_lab(root)
    spec, truth, T_ba, T_et, T_vb = lab.spec, lab.truth, lab.T_ba, lab.T_et, lab.T_vb
    joints, samples, tool_t, n_base = lab.joints, lab.samples, lab.tool_t, lab.n_base
    holds, prior, A = lab.holds, lab.prior, lab.A
    arm = ArmModel(joints)
    bound = arm_bound(arm, T_ba, T_et, T_vb, holds, joints, samples.n_tool, n_base,
                      samples.n_joints, prior, A)
    shared = None if LAB["light"] else arm_bound(
        arm, T_ba, T_et, T_vb, holds, joints, samples.n_tool, n_base, samples.n_joints, prior,
        A, shared_base=True)
    T_ba_hat, T_et_hat = result["T_ba"].value, result["T_et"].value
    e = np.r_[log6(inv(T_ba_hat) @ T_ba), log6(inv(T_et_hat) @ T_et)]
    frames = [k for k, c in enumerate(result.labels) if c.startswith(("T_ba.", "T_et."))]
    if len(frames) != 12:
        raise RuntimeError(f"bench: {len(frames)} free components of T_ba and T_et, not 12")
    P = np.asarray(result.covariance)[np.ix_(frames, frames)]  # without the compliances
    nees, dof = nees_projected(e, P, constraint_rows(spec, T_ba_hat, T_et_hat))
    # every message of the matched holds (mocap stamps on the joints' clock)
    span = hold_bounds(holds)
    base_t = pose_stream(spec.path, "bags", "base_topic").t_ns - samples.time_offset_ns
    still = None if LAB["light"] else arm_bound(
        arm, T_ba, T_et, T_vb, holds, joints, counts(tool_t, span),
        counts(base_t, span), counts(joint_stamps(spec.path), span), prior, A)
    share = still_share(tool_t, samples.windows, hold_bounds(truth["static_poses"]))
    draw = Draw(e, P, bound, nees, dof, status(result), shared_bound=shared, still_bound=still,
                still_share=share)
    if not LAB["light"]:
        draw.peers = arm_peers(arm, samples, base, T_ba, T_et, joints)
    found = result.model_error.get("tool")
    if found is not None:
        simulated = truth.get("posture_error", [0.0, 0.0])
        draw.model_error = np.array([found.sigma, found.variance_std, simulated])
        f = getattr(found, "variance_factors", None)
        root = np.sqrt(np.ones(len(P)) if f is None else np.asarray(f)[frames])
        draw.plain = P / np.outer(root, root)
        draw.plain_nees = nees_projected(e, draw.plain,
                                         constraint_rows(spec, T_ba_hat, T_et_hat))[0]
    held_out = s.validation.get("arm")
    v = held_out.to_json() if held_out is not None else {}  # a HeldOut record
    if v.get("position_ratio") is not None:
        draw.heldout = (float(v["position_ratio"]), float(v["rotation_ratio"]))
    return draw


def arm_peers(arm: ArmModel, samples: Any, base: BaseExports, T_ba: np.ndarray,
              T_et: np.ndarray, joints: Sequence[str]) -> dict[str, np.ndarray]:
    """OpenCV's closed forms on the package's windows and base poses.

    Robot-world/hand-eye ``A_i X = Z B_i`` (OpenCV: ``cT_w wT_b = cT_g gT_b``) with OpenCV's
    world = {b}, camera = {t}, robot base = {a}, gripper = {e}: ``A_i = T_tb,i =
    (T_wb,i^-1 T_wt,i)^-1``, ``B_i = T_ea,i = T_ae(q_i)^-1``, ``X = T_ba``, ``Z = T_te``.
    Hand-eye ``AX = XB`` with target = {b} (fixed to the arm's base while the base stands):
    ``gripper2base = T_ae,i``, ``target2cam = T_tb,i``, ``cam2gripper = T_et``; then ``T_ba``
    is the SE(3) mean of ``T_bt,i T_te T_ea,i``."""
    import cv2  # the [bench] extra: only the full arm rows need it (--light and --pool do not)

    active = base.active_zero_pose
    raw = recorded_to_raw(samples.T_wb, np.eye(4) if active is None else np.asarray(active))
    assert base.zero_pose is not None
    T_wb = apply_zero_pose(raw, np.asarray(base.zero_pose.T))
    names = list(samples.joint_names)
    q = samples.q_a[:, [names.index(j) for j in joints]]
    T_bt = [inv(b) @ t for b, t in zip(T_wb, samples.T_wt, strict=True)]
    T_tb = [inv(T) for T in T_bt]
    T_ae = [arm.T_ae(qi) for qi in q]
    T_ea = [inv(T) for T in T_ae]
    out = {}

    def err(T_ba_hat: np.ndarray, T_et_hat: np.ndarray) -> np.ndarray:
        return np.r_[log6(inv(T_ba_hat) @ T_ba), log6(inv(T_et_hat) @ T_et)]

    def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, np.ravel(t)
        return T

    for name, method in (("Shah", cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
                         ("Li", cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)):
        R_x, t_x, R_z, t_z = cv2.calibrateRobotWorldHandEye(
            [T[:3, :3] for T in T_tb], [T[:3, 3:4].copy() for T in T_tb],
            [T[:3, :3] for T in T_ea], [T[:3, 3:4].copy() for T in T_ea], method=method)
        out[f"RWHE {name}"] = err(pose(R_x, t_x), inv(pose(R_z, t_z)))
    for name, method in (("Tsai", cv2.CALIB_HAND_EYE_TSAI), ("Park", cv2.CALIB_HAND_EYE_PARK)):
        R_c, t_c = cv2.calibrateHandEye(
            [T[:3, :3] for T in T_ae], [T[:3, 3:4].copy() for T in T_ae],
            [T[:3, :3] for T in T_tb], [T[:3, 3:4].copy() for T in T_tb], method=method)
        T_et_hat = pose(R_c, t_c)
        T_ba_hat = se3_mean([bt @ inv(T_et_hat) @ ea for bt, ea in zip(T_bt, T_ea, strict=True)])
        out[f"HE {name}"] = err(T_ba_hat, T_et_hat)
    return out


def se3_mean(Ts: Sequence[np.ndarray]) -> np.ndarray:
    mean = Ts[0]
    for _ in range(20):
        mean = mean @ exp6(np.mean([log6(inv(mean) @ T) for T in Ts], axis=0))
    return mean


def centre_draw(root: Path, solved: Mapping[str, Any]) -> Draw:
    spec = casadi_calib.load_problem(root / "base_centre.toml")
    result = solved["base_centre"].results["centre"]
    truth = _json(root / "recordings" / "base_rotation.truth.json")
    r_true = inv(np.asarray(truth["T_bv"]))[:3, 3]
    samples = samples_of(spec.path, "rotation")
    holds = match(samples.windows, truth["static_poses"])
    bound = centre_bound([np.asarray(h["T_wv"]) for h in holds], samples.n, r_true)
    est = result["r_v_bv"]
    e = r_true[:2] - np.asarray(est.value).ravel()[:2]
    P = np.asarray(est.covariance)[:2, :2]
    return Draw(e, P, bound, float(e @ np.linalg.solve(P, e)), 2, status(result))


def yaw_draw(root: Path, solved: Mapping[str, Any]) -> Draw:
    spec = casadi_calib.load_problem(root / "base_yaw.toml")
    result = solved["base_yaw"].results["yaw"]
    truth = _json(root / "recordings" / "base_drive.truth.json")
    T_vb = inv(np.asarray(truth["T_bv"]))
    theta_true = float(np.arctan2(T_vb[1, 0], T_vb[0, 0]))
    xy, heading, t, windows = drive_messages(spec.path, truth)
    one = yaw_bound(xy, heading)
    per_leg = yaw_bound(xy, heading, legs_of(t, windows))
    est = result["theta"]
    e = theta_true - float(est.value[0])
    var = float(np.asarray(est.covariance)[0, 0])
    # the second copy goes with the per-leg bound (GROUPS)
    return Draw(np.array([e, e]), np.diag([var, var]), np.diag([one, per_leg]), e**2 / var, 1,
                status(result))


def force_draw(root: Path, solved: Mapping[str, Any]) -> Draw:
    spec = casadi_calib.load_problem(root / "force.toml")
    s = solved["force"]
    truth = _json(root / "recordings" / "force.truth.json")
    C_bf = np.asarray(truth["C_bf"])
    samples = samples_of(spec.path, "force")
    weight = truth["mass_kg"] * np.asarray(truth["gravity"])
    bound = tilt_bound(C_bf, weight, samples.n)
    tilt_true = float(np.arccos(np.clip(C_bf[2, 2], -1, 1)))
    est = s.estimates["tilt"]
    e = np.array([tilt_true - est["value"]])
    var = (est["std"] if est["std"] is not None else np.inf) ** 2
    return Draw(e, np.array([[var]]), np.array([[bound]]), float(e[0] ** 2 / var), 1,
                status(s.results["force"]))


def drive_messages(path: Path, truth: Mapping[str, Any]) -> tuple[np.ndarray, float, np.ndarray,
                                                                   np.ndarray]:
    """The drive recording of the problem at ``path`` as :func:`yaw_bound` takes it: the base
    messages' positions x, y (N, 2) from the first static window to the last, the true heading
    (rad, ``truth``: the recording's truth), the messages' stamps on the joints' clock (ns) and
    the package's windows."""
    samples = samples_of(path, "drive")
    base = pose_stream(path, "drive_bags", "base_topic")
    t = base.t_ns - samples.time_offset_ns
    inside = (t >= samples.windows[0, 0]) & (t < samples.windows[-1, 1])
    T_wb0 = np.asarray(truth["static_poses"][0]["T_wb"])
    heading = float(np.arctan2(T_wb0[1, 0], T_wb0[0, 0]))
    return np.asarray(base.position)[inside, :2], heading, t[inside], samples.windows


def base_information(base_path: Path, T_vb: np.ndarray) -> np.ndarray:
    """The base problem's information (3x3) on ``(theta_vb, r_v_bv x, y)`` (rad^-2, m^-2):
    ``1 / yaw_bound`` of its drive on ONE line (the simulator drives every leg along one
    heading and one line, and the base's yaw fit makes collinear drives joined by a stop one
    line, :mod:`casadi_calib.calibrations.base_yaw`; the per-leg lines' bound has a heading
    and an offset per leg the fit does not estimate) and ``inv(centre_bound)`` of its
    rotation (``T_vb`` the truth); the two recordings share no unknown."""
    root = base_path.parent
    rotation = samples_of(base_path, "rotation")
    rot_truth = _json(root / "recordings" / "base_rotation.truth.json")
    rot_holds = match(rotation.windows, rot_truth["static_poses"])
    centre = centre_bound([np.asarray(h["T_wv"]) for h in rot_holds], rotation.n, T_vb[:3, 3])
    xy, heading, _, _ = drive_messages(
        base_path, _json(root / "recordings" / "base_drive.truth.json"))
    info = np.zeros((3, 3))
    info[0, 0] = 1.0 / yaw_bound(xy, heading)
    info[1:, 1:] = np.linalg.inv(centre)
    return info


def robot_draw(root: Path, solved: Mapping[str, Any]) -> Draw:
    """The whole_robot problem (base and arm in one solve) against the joint bound
    (:func:`joint_bound`); ``heldout`` carries (joint solve s, base + arm solves s)."""
    base_path = root / "base.toml"
    s = solved["whole_robot"]
    result = s.results["robot"]
    lab = arm_lab(root)
    spec, T_ba, T_et, T_vb = lab.spec, lab.T_ba, lab.T_et, lab.T_vb
    joints, samples, tool_t, n_base = lab.joints, lab.samples, lab.tool_t, lab.n_base
    holds, prior, A = lab.holds, lab.prior, lab.A
    info = base_information(base_path, T_vb)
    still = {tuple(np.round(np.asarray(h["T_wv"], dtype=float), 9).ravel()) for h in holds}
    if len(still) != 1:
        raise RuntimeError(f"bench: the base is at {len(still)} poses in the arm's recording; "
                           "the joint bound takes one still base")
    args = (ArmModel(joints), T_ba, T_et, T_vb, holds, joints, counts(tool_t, samples.windows),
            n_base, samples.n_joints, prior, A, info)
    bound = joint_bound(*args)
    T_ba_hat, T_et_hat = result["T_ba"].value, result["T_et"].value
    e = np.r_[log6(inv(T_ba_hat) @ T_ba), log6(inv(T_et_hat) @ T_et)]
    labels = list(result.labels)
    idx = [labels.index(f"{b}.{c}") if f"{b}.{c}" in labels else -1
           for b in ("T_ba", "T_et") for c in ("x", "y", "z", "rx", "ry", "rz")]
    P = np.zeros((12, 12))
    for i, a in enumerate(idx):
        for j, b in enumerate(idx):
            if a >= 0 and b >= 0:
                P[i, j] = result.covariance[a, b]
    nees, dof = nees_projected(e, P, constraint_rows(spec, T_ba_hat, T_et_hat))
    draw = Draw(e, P, bound, nees, dof, status(result),
                per_window_bound=joint_bound(*args, shared_base=False))
    draw.heldout = (float(s.time_s), float(solved["base"].time_s + solved["arm"].time_s))
    # T_ba = T_vb^-1 T_va: its error through the base's estimate (T_va true) and through the
    # arm's (T_vb true), from independent recordings, and the bound's part of each
    theta = float(np.ravel(result["theta"].value)[0])
    T_vb_hat = np.eye(4)
    T_vb_hat[:2, :2] = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
    T_vb_hat[:3, 3] = np.ravel(result["r_v_bv"].value)
    T_va = T_vb @ T_ba
    via_base = log6(inv(inv(T_vb_hat) @ T_va) @ T_ba)
    via_arm = log6(inv(inv(T_vb) @ T_vb_hat @ T_ba_hat) @ T_ba)
    draw.arm_part_bound = joint_bound(*args[:-1], None)
    # the sequential arm of the same draw against the same joint bound
    arm_result = solved["arm"].results["arm"]
    e_seq = np.r_[log6(inv(arm_result["T_ba"].value) @ T_ba),
                  log6(inv(arm_result["T_et"].value) @ T_et)]
    draw.peers = {"sequential": e_seq, "T_ba via base": via_base, "T_ba via arm": via_arm}
    return draw


def robot_rows(draws: Sequence[Draw]) -> list[str]:
    """The sequential arm (base.toml's zero pose, with_systematic) and the joint solve against
    the same joint bound, and the solve times."""
    rows = []
    for group, (idx, unit) in ARM_GROUPS.items():
        crlb = np.sqrt(np.mean([np.trace(d.bound[idx, idx]) for d in draws]))
        joint = np.sqrt(np.mean([np.sum(d.error[idx] ** 2) for d in draws]))
        seq = np.sqrt(np.mean([np.sum(d.peers["sequential"][idx] ** 2) for d in draws]))
        loose = np.sqrt(np.mean([np.trace(d.per_window_bound[idx, idx]) for d in draws
                                 if d.per_window_bound is not None]))
        rows.append(f"| {group} | {1e3 * crlb:.4f} {unit} | {joint / crlb:.3f} | "
                    f"{seq / crlb:.3f} | {1e3 * loose:.4f} {unit} | {joint / loose:.3f} |")
    times = np.array([d.heldout for d in draws if d.heldout is not None])
    rows.append(f"(whole_robot's own solve, its used problems given solved: median "
                f"{np.median(times[:, 0]):.3f} s; base + arm solves: median "
                f"{np.median(times[:, 1]):.3f} s; ratio of medians "
                f"{np.median(times[:, 0]) / np.median(times[:, 1]):.2f})")
    return rows


def split_rows(draws: Sequence[Draw]) -> list[str]:
    """T_ba's error split (``T_ba = T_vb^-1 T_va``): through the base's ``(theta_vb,
    r_v_bv)`` (the base recordings) and through ``T_va`` (the arm's), each RMSE over its part
    of the bound, with a 95 % interval from the draws resampled; their correlation
    ``mean(e_arm . e_base) / sqrt(MSE_arm MSE_base)`` (zero in expectation: independent
    recordings); and ``sqrt((MSE_arm + MSE_base) / CRLB)``, the RMSE / bound without that
    cross term's Monte Carlo noise."""
    rows = []
    pick = np.random.default_rng(0).integers(0, len(draws), (2000, len(draws)))
    for group in ("T_ba position", "T_ba rotation"):
        idx, unit = ARM_GROUPS[group]
        arm = np.array([np.trace(d.arm_part_bound[idx, idx]) for d in draws
                        if d.arm_part_bound is not None])
        if len(arm) != len(draws):
            return []
        total = np.array([np.trace(d.bound[idx, idx]) for d in draws])
        base = total - arm
        ea = np.array([d.peers["T_ba via arm"][idx] for d in draws])
        eb = np.array([d.peers["T_ba via base"][idx] for d in draws])
        sa, sb = np.sum(ea**2, 1), np.sum(eb**2, 1)

        def ratio(sq: np.ndarray, crlb: np.ndarray) -> str:
            lo, hi = np.percentile(np.sqrt(sq[pick].mean(1) / crlb[pick].mean(1)), [2.5, 97.5])
            return f"{np.sqrt(sq.mean() / crlb.mean()):.3f} ({lo:.2f} - {hi:.2f})"

        corr = np.mean(np.sum(ea * eb, 1)) / np.sqrt(sa.mean() * sb.mean())
        rows.append(f"| {group} | {1e3 * np.sqrt(arm.mean()):.4f} {unit} | {ratio(sa, arm)} | "
                    f"{1e3 * np.sqrt(base.mean()):.4f} {unit} | {ratio(sb, base)} | "
                    f"{corr:+.3f} | {ratio(sa + sb, total)} |")
    return rows


EVALUATE = {"arm": arm_draw, ARM_GIVEN: lambda root, solved: arm_draw(root, solved, True),
            "base_centre": centre_draw, "base_yaw": yaw_draw,
            "force": force_draw, "whole_robot": robot_draw}


def _json(path: Path) -> Any:
    import json

    return json.loads(path.read_text())


# --- the tables ------------------------------------------------------------------------------


def group_rows(kind: str, draws: Sequence[Draw]) -> tuple[list[str], list[str]]:
    """The accuracy rows of a calibration, and (arm) the rows comparing the closed forms."""
    rows, peer_rows = [], []
    for group, (idx, unit) in GROUPS[kind].items():
        e = np.array([d.error[idx] for d in draws])
        sq = np.sum(e**2, axis=1)
        crlb = np.array([np.trace(d.bound[idx, idx]) for d in draws])
        rmse, bound = np.sqrt(sq.mean()), np.sqrt(crlb.mean())
        reported = np.sqrt(np.mean([np.trace(d.reported[idx, idx]) for d in draws]))
        spread = np.sqrt(np.sum(np.var(e, axis=0, ddof=1)))
        # 95 % interval of the ratio over the draws resampled (the effective number of degrees
        # of freedom is what the draws show, not the group's size)
        pick = np.random.default_rng(0).integers(0, len(draws), (2000, len(draws)))
        lo, hi = np.percentile(np.sqrt(sq[pick].mean(1) / crlb[pick].mean(1)), [2.5, 97.5])
        plain = [d.plain for d in draws if d.plain is not None]
        without = (f" {spread / np.sqrt(np.mean([np.trace(c[idx, idx]) for c in plain])):.3f} |"
                   if len(plain) == len(draws) else " - |")
        rows.append(
            f"| {kind} | {group} | {1e3 * rmse:.4f} {unit} | {1e3 * bound:.4f} {unit} | "
            f"{rmse / bound:.3f} | {lo:.2f} - {hi:.2f} | {1e3 * reported:.4f} {unit} | "
            f"{spread / reported:.3f} |" + without)
        if draws[0].peers and kind != "whole_robot":
            peer = [np.sqrt(np.mean([np.sum(d.peers[name][idx] ** 2) for d in draws]))
                    for name in draws[0].peers]
            ahead = "yes" if all(rmse < r for r in peer) else "no"
            variant = "base.toml" if kind == "arm" else "true zero pose"
            shared = np.sqrt(np.mean([np.trace(d.shared_bound[idx, idx]) for d in draws
                                      if d.shared_bound is not None]))
            every = np.sqrt(np.mean([np.trace(d.still_bound[idx, idx]) for d in draws
                                     if d.still_bound is not None]))
            peer_rows.append(f"| {variant} | {group} | {rmse / bound:.3f} | "
                             + " | ".join(f"{r / bound:.3f}" for r in peer) + f" | {ahead} | "
                             f"{1e3 * shared:.4f} {unit} | {rmse / shared:.3f} | "
                             f"{1e3 * every:.4f} {unit} | {rmse / every:.3f} | "
                             + " | ".join(f"{r / every:.3f}" for r in peer) + " |")
    return rows, peer_rows


def nees_row(kind: str, draws: Sequence[Draw]) -> str:
    dof, n = draws[0].dof, len(draws)
    mean = float(np.mean([d.nees for d in draws]))
    lo, hi = stats.chi2.ppf([0.025, 0.975], n * dof) / n
    inside = "yes" if lo <= mean <= hi else "no"
    statuses = ", ".join(f"{k} x{v}" for k, v in Counter(d.status for d in draws).items())
    plain = [d.plain_nees for d in draws if d.plain_nees is not None]
    without = f"{np.mean(plain):.2f}" if len(plain) == n else "-"
    return (f"| {kind} | {dof} | {n} | {mean:.2f} | {lo:.2f} - {hi:.2f} | {inside} | {without} "
            f"| {statuses} |")


def model_error_rows(kind: str, draws: Sequence[Draw]) -> list[str]:
    """The unmodelled error estimated against the simulated one, how often it is within two of
    its 1-sigma of zero, and the held-out RMS over the predicted one."""
    found = [d.model_error for d in draws if d.model_error is not None]
    rows = []
    if found:
        m = np.array(found)
        zero = np.mean(np.all(m[:, 0] ** 2 <= 2 * m[:, 1], axis=1))
        rel = np.mean(m[:, 0] / np.where(m[:, 2] > 0, m[:, 2], np.nan), axis=0)
        rows.append(f"| {kind} | {1e3 * m[:, 0, 0].mean():.3f} mm / "
                    f"{np.degrees(m[:, 0, 1].mean()):.4f} deg | {1e3 * m[:, 2, 0].mean():.3f} mm "
                    f"/ {np.degrees(m[:, 2, 1].mean()):.4f} deg | "
                    + (f"{rel[0]:.3f} / {rel[1]:.3f}" if np.all(np.isfinite(rel)) else "-")
                    + f" | {100 * zero:.0f} % |")
    held = np.array([d.heldout for d in draws if d.heldout is not None])
    if held.size:
        rows[-1:] = [(rows[-1] if rows else f"| {kind} | - | - | - | - |")
                     + f" {np.sqrt(np.mean(held[:, 0] ** 2)):.3f} / "
                     f"{np.sqrt(np.mean(held[:, 1] ** 2)):.3f} |"]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="draw i uses seed S + 4 i")
    parser.add_argument("--kinds", default=",".join(KINDS))
    parser.add_argument("--keep", type=Path, help="keep each draw's recordings under this dir")
    parser.add_argument("--save", type=Path, help="write every draw's errors, bounds and "
                        "reported covariances to this .npz")
    parser.add_argument("--vicon-hz", type=float, default=SMALL.vicon_hz,
                        help="vary the simulated lab: Vicon rate (Hz)")
    parser.add_argument("--position-noise-mm", type=float, default=1e3 * SMALL.position_noise_m)
    parser.add_argument("--rotation-noise-mrad", type=float,
                        default=1e3 * SMALL.rotation_noise_rad)
    parser.add_argument("--force-noise", type=float, default=SMALL.force_noise_n, help="N")
    parser.add_argument("--lab", choices=("noise", "model-error"), default="noise",
                        help="model-error: the arm has a pose error per posture (0.5-3 mm, "
                        "0.05-0.3 deg per axis, drawn per draw) and compliant joints")
    parser.add_argument("--compliance", type=float, default=1e-5,
                        help="model-error lab: joint compliance, rad / (N m), 5 kg payload")
    parser.add_argument("--light", action="store_true",
                        help="the arm's own rows only: no true-base solve, no closed-form peers, "
                        "no one-base and still-message bounds (about half the time a draw)")
    parser.add_argument("--pickle", type=Path, help="write every draw's record (to --pool)")
    parser.add_argument("--pool", type=Path, nargs="+",
                        help="no draws: print the tables of the --pickle files given, pooled")
    parser.add_argument("--estimate-compliance", action="store_true",
                        help='the arm problem estimates a compliance per joint ([options] '
                        'compliance = "estimate", [robot] payload the simulated 5 kg)')
    parser.add_argument("--motion", choices=("quintic", "trapezoid"), default=MOTION.shape,
                        help="the moves' profile")
    parser.add_argument("--overshoot", type=float, default=MOTION.overshoot,
                        help="ringing after arrival, a fraction of the step (0: none)")
    parser.add_argument("--hold-s", type=float, default=MOTION.hold_s,
                        help="each of the arm's stops (s)")
    parser.add_argument("--arm-poses", type=int, default=POSES["arm"], help="the arm's stops")
    args = parser.parse_args()
    LAB.update(name=args.lab, compliance=args.compliance,
               estimate_compliance=args.estimate_compliance, light=args.light)
    global TRUE
    moves = dataclasses.replace(MOTION, shape=args.motion, overshoot=args.overshoot)
    MOVES.update({p: moves for p in POSES})
    MOVES["arm"] = dataclasses.replace(moves, hold_s=args.hold_s)
    STOPS["arm"] = args.arm_poses
    TRUE = dataclasses.replace(
        SMALL, vicon_hz=args.vicon_hz, position_noise_m=1e-3 * args.position_noise_mm,
        rotation_noise_rad=1e-3 * args.rotation_noise_mrad, force_noise_n=args.force_noise)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        parser.error(f"unknown kinds {unknown}; expected some of {', '.join(KINDS)}")
    evaluated = [e for k in kinds
                 for e in ([k, ARM_GIVEN] if k == "arm" and not args.light else [k])]
    results: dict[str, list[Draw]] = {k: [] for k in evaluated}
    failed: Counter[str] = Counter()
    if args.pool:
        for path in args.pool:
            with path.open("rb") as f:
                chunk = pickle.load(f)
            for kind, draws in chunk["results"].items():
                results.setdefault(kind, []).extend(draws)
            failed.update(chunk["failed"])
            print(f"{path}: {chunk['what']}")
        evaluated = list(results)
        args.draws = max(len(d) for d in results.values())
    for i in range(0 if args.pool else args.draws):
        seed = args.seed + SEED_STRIDE * i
        root = (args.keep / f"seed{seed}") if args.keep else Path(tempfile.mkdtemp(prefix="acc"))
        try:
            solved = solve_all(simulate_draw(seed, kinds, root))
            for kind in evaluated:
                if solved.get(SOLVED_AS.get(kind, kind)) is None:
                    failed[kind] += 1
                    continue
                results[kind].append(EVALUATE[kind](root, solved))
        finally:
            pose_stream.cache_clear()
            samples_of.cache_clear()
            joint_stamps.cache_clear()
            if not args.keep:
                shutil.rmtree(root, ignore_errors=True)
        print(f"draw {i + 1}/{args.draws} (seed {seed}) done", flush=True)

    if args.pickle:
        with args.pickle.open("wb") as f:
            pickle.dump({"results": results, "failed": failed,
                         "what": f"{args.draws} draws, seeds {args.seed} + 4 i, {LAB}"}, f)
    if args.save:
        np.savez(args.save, **{
            f"{kind}/{what}": np.array([getattr(d, what) for d in draws])
            for kind, draws in results.items() if draws
            for what in ("error", "bound", "reported", "nees")})
    print(f"\n{args.draws} draws, seeds {args.seed} + 4 i; failed: {dict(failed) or 'none'}\n")
    print("| kind | group | RMSE | sqrt(CRLB) | RMSE / sqrt(CRLB) | its 95 % interval | "
          "mean reported sigma | MC spread / reported | the same without the t factor |")
    print("|---|---|---:|---:|---:|---|---:|---:|---:|")
    peer_rows: list[str] = []
    for kind in evaluated:
        if results[kind]:
            rows, peers = group_rows(kind, results[kind])
            print("\n".join(rows))
            peer_rows += peers
    if peer_rows:
        names = list(next(r[0].peers for k, r in results.items()
                          if r and r[0].peers and k != "whole_robot"))
        print("\n| arm | group | casadi_calib | " + " | ".join(names) + " | casadi_calib ahead | "
              "sqrt(CRLB), one T_wb | casadi_calib / it | sqrt(CRLB), all still messages | "
              "casadi_calib / it | " + " | ".join(f"{n} / it" for n in names) + " |")
        print("|---|---|---:|" + "---:|" * len(names) + "---|---:|---:|---:|---:|"
              + "---:|" * len(names))
        print("\n".join(peer_rows))
        print("(RMSE / sqrt(CRLB) of each method on the same windows; then the bound with one "
              "base pose for all windows and casadi_calib's RMSE over it; then the bound on "
              "every message recorded while the robot stands still, and each method's RMSE "
              "over it)")
        for kind in evaluated:
            shares = [d.still_share for d in results[kind] if d.still_share is not None]
            if shares:
                arm = MOVES["arm"]
                print(f"{kind}: still messages used {100 * np.mean(shares):.1f} % (min "
                      f"{100 * np.min(shares):.1f} %, {len(shares)} draws; motion "
                      f"{arm.shape}, overshoot {arm.overshoot:g}, stops {arm.hold_s:g} s)")
    print("\n| kind | dof | draws | mean NEES | chi2 95 % band of the mean | inside | "
          "without the t factor | status |")
    print("|---|---:|---:|---:|---|---|---:|---|")
    for kind in evaluated:
        if results[kind]:
            print(nees_row(kind, results[kind]))
    if results.get("whole_robot"):
        print("\n| whole_robot | group | sqrt(joint CRLB), still base | joint RMSE / it | "
              "sequential arm (base.toml's zero pose) RMSE / it | sqrt(joint CRLB), "
              "per-window base | joint RMSE / it |")
        print("|---|---|---:|---:|---:|---:|---:|")
        print("\n".join(f"| whole_robot | {r[2:]}" if r.startswith("| ") else r
                        for r in robot_rows(results["whole_robot"])))
        split = split_rows(results["whole_robot"])
        if split:
            print("\n| T_ba's error | sqrt(CRLB), arm's part | through T_va: RMSE / it | "
                  "sqrt(CRLB), base's part | through theta_vb, r_v_bv: RMSE / it | their "
                  "correlation | both parts' MSE / CRLB, sqrt |")
            print("|---|---:|---:|---:|---:|---:|---:|")
            print("\n".join(split))
    rows = [r for kind in evaluated if results[kind] and kind != "whole_robot"
            for r in model_error_rows(kind, results[kind])]
    if rows:
        print("\n| kind | unmodelled error, mean estimate | simulated (per axis) | estimate / "
              "simulated | consistent with 0 | held-out / predicted RMS (pos / rot) |")
        print("|---|---:|---:|---:|---:|---:|")
        print("\n".join(rows))
        print("(the estimate is a per-sample 1-sigma per axis of the window means; with "
              "compliance it also holds the deflection the frames do not absorb)")


if __name__ == "__main__":
    main()

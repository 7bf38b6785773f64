"""The whole robot in one solve (calibrations/robot.py): base yaw, centre and the arm's frames
on simulated Vicon poses with known truth; the joint covariance against finite differences of
an independent numpy/Pinocchio model of every residual."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.calibrations.base_centre import calibrate_base_centre
from casadi_calib.calibrations.base_yaw import calibrate_base_yaw
from casadi_calib.calibrations.chain import residual_covariance
from casadi_calib.calibrations.robot import BaseModel, RobotCalibration, calibrate_robot
from casadi_calib.engine.parameters import Prior, SE3Block
from casadi_calib.errors import FitQualityWarning, InputError

SP, SR = 5e-4, 1e-3  # m, rad: each pose's (window mean's) noise per axis
S = np.diag([SP**2] * 3 + [SR**2] * 3)
THETA, R_V_BV = 0.12, np.array([0.06, -0.04, -0.32])
T_BA = pin.exp6(np.array([0.30, -0.10, 0.55, 0.02, -0.03, 1.2])).homogeneous
T_ET = pin.exp6(np.array([0.01, 0.02, 0.15, 0.1, -0.05, 0.3])).homogeneous


def planar(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.utils.rpyToMatrix(0.0, 0.0, yaw)
    T[:3, 3] = [x, y, z]
    return T


T_VB = planar(R_V_BV[0], R_V_BV[1], THETA, R_V_BV[2])
T_WB = planar(0.5, -0.2, 0.7, 0.4)
"""The base, standing still while the arm is recorded."""


def measure(rng: np.random.Generator, T: np.ndarray) -> np.ndarray:
    """``T exp(n)``, ``n ~ N(0, S)`` (right perturbation, [v; w])."""
    return np.asarray(T @ pin.exp6(rng.normal(size=6) * np.sqrt(np.diag(S))).homogeneous)


def recordings(rng: np.random.Generator, n_arm: int = 10) -> dict[str, np.ndarray]:
    T_bv = np.linalg.inv(T_VB)
    yaws = np.radians(np.arange(0, 330, 40))
    rotation = np.stack([measure(rng, planar(1.0, 2.0, psi, 0.4) @ T_bv) for psi in yaws])
    drives = [np.stack([measure(rng, planar(x0 + s * np.cos(h), y0 + s * np.sin(h), h, 0.4)
                                @ T_bv) for s in np.linspace(0.0, 1.0, 6)])
              for x0, y0, h in ((0.0, 0.0, 0.3), (2.0, -1.0, 2.0))]
    T_wb = T_WB
    T_ae = np.stack([pin.exp6(np.r_[rng.uniform(-0.5, 0.5, 3), rng.uniform(-2, 2, 3)])
                     .homogeneous for _ in range(n_arm)])
    T_wt = np.stack([measure(rng, T_wb @ T_BA @ B @ T_ET) for B in T_ae])
    T_wv = np.stack([measure(rng, T_wb @ T_bv) for _ in range(n_arm)])
    return {"rotation": rotation, "drive0": drives[0], "drive1": drives[1], "T_ae": T_ae,
            "T_wt": T_wt, "T_wv": T_wv}


def solve(rec: dict[str, np.ndarray], rng: np.random.Generator,
          base: BaseModel = "per_window", zero: np.ndarray | None = None,
          T_ba: SE3Block | None = None) -> RobotCalibration:
    drives = [rec["drive0"], rec["drive1"]]
    yaw = calibrate_base_yaw(drives, covariances=[np.broadcast_to(S, (len(d), 6, 6))
                                                  for d in drives])
    centre = calibrate_base_centre(rec["rotation"], height=R_V_BV[2], covariance=S)
    assert yaw.fit is not None and centre.fit is not None
    n = len(rec["T_wt"])
    cov = (residual_covariance(rec["T_wv"], rec["T_wt"], S, S) if base == "per_window"
           else np.broadcast_to(S, (n, 6, 6)))
    start = {"T_ba": T_BA @ pin.exp6(0.02 * rng.normal(size=6)).homogeneous,
             "T_et": T_ET @ pin.exp6(0.02 * rng.normal(size=6)).homogeneous,
             "theta": [yaw.theta_vb], "r_v_bv": centre.r_v_bv}
    return calibrate_robot(yaw.fit, centre.fit, rec["T_wv"], rec["T_wt"], rec["T_ae"],
                           T_ba=T_ba or SE3Block("T_ba", np.eye(4)),
                           T_et=SE3Block("T_et", np.eye(4)),
                           start=start, cov_tool=cov, base=base, active_zero_pose=zero,
                           cov_T_wv=None if base == "per_window"
                           else np.broadcast_to(S, (n, 6, 6)))


def errors(cal: RobotCalibration) -> np.ndarray:
    """(theta, r_x, r_y, T_ba (6), T_et (6)) of the truth in the estimate's perturbations:
    ``log(T_hat^-1 T_true)``, ``true - hat`` for the vectors."""
    return np.r_[THETA - cal.theta_vb, R_V_BV[:2] - np.ravel(cal.result["r_v_bv"].value)[:2],
                 pin.log6(np.linalg.inv(cal.T_ba) @ T_BA).vector,
                 pin.log6(np.linalg.inv(cal.T_et) @ T_ET).vector]


LABELS = ["theta.theta_vb", "r_v_bv.x", "r_v_bv.y", *[f"T_ba.{c}" for c in
          ("x", "y", "z", "rx", "ry", "rz")], *[f"T_et.{c}" for c in
                                                ("x", "y", "z", "rx", "ry", "rz")]]


def test_the_joint_estimate_recovers_the_truth_within_its_sigma() -> None:
    """30 seeded draws: the mean NEES of the 15 shared components (yaw, centre, T_ba, T_et)
    against 15 within 4 sigma of its mean (sqrt(2 * 15 / 30) = 1); each component's spread
    over its mean reported sigma within the chi2 band of 30 draws (0.6-1.5 at 4 sigma)."""
    rng = np.random.default_rng(32)
    nees, ratio = _monte_carlo([solve(recordings(rng), rng) for _ in range(30)], LABELS,
                               errors)
    assert abs(nees - 15) < 4.0, nees
    assert np.all((ratio > 0.6) & (ratio < 1.5)), dict(zip(LABELS, ratio.round(2), strict=True))


def _monte_carlo(cals: list[Any], labels: list[str],
                 error: Callable[[Any], np.ndarray]) -> tuple[float, np.ndarray]:
    """The mean NEES of ``labels`` over the draws ``cals`` (each ``ok``, its error from the
    truth ``error(cal)``), and each component's RMS error over its mean reported sigma."""
    errs, sigmas, nees = [], [], []
    for cal in cals:
        assert cal.result.status == "ok"
        idx = [list(cal.result.labels).index(c) for c in labels]
        P = cal.result.covariance[np.ix_(idx, idx)]
        e = error(cal)
        errs.append(e)
        sigmas.append(np.sqrt(np.diag(P)))
        nees.append(float(e @ np.linalg.solve(P, e)))
    return float(np.mean(nees)), np.sqrt(np.mean(np.square(errs), axis=0)) / np.mean(sigmas,
                                                                                     axis=0)


@pytest.mark.slow
def test_a_still_base_is_one_pose_recovered_within_its_sigma() -> None:
    """``base = "still"``: 20 seeded draws of the still base (each window's base mean the one
    true pose with noise S); the mean NEES of the 21 components (yaw, centre, T_ba, T_et and
    the still base's T_wv, truth ``T_wb T_bv``) against 21 within 4 sigma of its mean
    (sqrt(2 * 21 / 20) = 1.45: 5.8), each component's spread over its mean reported sigma
    within 0.5-1.6 (the chi-square band of 20 draws at 4 sigma).

    20 joint solves with their base fits (about 0.35 s each): a Monte Carlo is the only check
    of the reported sigma of a model against its spread (marked slow)."""
    rng = np.random.default_rng(320)
    T_wv = T_WB @ np.linalg.inv(T_VB)
    labels = [*LABELS, *[f"T_wv.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")]]
    cals = [solve(recordings(rng), rng, "still") for _ in range(20)]
    for cal in cals:
        assert cal.base == "still" and cal.still_base is not None and cal.still_base.still
    nees, ratio = _monte_carlo(cals, labels, lambda cal: np.r_[
        errors(cal), pin.log6(np.linalg.inv(cal.result["T_wv"].value) @ T_wv).vector])
    assert abs(nees - 21) < 5.8, nees
    assert np.all((ratio > 0.5) & (ratio < 1.6)), dict(zip(labels, ratio.round(2), strict=True))


def test_a_base_that_moved_is_detected_and_solved_per_window() -> None:
    """The base rocks between the arm's windows by 5 sigma of a window mean's rotation noise
    (about each axis, drawn per window): the windows' chi2 about their mean (dof 54) is far
    above its 99.9 % range (~5 x 54), so the still solve warns, naming the chi2, and solves
    each window on its own base pose; the same draw without the rocking stays still."""
    rng = np.random.default_rng(5)
    rec = recordings(rng)
    rocked = dict(rec)
    rocked["T_wv"] = np.stack([T @ pin.exp6(np.r_[0, 0, 0, 5 * SR * rng.normal(size=3)])
                               .homogeneous for T in rec["T_wv"]])
    rocked["T_wt"] = np.stack([T_wv @ np.linalg.inv(a) @ t for T_wv, a, t in zip(
        rocked["T_wv"], rec["T_wv"], rec["T_wt"], strict=True)])  # the tool rocks with it
    with pytest.warns(FitQualityWarning, match=r"the base moved .* chi2 \d+.*; solved with "
                      r"each window's own base pose \(fix the base, or solve it as it is: "
                      r'\[options\] base = "per_window"\)$'):
        cal = solve(rocked, rng, "still")
    assert cal.base == "per_window" and cal.still_base is not None
    assert not cal.still_base.still and "T_wv" not in cal.result.blocks
    # solved per window, each arm residual weighs the tool's S and the base's S through the
    # chain, as the per-window solve given their sum (whose covariance
    # test_the_joint_covariance_is_that_of_the_stacked_linearised_problem checks against
    # numpy): the same covariance, to the two solves' convergence (1e-6 of each sigma)
    P, Q = cal.result.covariance, solve(rocked, rng).result.covariance
    scale = np.sqrt(np.outer(np.diag(Q), np.diag(Q)))
    np.testing.assert_allclose(P / scale, Q / scale, rtol=0, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        assert solve(rec, rng, "still").base == "still"


def _numpy_residuals(x: np.ndarray, cal: RobotCalibration, rec: dict[str, np.ndarray],
                     data: dict[str, np.ndarray], W: dict[str, np.ndarray]) -> np.ndarray:
    """Every whitened residual at the estimate moved by ``x`` (the result's free components,
    in its labels' order), written anew with numpy and Pinocchio: the drives' perpendiculars
    and yaws (base_yaw's module docstring), the centre's (base_centre's), the arm's pose
    errors ``log6((T_vb T_ba T_ae T_et)^-1 T_wv^-1 T_wt)``."""
    labels = list(cal.result.labels)
    v = {b: np.ravel(cal.result[b].value).astype(float).copy()
         for b in ("theta", "heading", "offset", "r_v_bv", "r_w_bw")}
    T = {b: np.asarray(cal.result[b].value) for b in ("T_ba", "T_et", "T_wv")
         if b in cal.result.blocks}
    moves: dict[str, np.ndarray] = {b: np.zeros(6) for b in T}
    for k, label in enumerate(labels):
        block, comp = label.split(".")
        if block in T:
            moves[block][("x", "y", "z", "rx", "ry", "rz").index(comp)] += x[k]
        else:
            names = list(cal.result[block].components)
            v[block][names.index(comp)] += x[k]
    T = {b: T[b] @ pin.exp6(moves[b]).homogeneous for b in T}
    out = []
    lines, runs = len(v["offset"]), len(v["heading"])
    for d, w in zip(data["drive"], W["drive"], strict=True):
        line, run = int(np.argmax(d[4:4 + lines])), int(np.argmax(d[4 + lines:4 + lines + runs]))
        phi = v["theta"][0] + d[3] + v["heading"][run]
        dpsi = d[2] - v["heading"][run]
        r = np.r_[-np.sin(phi) * d[0] + np.cos(phi) * d[1] - v["offset"][line],
                  np.arctan2(np.sin(dpsi), np.cos(dpsi))]
        out.append(w @ r)
    for d, w in zip(data["centre"], W["centre"], strict=True):
        P = d.reshape(4, 4, order="F")
        out.append(w @ ((P[:3, :3] @ v["r_v_bv"] + P[:3, 3])[:2] - v["r_w_bw"]))
    T_vb = planar(v["r_v_bv"][0], v["r_v_bv"][1], v["theta"][0], v["r_v_bv"][2])
    if "T_wv" in T:  # the still base: one T_wv for every window, each window's mean measures it
        for T_wv, w in zip(rec["T_wv"], W["still_base"], strict=True):
            out.append(w @ pin.log6(np.linalg.inv(T["T_wv"]) @ T_wv).vector)
    for B, T_wv, T_wt, w in zip(rec["T_ae"], rec["T_wv"], rec["T_wt"], W["tool"], strict=True):
        model = T.get("T_wv", T_wv) @ T_vb @ T["T_ba"] @ B @ T["T_et"]
        out.append(w @ pin.log6(np.linalg.inv(model) @ T_wt).vector)
    return np.concatenate(out)


def test_the_joint_covariance_is_that_of_the_stacked_linearised_problem() -> None:
    """The covariance of every block, cross terms included, against ``(J^T J)^-1`` of the
    whitened residuals differentiated by central differences (step 1e-6: truncation ~1e-12,
    rounding ~1e-10 of J's entries of order 1e3, so J^T J to ~1e-7 relative)."""
    rng = np.random.default_rng(7)
    rec = recordings(rng)
    Z0 = pin.exp6(np.array([0.2, -0.1, 0.05, 0.01, 0.02, 0.4])).homogeneous
    cal = solve(rec, rng, zero=Z0)
    drives = [rec["drive0"], rec["drive1"]]
    yaw = calibrate_base_yaw(drives, covariances=[np.broadcast_to(S, (len(d), 6, 6))
                                                  for d in drives])
    centre = calibrate_base_centre(rec["rotation"], height=R_V_BV[2], covariance=S)
    assert yaw.fit is not None and centre.fit is not None
    assert "stop" not in yaw.fit.data  # two separate drives: no shared stop
    data = {k: np.asarray(o.data) for k, o in {**yaw.fit.data, **centre.fit.data}.items()}

    def whitening(cov: np.ndarray) -> np.ndarray:
        L = np.linalg.cholesky(np.linalg.inv(cov))  # W^T W = Sigma^-1
        return np.asarray(L.T)

    W = {k: np.stack([whitening(c) for c in o.covariance])
         for k, o in {**yaw.fit.data, **centre.fit.data}.items()}
    W["tool"] = np.stack([whitening(c) for c in residual_covariance(rec["T_wv"], rec["T_wt"],
                                                                    S, S)])
    _check_covariance(cal, rec, data, W)
    # the base <-> T_ba cross-covariance is there, not zero (one NLP, not two)
    P = cal.result.covariance
    i_theta = list(cal.result.labels).index("theta.theta_vb")
    i_ba = [list(cal.result.labels).index(f"T_ba.{c}") for c in ("x", "y", "rz")]
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert np.max(np.abs(P[i_theta, i_ba] / scale[i_theta, i_ba])) > 0.3
    # the zero pose's cross-covariance with T_ba: -Ad(Z^-1) d xi_vb / d(theta, r) P_cross
    assert cal.cross_T_ba.shape == (6, 6) and np.max(np.abs(cal.cross_T_ba)) > 0
    _check_zero_pose(cal, Z0)
    # the still base: the tool whitened by its own noise, each window's base mean by S
    still = solve(rec, rng, "still")
    assert still.base == "still"
    W["tool"] = W["still_base"] = np.broadcast_to(whitening(S), (len(rec["T_wt"]), 6, 6))
    _check_covariance(still, rec, data, W)
    # the arm's and the still base's pose errors are in m and rad (their worst samples say so:
    # this draw's worst include both terms of either model)
    worst = [*cal.result.worst_samples, *still.result.worst_samples]
    assert {w.term for w in cal.result.worst_samples} >= {"tool"}
    assert {w.term for w in still.result.worst_samples} >= {"tool", "still_base"}
    for w in worst:
        if w.term in ("tool", "still_base"):
            assert w.units == ("m",) * 3 + ("rad",) * 3, w


def _check_covariance(cal: RobotCalibration, rec: dict[str, np.ndarray],
                      data: dict[str, np.ndarray], W: dict[str, np.ndarray]) -> None:
    n = len(cal.result.labels)
    h = 1e-6
    J = np.column_stack([
        (_numpy_residuals(h * e, cal, rec, data, W) - _numpy_residuals(-h * e, cal, rec, data, W))
        / (2 * h) for e in np.eye(n)])
    expected = np.linalg.inv(J.T @ J)
    P = cal.result.covariance
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    np.testing.assert_allclose(P / scale, expected / scale, rtol=0, atol=1e-6)


def test_a_prior_of_another_sigma_is_another_problem(monkeypatch: pytest.MonkeyPatch) -> None:
    """The joint problems are kept by content: a T_ba prior of 1 um solved first, then one of
    1 km about the same mean. A posterior std is at most its prior's (information only adds),
    and with the weak prior the data's (~1e-4 m and rad from 10 poses at 0.5 mm and 1 mrad),
    not the first prior's: the second solve did not reuse the first's problem."""
    # CasADi's virtual machine: the estimates are the point, not the compiled backend
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    rng = np.random.default_rng(11)
    rec = recordings(rng)
    tight = solve(rec, rng, T_ba=SE3Block("T_ba", T_BA, prior=Prior(sigma=[1e-6] * 6)))
    weak = solve(rec, rng, T_ba=SE3Block("T_ba", T_BA, prior=Prior(sigma=[1e3] * 6)))
    assert np.all(tight.result["T_ba"].std <= 1e-6)
    # the prior's mean is its block's nominal (the truth), not the start 0.02 away: within
    # 6 of its sigmas (the data pull by at most their 1e-4 against the prior's 1e-6)
    np.testing.assert_allclose(pin.log6(np.linalg.inv(T_BA) @ tight.T_ba).vector, 0.0,
                               atol=6e-6)
    assert np.all(weak.result["T_ba"].std > 1e-5)
    # each block is solved about (Result's ``initial``, what ``perturbation()`` is from) its
    # own nominal when a prior refers to it (T_ba: the truth), the start otherwise (T_et: the
    # truth moved by 0.02 N(0, 1) per component, ~0.05 away, where its identity nominal is
    # 0.35 away)
    np.testing.assert_allclose(tight.result["T_ba"].initial, T_BA, atol=1e-15)
    assert np.linalg.norm(pin.log6(np.linalg.inv(T_ET) @ tight.result["T_et"].initial)
                          .vector) < 0.15


def test_a_malformed_base_pose_is_named() -> None:
    """Poses that are not (N, 4, 4) are refused before anything is built, naming the input
    (text, compared as text)."""
    none: Any = None
    with pytest.raises(InputError, match=r"^T_wv must have shape \(N, 4, 4\), got \(3, 3\)$"):
        calibrate_robot(none, none, np.eye(3), np.eye(3), np.eye(3), T_ba=SE3Block("T_ba"),
                        T_et=SE3Block("T_et"), start={})


@pytest.mark.parametrize("wrong", ["T_ae"])
def test_samples_of_different_counts_are_refused(wrong: str) -> None:
    rng = np.random.default_rng(3)
    rec = recordings(rng)
    rec[wrong] = rec[wrong][:-1]
    with pytest.raises(Exception, match="T_ae"):
        solve(rec, rng)


def _check_zero_pose(cal: RobotCalibration, Z0: np.ndarray) -> None:
    """T_vb, the zero pose ``Z = T_vb^-1 Z0`` and their covariances against the result's
    covariance of (theta_vb, r_v^bv) carried by central differences of the right
    perturbations ``log6(T_hat^-1 T(theta, r))`` (step 1e-6: truncation ~1e-12, rounding
    ~1e-10 of entries of order 1), the cross-covariances with T_ba and T_et likewise."""
    labels = list(cal.result.labels)
    base = [k for k, c in enumerate(labels) if c.split(".")[0] in ("theta", "r_v_bv")]
    theta, r = cal.theta_vb, np.ravel(cal.result["r_v_bv"].value).astype(float)
    T_vb = planar(r[0], r[1], theta, r[2])
    np.testing.assert_allclose(cal.T_vb, T_vb, atol=1e-15)
    Z = np.linalg.inv(T_vb) @ Z0
    np.testing.assert_allclose(cal.zero_pose.T, Z, atol=1e-12)

    def moved(k: int, h: float) -> tuple[np.ndarray, np.ndarray]:
        block, comp = labels[k].split(".")
        t, v = theta, r.copy()
        if block == "theta":
            t += h
        else:
            v["xyz".index(comp)] += h
        T = planar(v[0], v[1], t, v[2])
        return (pin.log6(np.linalg.inv(T_vb) @ T).vector,
                pin.log6(np.linalg.inv(Z) @ np.linalg.inv(T) @ Z0).vector)

    h = 1e-6
    J_vb = np.column_stack([(moved(k, h)[0] - moved(k, -h)[0]) / (2 * h) for k in base])
    J_z = np.column_stack([(moved(k, h)[1] - moved(k, -h)[1]) / (2 * h) for k in base])
    P = cal.result.covariance

    def rows(block: str) -> list[int]:
        return [labels.index(f"{block}.{c}") for c in ("x", "y", "z", "rx", "ry", "rz")]

    P_bb = P[np.ix_(base, base)]
    for got, want in ((cal.cov_T_vb, J_vb @ P_bb @ J_vb.T),
                      (cal.zero_pose.covariance, J_z @ P_bb @ J_z.T),
                      (cal.cross_T_ba, J_z @ P[np.ix_(base, rows("T_ba"))]),
                      (cal.cross_T_et, J_z @ P[np.ix_(base, rows("T_et"))])):
        scale = np.max(np.abs(want))
        np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-7)


@pytest.mark.parametrize(("count", "base", "expected"), [
    (4, "per_window", "T_wt must have shape (3, 4, 4), got (4, 4, 4)"),
    (3, "still", "a still base needs the covariances of the base's window means (cov_T_wv)"),
])
def test_inputs_it_cannot_take_are_one_line_before_the_solve(
        count: int, base: BaseModel, expected: str) -> None:
    """Three base poses and ``count`` tool poses: the tool's count must be the base's (the
    message names T_wt and both shapes); a still base without its windows' covariances is
    refused, whole. Both before the base's fits are read (none given)."""
    I4 = np.eye(4)
    with pytest.raises(InputError) as caught:
        calibrate_robot(None, None, np.stack([I4] * 3), np.stack([I4] * count),  # type: ignore[arg-type]
                        np.stack([I4] * 3), T_ba=SE3Block("T_ba"), T_et=SE3Block("T_et"),
                        start={}, base=base)
    assert str(caught.value) == expected

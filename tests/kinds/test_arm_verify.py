"""kinds/arm_verify.py's evaluation of new samples under an old ``T_ba``, ``T_et``, in process on
hand-built samples (no solve): the tool poses are made as ``T_wb T_ba T_ae(q) T_et exp(e_i)``
with known errors ``e_i`` (Pinocchio's kinematics and ``exp6``), and the covariance, chi-square,
its range and the summaries are recomputed here with Pinocchio's action matrices, numpy's solve
and scipy's chi-square and F quantiles, independent of the module's own adjoint and gate."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from casadi_calib.kinds import arm_verify
from casadi_calib.kinds.arm_records import ArmArrays
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q

N = 4
TAIL = 0.0005  # the gate's two-sided 99.9 % range


@pytest.fixture(scope="module")
def ur10() -> Any:
    return load_urdf(bundled_urdf("mobile_ur10"))


def _fk(model: Any, q: np.ndarray) -> np.ndarray:
    """``T_ae(q)``: the ee frame in the arm_base frame (Pinocchio's frames directly)."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    a = data.oMf[model.getFrameId("arm_base")]
    e = data.oMf[model.getFrameId("ee")]
    return np.asarray((a.inverse() * e).homogeneous)


def _pose(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(scale * rng.normal(size=6))).homogeneous)


def _entry(T: np.ndarray) -> dict[str, Any]:
    return {"xyz": T[:3, 3].tolist(),
            "quat_xyzw": Rotation.from_matrix(T[:3, :3]).as_quat().tolist()}


def _spd(rng: np.random.Generator, scale: np.ndarray) -> np.ndarray:
    X = rng.normal(size=(6, 6))
    return np.asarray(np.diag(scale) @ (X @ X.T / 6 + np.eye(6)) @ np.diag(scale))


def _ad(T: np.ndarray) -> np.ndarray:
    """Pinocchio's action matrix of T on twists [v; w]."""
    return np.asarray(pin.SE3(T[:3, :3], T[:3, 3]).toActionMatrix())


def _case(ur10: Any, seed: int, base: bool) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    q = np.stack([random_q(ur10, rng) for _ in range(N)])
    T_ba, T_et = _pose(rng), _pose(rng)
    T_wb = np.stack([_pose(rng, 1.0) for _ in range(N)]) if base else None
    e = 1e-3 * rng.normal(size=(N, 6))
    X = np.stack([_fk(ur10, qi) @ T_et for qi in q])
    base_poses = T_wb if T_wb is not None else np.broadcast_to(np.eye(4), (N, 4, 4))
    T_pred = base_poses @ T_ba @ X
    T_wt = np.stack([P @ pin.exp6(pin.Motion(ei)).homogeneous for P, ei in zip(T_pred, e,
                                                                                 strict=True)])
    P_ba = _spd(rng, np.array([1e-4] * 3 + [2e-4] * 3))
    P_et = _spd(rng, np.array([3e-4] * 3 + [1e-4] * 3))
    cross = 0.3 * np.sqrt(np.outer(np.diag(P_ba), np.diag(P_et)))
    return {"q": q, "T_ba": T_ba, "T_et": T_et, "T_wb": T_wb, "e": e, "X": X, "T_wt": T_wt,
            "P_ba": P_ba, "P_et": P_et, "cross": cross}


def _old(c: dict[str, Any], model_error: Any = None, nan: bool = False) -> dict[str, Any]:
    P_et = c["P_et"].copy()
    if nan:  # an undetermined component: counted as 0
        P_et[5, :] = P_et[:, 5] = math.nan
    arm: dict[str, Any] = {"blocks": {"T_ba": {"covariance": c["P_ba"].tolist()},
                                      "T_et": {"covariance": P_et.tolist()}}}
    if model_error is not None:
        arm["model_error"] = model_error
    return {"estimates": {"T_ba": _entry(c["T_ba"]), "T_et": _entry(c["T_et"])},
            "solves": {"arm": arm},
            "cross_covariance": {"arm": {"T_ba|T_et": {"matrix": c["cross"].tolist()}}}}


def _solved(ur10: Any, c: dict[str, Any], e_scale: float, cov_T_wt: Any = None,
            cov_T_wb: Any = None, noise_dof: float = math.inf) -> Any:
    T_wt = c["T_wt"]
    if e_scale != 1.0:
        T_pred = (c["T_wb"] if c["T_wb"] is not None else np.eye(4)) @ c["T_ba"] @ c["X"]
        T_wt = np.stack([P @ pin.exp6(pin.Motion(e_scale * ei)).homogeneous
                         for P, ei in zip(T_pred, c["e"], strict=True)])
    samples = SimpleNamespace(q_a=c["q"], T_wt=T_wt)
    arrays = ArmArrays(samples, c["T_wb"], cov_T_wt, cov_T_wb, noise_dof,  # type: ignore[arg-type]
                       ur10)
    robot = SimpleNamespace(ee="ee", arm_base="arm_base")
    spec = SimpleNamespace(robot=robot, noise=SimpleNamespace(sigma_position=1e-3,
                                                              sigma_rotation=2e-3))
    return SimpleNamespace(spec=spec, arrays={"arm": arrays})


def _expected(c: dict[str, Any], e: np.ndarray, S: np.ndarray, nan: bool = False
              ) -> tuple[float, np.ndarray]:
    """chi2 and the stacked covariance C = blockdiag(S_i) + J P J^T, J_i = -[Ad(X_i^-1), I]."""
    P = np.zeros((12, 12))
    P[:6, :6], P[6:, 6:] = c["P_ba"], c["P_et"]
    P[:6, 6:], P[6:, :6] = c["cross"], c["cross"].T
    if nan:
        P[11, 6:] = P[6:, 11] = 0.0
    J = np.vstack([-np.hstack([_ad(np.linalg.inv(Xi)), np.eye(6)]) for Xi in c["X"]])
    C = J @ P @ J.T
    for i in range(N):
        C[6 * i:6 * i + 6, 6 * i:6 * i + 6] += S[i]
    ef = e.ravel()
    return float(ef @ np.linalg.solve(C, ef)), C


def test_the_file_s_sigmas_weight_the_errors_under_the_old_calibration(ur10: Any) -> None:
    """No base, the file's sigmas (1 mm, 2 mrad): each error is the ``e_i`` the tool poses were
    made with (to rounding, 1e-10), chi2 is numpy's ``e^T C^-1 e`` (relative 1e-9: a solve of a
    24 x 24 of condition ~1e3), the range scipy's chi-square(24) 99.9 % quantiles, the status
    follows chi2 below, inside and above it (the errors scaled to chi2 = dof, the range's middle,
    and that by 0.01 and 30), the summaries
    are the errors' RMS and the blocks' traces by hand; an undetermined (NaN) entry of the old
    covariance counts as 0."""
    c = _case(ur10, 1, base=False)
    S = np.broadcast_to(np.diag([1e-6] * 3 + [4e-6] * 3), (N, 6, 6))
    lo, hi = stats.chi2.ppf(TAIL, 6 * N), stats.chi2.ppf(1 - TAIL, 6 * N)
    seen = set()
    middle = math.sqrt(6 * N / _expected(c, c["e"], S, nan=True)[0])  # chi2 = dof
    for scale in (0.01 * middle, middle, 30.0 * middle):
        e = scale * c["e"]
        got = arm_verify.evaluate(_solved(ur10, c, scale), _old(c, nan=True))
        chi2, C = _expected(c, e, S, nan=True)
        np.testing.assert_allclose(got["per_sample"]["error"], e, rtol=0, atol=1e-10 * scale)
        assert got["chi2"] == pytest.approx(chi2, rel=1e-9)
        assert (got["dof"], got["samples"], got["noise_dof"]) == (6 * N, N, None)
        assert got["range"] == pytest.approx([lo, hi], rel=1e-6)
        status = "above" if chi2 > hi else "below" if chi2 < lo else "inside"
        assert got["status"] == status and got["available"] is True
        assert got["method"] == ("the new samples predicted by the old T_ba, T_et "
                                 "(kinds/arm_verify.py)")
        seen.add(status)
        pos, rot = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
        np.testing.assert_allclose(got["per_sample"]["position_mm"], 1e3 * pos, rtol=1e-9)
        np.testing.assert_allclose(got["per_sample"]["rotation_deg"], np.degrees(rot),
                                   rtol=1e-9)
        assert got["rms_mm"] == pytest.approx(1e3 * math.sqrt(np.mean(pos**2)), rel=1e-9)
        assert got["rms_deg"] == pytest.approx(math.degrees(math.sqrt(np.mean(rot**2))),
                                               rel=1e-9)
        blocks = [C[6 * i:6 * i + 6, 6 * i:6 * i + 6] for i in range(N)]
        assert got["expected_mm"] == pytest.approx(
            1e3 * math.sqrt(np.mean([np.trace(b[:3, :3]) for b in blocks])), rel=1e-12)
        assert got["expected_deg"] == pytest.approx(
            math.degrees(math.sqrt(np.mean([np.trace(b[3:, 3:]) for b in blocks]))), rel=1e-12)
        assert got["model_error"] is None
    assert seen == {"below", "inside", "above"}


def test_measured_covariances_a_base_and_an_old_unmodelled_error(ur10: Any) -> None:
    """A base (its poses and covariances), the tool's measured covariances, 40 degrees of
    freedom of the noise estimate and an old unmodelled error given rad first: each sample's
    ``S_i = S_t + Ad(A^-1) S_b Ad(A^-1)^T + diag(p^2 I, r^2 I)`` with ``A = T_wb^-1 T_wt``
    (Pinocchio's action matrix), the range ``dof F(dof, 40)``'s 99.9 % quantiles (scipy)."""
    c = _case(ur10, 2, base=True)
    rng = np.random.default_rng(9)
    S_t = np.stack([_spd(rng, np.array([5e-4] * 3 + [1e-3] * 3)) for _ in range(N)])
    S_b = np.stack([_spd(rng, np.array([2e-4] * 3 + [5e-4] * 3)) for _ in range(N)])
    p, r = 7e-4, 3e-3
    old = _old(c, model_error={"tool": {"names": ["rotation", "position"],
                                        "units": ["rad", "m"], "sigma": [r, p]}})
    got = arm_verify.evaluate(_solved(ur10, c, 1.0, S_t, S_b, 40.0), old)
    A_inv = [np.linalg.inv(np.linalg.inv(Tb) @ Tt) for Tb, Tt in zip(c["T_wb"], c["T_wt"],
                                                                     strict=True)]
    S = np.stack([S_t[i] + _ad(A_inv[i]) @ S_b[i] @ _ad(A_inv[i]).T
                  + np.diag([p**2] * 3 + [r**2] * 3) for i in range(N)])
    chi2, _ = _expected(c, c["e"], S)
    np.testing.assert_allclose(got["per_sample"]["error"], c["e"], rtol=0, atol=1e-10)
    assert got["chi2"] == pytest.approx(chi2, rel=1e-9)
    dof = 6 * N
    assert got["range"] == pytest.approx([dof * stats.f.ppf(TAIL, dof, 40),
                                          dof * stats.f.ppf(1 - TAIL, dof, 40)], rel=1e-6)
    assert got["noise_dof"] == 40.0
    assert got["model_error"] == {"position_m": p, "rotation_rad": r}


def test_the_old_unmodelled_error_and_covariance_as_result_json_gives_them() -> None:
    """units default to (m, rad); no sigma, or no tool entry: none; the covariance's blocks,
    their cross-covariance (and its transpose), zeros where result.json has none."""
    assert arm_verify.model_error({"solves": {"arm": {"model_error": {"tool": {
        "sigma": [1e-3, 2e-3]}}}}}) == (1e-3, 2e-3)
    # a sigma without a unit is not used, nor is a missing one an error
    assert arm_verify.model_error({"solves": {"arm": {"model_error": {"tool": {
        "units": ["m"], "sigma": [1e-3, 5e-3]}}}}}) == (1e-3, 0.0)
    assert arm_verify.model_error({"solves": {"arm": {"model_error": {"tool": {
        "units": ["rad", "m"], "sigma": [2e-3]}}}}}) == (0.0, 2e-3)
    assert arm_verify.model_error({"solves": {"arm": {"model_error": {"tool": {
        "units": ["m", "rad"]}}}}}) is None
    assert arm_verify.model_error({"solves": {"arm": {"model_error": {"tool": 1.0}}}}) is None
    assert arm_verify.model_error({"solves": {"arm": {"model_error": 1.0}}}) is None
    assert arm_verify.model_error({}) is None
    np.testing.assert_array_equal(arm_verify.old_covariance({}), np.zeros((12, 12)))
    X = np.arange(36.0).reshape(6, 6)
    only_et = arm_verify.old_covariance({
        "solves": {"arm": {"blocks": {"T_et": {"covariance": np.eye(6).tolist()}}}},
        "cross_covariance": {"arm": {"T_ba|T_et": {"matrix": X.tolist()}}}})
    want = np.zeros((12, 12))
    want[6:, 6:] = np.eye(6)
    want[:6, 6:], want[6:, :6] = X, X.T
    np.testing.assert_array_equal(only_et, want)


def test_without_the_old_frames_or_the_samples_there_is_no_evaluation(ur10: Any) -> None:
    c = _case(ur10, 3, base=False)
    solved = _solved(ur10, c, 1.0)
    for estimates in ({"T_ba": 1, "T_et": 1, "dq": 1}, {"T_ba": 1, "T_et": 1, "placements": 1},
                      {"T_ba": 1}, {"T_et": 1}):
        got = arm_verify.evaluate(solved, {"estimates": estimates})
        assert got == {"available": False, "reason": "(the old result estimated the arm's "
                       "geometry or lacks T_ba, T_et: compared by its frames)"}
    point = SimpleNamespace(spec=solved.spec, arrays={"arm": object()})
    assert arm_verify.evaluate(point, _old(c)) == {
        "available": False,
        "reason": "(a tracked point: compared by T_ba and the markers' offsets only)"}

"""calibrations/arm_point.py on noise-free marker positions of small URDF arms (cheap): the
truth is recovered exactly, the covariance is Gauss-Newton's ``(sum J^T S^-1 J + P)^-1`` with
``J`` the central-difference Jacobian of ``T_ba exp(xi) T_ae(q) r_e_me - T_wb^-1 r_w_mw`` and
``P`` the marker prior, and the forward kinematics are Pinocchio's."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from casadi_calib.calibrations import arm_point as ap
from casadi_calib.calibrations import arm_point_kinematics as pk
from casadi_calib.calibrations.arm_kinematics import JointFreedom
from casadi_calib.engine.parameters import Prior, SE3Block, VectorBlock
from casadi_calib.engine.residuals import Loss
from casadi_calib.errors import FitQualityWarning, GaugeWarning, IdentifiabilityWarning, InputError
from casadi_calib.robot.model import load_urdf_string

H = 1e-6
SIGMA = 5e-4


def _urdf(joints: list[tuple[str, str, str]]) -> str:
    """A chain root -> base_link -> ... -> ee; each joint (type, axis, origin xyz). The arm's
    base {a} is base_link, 0.4 m and 0.3 rad away from the model's root."""
    links = ["base_link", *(f"l{k}" for k in range(len(joints))), "ee"]
    parts = ['<link name="root"/>', *(f'<link name="{n}"/>' for n in links)]
    parts.append('<joint name="mount" type="fixed"><parent link="root"/><child link="base_link"/>'
                 '<origin xyz="0.4 0 0.1" rpy="0 0 0.3"/></joint>')
    for k, (kind, axis, xyz) in enumerate(joints):
        limit = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
        parts.append(f'<joint name="j{k}" type="{kind}"><parent link="{links[k]}"/>'
                     f'<child link="{links[k + 1]}"/><origin xyz="{xyz}" rpy="0 0 0"/>'
                     f'<axis xyz="{axis}"/>{limit}</joint>')
    parts.append(f'<joint name="ee_joint" type="fixed"><parent link="{links[-2]}"/>'
                 '<child link="ee"/><origin xyz="0.1 0 0.05" rpy="0 0 0"/></joint>')
    return f'<robot name="t">{"".join(parts)}</robot>'


ROTATING = _urdf([("revolute", "0 0 1", "0 0 0.1"), ("revolute", "0 1 0", "0 0 0.3"),
                  ("revolute", "1 0 0", "0.2 0 0")])
TRANSLATING = _urdf([("prismatic", "1 0 0", "0 0 0"), ("prismatic", "0 1 0", "0 0 0"),
                     ("prismatic", "0 0 1", "0 0 0")])


def _exp(xi: np.ndarray) -> np.ndarray:
    return np.asarray(pin.exp6(pin.Motion(np.asarray(xi, float))).homogeneous)


T_BA = _exp(np.array([0.3, -0.1, 0.7, 0.1, -0.2, 1.2]))
R_E_ME = np.array([0.02, -0.03, 0.11])


def _fk(model: Any, q: np.ndarray) -> np.ndarray:
    """T_ae(q): ee in base_link."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    a, e = data.oMf[model.getFrameId("base_link")], data.oMf[model.getFrameId("ee")]
    return np.asarray((a.inverse() * e).homogeneous)


def _samples(model: Any, n: int, seed: int, base: bool) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.2, 1.2, (n, model.nv))
    T_wb = (np.stack([_exp(np.r_[rng.uniform(-2, 2, 2), 0, 0, 0, rng.uniform(-3, 3)])
                      for _ in range(n)]) if base else np.broadcast_to(np.eye(4), (n, 4, 4)))
    r_w = np.stack([(T_wb[i] @ T_BA @ _fk(model, q[i]) @ np.r_[R_E_ME, 1.0])[:3]
                    for i in range(n)])
    return q, T_wb, r_w


@pytest.fixture(scope="module")
def rotating() -> Any:
    return load_urdf_string(ROTATING)


def _solve(cal: ap.PointCalibrator, *args: Any, **kwargs: Any) -> ap.PointCalibration:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitQualityWarning)  # noise-free: chi2 = 0
        return cal.solve(*args, **kwargs)


def _gauss_newton(model: Any, q: np.ndarray, T_wb: np.ndarray, r_w: np.ndarray,
                  cov: np.ndarray) -> np.ndarray:
    """(9, 9) covariance of (xi_ba [v; w], r_e_me), marker prior 1 m on r_e_me."""
    info = np.diag([0.0] * 6 + [1.0] * 3)
    for i in range(len(q)):
        T_ae = _fk(model, q[i])
        p = (np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1.0])[:3]

        def r(x: np.ndarray, T_ae: np.ndarray = T_ae, p: np.ndarray = p) -> np.ndarray:
            return (T_BA @ _exp(x[:6]) @ T_ae @ np.r_[R_E_ME + x[6:], 1.0])[:3] - p

        J = np.column_stack([(r(H * e) - r(-H * e)) / (2 * H) for e in np.eye(9)])
        info += J.T @ np.linalg.inv(cov[i]) @ J
    return np.asarray(np.linalg.inv(info))


def test_point_covariance_is_the_jacobian_of_the_measured_point() -> None:
    """p = T_wb^-1 r_w_mw: d p / d r_w_mw = C_wb^T and d p / d xi_b by central differences."""
    rng = np.random.default_rng(0)
    n = 3
    T_wb = np.stack([_exp(rng.normal(size=6)) for _ in range(n)])
    r_w = rng.normal(size=(n, 3))
    p_b = np.stack([(np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1.0])[:3] for i in range(n)])
    A = rng.normal(size=(n, 3, 3)) * 1e-3
    S_m = A @ A.transpose(0, 2, 1)
    B = rng.normal(size=(n, 6, 6)) * 1e-3
    S_b = B @ B.transpose(0, 2, 1)
    expected = []
    for i in range(n):
        def p(xi: np.ndarray, i: int = i) -> np.ndarray:
            return (np.linalg.inv(T_wb[i] @ _exp(xi)) @ np.r_[r_w[i], 1.0])[:3]

        J_b = np.column_stack([(p(H * e) - p(-H * e)) / (2 * H) for e in np.eye(6)])
        C = T_wb[i, :3, :3]
        expected.append(C.T @ S_m[i] @ C + J_b @ S_b[i] @ J_b.T)
    out = ap.point_covariance(T_wb, p_b, S_m, S_b)
    np.testing.assert_allclose(out, np.stack(expected), rtol=1e-6, atol=1e-15)
    alone = ap.point_covariance(T_wb, p_b, S_m, None)
    np.testing.assert_allclose(alone, T_wb[:, :3, :3].transpose(0, 2, 1) @ S_m @ T_wb[:, :3, :3],
                               rtol=1e-12, atol=1e-20)


def test_fk_poses_are_pinocchios(rotating: Any) -> None:
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee")
    q = np.array([[0.1, -0.5, 0.9], [1.0, 0.2, -0.3]])
    out = cal.fk_poses(q)
    for i in range(2):
        np.testing.assert_allclose(out[i], _fk(rotating, q[i]), atol=1e-12)
    np.testing.assert_allclose(cal.fk_poses(q[0]), _fk(rotating, q[0])[None], atol=1e-12)


@pytest.mark.parametrize("base", [False, True])
def test_point_calibration_is_exact_and_its_covariance_gauss_newton(rotating: Any,
                                                                    base: bool) -> None:
    q, T_wb, r_w = _samples(rotating, 25, 1, base)
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee")
    start = cal.start(q, np.stack([(np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1])[:3]
                                   for i in range(len(q))]))
    # a start: the alternation converges (to 2e-5 here after START_ROUNDS), not exactly
    np.testing.assert_allclose(start["T_ba"], T_BA, atol=1e-3)
    np.testing.assert_allclose(start["r_e_me"], R_E_ME, atol=1e-3)
    out = _solve(cal, q, r_w, T_wb=T_wb if base else None)
    # exact but for the prior's pull towards r_e_me = 0: about |r_e_me| sigma^2 / (N 1 m^2)
    # = 1e-9 m
    np.testing.assert_allclose(out.T_ba, T_BA, atol=1e-7)
    np.testing.assert_allclose(out.r_e_me, R_E_ME, atol=1e-7)
    expected = _gauss_newton(rotating, q, T_wb, r_w, np.broadcast_to(SIGMA**2 * np.eye(3),
                                                                     (len(q), 3, 3)))
    np.testing.assert_allclose(out.result["T_ba"].covariance, expected[:6, :6], rtol=1e-4,
                               atol=1e-6 * SIGMA**2)
    np.testing.assert_allclose(out.result["r_e_me"].covariance, expected[6:, 6:], rtol=1e-4,
                               atol=1e-6 * SIGMA**2)
    # a given marker covariance (and the base's) replaces the sigma
    rng = np.random.default_rng(2)
    S_m = np.stack([np.diag(rng.uniform(0.5, 2.0, 3)) * 1e-6 for _ in q])
    S_b = np.stack([np.diag(rng.uniform(0.5, 2.0, 6)) * 1e-6 for _ in q])
    given = _solve(cal, q, r_w, T_wb=T_wb, cov_m=S_m, cov_T_wb=S_b if base else None)
    p_b = np.stack([(np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1])[:3] for i in range(len(q))])
    cov = ap.point_covariance(T_wb, p_b, S_m, S_b if base else None)  # checked above
    expected = _gauss_newton(rotating, q, T_wb, r_w, cov)
    np.testing.assert_allclose(given.result["r_e_me"].covariance, expected[6:, 6:], rtol=1e-4,
                               atol=1e-6 * SIGMA**2)


def test_sigma_nominal_block_and_loss(rotating: Any) -> None:
    q, _, r_w = _samples(rotating, 20, 3, False)
    base = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee"), q, r_w)
    double = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", sigma=2 * SIGMA),
                    q, r_w)
    # the 1 m prior is negligible beside 0.5 mm per sample: the std doubles
    np.testing.assert_allclose(double.result["T_ba"].std, 2 * base.result["T_ba"].std, rtol=1e-4)
    # a block with a prior keeps its nominal (the start is only the initial value)
    block = SE3Block("T_ba", T_BA, prior=Prior(sigma=[1e-3] * 6))
    held = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", T_ba=block), q, r_w)
    np.testing.assert_allclose(held.T_ba, T_BA, atol=1e-7)
    assert np.all(held.result["T_ba"].std < base.result["T_ba"].std)
    # a plain 4x4 nominal is a free block: the closed-form start replaces it
    far = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee",
                                    T_ba=_exp(np.r_[1.0, 1.0, 1.0, 2.0, 0.0, 0.0])), q, r_w)
    np.testing.assert_allclose(far.T_ba, T_BA, atol=1e-7)
    # an outlier: a robust loss keeps the others' answer
    bad = r_w.copy()
    bad[4] += [0.05, 0.0, 0.0]
    plain = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee"), q, bad,
                   gate="off")
    robust = _solve(ap.PointCalibrator(rotating, arm_base="base_link", ee="ee",
                                       loss=Loss("huber", 1.0)), q, bad, gate="off")
    worst = plain.result.worst_samples[0]
    assert worst.index == 4 and worst.units == ("m", "m", "m")
    assert [name for name, _ in worst.residual] == ["x", "y", "z"]
    assert (np.linalg.norm(robust.r_e_me - R_E_ME)
            < 0.2 * np.linalg.norm(plain.r_e_me - R_E_ME))


def test_the_default_gate_is_two_sided(rotating: Any) -> None:
    q, _, r_w = _samples(rotating, 12, 4, False)
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee")
    with pytest.warns(FitQualityWarning, match="below its 99.9 % range"):
        cal.solve(q, r_w)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)
        cal.solve(q, r_w, gate="upper")


def test_a_translating_tool_leaves_the_marker_to_its_prior() -> None:
    """C_ae constant: r_e_me trades with r_ba along three directions, so its std is the
    prior's, MARKER_PRIOR = 1 m, and the engine names it."""
    model = load_urdf_string(TRANSLATING)
    q, _, r_w = _samples(model, 12, 5, False)
    cal = ap.PointCalibrator(model, arm_base="base_link", ee="ee")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = cal.solve(q, r_w)
    assert any(w.category is IdentifiabilityWarning and "r_e_me" in str(w.message)
               for w in caught)
    np.testing.assert_allclose(out.result["r_e_me"].std, 1.0, rtol=1e-6)
    np.testing.assert_allclose(out.T_ba[:3, :3] @ out.r_e_me + out.T_ba[:3, 3],
                               T_BA[:3, :3] @ R_E_ME + T_BA[:3, 3], atol=1e-7)


def test_bad_shapes_name_the_coordinates(rotating: Any) -> None:
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee")
    with pytest.raises(InputError, match=r"^q must be \(N, 3\) \(j0, j1, j2\) and r_w_mw \(N, 3\); "
                                         r"got \(4, 2\) and \(4, 3\)$"):
        cal.solve(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(InputError, match=r"got \(4, 3\) and \(3, 3\)"):
        cal.solve(np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"got \(3,\) and \(1, 3\)"):
        cal.solve(np.zeros(3), np.zeros((1, 3)))


def test_the_residual_jacobian_is_the_central_difference(rotating: Any) -> None:
    """PointCalibrator.jacobian (the REML's leverage) against central differences of the
    module docstring's residual in T_ba's right perturbation and r_e_me."""
    q, T_wb, r_w = _samples(rotating, 6, 3, True)
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee")
    result = _solve(cal, q, r_w, T_wb=T_wb, gate="off").result
    J = cal.jacobian(result, q)
    T0, r0 = result["T_ba"].value, np.asarray(result["r_e_me"].value).ravel()

    def residual(T: np.ndarray, r: np.ndarray) -> np.ndarray:
        return np.stack([(T @ _fk(rotating, q[i]) @ np.r_[r, 1.0])[:3]
                         - (np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1.0])[:3]
                         for i in range(len(q))])

    columns = []
    for k in range(9):
        d = np.zeros(9)
        d[k] = H
        plus = residual(T0 @ _exp(d[:6]), r0 + d[6:])
        minus = residual(T0 @ _exp(-d[:6]), r0 - d[6:])
        columns.append((plus - minus) / (2 * H))
    np.testing.assert_allclose(J, np.stack(columns, axis=2), atol=1e-7)


@pytest.mark.slow  # 30 recordings, each solved 3-5 times by the REML iteration: 3-6 s
def test_an_unmodelled_position_error_is_estimated(rotating: Any) -> None:
    """Issue 28, point measurements: a marker error of 2 mm per axis and sample on top of
    0.5 mm of mocap noise, estimated by REML over 30 seeded recordings of 40 samples: the mean
    variance within 4 Monte Carlo sigma (``sqrt(2 / (3 n - 9) / 30)`` relative) of the truth,
    and the NEES of T_ba and r_e_me inside chi-square(9 x 30)'s 99.9 % band."""
    from tests.stats import variance_ratio_band

    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", sigma=SIGMA)
    draws, n, error = 30, 40, 2e-3
    s2, nees = [], 0.0
    for seed in range(draws):
        q, T_wb, r_w = _samples(rotating, n, 200 + seed, True)
        rng = np.random.default_rng(300 + seed)
        noisy = r_w + rng.normal(scale=np.hypot(SIGMA, error), size=r_w.shape)
        c = _solve(cal, q, noisy, T_wb=T_wb, model_error="estimate")
        assert c.model_error is not None and c.model_error.converged
        assert c.result.status == "ok", c.result.messages
        s2.append(float(c.model_error.sigma[0]) ** 2)
        z = np.r_[np.asarray(pin.log6(pin.SE3(np.linalg.inv(T_BA) @ c.T_ba)).vector),
                  c.r_e_me - R_E_ME]
        assert len(c.result.labels) == 9  # T_ba's six, then r_e_me's three: z's order
        nees += float(z @ np.linalg.solve(c.result.covariance, z))
    rel = 4 * np.sqrt(2 / (3 * n - 9) / draws)
    assert abs(np.mean(s2) / error**2 - 1) < rel, (np.mean(s2), error**2, rel)
    lo, hi = variance_ratio_band(9 * draws)
    assert lo < nees / (9 * draws) < hi, (nees / (9 * draws), lo, hi)


CLUSTER = np.array([[0.04, 0.0, 0.12], [-0.03, 0.05, 0.14], [-0.02, -0.06, 0.10]])


def _cluster(model: Any, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """n configurations, each seeing the three markers of CLUSTER (noise-free), grouped by
    marker: q (3n, nv), T_wb (3n, 4, 4), r_w (3n, 3), marker (3n,)."""
    q, T_wb, _ = _samples(model, n, seed, True)
    marker = np.repeat(np.arange(3), n)
    Q, B = np.tile(q, (3, 1)), np.tile(T_wb, (3, 1, 1))
    r_w = np.stack([(B[i] @ T_BA @ _fk(model, Q[i]) @ np.r_[CLUSTER[marker[i]], 1.0])[:3]
                    for i in range(len(Q))])
    return Q, B, r_w, marker


def test_a_marker_cluster_is_exact_with_one_offset_per_marker(rotating: Any) -> None:
    """Three markers, one T_ba: each offset recovered (to the prior's pull, 1e-9 m) and the
    covariance Gauss-Newton's with the central-difference Jacobian of each sample's marker's
    residual (the other markers' columns zero), the three 1 m priors added."""
    q, T_wb, r_w, marker = _cluster(rotating, 12, 7)
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee",
                             markers=("tool/a", "b", "c"))
    assert cal.offsets == ("r_e_tool_a", "r_e_b", "r_e_c")
    out = _solve(cal, q, r_w, T_wb=T_wb, marker=marker)
    np.testing.assert_allclose(out.T_ba, T_BA, atol=1e-7)
    np.testing.assert_allclose(out.offsets, CLUSTER, atol=1e-7)
    np.testing.assert_allclose(out.r_e_me, CLUSTER[0], atol=1e-7)
    info = np.diag([0.0] * 6 + [1.0] * 9)
    for i in range(len(q)):
        k = marker[i]
        T_ae, p = _fk(rotating, q[i]), (np.linalg.inv(T_wb[i]) @ np.r_[r_w[i], 1.0])[:3]

        def r(x: np.ndarray, T_ae: np.ndarray = T_ae, p: np.ndarray = p, k: int = k
              ) -> np.ndarray:
            offsets = CLUSTER + x[6:].reshape(3, 3)
            return (T_BA @ _exp(x[:6]) @ T_ae @ np.r_[offsets[k], 1.0])[:3] - p

        J = np.column_stack([(r(H * e) - r(-H * e)) / (2 * H) for e in np.eye(15)])
        info += J.T @ J / SIGMA**2
    expected = np.linalg.inv(info)
    labels = list(out.result.labels)
    assert labels[6:] == [f"{b}.{c}" for b in cal.offsets for c in "xyz"]
    np.testing.assert_allclose(out.result.covariance, expected, rtol=1e-4,
                               atol=1e-6 * SIGMA**2)
    # the prediction's Jacobian (the held-out validation's) is the same central difference
    _, J_pred, names = cal.point_jacobian(out.T_ba, out.offsets, q[:4], marker[:4])
    assert names == labels
    T_ae = _fk(rotating, q[0])
    columns = []
    for e in np.eye(15):
        def point(x: np.ndarray) -> np.ndarray:
            return (T_BA @ _exp(x[:6]) @ T_ae @ np.r_[(CLUSTER + x[6:].reshape(3, 3))[0],
                                                       1.0])[:3]
        columns.append((point(H * e) - point(-H * e)) / (2 * H))
    np.testing.assert_allclose(J_pred[0], np.column_stack(columns), atol=1e-7)


def test_a_cluster_needs_each_samples_marker(rotating: Any) -> None:
    q, T_wb, r_w, marker = _cluster(rotating, 4, 8)
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", markers=("a", "b", "c"))
    with pytest.raises(InputError, match=r"3 markers: give each sample's marker index"):
        cal.solve(q, r_w, T_wb=T_wb)
    with pytest.raises(InputError, match=r"marker must be \(N,\) = \(12,\) indices in 0\.\.2"):
        cal.solve(q, r_w, T_wb=T_wb, marker=marker + 1)
    with pytest.raises(InputError, match=r"same block name"):
        ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", markers=("a/b", "a_b"))
    # motion samples: each marker's stamps one series after the other, far apart
    stamps = np.tile(np.arange(4) * 0.01, 3)
    np.testing.assert_allclose(ap._series(stamps, marker),
                               np.r_[stamps[:4], 10.03 + stamps[:4], 20.06 + stamps[:4]])
    with pytest.raises(InputError, match="group the samples by marker"):
        ap._series(stamps, marker[::-1].copy())


def _moved_point(model: Any, q: np.ndarray, x: np.ndarray, joints: list[str],
                 placements: bool) -> np.ndarray:
    """Pinocchio's marker point of a copy of the model: x = [xi_ba (6), the three CLUSTER
    offsets' changes (9), dq (3), then per joint the right perturbation of its placement (6,
    placements only)]; the marker k = x's ``k`` entry appended last (an index)."""
    m = pin.Model(model)
    if placements:
        for j, name in enumerate(joints):
            jid = m.getJointId(name)
            m.jointPlacements[jid] = m.jointPlacements[jid] * pin.exp6(
                pin.Motion(x[18 + 6 * j: 24 + 6 * j]))
    d = m.createData()
    pin.framesForwardKinematics(m, d, q + x[15:18])
    T_ae = (d.oMf[m.getFrameId("base_link")].inverse() * d.oMf[m.getFrameId("ee")]).homogeneous
    k = int(x[-1])
    r_e = CLUSTER[k] + x[6 + 3 * k: 9 + 3 * k]
    return np.asarray((T_BA @ _exp(x[:6]) @ T_ae @ np.r_[r_e, 1.0])[:3])


@pytest.mark.parametrize("kinematics", ["offsets", "placements"])
def test_point_kinematics_hold_what_the_frames_absorb(
    rotating: Any, kinematics: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Points with the arm's geometry (issue 27): the reduction holds as many parameters as
    the central-difference Jacobian of Pinocchio's marker points (three markers, 12 random
    configurations, every T_ba, offset, dq and placement component) lacks in rank; the held
    offsets are the hand-derived gauges (j0 turns about z at the base: T_ba.rz; j2 is the
    last joint: the markers' offsets turn with it); the retained parameters are recovered from
    noise-free points with a true dq.j1 of 0.01 rad, and the covariance is Gauss-Newton's."""
    # CasADi's virtual machine: compiling this test's own functions to C would be most of its
    # time; the compiled path is tested against the VM to 1e-12 (tests/engine/native/)
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    joints = ["j0", "j1", "j2"]
    width = 18 + (18 if kinematics == "placements" else 0)
    rng = np.random.default_rng(11)
    Q = rng.uniform(-1.5, 1.5, (12, 3))
    rows = []
    for qi in Q:
        for k in range(3):
            def f(x: np.ndarray, qi: np.ndarray = qi, k: int = k) -> np.ndarray:
                return _moved_point(rotating, qi, np.r_[x, k], joints,
                                    kinematics == "placements")
            rows.append(np.column_stack([(f(H * e) - f(-H * e)) / (2 * H)
                                         for e in np.eye(width)]))
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    rank = int(np.sum(s > 1e-6 * s[0]))
    cal = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", markers=("a", "b", "c"),
                             kinematics=kinematics)  # type: ignore[arg-type]
    assert len(cal.reduction.retained) == rank and len(cal.reduction.held) == width - rank
    if kinematics == "offsets":
        assert cal.held_offsets == ("j0", "j2")
    n = 20
    q = rng.uniform(-1.2, 1.2, (n, 3))
    marker = np.repeat(np.arange(3), n)
    Q3 = np.tile(q, (3, 1))
    truth = np.zeros(width)
    truth[16] = 0.01  # dq.j1
    r_w = np.stack([_moved_point(rotating, Q3[i], np.r_[truth, marker[i]], joints,
                                 kinematics == "placements") for i in range(len(Q3))])
    with pytest.warns(GaugeWarning, match=r"dq\.j0, .*dq\.j2"):
        out = _solve(cal, Q3, r_w, marker=marker, gate="off")
    if kinematics == "offsets":
        assert out.joint_offsets is not None
        np.testing.assert_allclose(out.joint_offsets, [0.0, 0.01, 0.0], atol=1e-7)
        np.testing.assert_allclose(out.T_ba, T_BA, atol=1e-7)
        np.testing.assert_allclose(out.offsets, CLUSTER, atol=1e-7)
    else:
        assert set(out.placements) == set(joints)
    # Gauss-Newton's covariance of the retained components, the Jacobian's columns by
    # central differences of Pinocchio's points at the solution (the truth: noise-free)
    labels = list(out.result.labels)
    order = ([f"T_ba.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")]
             + [f"{b}.{c}" for b in cal.offsets for c in "xyz"]
             + [f"dq.{j}" for j in joints]
             + [f"P_{j}.{c}" for j in joints for c in ("x", "y", "z", "rx", "ry", "rz")])
    keep = [order.index(label) for label in labels]
    if kinematics == "offsets":
        info = np.zeros((len(keep), len(keep)))
        for i in range(len(Q3)):
            def g(x: np.ndarray, i: int = i) -> np.ndarray:
                return _moved_point(rotating, Q3[i], np.r_[x, marker[i]], joints, False)
            J = np.column_stack([(g(truth + H * e) - g(truth - H * e)) / (2 * H)
                                 for e in np.eye(width)])[:, keep]
            info += J.T @ J / SIGMA**2
        info[6:15, 6:15] += np.eye(9)  # the markers' 1 m priors
        np.testing.assert_allclose(out.result.covariance, np.linalg.inv(info), rtol=1e-4,
                                   atol=1e-6 * SIGMA**2)


@pytest.mark.parametrize("arm_base, ee", [("base_link", "ee"), ("ee", "base_link")])
def test_point_function_is_pinocchios_point_and_its_central_difference(
    rotating: Any, arm_base: str, ee: str
) -> None:
    """``point_function`` (with ``evaluate``) against Pinocchio: the point ``T_ba exp(xi)
    T_ae(q + dq) [r_e + dr; 1]`` with ``T_ae = oMf(a)^-1 oMf(e)`` at offsets dq, and its
    derivative by ``(xi, dr, dq)`` by central differences (step 1e-6: truncation ~1e-12,
    rounding ~1e-10, so 1e-8 absolute). The arm upside down ({a} = ee, {e} = base_link) has
    every joint on {a}'s side, so it takes the model's forward kinematics instead of the
    closed-form chain."""
    blocks = [SE3Block("T_ba", T_BA), VectorBlock("r_e_me", np.zeros(3), names=("x", "y", "z")),
              *pk.blocks_of(rotating, arm_base, ee, "offsets", None)[0]]
    assert [b.name for b in blocks] == ["T_ba", "r_e_me", "dq"]
    function = pk.point_function(rotating, arm_base, ee, blocks, ["r_e_me"], [])
    dq = np.array([0.01, -0.02, 0.03])
    Q = np.array([[0.1, -0.5, 0.9], [1.0, 0.2, -0.3]])
    p, J = pk.evaluate(function, blocks, {"T_ba": T_BA, "r_e_me": R_E_ME, "dq": dq}, Q,
                       np.zeros(2, int), 1)
    assert pk.full_labels(blocks)[-3:] == ["dq.j0", "dq.j1", "dq.j2"]

    def point(q: np.ndarray, x: np.ndarray) -> np.ndarray:
        data = rotating.createData()
        pin.framesForwardKinematics(rotating, data, q + dq + x[9:12])
        T_ae = (data.oMf[rotating.getFrameId(arm_base)].inverse()
                * data.oMf[rotating.getFrameId(ee)]).homogeneous
        return np.asarray((T_BA @ _exp(x[:6]) @ T_ae @ np.r_[R_E_ME + x[6:9], 1.0])[:3])

    for i, q in enumerate(Q):
        np.testing.assert_allclose(p[i], point(q, np.zeros(12)), atol=1e-12)
        columns = [(point(q, H * e) - point(q, -H * e)) / (2 * H) for e in np.eye(12)]
        np.testing.assert_allclose(J[i], np.column_stack(columns), atol=1e-8)


def test_a_joint_prior_keeps_its_offset_from_the_gauges(rotating: Any) -> None:
    """``[parameters.joints]`` priors: j0's offset is a gauge of the points (it turns about z
    at the base, as T_ba.rz does) unless a prior keeps it; j1 and j2 have none, so j2 (the
    last joint, the markers turn with it) is still held and j1 (identifiable) is not."""
    # without the prior, j0 and j2 are held (test_point_kinematics_hold_what_the_frames_absorb)
    kept = ap.PointCalibrator(rotating, arm_base="base_link", ee="ee", markers=("a", "b", "c"),
                              kinematics="offsets",
                              joints={"j0": JointFreedom(prior_sigma={"dq": 0.01})})
    assert kept.held_offsets == ("j2",)
    assert "dq.j0" in kept.reduction.retained and "dq.j1" in kept.reduction.retained

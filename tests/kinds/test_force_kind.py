"""kinds/force.py in process on the bundled force recording (three windows with the 2 kg mass
hanging, at one arm configuration): the tilt against the simulator's truth within its sigma,
in rad, and the same tilt found by an independent least-squares fit (scipy) of the window
means; the headline in deg, the frames, the force noise record in N against the simulated
sensor's, the leave-one-window-out errors as the same independent fits predict them; a
nominal ``sensor_rpy`` with the recording as its own separate validation recording; the
engine problem ``export`` writes; the example text and the refused ``bias`` in tilt mode."""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.errors import SpecError
from casadi_calib.kinds import force
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
RECORDING = json.loads((PROBLEMS / "recordings" / "force.truth.json").read_text())
"""The simulator's truth of force.bag: the sensor's orientation C_bf, the mass, the windows."""
TILT = json.loads((PROBLEMS / "force.truth.json").read_text())["expected"]["tilt"]
"""arccos(C_bf[2, 2]) of the simulator's C_bf (rad)."""
MASS = RECORDING["mass_kg"]
G = np.asarray(RECORDING["gravity"])  # m/s^2 in {b}
C_BF = np.asarray(RECORDING["C_bf"])
K = 4.0
"""k of the k-sigma bounds: the recording is one fixed draw (seed 3); a Gaussian estimate is
outside 4 sigma for 6e-5 of draws, so a failure says bias, not bad luck."""
FIT_ATOL = 1e-8
"""N: two converged minimizations of the same weighted sum agree far closer than this (the
tilts agree to 1e-12 rad, i.e. 2e-11 N of a 19.6 N weight); dropping the windows' covariances
from a fit moves its predictions by 1e-5 to 2e-4 N."""


def _problem(tmp_path: Path, extra: str = "", replace: tuple[str, str] = ("", "")) -> Path:
    """force.toml with absolute recording paths, ``replace`` applied, ``extra`` lines after
    ``mass_kg``, written to ``tmp_path``."""
    text = (PROBLEMS / "force.toml").read_text().replace(
        '"recordings/', f'"{PROBLEMS}/recordings/')
    if replace[0]:
        assert replace[0] in text
        text = text.replace(*replace)
    text = text.replace("mass_kg = 2.0\n", f"mass_kg = 2.0\n{extra}")
    path = tmp_path / "force.toml"
    path.write_text(text)
    return path


def _solve(path: Path) -> tuple[Any, list[str]]:
    """The kind's solve of ``path`` and the warnings it issued (their texts)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solved = force.KIND.solve(load_problem(path), {}, [])
    return solved, [str(w.message) for w in caught]


@pytest.fixture
def solved() -> tuple[Any, list[str]]:
    """force.toml solved for each test (0.15 s): mutmut attributes a module fixture's calls
    to its first test only."""
    return _solve(PROBLEMS / "force.toml")


def _windows(path: Path) -> Any:
    """The loaded windows' mean forces (N, {f}) and covariances (N^2) of the file's recording."""
    return force.KIND.samples(load_problem(path))["force"]


def _fit(f: np.ndarray, C: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Independent tilt fit: ``dC = exp([wx, wy, 0])`` minimizing ``sum r^T (C S C^T)^-1 r``,
    ``r = dC C f - m g`` (scipy), and the covariance of (wx, wy) from its whitened Jacobian."""
    chol = [np.linalg.cholesky(C @ s @ C.T) for s in S]

    def whitened(w: np.ndarray) -> np.ndarray:
        dC = Rotation.from_rotvec([w[0], w[1], 0.0]).as_matrix()
        r = (dC @ C @ f.T).T - MASS * G
        return np.concatenate([np.linalg.solve(L, ri) for L, ri in zip(chol, r, strict=True)])

    sol = least_squares(whitened, np.zeros(2), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    dC = Rotation.from_rotvec([sol.x[0], sol.x[1], 0.0]).as_matrix()
    return dC, np.linalg.inv(sol.jac.T @ sol.jac)


def _held_out_errors(f: np.ndarray, C: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Window k's weight predicted by the fit of the other windows, less ``m g`` (N, {b})."""
    out = []
    for k in range(len(f)):
        keep = [i for i in range(len(f)) if i != k]
        dC, _ = _fit(f[keep], C, S[keep])
        out.append(dC @ C @ f[k] - MASS * G)
    return np.asarray(out)


def _errors(held: HeldOut) -> np.ndarray:
    return np.array([[value for _, value in s.error] for s in held.per_sample], dtype=float)


def _numbers(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"[-+]?\d+\.\d+", text)]


def test_the_tilt_is_the_truth_within_its_sigma_in_rad(solved: tuple[Any, list[str]]) -> None:
    """The tilt within 4 sigma of the simulator's ``arccos(C_bf[2, 2])``; its value and sigma
    as an independent fit gives them (tilt = |w| for a rotation about a horizontal axis, its
    variance along w); the headline in deg to its 4 decimals; the one-orientation tilt has no
    yaw (``dC`` about the horizontal axes, the note's sec. 5) and with ``sensor_rpy`` zero
    ``C_bf`` is ``dC``; the weight's magnitude within 4 sigma of m|g|; no warning."""
    result, said = solved
    assert said == []
    est = result.estimates
    assert isinstance(est, force.ForceEstimates)
    tilt = est.tilt
    assert tilt.unit == "rad" and tilt.std is not None and 0 < tilt.std < 1e-3
    assert abs(tilt.value - TILT) < K * tilt.std, (tilt.value, TILT, tilt.std)
    samples = _windows(PROBLEMS / "force.toml")
    dC, cov = _fit(samples.f_f, np.eye(3), samples.cov_f)
    w = Rotation.from_matrix(dC).as_rotvec()
    assert tilt.value == pytest.approx(np.linalg.norm(w), abs=1e-9)  # two solvers' convergence
    u = w[:2] / np.linalg.norm(w[:2])
    # the engine's covariance and the Jacobian's of scipy's fit differ by 1e-4 relative
    assert tilt.std == pytest.approx(math.sqrt(u @ cov @ u), rel=1e-3)
    delta, C_bf = est.delta_C_quat_xyzw.xyzw, est.C_bf_quat_xyzw.xyzw
    assert abs(delta[2]) < 1e-12  # no yaw: q_z = sin(yaw / 2) ...
    np.testing.assert_allclose(delta, Rotation.from_matrix(dC).as_quat(), atol=1e-9)
    np.testing.assert_allclose(C_bf, delta, atol=1e-15)  # C_bf = dC I
    # the gravity direction the sensor sees, C_bf^T e_z, against the truth's, within 4 sigma
    z_est = Rotation.from_quat(C_bf).as_matrix()[2]
    d = np.cross(C_BF[2], z_est)[:2]  # the small rotation (rad) between the two, horizontal
    assert float(np.sqrt(d @ np.linalg.solve(cov, d))) < K
    # mean |f| / (m |g|) - 1 (straight arithmetic), zero within 4 sigma: |f| of a window mean
    # near the vertical moves with its fz noise, sqrt(S_zz); the mean of three, sqrt(sum) / 3
    weight = MASS * np.linalg.norm(G)
    assert est.magnitude_mismatch.value == pytest.approx(
        np.mean(np.linalg.norm(samples.f_f, axis=1)) / weight - 1.0, rel=1e-12, abs=1e-15)
    std = math.sqrt(float(np.sum(samples.cov_f[:, 2, 2]))) / 3 / weight
    assert abs(est.magnitude_mismatch.value) < K * std
    value, std = _numbers(est.headline())
    assert est.headline().startswith("tilt ") and est.headline().endswith(" deg")
    assert value == pytest.approx(math.degrees(tilt.value), abs=5e-5)
    assert std == pytest.approx(math.degrees(tilt.std), abs=5e-5)


def test_the_record_names_frames_noise_windows_and_file(solved: tuple[Any, list[str]],
                                                        tmp_path: Path) -> None:
    """C_bf's frames; the noise record: from the data, each axis's per-message sigma the
    simulated sensor's 0.1 N (white) within 4 sigma of a sigma estimated with ``dof``
    degrees of freedom, 1 / sqrt(2 dof); three windows with the mass of the truth's seven
    stills (the other four rejected as unloaded); force.yaml holds the tilt and its sigma."""
    result, _ = solved
    assert result.frames["C_bf"].parent == "gravity-aligned base {b}"
    assert result.frames["C_bf"].child == "sensor {f}"
    assert list(result.results) == ["force"]
    assert result.results["force"].labels == ("dC.rx", "dC.ry")
    noise = result.noise["force"]
    assert noise.source == "data" and noise.given == {}
    ((name, estimate),) = noise.estimated.items()
    assert name == "force"
    sigma = estimate["sigma_per_message"]
    assert list(sigma) == ["fx", "fy", "fz"]
    rel = K / math.sqrt(2.0 * estimate["dof"])
    for value in sigma.values():
        assert abs(value / 0.1 - 1.0) < rel, (value, rel)
    assert estimate["period_s"] == pytest.approx(1 / 50.0, rel=1e-3)  # the sensor's 50 Hz
    loaded = [p["loaded"] for p in RECORDING["static_poses"]]
    info = result.samples["force"]
    assert info.count == sum(loaded) == 3
    assert len(info.rejected) == len(loaded) - sum(loaded)
    assert all(r.startswith("unloaded: ") for r in info.rejected)
    ((file, writer),) = result.writers
    assert file == "force.yaml"
    writer(tmp_path / file)
    ((_, doc),) = yaml.safe_load((tmp_path / file).read_text()).items()
    est = result.estimates.tilt
    assert doc["tilt"] == pytest.approx(est.value, rel=1e-12)
    assert doc["tilt_std"] == pytest.approx(est.std, rel=1e-12)
    assert abs(doc["tilt"] - TILT) < K * doc["tilt_std"]


def test_each_window_is_held_out_once(solved: tuple[Any, list[str]]) -> None:
    """Leave-one-window-out: window k's error is the weight the fit of the other two windows
    predicts from its mean force, less m g (independent fits, weighted by the windows'
    covariances); the noise model's prediction ``2 S_k`` per window (leverage 1 + 2 / 2);
    in N, per component fx, fy, fz; no fold skipped, no warning."""
    held = solved[0].validation["force"]
    assert isinstance(held, HeldOut) and held.method == "leave-one-window-out"
    assert held.samples == 3 and held.skipped_folds == 0 and held.warnings == []
    assert held.units == (("fx", "N"), ("fy", "N"), ("fz", "N"))
    ((group,),) = [held.groups]
    assert (group.name, group.unit) == ("force", "N")
    samples = _windows(PROBLEMS / "force.toml")
    want = _held_out_errors(samples.f_f, np.eye(3), samples.cov_f)
    np.testing.assert_allclose(_errors(held), want, rtol=0, atol=FIT_ATOL)
    norms = np.linalg.norm(want, axis=1)
    np.testing.assert_allclose([s.norms[0] for s in held.per_sample], norms, atol=FIT_ATOL)
    assert group.rms == pytest.approx(math.sqrt(np.mean(norms**2)), abs=FIT_ATOL)
    variance = 2.0 * np.trace(samples.cov_f, axis1=1, axis2=2)  # C = I
    assert group.predicted_rms == pytest.approx(math.sqrt(np.mean(variance)), rel=1e-12)
    assert held.separate_recording is None  # none given


def test_a_given_sigma_weights_every_window_equally(tmp_path: Path) -> None:
    """``sigma_force`` given (far below the recording's noise): the fit and each fold weight
    the windows equally, by it, not by their covariances (the independent fits, unweighted),
    the noise model's prediction ``2 sigma^2`` per component (leverage 1 + 2 / 2), and the
    noise record says the weights came from the problem file."""
    sigma = 1e-3
    path = _problem(tmp_path, replace=("# each window's", f"sigma_force = {sigma}\n#"))
    result, _ = _solve(path)
    held = result.validation["force"]
    assert held.method == "leave-one-window-out" and held.skipped_folds == 0
    # the sigma is too small for the recording: the held-out errors say so (to 3 digits)
    (warning,) = held.warnings
    assert warning.startswith("held-out force error ") and " N RMS is " in warning
    assert float(warning.split()[3]) == pytest.approx(held.groups[0].rms, rel=5e-3)
    samples = _windows(path)
    equal = np.broadcast_to(sigma**2 * np.eye(3), samples.cov_f.shape)
    dC, _ = _fit(samples.f_f, np.eye(3), equal)
    np.testing.assert_allclose(
        Rotation.from_quat(result.estimates.delta_C_quat_xyzw.xyzw).as_matrix(), dC, atol=1e-9)
    np.testing.assert_allclose(_errors(held), _held_out_errors(samples.f_f, np.eye(3), equal),
                               rtol=0, atol=FIT_ATOL)
    ((group,),) = [held.groups]
    assert group.predicted_rms == pytest.approx(math.sqrt(2 * 3) * sigma, rel=1e-12)
    assert result.noise["force"].source == "problem file"
    assert result.noise["force"].given == {"sigma_force": sigma}


RPY = (0.01, -0.02, 0.3)
"""rad: a nominal sensor orientation, roll and pitch of the order of the true tilt, and a yaw
(which the tilt cannot see)."""


def test_a_nominal_orientation_and_a_separate_recording(tmp_path: Path) -> None:
    """``sensor_rpy`` (URDF rpy: Rz Ry Rx, scipy's extrinsic "xyz") and the recording as its
    own ``validation_bags``: ``C_bf = dC Cbar`` still sees the truth's gravity direction
    (within 4 sigma), ``dC`` is the independent fit with the nominal, the held-out errors its
    predictions ``dC Cbar f_k - m g``; the separate recording's errors are then the fit's own
    residuals of the same three windows, its noise prediction the mean rotated variance times
    the leverage 1 + 2 / 3."""
    path = _problem(tmp_path, f"sensor_rpy = {list(RPY)!r}\n",
                    ('bags = ["', f'validation_bags = ["{PROBLEMS}/recordings/force.bag"]\n'
                     'bags = ["'))
    result, said = _solve(path)
    assert said == []
    C = Rotation.from_euler("xyz", RPY).as_matrix()
    samples = _windows(path)
    dC, cov = _fit(samples.f_f, C, samples.cov_f)
    est = result.estimates
    np.testing.assert_allclose(Rotation.from_quat(est.delta_C_quat_xyzw.xyzw).as_matrix(), dC,
                               atol=1e-9)
    C_bf = Rotation.from_quat(est.C_bf_quat_xyzw.xyzw).as_matrix()
    np.testing.assert_allclose(C_bf, dC @ C, atol=1e-9)
    d = np.cross(C_BF[2], C_bf[2])[:2]
    assert float(np.sqrt(d @ np.linalg.solve(cov, d))) < K
    # the tilt is now dC's: the angle between the nominal's gravity direction and the truth's
    want_tilt = math.acos(float(C_BF[2] @ C[2]))
    assert abs(est.tilt.value - want_tilt) < K * est.tilt.std
    held = result.validation["force"]
    assert held.method == "leave-one-window-out" and held.skipped_folds == 0
    np.testing.assert_allclose(_errors(held), _held_out_errors(samples.f_f, C, samples.cov_f),
                               rtol=0, atol=FIT_ATOL)
    separate = held.separate_recording
    assert separate is not None and separate.method == "separate recording"
    assert separate.samples == 3 and separate.skipped_folds == 0
    assert separate.units == (("fx", "N"), ("fy", "N"), ("fz", "N"))
    residuals = (dC @ C @ samples.f_f.T).T - MASS * G
    np.testing.assert_allclose(_errors(separate), residuals, rtol=0, atol=FIT_ATOL)
    ((group,),) = [separate.groups]
    assert (group.name, group.unit) == ("force", "N")
    rotated = np.einsum("ij,njk,lk->nil", C, samples.cov_f, C)
    per = float(np.mean(np.diagonal(rotated, axis1=1, axis2=2)))
    assert group.predicted_rms == pytest.approx(math.sqrt(3 * per * (1 + 2 / 3)), rel=1e-12)
    assert result.samples["validation"].count == 3


def _residual(problem: Any, f: Sequence[float], C: np.ndarray, W: np.ndarray,
              w: Sequence[float]) -> tuple[np.ndarray, float]:
    """The exported one-sample residual ``r`` at ``dC = exp([wx, wy, 0])`` and its robust
    weight."""
    ((function, _), _) = problem.sample_functions()
    out = function(x=np.asarray(w), nominal=np.eye(3).ravel(order="F"),
                   d=np.concatenate([f, C.ravel(order="F")]), W=W)
    return np.asarray(out["r"]).ravel(), float(out["weight"])


def test_the_exported_problem_is_the_file_s(tmp_path: Path) -> None:
    """What ``casadi-calib export`` writes: the residual ``exp([wx, wy, 0]) Cbar f - m g``
    with the file's mass and gravity (by scipy, relative 1e-12 of straight arithmetic), and
    the file's robust loss: Huber's weight ``c / |e|`` outside its scale ``c``."""
    path = _problem(tmp_path, "gravity = 9.5\n",
                    ("# each window's", 'loss = "huber"\nloss_scale = 1.5\n#'))
    spec = load_problem(path)
    problem = force.KIND.engine_problem(spec)
    f, C, w = np.array([0.3, -0.2, -15.0]), Rotation.from_euler("xyz", RPY).as_matrix(), \
        (0.01, -0.02)
    r, weight = _residual(problem, f, C, np.eye(3), w)
    want = Rotation.from_rotvec([*w, 0.0]).as_matrix() @ C @ f - 2.0 * np.array([0, 0, -9.5])
    np.testing.assert_allclose(r, want, rtol=1e-12, atol=1e-12)
    assert weight == pytest.approx(1.5 / np.linalg.norm(want), rel=1e-12)
    assert np.linalg.norm(want) > 1.5  # outside: the weight is Huber's own


def test_the_example_is_a_force_problem_of_the_recording(tmp_path: Path) -> None:
    """``casadi-calib simulate``'s text for the recording reads back as a tilt problem of its
    bag, topics and mass, with the noise from the data."""
    bag = str(PROBLEMS / "recordings" / "force.bag")
    path = tmp_path / "force.toml"
    path.write_text(force.KIND.example.problem({"bags": [bag]}, RECORDING, ""))
    spec = load_problem(path)
    assert spec.kind == "force" and spec.bags == {"bags": (Path(bag),)}
    assert spec.options.mode == "tilt" and spec.options.mass_kg == MASS
    assert {spec.topics["wrench_topic"], spec.topics["joints_topic"]} <= set(RECORDING["topics"])
    assert spec.noise.sigma_force is None


def test_bias_needs_the_orientation_mode(tmp_path: Path) -> None:
    """``bias`` in tilt mode is refused at the key, with what to set."""
    path = _problem(tmp_path, "bias = true\n")
    with pytest.raises(SpecError) as caught:
        load_problem(path)
    line = path.read_text().splitlines().index("bias = true") + 1
    assert str(caught.value) == (f'{path}:{line}: options.bias: bias and scale need '
                                 'mode = "orientation"')

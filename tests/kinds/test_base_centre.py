"""kinds/base_centre.py in process on the bundled rotation recording (six still headings):
r_v_bv against the simulator's truth within its sigma, z the file's height; the fit and each
leave-one-heading-out fold against fits done here with calibrate_base_centre and residuals and
variances derived by hand (each pose's covariance carried to the centre by ``J = [C, -C [r]x]``,
eq. 2; or the file's sigmas); the zero pose, calibration.yaml and the picture against numpy
and scipy; the texts users see (noise record, frames, outputs note, example problem)."""

from __future__ import annotations

import json
import math
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import BaseCentre, calibrate_base_centre
from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.engine.residuals import Loss
from casadi_calib.kinds import base_centre
from casadi_calib.kinds.base_yaw import YawExport, YawExports
from casadi_calib.pipeline import load_problem
from casadi_calib.records.frames import FramePair

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
ROTATION_BAG = PROBLEMS / "recordings" / "base_rotation.bag"
YAW = YawExport(-0.035, 1e-4)
"""The yaw a base_yaw problem would export: the simulator's theta_vb (base_centre.truth.json),
a 1-sigma of its size."""
HEIGHT = -0.32  # base_centre.toml's [options] height (m)
LOSS = Loss("squared", 2.385)  # the default [noise] loss and loss_scale
CAPTION = ("From above, in {w}: the base's Vicon model {v} at its first still heading; dots: "
           "{v}'s origin at every still heading; dashed: the circle it turns on, centred on "
           "the fitted r_w_bw with radius |r_v_bv| (x, y).")


def _hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _quiet(**kwargs: Any) -> BaseCentre:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the refits' fit-quality and one-axis notes
        return calibrate_base_centre(**kwargs)


def _check_folds(held: Any, T_wv: np.ndarray, fit: dict[str, Any], full: BaseCentre,
                 S: np.ndarray) -> None:
    """Leave-one-heading-out by hand: heading i's error is ``C_i r_v_bv + r_w_vw,i - r_w_bw``
    (mm) with the centre refitted to the other headings (``fit``: calibrate_base_centre's
    arguments; the folds ungated); its variance the pose covariance ``S_i`` (right tangent)
    carried to that point: ``T exp(xi)`` moves ``C r + t`` by ``C rho - C [r]x phi``, so
    ``J = [C, -C [r]x]`` at the full fit's ``r``, times the least-squares factor
    ``1 + n_p / (n - 1)`` (n_p the fit's unknowns); the noise scaled by the full fit's
    chi2/dof for ``predicted_rms_fitted_noise``. The same fits of the same inputs: rel 1e-9."""
    assert isinstance(held, HeldOut) and held.method == "leave-one-window-out"
    n, m = len(T_wv), len(full.r_w_bw)
    fit = dict(fit)
    cov = fit.pop("covariance", None)
    errors, variances = [], []
    for i in range(n):
        keep = np.arange(n) != i
        c = _quiet(T_wv=T_wv[keep], gate="off", **fit,
                   **({} if cov is None else {"covariance": cov[keep]}))
        C = T_wv[i, :3, :3]
        errors.append(1e3 * (C @ c.r_v_bv + T_wv[i, :3, 3])[:m] - 1e3 * c.r_w_bw)
        J = np.hstack([C, -C @ _hat(full.r_v_bv)])
        variances.append(1e6 * np.trace((J @ S[i] @ J.T)[:m, :m]))
    got = np.array([[v for _, v in s.error] for s in held.per_sample])
    np.testing.assert_allclose(got, np.array(errors), rtol=1e-9, atol=1e-12)
    assert [c for c, _ in held.per_sample[0].error] == ["x", "y", "z"][:m]
    n_params = 2 * m  # r_v_bv's and r_w_bw's x, y (and z when not planar)
    predicted = math.sqrt(np.mean(variances) * (1 + n_params / (n - 1)))
    (group,) = held.groups
    assert (group.name, group.unit) == ("position", "mm")
    assert group.predicted_rms == pytest.approx(predicted, rel=1e-9)
    vf = full.result.chi2 / full.result.dof
    assert group.predicted_rms_fitted_noise == pytest.approx(predicted * math.sqrt(vf), rel=1e-9)


@pytest.fixture
def solved() -> Any:
    """base_centre.toml with the yaw used, solved for each test (0.2 s): mutmut runs only the
    test it attributes a call to."""
    return base_centre.KIND.solve(load_problem(PROBLEMS / "base_centre.toml"),
                                  {"yaw": YawExports(yaw=YAW)}, [])


def test_the_centre_is_the_truth_within_its_sigma_and_the_data_s_fit(solved: Any) -> None:
    """r_v_bv x, y within 4 sigma of the simulator's, z the file's height exactly; the fit
    and each fold weighted by the covariances the recording gives each heading (samples'
    cov_T_wv), as calibrate_base_centre fits them here; the noise record says "data"."""
    spec = load_problem(PROBLEMS / "base_centre.toml")
    samples = base_centre.KIND.samples(spec)["rotation"]
    truth = json.loads((PROBLEMS / "base_centre.truth.json").read_text())["expected"]
    est = solved.estimates
    for k, name in enumerate("xy"):
        value, std = est.r_v_bv.component(name)
        assert std is not None and abs(value - truth["r_v_bv"][k]) < 4 * std, (name, value)
    assert est.r_v_bv.component("z") == (HEIGHT, 0.0)
    assert est.r_w_bw.names == ("x", "y")
    fit: dict[str, Any] = {"planar": True, "height": HEIGHT, "loss": LOSS,
                           "covariance": samples.cov_T_wv}
    full = _quiet(T_wv=samples.T_wv, noise_dof=samples.noise.dof, **fit)
    np.testing.assert_allclose(est.r_v_bv.value, full.r_v_bv, rtol=1e-9)
    np.testing.assert_allclose(est.r_v_bv.std, np.sqrt(np.diag(full.covariance)), rtol=1e-9)
    np.testing.assert_allclose(est.r_w_bw.value, full.r_w_bw, rtol=1e-9)
    _check_folds(solved.validation["centre"], samples.T_wv, fit, full, samples.cov_T_wv)
    record = solved.noise["rotation"]
    assert (record.source, dict(record.given)) == ("data", {})
    assert dict(record.estimated) == {"base": samples.noise.summary()}
    assert solved.samples["rotation"].count == len(samples.T_wv) == 6


def test_the_used_yaw_gives_t_vb_and_the_zero_pose(solved: Any, tmp_path: Path) -> None:
    """With [uses] yaw: calibration.yaml's T_vb is (Rz(theta_vb) by scipy, r_v_bv); the zero
    pose its inverse (numpy; no active zero pose), exported with the identity active one; the
    frames named as users read them; the picture of {v} at the first heading, its origins and
    the circle about r_w_bw (z: the origins' mean height) of radius |r_v_bv| in x-y."""
    est = solved.estimates
    T_vb = np.eye(4)
    T_vb[:3, :3] = Rotation.from_euler("z", YAW.theta_vb).as_matrix()
    T_vb[:3, 3] = est.r_v_bv.value
    names = [name for name, _ in solved.writers]
    assert names == ["calibration.yaml", "zero_pose.yaml", "zero_pose.launch"]
    solved.writers[0][1](tmp_path / "calibration.yaml")
    written = yaml.safe_load((tmp_path / "calibration.yaml").read_text())
    assert list(written) == ["T_vb"]
    np.testing.assert_allclose(written["T_vb"]["matrix"], T_vb, atol=1e-12)
    assert est.zero_pose is not None
    np.testing.assert_allclose(solved.exports.zero_pose.T, np.linalg.inv(T_vb), atol=1e-12)
    np.testing.assert_array_equal(solved.exports.active_zero_pose, np.eye(4))
    assert solved.frames["T_vb"] == FramePair("Vicon model {v} of the base", "base {b}")
    picture = est.picture(solved.arrays)
    T_wv = solved.arrays["centre"].T_wv
    ((frame, T0),) = picture.frames
    assert frame == "{v}"
    np.testing.assert_array_equal(T0, T_wv[0])
    ((label, origins),) = picture.points
    assert label == "{v} origins"
    np.testing.assert_array_equal(origins, T_wv[:, :3, 3])
    ((circle, centre, radius),) = picture.circles
    assert circle == "rotation circle"
    np.testing.assert_allclose(centre, [*est.r_w_bw.value, T_wv[:, 2, 3].mean()], rtol=1e-12)
    assert radius == pytest.approx(math.hypot(*est.r_v_bv.value[:2]), rel=1e-12)
    assert picture.caption == CAPTION and picture.views == ("xy",)


@pytest.fixture
def given(tmp_path: Path) -> Any:
    """The rotation recording with the file's sigmas (a window mean's noise), planar = false
    (r_v_bv.z undetermined: the one-axis warning) and r_v_bv renamed, without [uses] yaw;
    solved for each test (0.1 s; the non-planar fit compiled once per run, as for
    test_warning_words.py)."""
    problem = tmp_path / "given.toml"
    problem.write_text(
        f'kind = "base_centre"\n[data]\nrotation_bags = [{json.dumps(str(ROTATION_BAG))}]\n'
        'base_topic = "/vicon/base/base"\njoints_topic = "/joint_states"\n'
        "[options]\nplanar = false\n[noise]\nsigma_position = 2e-5\nsigma_rotation = 6e-5\n"
        '[outputs]\nnames = {r_v_bv = "base_centre"}\n')
    spec = load_problem(problem)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the one-axis warning (test_warning_words.py's)
        return base_centre.KIND.solve(spec, {}, [])


def test_the_file_s_sigmas_weight_the_fit_and_each_fold(given: Any, tmp_path: Path) -> None:
    """[noise] sigmas: the fit and each fold weighted by them (the pose covariance
    ``diag(sigma_p^2 I, sigma_r^2 I)``), as calibrate_base_centre fits them here; x, y, z of
    r_w_bw when not planar; the noise record says "problem file" with the sigmas; without the
    yaw calibration.yaml writes r_v_bv (identity rotation) under the file's name, no zero
    pose, and the outputs say why."""
    solved = given
    T_wv = solved.arrays["centre"].T_wv
    fit: dict[str, Any] = {"planar": False, "height": 0.0, "loss": LOSS,
                           "sigma_position": 2e-5, "sigma_rotation": 6e-5}
    full = _quiet(T_wv=T_wv, **fit)
    est = solved.estimates
    assert est.r_w_bw.names == ("x", "y", "z")
    np.testing.assert_allclose(est.r_v_bv.value, full.r_v_bv, rtol=1e-9)
    np.testing.assert_allclose(est.r_w_bw.value, full.r_w_bw, rtol=1e-9)
    S = np.diag([2e-5**2] * 3 + [6e-5**2] * 3)
    _check_folds(solved.validation["centre"], T_wv, fit, full, np.broadcast_to(S, (6, 6, 6)))
    record = solved.noise["rotation"]
    assert record.source == "problem file"
    assert dict(record.given) == {"sigma_position": 2e-5, "sigma_rotation": 6e-5}
    assert est.zero_pose is None and solved.exports.zero_pose is None
    assert [name for name, _ in solved.writers] == ["calibration.yaml"]
    assert solved.frames == {"r_v_bv": FramePair("Vicon model {v} of the base", "base {b}")}
    solved.writers[0][1](tmp_path / "calibration.yaml")
    written = yaml.safe_load((tmp_path / "calibration.yaml").read_text())
    assert list(written) == ["base_centre"]
    want = np.eye(4)
    want[:3, 3] = est.r_v_bv.value
    np.testing.assert_allclose(written["base_centre"]["matrix"], want, atol=1e-12)
    picture = est.picture(solved.arrays)
    ((_, centre, _),) = picture.circles
    np.testing.assert_allclose(centre, est.r_w_bw.value, rtol=1e-12)  # its own z when fitted
    assert base_centre.KIND.possible_outputs({}) == (
        ("calibration.yaml",), " (the zero pose needs [uses] yaw)")
    assert base_centre.KIND.possible_outputs({"yaw": Path("base_yaw.toml")}) == (
        ("calibration.yaml", "zero_pose.yaml", "zero_pose.launch"), "")


def test_the_example_reads_back_as_the_rotation_problem() -> None:
    """The example problem read back by tomllib: the rotation bags given, the yaw used, the
    height that of the simulator's T_vb = T_bv^-1 (numpy)."""
    truth = json.loads((PROBLEMS / "recordings" / "base_rotation.truth.json").read_text())
    bags = {"rotation_bags": ["recordings/base rotation.bag"]}
    text = base_centre.KIND.example.problem(bags, truth, "")
    got = tomllib.loads(text)
    assert got["kind"] == "base_centre" and got["uses"] == {"yaw": "base_yaw.toml"}
    assert got["data"]["rotation_bags"] == bags["rotation_bags"]
    height = np.linalg.inv(np.asarray(truth["T_bv"]))[2, 3]
    assert got["options"]["height"] == pytest.approx(height, rel=1e-12)
    assert text.endswith("\n")

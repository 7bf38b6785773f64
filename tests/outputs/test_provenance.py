"""provenance.py's fit-quality record: the test text says what was tested, the range, and
which side failed."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.outputs.provenance import fit_quality
from tests.engine.pose_fit import SIGMA, flat, noisy
from tests.engine.pose_fit import pose_fit_problem as problem


@pytest.mark.parametrize(("scale", "side", "status"),
                         [(1.0, "inside", "ok"), (10.0, "above", "suspect"),
                          (0.1, "below", "ok"), (0.0, "below", "ok")])
def test_the_test_text_says_which_side(scale: float, side: str, status: str) -> None:
    """Issue 28: the text read "inside" for suspect results and for a noise-free recording
    (chi2 2e-15); now it gives chi2, the range and the side."""
    rng = np.random.default_rng(3)
    T = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    samples = np.stack([T @ lie.se3_exp(scale * SIGMA * rng.normal(size=6)) for _ in range(30)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = problem().solve({"pose": flat(samples)})
    q = fit_quality(result)
    lo, hi = result.chi2_range
    assert q.status == status == result.status
    assert q.test == (f"chi2 {result.chi2:.4g} for {result.dof} dof tested against the "
                         f"two-sided 99.9 % range [{lo:.4g}, {hi:.4g}] of chi-square(dof): {side}")


def test_no_range_is_not_tested() -> None:
    result = problem().solve({"pose": flat(noisy(np.random.default_rng(1), np.eye(4), 20))},
                             gate="off")
    assert fit_quality(result).test.endswith("not tested (the gate is off, or no dof left)")


def _placement(pitch: float) -> tuple[Any, np.ndarray]:
    """A joint placement estimate: a URDF origin of the given pitch (rad), perturbed on the
    right by a known xi (Pinocchio's exp6), its rz held, each component its own sigma."""
    import pinocchio as pin

    from casadi_calib.engine.result import BlockEstimate

    origin = np.asarray(pin.SE3(pin.rpy.rpyToMatrix(np.array([0.3, pitch, -0.7])),
                                np.array([0.0825, -0.316, 0.0])).homogeneous)
    xi = np.array([4e-4, -1.3e-3, 2.5e-3, 1e-3, -3e-3, 0.0])
    value = origin @ pin.exp6(pin.Motion(xi)).homogeneous
    std = np.array([1e-4, 2e-4, 3e-4, 1e-4, 4e-4, 0.0])
    names = ("x", "y", "z", "rx", "ry", "rz")
    block = BlockEstimate("P_panda_joint4", "se3", value, origin, names,
                          ("m",) * 3 + ("rad",) * 3, ("rz",), np.diag(std**2), {
                              "rpy": pin.rpy.matrixToRpy(value[:3, :3]).tolist()})
    return block, xi


def test_a_placement_prints_its_perturbation_with_its_own_sigma() -> None:
    """Issue 34: the perturbation's components (not the origin's parent-frame xyz/rpy) with
    the sigma of each, in mm and deg by hand; a held one says so; the origin after them."""
    import re

    from casadi_calib.outputs.summary import placement_line

    block, xi = _placement(0.2)
    line = placement_line("arm", block)
    found = dict(re.findall(r"\b(x|y|z|rx|ry|rz) ([+-][0-9.]+ ± [0-9.]+) (?:mm|deg)", line))
    scale = [1e3] * 3 + [float(np.degrees(1.0))] * 3
    for k, c in enumerate(("x", "y", "z", "rx", "ry")):
        value, sigma = (float(v) for v in found[c].split(" ± "))
        assert abs(value - scale[k] * xi[k]) <= 5e-5 and abs(
            sigma - scale[k] * np.sqrt(block.covariance[k, k])) <= 5e-5, (c, line)
    assert "rz held" in line and "rz " not in found
    xyz = ", ".join(f"{1e3 * v:+.3f}" for v in block.value[:3, 3])
    assert f"origin xyz [{xyz}] mm" in line and "ill-conditioned" not in line


@pytest.mark.parametrize(("pitch_deg", "flagged"), [(88.0, True), (-86.0, True),
                                                     (84.0, False), (0.0, False)])
def test_a_pitch_near_90_degrees_is_flagged(pitch_deg: float, flagged: bool) -> None:
    from casadi_calib.outputs.summary import _block_line, placement_line

    block, _ = _placement(np.radians(pitch_deg))
    for line in (placement_line("arm", block),
                 _block_line("arm", dataclasses.replace(block, name="T_ba"))):
        assert ("within 5 deg of +-90 deg" in line) is flagged, line


# --- the module's other entries on stand-ins (no solve) ----------------------------------

def _result(**given: Any) -> Any:
    from types import SimpleNamespace
    values: dict[str, Any] = {"dof": 10, "chi2": 12.5, "chi2_range": (3.0, 29.6),
                              "status": "ok", "model_error": {}}
    return SimpleNamespace(**{**values, **given})


def test_the_gate_s_distribution_and_sides_in_words() -> None:
    """Without the gate's attributes: chi-square(dof), noise by hand (None), kappa 1; an
    estimated noise on nu dof: ``dof F(dof, nu)``; correlated samples: kappa's forms; each
    side of the range; no dof: no chi2/dof; the unmodelled error's test after the gate's."""
    from types import SimpleNamespace
    q = fit_quality(_result())
    assert (q.chi2, q.dof, q.chi2_per_dof, q.range) == (12.5, 10, 1.25, (3.0, 29.6))
    assert (q.noise_dof, q.correlation, q.distribution, q.status) == (None, 1.0,
                                                                      "chi-square(dof)", "ok")
    assert q.test == ("chi2 12.5 for 10 dof tested against the two-sided 99.9 % range "
                      "[3, 29.6] of chi-square(dof): inside")
    assert fit_quality(_result(gate_noise_dof=40.0)).distribution == "dof F(dof, 40)"
    assert fit_quality(_result(gate_noise_dof=40.0)).noise_dof == 40.0
    assert fit_quality(_result(gate_noise_dof=40.0, gate_correlation=2.5)).distribution == (
        "dof F(dof / 2.5, 40)")
    kappa = fit_quality(_result(gate_correlation=2.5))
    assert kappa.distribution == "2.5 chi-square(dof / 2.5)" and kappa.correlation == 2.5
    assert fit_quality(_result(chi2=29.6)).test.endswith(": inside")
    assert fit_quality(_result(chi2=29.7)).test.endswith(": above")
    assert fit_quality(_result(chi2=3.0)).test.endswith(": inside")
    assert fit_quality(_result(chi2=2.9)).test.endswith(": below")
    none = fit_quality(_result(dof=0, chi2_range=None))
    assert none.chi2_per_dof is None and none.range is None
    assert none.test == "chi2 12.5 for 0 dof not tested (the gate is off, or no dof left)"
    errors = {"a": SimpleNamespace(test=lambda: "unmodelled: plausible"),
              "b": SimpleNamespace(test=lambda: None)}
    assert fit_quality(_result(model_error=errors)).test.endswith(
        ": inside; unmodelled: plausible")
    assert fit_quality(_result()).to_json() == {
        "chi2": 12.5, "dof": 10, "chi2_per_dof": 1.25, "range": [3.0, 29.6], "noise_dof": None,
        "correlation": 1.0, "distribution": "chi-square(dof)", "status": "ok",
        "test": q.test}
    assert none.to_json()["range"] is None


def test_cross_covariances_and_correlations_of_the_blocks() -> None:
    """Each pair of blocks with free components: the covariance's rows and columns by label
    (None where not finite); a block without free components has no pair; correlations
    ``C_ij / (s_i s_j)``, NaN where a sigma is 0 or infinite."""
    from casadi_calib.outputs.provenance import correlation, cross_covariances
    labels = ("A.x", "A.y", "B.z", "AB.w")
    C = np.array([[4.0, 1.0, 0.5, 0.0], [1.0, 9.0, -1.5, 0.0], [0.5, -1.5, 1.0, np.inf],
                  [0.0, 0.0, np.inf, 0.0]])
    result = _result(labels=labels, blocks={"A": 0, "B": 0, "AB": 0, "D": 0}, covariance=C)
    got = cross_covariances(result)
    assert list(got) == ["A|B", "A|AB", "B|AB"]
    assert got["A|B"] == {"rows": ["A.x", "A.y"], "columns": ["B.z"],
                          "matrix": [[0.5], [-1.5]], "unit": "m^2, m rad, rad^2 by component"}
    assert got["B|AB"]["matrix"] == [[None]] and got["A|AB"]["columns"] == ["AB.w"]
    names, R = correlation(result)
    assert names == list(labels)
    np.testing.assert_allclose(R[:3, :3], [[1.0, 1 / 6, 0.25], [1 / 6, 1.0, -0.5],
                                           [0.25, -0.5, 1.0]], rtol=1e-15)
    assert np.all(np.isnan(R[3])) and np.all(np.isnan(R[:, 3]))


def test_versions_time_and_relative_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The versions from the distributions' metadata (None when one is not installed; the
    pinocchio wheel "pin" standing for "pinocchio"); SOURCE_DATE_EPOCH's UTC time; paths
    relative to a folder with ``..``."""
    from importlib import metadata
    from pathlib import Path

    from casadi_calib.outputs import provenance
    installed = {"casadi-calib": "1.2.3", "casadi": "3.6", "pin": "2.7", "numpy": "2.0"}

    def version(name: str) -> str:
        if name not in installed:
            raise metadata.PackageNotFoundError(name)
        return installed[name]

    monkeypatch.setattr(provenance.metadata, "version", version)
    got = provenance.versions()
    assert got["casadi_calib"] == "1.2.3" and got["pinocchio"] == "2.7" and "pin" not in got
    assert got["rosbags"] is None and got["casadi"] == "3.6" and got["numpy"] == "2.0"
    assert set(got) == {"casadi_calib", "python", "casadi", "pinocchio", "rosbags", "numpy"}
    installed["pinocchio"] = "3.1"
    got = provenance.versions()
    assert got["pinocchio"] == "3.1" and "pin" not in got
    del installed["casadi-calib"]
    assert provenance.package_version() == provenance.UNKNOWN_VERSION == "0+unknown"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert provenance.utc_now() == "2023-11-14T22:13:20Z"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "soon")
    now = provenance.utc_now()
    assert now.endswith("Z") and "." not in now and len(now) == 20
    assert provenance.relative(Path("/a/b/c.bag"), Path("/a/d")) == "../b/c.bag"


def test_validation_json_is_the_one_solve_s_or_each_by_name() -> None:
    from types import SimpleNamespace

    from casadi_calib.outputs.provenance import validation_json
    one = SimpleNamespace(to_json=lambda: {"folds": 5})
    two = SimpleNamespace(to_json=lambda: {"folds": 3})
    assert validation_json({"arm": one}) == {"folds": 5}  # type: ignore[dict-item]
    assert validation_json({"arm": one, "base": two}) == {  # type: ignore[dict-item]
        "arm": {"folds": 5}, "base": {"folds": 3}}


def test_result_json_s_self_description(monkeypatch: pytest.MonkeyPatch) -> None:
    """``describe``: the time, versions, the file's and its inputs' and uses' paths relative
    to its folder, the units, frames, time offsets, each solve's cross-covariances, fit
    quality and validation."""
    from pathlib import Path
    from types import SimpleNamespace

    from casadi_calib.outputs import provenance
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    monkeypatch.setattr(provenance, "versions", lambda: {"casadi_calib": "9"})
    result = _result(labels=("A.x", "B.y"), blocks={"A": 0, "B": 0},
                     covariance=np.array([[1.0, 0.25], [0.25, 2.0]]))
    solved: Any = SimpleNamespace(
        spec=SimpleNamespace(path=Path("/lab/p/arm.toml"),
                             input_files=lambda: [Path("/lab/rec/a.bag"), Path("/lab/p/b.bag")],
                             uses={"base": Path("/lab/base/base.toml")}),
        estimates=SimpleNamespace(units=lambda: {"T_ba": "m, rad"}),
        frames={"T_ba": SimpleNamespace(to_json=lambda: {"parent": "world"})},
        time_offsets={"bags": SimpleNamespace(to_json=lambda: {"s": 0.02})},
        results={"arm": result},
        validation={"arm": SimpleNamespace(to_json=lambda: {"folds": 5})})
    got = provenance.describe(solved)
    assert got == {
        "created_utc": "1970-01-01T00:00:00Z", "versions": {"casadi_calib": "9"},
        "file_relative": "arm.toml", "inputs_relative": ["../rec/a.bag", "b.bag"],
        "uses_relative": {"base": "../base/base.toml"},
        "units": {"estimates": {"T_ba": "m, rad"},
                  "si": "m, rad, N, s inside; reports in mm and deg"},
        "frames": {"T_ba": {"parent": "world"}}, "time_offsets": {"bags": {"s": 0.02}},
        "cross_covariance": {"arm": provenance.cross_covariances(result)},
        "fit_quality": {"arm": fit_quality(result).to_json()},
        "validation": {"folds": 5}}
    assert got["cross_covariance"]["arm"]["A|B"]["matrix"] == [[0.25]]

"""The package's top-level API: casadi_calib.solve takes a problem file or an engine Problem."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import casadi_calib as cc
from casadi_calib import lie
from casadi_calib.errors import ProblemError

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def test_solve_accepts_a_loaded_problem_file() -> None:
    spec = cc.load_problem(PROBLEMS / "force.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solved = cc.solve(spec)
    assert isinstance(solved, cc.Solved)
    (result,) = solved.results.values()
    # the simulated recording's tilt (problems/force.truth.json), within 4 sigma
    truth = json.loads((PROBLEMS / "force.truth.json").read_text())["expected"]["tilt"]
    dC = result["dC"].value
    tilt = float(np.arccos(dC[2, 2]))
    assert abs(tilt - truth) < 4 * solved.estimates.tilt.std
    assert solved.estimates.tilt.value == pytest.approx(tilt, abs=1e-12)
    # a tilt correction: a rotation about a horizontal axis
    assert abs(lie.so3_log(dC)[2]) < 1e-12
    with pytest.raises(ProblemError, match="its own data"):
        cc.solve(spec, {"x": np.zeros(3)})


def test_solve_accepts_an_engine_problem_and_stays_a_function() -> None:
    import casadi_calib.engine.solve  # noqa: F401  importing the module must not rebind the name

    fit = cc.Residual(
        "p",
        ("T",),
        16,
        6,
        lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
        cc.Noise(sigma=[1e-3] * 6),
    )
    T = lie.se3_exp(np.r_[0.1, 0.2, 0.3, 0.1, -0.2, 0.3])
    result = cc.solve(cc.Problem([cc.SE3Block("T")], [fit]), {"p": np.tile(T.T.ravel(), (3, 1))})
    assert callable(cc.solve) and isinstance(result, cc.Result)
    np.testing.assert_allclose(result["T"].value, T, atol=1e-9)
    # three identical samples of sigma 1e-3: each component's std is 1e-3 / sqrt(3)
    np.testing.assert_allclose(result["T"].std, 1e-3 / np.sqrt(3), rtol=1e-6)
    with pytest.raises(ProblemError, match="needs its data"):
        cc.solve(cc.Problem([cc.SE3Block("T")], [fit]))


def test_the_version_is_pyprojects_and_result_json_states_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """pyproject.toml is the one place the version is written: ``casadi_calib.__version__`` and
    result.json's versions read it from the installed metadata; a source tree that is not
    installed says so instead of a made-up number."""
    from importlib import metadata

    from casadi_calib.outputs import provenance

    text = (PROBLEMS.parent / "pyproject.toml").read_text(encoding="utf-8")
    (declared,) = [line.split("=", 1)[1].strip().strip('"') for line in text.splitlines()
                   if line.startswith("version =")]
    assert cc.__version__ == declared
    assert provenance.versions()["casadi_calib"] == declared
    assert "__version__" not in vars(cc)  # read when asked, not kept a second time

    def not_installed(name: str) -> str:
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", not_installed)
    assert cc.__version__ == provenance.UNKNOWN_VERSION == "0+unknown"
    with pytest.raises(AttributeError) as err:
        cc.nonexistent  # noqa: B018  (the attribute access is the test)
    # whole, and the message Python itself gives for a plain module's missing attribute
    import types
    with pytest.raises(AttributeError) as plain:
        types.ModuleType("casadi_calib").nonexistent  # noqa: B018
    assert str(err.value) == str(plain.value) == (
        "module 'casadi_calib' has no attribute 'nonexistent'")

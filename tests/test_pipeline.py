"""pipeline.py's dispatch that the kinds' own tests go around: the problems used (a suspect one
named in the warnings), the held-out validation asked for or not, ``casadi_calib.solve``'s
options and refusal, and ``export``'s engine problem and library name (a file name with a
hyphen; the compiler and the engine's export stood in: a real compile is seconds of C)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib import pipeline
from casadi_calib.engine import Problem
from casadi_calib.engine.chunks import CHUNK
from casadi_calib.engine.native.codegen import CompileError
from casadi_calib.errors import ProblemError
from casadi_calib.kinds.base_yaw import YawExport, YawExports
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.records.solved import NotValidated

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
YAW = YawExport(-0.035, 1e-4)  # a used base_yaw's theta_vb and sigma (rad), as test_base_centre


def test_a_suspect_problem_used_is_said_and_validation_is_asked_for(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """base_centre.toml with its yaw given (0.2 s a solve): a used problem whose status is
    ``suspect`` makes this one ``uses_suspect`` with the warning naming the used file and its
    role, last; an ``ok`` one does not. The held-out validation is there by default and absent
    with ``validate=False`` (``casadi-calib verify``'s solves); the exports carry the status."""
    spec = load_problem(PROBLEMS / "base_centre.toml")
    # about the dispatch, not the backend: CasADi's VM, no C compiled for this problem
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fine = solve_problem(spec, {"yaw": YawExports(status="ok", yaw=YAW)})
        doubted = solve_problem(spec, {"yaw": YawExports(status="suspect", yaw=YAW)},
                                validate=False)
    assert fine.uses_suspect is False
    assert not [w for w in fine.warnings if "whose fit is suspect" in w]
    assert list(fine.validation) == ["centre"]
    assert doubted.uses_suspect is True
    assert doubted.warnings[-1] == "it uses base_yaw.toml (yaw), whose fit is suspect"
    (none,) = doubted.validation.values()
    assert isinstance(none, NotValidated) and not isinstance(fine.validation["centre"],
                                                             NotValidated)
    assert none.reason == ("not asked for: a solve with validate=False (casadi-calib verify's "
                           "re-estimate, which compares the estimates and holds no sample out)")
    assert (fine.exports.status, doubted.exports.status) == (fine.status, doubted.status)


def _fit() -> tuple[Problem, dict[str, Any]]:
    """A 3-vector observed directly by three samples (sigma 1e-2): the engine's smallest fit."""
    from casadi_calib import Noise, Residual, VectorBlock

    fit = Residual("y", ("p",), 3, 3, lambda v, d: v["p"] - d, Noise(sigma=[1e-2] * 3))
    samples = np.array([[0.1, 0.2, 0.3], [0.1, 0.21, 0.3], [0.09, 0.2, 0.31]])
    return Problem([VectorBlock("p", [0.0, 0.0, 0.0])], [fit]), {"y": samples}


def test_solve_passes_its_options_to_the_engine_and_refuses_no_data(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``solve(problem, data, gate="off")``: the engine's option reaches it (no range tested);
    without the data, the refusal's whole message."""
    # about the options' route, not the backend: CasADi's VM, no C compiled for this problem
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    problem, data = _fit()
    assert pipeline.solve(problem, data).chi2_range is not None
    assert pipeline.solve(problem, data, gate="off").chi2_range is None
    with pytest.raises(ProblemError) as err:
        pipeline.solve(problem)
    assert str(err.value) == "solving an engine Problem needs its data (per residual term)"


def _hyphenated(tmp_path: Path) -> Any:
    """force.toml as ``my-force.toml`` (absolute recording paths, gravity 9.5 m/s^2)."""
    text = (PROBLEMS / "force.toml").read_text().replace(
        '"recordings/', f'"{PROBLEMS}/recordings/').replace(
        "mass_kg = 2.0\n", "mass_kg = 2.0\ngravity = 9.5\n")
    path = tmp_path / "my-force.toml"
    path.write_text(text)
    return load_problem(path)


def test_export_names_the_library_after_the_file(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """``my-force.toml`` exports ``libmy_force`` (a C identifier: "-" becomes "_"): in the
    refusal without a compiler (whole message, nothing written), and in what the engine is
    asked to write with one: the given folder, the solver's chunk of samples, that name."""
    spec = _hyphenated(tmp_path)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(CompileError) as err:
        pipeline.export_problem(spec, tmp_path / "out")
    assert str(err.value) == (
        f"{spec.path}: cannot export libmy_force.so: CC='/nonexistent/cc' is not a program on "
        "the PATH (set CC to an installed C compiler, or unset it to use cc, gcc or clang)")
    assert not (tmp_path / "out").exists()
    asked: list[tuple[Any, ...]] = []

    def export(self: Problem, out_dir: Any, counts: Any = None, name: str = "") -> Any:
        asked.append((out_dir, counts, name))
        return {"so": Path(out_dir) / f"lib{name}.so"}

    monkeypatch.delenv("CC")  # building the problem: CasADi's VM (no compiler asked for)
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")
    monkeypatch.setattr(pipeline, "find_compiler", lambda: "/usr/bin/cc")
    monkeypatch.setattr(Problem, "export", export)
    got = pipeline.export_problem(spec, tmp_path / "out")
    assert asked == [(tmp_path / "out", (CHUNK,), "my_force")]
    assert got == {"so": tmp_path / "out" / "libmy_force.so"}


def test_the_exported_problem_is_the_file_s(tmp_path: Path) -> None:
    """``engine_problem``: the force file's one-sample residual ``exp([wx, wy, 0]) C f - m g``
    with its mass 2 kg and gravity 9.5 (by scipy; relative 1e-12: straight arithmetic)."""
    problem = pipeline.engine_problem(_hyphenated(tmp_path))
    f, w = np.array([0.3, -0.2, -15.0]), np.array([0.01, -0.02])
    C = Rotation.from_euler("xyz", (0.01, -0.02, 0.3)).as_matrix()
    ((function, _), _) = problem.sample_functions()
    out = function(x=w, nominal=np.eye(3).ravel(order="F"),
                   d=np.concatenate([f, C.ravel(order="F")]), W=np.eye(3))
    want = Rotation.from_rotvec([*w, 0.0]).as_matrix() @ C @ f - 2.0 * np.array([0, 0, -9.5])
    np.testing.assert_allclose(np.asarray(out["r"]).ravel(), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("validate", [True, False])
def test_a_whole_robot_solves_its_base_validated_when_it_is(
        monkeypatch: pytest.MonkeyPatch, validate: bool) -> None:
    """whole_robot.toml without ``uses``: the problems it uses are solved first, the base with
    its held-out validation when the whole robot's is asked for (the base's recordings' fits
    are the whole robot's validation, as the command's re-solve of the base gives them), the
    arm without (its fits are computed at the joint solution). The used solves and the kind's
    are stood in: only what ``solve_problem`` asks of them is recorded."""
    asked: list[tuple[str, bool]] = []
    solve = pipeline.solve_problem

    class Stop(Exception):
        """The kind's solve, reached with every used problem solved."""

    def used(spec: Any, uses: Any = None, *, constraints: Any = (),
             validate: bool = True) -> object:
        asked.append((spec.path.name, validate))
        return object()

    class Kind:
        blocks = ("T_ba", "T_et")
        validated_uses = pipeline.kind_named("whole_robot").validated_uses

        def solve(self, *args: Any, **kwargs: Any) -> None:
            raise Stop

    monkeypatch.setattr(pipeline, "solve_problem", used)
    monkeypatch.setattr(pipeline, "kind_named", lambda name: Kind())
    with pytest.raises(Stop):
        solve(load_problem(PROBLEMS / "whole_robot.toml"), validate=validate)
    assert asked == [("base.toml", validate), ("arm.toml", False)]

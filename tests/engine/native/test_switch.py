"""The one switch of the native path (engine/native/switch.py): ``backend=`` and
``CASADI_CALIB_NATIVE``, which wins, and that both paths give the same numbers."""

from __future__ import annotations

import inspect
import warnings
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine.native import codegen, switch
from casadi_calib.engine.native.codegen import CompileError
from casadi_calib.engine.native.switch import ENVIRONMENT, resolve_backend
from casadi_calib.engine.problem import Problem
from casadi_calib.errors import CalibError, InputError
from tests.engine.native.test_codegen import chain
from tests.engine.test_solve import chain_problem

needs_compiler = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@needs_compiler
def test_both_paths_give_the_same_estimates_and_covariance(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """An arm-like chain (T_wt = T_wb T_ba T_ae T_et, 200 noisy samples: T_ba and T_et) solved
    natively (the default) and with ``CASADI_CALIB_NATIVE=0`` (CasADi's map on its virtual
    machine, no C generated). The passes' sums differ only in summation order and fused
    multiply-adds, about 1e-16 relative a number (at most N eps = 2e-14 over 200 samples), so
    IPOPT takes the same steps; the estimates (entries of size 1) agree to 1e-12 and the
    covariance, the inverse of J^T J (condition number about 30), to 1e-11 of its largest
    entry."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base, data, truth = chain_problem(200, np.random.default_rng(3))
    start = {name: T @ lie.se3_exp(0.05 * np.ones(6)) for name, T in truth.items()}
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    native = Problem(base.layout.blocks, base.residuals)
    assert native.backend == "compiled"
    native_result = native.solve(data, initial=start)
    assert [path.name for path in (tmp_path / "casadi_calib").glob("*.so")]
    monkeypatch.setenv(ENVIRONMENT, "0")
    other_cache = tmp_path / "other"
    monkeypatch.setenv("XDG_CACHE_HOME", str(other_cache))
    own = Problem(base.layout.blocks, base.residuals)
    assert own.backend == "vm"
    own_result = own.solve(data, initial=start)
    assert not other_cache.exists()  # nothing generated, compiled or cached
    shape = native.sample(data).shape
    assert native.mapped_functions(shape)["tool"].gauss_newton.class_name() == "External"
    assert own.mapped_functions(shape)["tool"].gauss_newton.class_name() != "External"

    assert own_result.iterations == native_result.iterations
    for name in truth:
        np.testing.assert_allclose(own_result[name].value, native_result[name].value,
                                   rtol=1e-12, atol=1e-12)
        err = lie.pose_error(native_result[name].value, truth[name])
        assert np.all(np.abs(err) < 4 * native_result[name].std)  # a real fit, not a no-op
    C = native_result.covariance
    np.testing.assert_allclose(own_result.covariance, C, rtol=0, atol=1e-11 * np.abs(C).max())
    assert own_result.cost == pytest.approx(native_result.cost, rel=1e-12)


def test_the_argument_wins_over_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """``"auto"`` follows CASADI_CALIB_NATIVE (0: CasADi's; 1 or unset: native where a
    compiler is found); an explicit ``"compiled"`` or ``"vm"`` is obeyed whatever it says."""
    monkeypatch.setenv(ENVIRONMENT, "0")
    assert resolve_backend("auto") == "vm"
    assert resolve_backend("compiled") == "compiled"
    assert chain("auto").backend == "vm"
    monkeypatch.setenv(ENVIRONMENT, "1")
    assert resolve_backend("vm") == "vm"
    expected = "compiled" if codegen.find_compiler() is not None else "vm"
    assert chain("auto").backend == expected
    monkeypatch.delenv(ENVIRONMENT)
    assert chain("auto").backend == expected


def test_a_bad_switch_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENVIRONMENT, "off")
    with pytest.raises(InputError, match=r"^the environment variable CASADI_CALIB_NATIVE='off': "
                                         r"set it to 0 .* or 1 .*, or unset it$"):
        chain("auto")
    assert chain("vm").backend == "vm"  # not read when the argument decides
    with pytest.raises(InputError, match=r"backend must be 'auto', 'compiled' or 'vm', got 'C'"):
        resolve_backend("C")


def test_no_compiler_falls_back_with_one_notice(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setattr(switch, "_notified_vm", False)
    # the notice names CC, which is what is wrong (it said "no C compiler found (set CC)")
    with pytest.warns(RuntimeWarning, match=r"CC='/nonexistent/cc' is not a program on the "
                                            r"PATH \(set CC to an installed C compiler, or "
                                            r"unset it"):
        p = chain("auto")
    assert p.backend == "vm"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert chain("auto").backend == "vm"  # the notice is said once
    with pytest.raises(CompileError) as info:
        chain("compiled").mapped_functions(((2, True, False),))
    assert isinstance(info.value, CalibError)


def test_an_empty_or_padded_switch_is_read_as_its_value(monkeypatch: pytest.MonkeyPatch) -> None:
    """``CASADI_CALIB_NATIVE=`` (set, empty) is as unset; surrounding blanks are ignored
    (``" 0 "`` is 0): what a shell's ``export VAR=`` or a quoted value gives."""
    expected = "compiled" if codegen.find_compiler() is not None else "vm"
    monkeypatch.setattr(switch, "_notified_vm", True)  # no notice, whichever path
    monkeypatch.setenv(ENVIRONMENT, "")
    assert resolve_backend("auto") == expected
    monkeypatch.setenv(ENVIRONMENT, " 0 ")
    assert resolve_backend("auto") == "vm"
    monkeypatch.setenv(ENVIRONMENT, "1\n")
    assert resolve_backend("auto") == expected


def test_the_no_compiler_notice_points_at_the_line_that_made_the_problem(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The notice is attributed to the caller's ``Problem(...)`` line (``stacklevel`` counts
    resolve_backend, Problem.__init__, the caller), not to the engine's own files."""
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setattr(switch, "_notified_vm", False)
    base = chain("vm")
    with pytest.warns(RuntimeWarning, match="/nonexistent/cc") as record:
        line = inspect.currentframe().f_lineno + 1  # type: ignore[union-attr]
        Problem(base.layout.blocks, base.residuals)
    (notice,) = record
    assert (Path(notice.filename), notice.lineno) == (Path(__file__), line)


@needs_compiler
@pytest.mark.parametrize("problem", ["base_centre", "force", "arm"])
def test_a_problem_a_calibration_keeps_follows_the_environment_of_each_solve(
        monkeypatch: pytest.MonkeyPatch, problem: str) -> None:
    """The calibrations keep their problems between solves of equal settings. One kept while
    ``CASADI_CALIB_NATIVE=0`` must not serve a later solve without it: every problem that
    solve solves is on the native path (``Problem.backend`` "compiled", as a new process's
    would be), every one of the first on CasADi's ("vm"); arm.toml's kept ArmCalibrator and
    the base problems it uses, solved first, likewise. Before, the first solve's problem was
    reused, and a batch solved in this process differed in its last bits from the same
    batch solved by workers (tests/test_batch.py's serial against parallel jobs)."""
    from casadi_calib.kinds.base_yaw import YawExport, YawExports
    from casadi_calib.pipeline import load_problem, solve_problem

    root = Path(__file__).resolve().parents[3] / "problems"
    spec = load_problem(root / f"{problem}.toml")
    yaw = YawExports(status="ok", yaw=YawExport(-0.035, 1e-4))  # base_centre's, as given
    uses = {"yaw": yaw} if problem == "base_centre" else {}
    solved: list[str] = []
    real_solve = Problem.solve

    def solve(self: Problem, *args: object, **kwargs: object) -> object:
        solved.append(self.backend)
        return real_solve(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Problem, "solve", solve)

    def backends_of_a_solve() -> set[str]:
        solved.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solve_problem(spec, dict(uses), validate=False)
        return set(solved)

    monkeypatch.setenv(ENVIRONMENT, "0")
    assert backends_of_a_solve() == {"vm"}
    monkeypatch.delenv(ENVIRONMENT)
    assert backends_of_a_solve() == {"compiled"}

"""kinds/whole_robot.py without a solve: the per-recording fit-quality gate at the joint
solution (:func:`recording_fits`, :func:`still_base_fit`) on hand-built residuals, whose chi2
is summed by hand and whose ranges are scipy's chi-square quantiles, and the used problems
as :meth:`RobotKind.solve` takes them (a motion-sampled arm refused before any solve, a base
given by its exports read again from its file). The joint solves themselves:
tests/kinds/test_whole_robot_kind.py."""

from __future__ import annotations

import dataclasses
import re
import shutil
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy import stats

from casadi_calib.errors import CalibError, FitQualityWarning
from casadi_calib.kinds.whole_robot import recording_fits, still_base_fit
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.records.exports import Exports
from casadi_calib.records.solved import SolveArrays, Solved

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
NUMBER = r"(?<![\d.])\d+\.\d(?!\d)(?! %)"  # one decimal; not "99.9 %"


@dataclasses.dataclass(frozen=True)
class _Result:
    """What the gate reads of the joint solve's Result: per term its whitened residuals and
    mask, and the status it replaces."""

    residuals: dict[str, Any]
    status: str = "ok"


def _term(r: list[float], mask: list[bool] | None = None) -> SimpleNamespace:
    return SimpleNamespace(whitened_after=np.array(r, dtype=float),
                           mask=np.ones(len(r), bool) if mask is None else np.array(mask))


def _own(dof: int) -> SimpleNamespace:
    """A recording's own solve: its dof, the noise known (nu = inf) and independent samples
    (kappa = 1), so its range is chi-square(dof)'s two-sided 99.9 %."""
    return SimpleNamespace(degrees_of_freedom=dof, gate_noise_dof=float("inf"),
                           gate_correlation=1.0)


def _chi2_range(dof: int) -> tuple[float, float]:
    return float(stats.chi2.ppf(5e-4, dof)), float(stats.chi2.ppf(1 - 5e-4, dof))


# per recording: drive (terms drive + stop, own solve yaw, dof 2), rotation (centre, dof 3),
# arm (tool, dof 4). chi2 by hand: drive 6^2 + 8^2 + 6^2 (the masked 100 left out) = 136,
# above chi-square(2)'s 15.2; rotation 0.01^2 * 3 = 3e-4, below chi-square(3)'s 0.0152;
# arm 1 + 1 + 1 + 1 = 4, inside chi-square(4)'s 0.06-20.0
RESIDUALS = {"drive": _term([6.0, 8.0, 100.0], [True, True, False]), "stop": _term([6.0]),
             "centre": _term([0.01, 0.01, 0.01]), "tool": _term([1.0, -1.0, 1.0, -1.0])}
OWN = {"yaw": _own(2), "centre": _own(3), "arm": _own(4)}
CHI2 = {"drive": 136.0, "rotation": 3e-4, "arm": 4.0}
DOF = {"drive": 2, "rotation": 3, "arm": 4}


def _gate(gate: str, cal: Any = None) -> tuple[Any, Any, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result, fits = recording_fits(_Result(dict(RESIDUALS)), OWN, gate, cal)
    assert all(issubclass(w.category, FitQualityWarning) for w in caught)
    return result, fits, [str(w.message) for w in caught]


def _numbers(text: str) -> tuple[str, list[float]]:
    """A warning's words with its numbers taken out, and the numbers (compared as numbers)."""
    return re.sub(NUMBER, "#", text), [float(v) for v in re.findall(NUMBER, text)]


def test_a_recording_outside_its_range_is_warned_and_one_above_makes_the_fit_suspect() -> None:
    """Two-sided gate: the drive recording above its range (the result suspect, the warning
    says the joint fit does not fit it), the rotation below (a warning that its noise is
    overstated, status ok), the arm inside; each fit's chi2 the hand sums (relative 1e-12:
    sums of squares), its dof its own solve's, its range chi-square's 99.9 % (scipy, 1e-9:
    quantiles by another implementation)."""
    result, fits, messages = _gate("two-sided")
    assert result.status == "suspect"
    by = {f.recording: f for f in fits.fits}
    assert list(by) == ["drive", "rotation", "arm"]
    assert by["drive"].terms == ("drive", "stop") and by["rotation"].terms == ("centre",)
    assert {k: f.status for k, f in by.items()} == {"drive": "suspect", "rotation": "ok",
                                                    "arm": "ok"}
    for name, f in by.items():
        assert f.dof == DOF[name]
        np.testing.assert_allclose(f.chi2, CHI2[name], rtol=1e-12)
        np.testing.assert_allclose(f.chi2_range, _chi2_range(DOF[name]), rtol=1e-9)
    assert len(messages) == 2
    texts = [_numbers(m) for m in messages]
    assert texts[0][0] == ("the drive recording's residuals at the joint solution: chi2 # "
                           "outside its 99.9 % range #-# (dof 2): the joint fit does not fit "
                           "it; solve its problem on its own and compare")
    assert texts[1][0] == ("the rotation recording's residuals at the joint solution: chi2 # "
                           "outside its 99.9 % range #-# (dof 3): below the range: its noise "
                           "is overstated")
    # the numbers as printed, to one decimal
    np.testing.assert_allclose(texts[0][1], [136.0, *np.round(_chi2_range(2), 1)], atol=0.051)
    np.testing.assert_allclose(texts[1][1], [0.0, *np.round(_chi2_range(3), 1)], atol=0.051)


def test_the_upper_gate_lets_a_recording_below_its_range_pass() -> None:
    """``gate = "upper"``: only the drive recording, above its range, is warned."""
    result, fits, messages = _gate("upper")
    assert result.status == "suspect"
    assert [f.status for f in fits.fits] == ["suspect", "ok", "ok"]
    assert len(messages) == 1 and messages[0].startswith("the drive recording's")


def test_with_the_gate_off_no_recording_is_judged() -> None:
    """``gate = "off"``: the same chi2 and dof, no range, no warning, every status ok and the
    result's unchanged, although the drive recording is far above its range."""
    result, fits, messages = _gate("off")
    assert result.status == "ok" and messages == []
    for f in fits.fits:
        assert f.status == "ok" and f.chi2_range is None
        np.testing.assert_allclose(f.chi2, CHI2[f.recording], rtol=1e-12)
        assert f.dof == DOF[f.recording]


def _cal(chi2_range: tuple[float, float], dof: int) -> SimpleNamespace:
    return SimpleNamespace(still_base=SimpleNamespace(chi2_range=chi2_range, dof=dof))


STILL = _term([3.0, 4.0, 12.0])  # chi2 by hand: 9 + 16 + 144 = 169


@pytest.mark.parametrize(("gate", "status"), [("two-sided", "suspect"), ("upper", "suspect"),
                                              ("off", "ok")])
def test_the_still_base_above_its_range_is_suspect_unless_the_gate_is_off(
        gate: str, status: str) -> None:
    """The still base's windows (``still_base``'s term) at chi2 169 against a range of
    (1, 30) on dof 12: suspect, warned that the base moved, with the gate on; ok, without a
    range or warning, with it off. Their fit is appended to the recordings' by
    :func:`recording_fits`."""
    cal = _cal((1.0, 30.0), 12)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = still_base_fit(_Result({"still_base": STILL}), cal, gate)
    assert fit is not None
    assert (fit.recording, fit.terms, fit.dof, fit.status) == ("arm base", ("still_base",), 12,
                                                               status)
    np.testing.assert_allclose(fit.chi2, 169.0, rtol=1e-12)
    assert fit.chi2_range == (None if gate == "off" else (1.0, 30.0))
    messages = [_numbers(str(w.message)) for w in caught]
    if gate == "off":
        assert messages == []
    else:
        assert messages == [(
            "the arm's base poses at the joint solution: chi2 # above its 99.9 % range #-# "
            '(dof 12): the base moved; solve with [options] base = "per_window"',
            [169.0, 1.0, 30.0])]
        assert issubclass(caught[0].category, FitQualityWarning)
    residuals = {**RESIDUALS, "still_base": STILL}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result, fits = recording_fits(_Result(residuals), OWN, gate, cal)
    assert fits.fits[-1].recording == "arm base" and fits.fits[-1].status == status
    # the drive recording (above its range) alone makes it suspect with the gate on
    assert result.status == ("ok" if gate == "off" else "suspect")


def test_a_base_solved_per_window_has_no_still_fit() -> None:
    """No still base (solved per window), or no ``still_base`` term: no fit of it."""
    assert still_base_fit(_Result({"still_base": STILL}), SimpleNamespace(still_base=None),
                          "two-sided") is None
    assert still_base_fit(_Result({}), _cal((1.0, 30.0), 12), "two-sided") is None


def _stand_in(path: Path, role: str, mode: str) -> Solved:
    """A problem solved in this process, as :class:`Solved`: its file, samples kept (the
    joint solve takes only these as given) and, for the arm, its recording's sampling mode."""
    solved = Solved(load_problem(path))
    solved.arrays[role] = SolveArrays()
    if role == "arm":
        solved.sampling["arm"] = SimpleNamespace(mode=mode)  # type: ignore[assignment]
    return solved


def test_a_motion_sampled_arm_is_refused_before_the_joint_solve() -> None:
    """The joint problem takes static poses: an arm solved from motion samples is one clear
    error naming its sampling (compared whole), before any solve."""
    spec = load_problem(PROBLEMS / "whole_robot.toml")
    uses = {"base": _stand_in(PROBLEMS / "base.toml", "base", "static"),
            "arm": _stand_in(PROBLEMS / "arm.toml", "arm", "motion")}
    with pytest.raises(CalibError) as err:
        solve_problem(spec, uses=uses, validate=False)
    assert str(err.value) == (
        f"{spec.path}: uses.arm: the joint problem takes an arm's frames from static poses "
        'with joints and a URDF; arm.toml has sampling = "motion": solve it on its own')


def test_a_base_given_by_its_exports_is_read_again_from_its_file(tmp_path: Path) -> None:
    """The joint solve needs the base's samples: a base given by its exports alone (as the
    command gives a problem solved before) is solved again from its file, whose recordings
    are read again: here removed after the files were loaded, so the error is the base
    file's own, naming its missing rotation recording."""
    for f in ("base.toml", "arm.toml", "whole_robot.toml"):
        shutil.copy(PROBLEMS / f, tmp_path / f)
    (tmp_path / "recordings").symlink_to(PROBLEMS / "recordings")
    spec = load_problem(tmp_path / "whole_robot.toml")
    arm = _stand_in(tmp_path / "arm.toml", "arm", "static")
    (tmp_path / "recordings").unlink()
    with pytest.raises(CalibError) as err:
        solve_problem(spec, uses={"base": Exports(), "arm": arm}, validate=False)
    assert f" {tmp_path / 'base.toml'}:" in str(err.value)  # after the joint file's name
    assert "data.rotation_bags: 'recordings/base_rotation.bag': no such file" in str(err.value)

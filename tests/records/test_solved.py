"""records/solved.py, exports.py and calibrations/validation.py's records: the exports cross
process boundaries (pickled), a kind's record is checked on the way in, and the validation's
result.json data written out by hand."""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from casadi_calib.calibrations import ZeroPose
from casadi_calib.calibrations.validation import HeldOut, HeldOutGroup, HeldOutSample, NotValidated
from casadi_calib.errors import CalibError
from casadi_calib.kinds.arm_records import ArmEstimates
from casadi_calib.kinds.base_centre import BaseExports
from casadi_calib.kinds.base_yaw import YawExports
from casadi_calib.records.estimates import Estimates, ScalarEstimate
from casadi_calib.records.exports import Exports, exports_as
from casadi_calib.records.solved import Solved, estimates_as, exports_of


def test_exports_survive_a_pickle_and_are_checked_by_role() -> None:
    zero = ZeroPose(np.eye(4), 1e-6 * np.eye(6))
    exports = BaseExports(status="ok", zero_pose=zero, active_zero_pose=np.eye(4))
    back = pickle.loads(pickle.dumps(exports))
    np.testing.assert_array_equal(back.zero_pose.T, zero.T)
    np.testing.assert_array_equal(back.zero_pose.covariance, zero.covariance)
    assert back.status == "ok" and exports_of(back) is back
    assert exports_as(back, BaseExports, "base") is back
    with pytest.raises(CalibError, match=r"\[uses\] yaw: got the exports BaseExports, expected "
                       "YawExports"):
        exports_as(back, YawExports, "yaw")
    with pytest.raises(CalibError, match="estimates Estimates, expected ArmEstimates"):
        estimates_as(Estimates(), ArmEstimates)
    assert Exports().status == ""


def test_held_out_validation_is_written_as_result_json_has_it() -> None:
    separate = HeldOut("separate recording", 1, 0, [], groups=(
        HeldOutGroup("force", "N", 0.5, 0.4, 1.25),), units=(("fx", "N"),),
        per_sample=(HeldOutSample(0, (0.5,), (("fx", 0.5),)),))
    doc = HeldOut("leave-one-window-out", 2, 1, ["w"], groups=(
        HeldOutGroup("position", "mm", 1.0, 2.0, 0.5, 3.0),
        HeldOutGroup("rotation", "deg", None, 0.1, None)),
        units=(("x", "mm"), ("rx", "deg")),
        per_sample=(HeldOutSample(0, (1.0, None), (("x", 1.0), ("rx", None))),
                    HeldOutSample(1, (1.0, 0.2), (("x", -1.0), ("rx", 0.2)))),
        separate_recording=separate)
    expected = {
        "method": "leave-one-window-out", "samples": 2, "skipped_folds": 1, "warnings": ["w"],
        "position_rms_mm": 1.0, "position_predicted_rms_mm": 2.0, "position_ratio": 0.5,
        "position_predicted_rms_mm_fitted_noise": 3.0,
        "rotation_rms_deg": None, "rotation_predicted_rms_deg": 0.1, "rotation_ratio": None,
        "units": {"x": "mm", "rx": "deg"},
        "per_sample": [
            {"sample": 0, "position_mm": 1.0, "rotation_deg": None,
             "error": {"x": 1.0, "rx": None}},
            {"sample": 1, "position_mm": 1.0, "rotation_deg": 0.2,
             "error": {"x": -1.0, "rx": 0.2}}],
        "separate_recording": {
            "method": "separate recording", "samples": 1, "skipped_folds": 0, "warnings": [],
            "force_rms_N": 0.5, "force_predicted_rms_N": 0.4, "force_ratio": 1.25,
            "units": {"fx": "N"},
            "per_sample": [{"sample": 0, "force_N": 0.5, "error": {"fx": 0.5}}]},
    }
    got = doc.to_json()
    assert got == expected and list(got) == list(expected)
    none = HeldOut("none", 4, 4, ["no fold"], reason="no fold of held-in samples could be solved")
    assert none.to_json() == {"method": "none", "samples": 4, "skipped_folds": 4,
                              "warnings": ["no fold"],
                              "reason": "no fold of held-in samples could be solved"}
    assert list(NotValidated("one drive").to_json()) == ["method", "reason", "warnings"]
    assert NotValidated("no recording", reason_last=True).to_json() == {
        "method": "none", "warnings": [], "reason": "no recording"}


def _text(text: str) -> Any:
    return lambda path: path.write_text(text, encoding="utf-8")


def _raise(err: Exception) -> Any:
    def writer(path: Path) -> None:
        raise err
    return writer


def test_each_file_asked_for_is_written_and_a_failure_costs_that_file_only(
        tmp_path: Path) -> None:
    """Files the problem does not ask for are skipped (not the ones after them); bad input and
    the file system's errors are said in one line, any other exception as an internal error."""
    spec: Any = SimpleNamespace(outputs=("a.txt", "urdf", "gone.txt", "bug.yaml", "b.txt"))
    solved = Solved(spec, writers=[
        ("not_asked.txt", _text("x")), ("a.txt", _text("first")),
        ("urdf", _raise(CalibError("cannot place\n   the frame  tool0"))),
        ("gone.txt", lambda p: (p.parent / "missing" / p.name).write_text("y")),
        ("bug.yaml", _raise(ValueError("no frame\n  tool0"))), ("b.txt", _text("last"))])
    names, unwritten = solved.write(tmp_path)
    assert names == ["a.txt", "b.txt"]
    missing = tmp_path / "missing" / "gone.txt"
    assert unwritten == {
        "urdf": "cannot place the frame tool0",
        "gone.txt": f"[Errno 2] No such file or directory: '{missing}'",
        "bug.yaml": "internal error (please report): ValueError: no frame tool0"}
    assert (tmp_path / "a.txt").read_text() == "first"
    assert (tmp_path / "b.txt").read_text() == "last"
    assert not (tmp_path / "not_asked.txt").exists()


@dataclass(frozen=True)
class _Angle(Estimates):
    theta: ScalarEstimate


def test_a_solved_problem_gives_its_estimates_as_its_kind_s_record() -> None:
    solved = Solved(SimpleNamespace(outputs=()), estimates=_Angle(ScalarEstimate(0.1, None, "rad")),
                    exports=Exports(status="ok"))
    assert solved.estimates_as(_Angle) is solved.estimates
    with pytest.raises(CalibError, match="estimates _Angle, expected ArmEstimates"):
        solved.estimates_as(ArmEstimates)
    assert exports_of(solved) is solved.exports

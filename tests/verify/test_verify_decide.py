"""verify/run.py without a solve: ``decide`` on hand-built Verifications (each status's reasons
and notes, whole, their numbers from the changes by hand), ``load_old``'s refusals of a
result.json that is not an arm result, and ``shared_inputs`` of a ROS2 bag folder."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from casadi_calib.errors import InputError
from casadi_calib.records.estimates import Estimates
from casadi_calib.records.solved import Solved
from casadi_calib.verify.run import (
    OldResult,
    decide,
    load_old,
    one_sided,
    recorded_uses_variances,
    shared_inputs,
    shared_variances,
)
from tests.verify.test_verify_write import CHANGES, _verification

DEG = 180.0 / math.pi
WEAK = ("too weak to detect the tolerance: T_et.rz (smallest change detectable at 3 sigma "
        f"{3 * math.hypot(4e-4, 5e-4) * DEG:.4g} deg, tolerance {1.745e-3 * DEG:.4g} deg)")
"""The rz change of CHANGES: 3 sqrt(0.4^2 + 0.5^2) mrad against 1.745 mrad, in deg."""


def _fresh(**kwargs: Any) -> Any:
    v = _verification(status="", **kwargs)
    v.reasons.clear(), v.notes.clear(), v.replace.clear()
    return v


def test_a_moved_component_says_what_to_replace_or_its_outputs() -> None:
    v = decide(_fresh())
    assert v.status == "drifted"
    assert v.reasons[-1] == ("T_et changed: solve arm_new.toml and replace its outputs from "
                             "results/arm")
    assert WEAK in v.notes
    listed = decide(_fresh(old={"outputs": ["calibration.yaml", "urdf_origins.xml"]}))
    assert listed.replace == ["calibration.yaml", "urdf_origins.xml"]
    assert listed.reasons[-1] == ("T_et changed: solve arm_new.toml and replace "
                                  "calibration.yaml, urdf_origins.xml from results/arm")


ABOVE = "the changes are significant but within the tolerance"
BELOW = ("it fits better than its noise model predicts (is the [noise] too pessimistic, or the "
         'poses noise-free? gate = "upper" leaves this side out)')


@pytest.mark.parametrize(("where", "gate", "meaning"), [
    ("above", "two-sided", ABOVE), ("below", "two-sided", BELOW), ("above", "upper", ABOVE),
    ("below", "upper", None), ("above", "off", None), ("below", "off", None)])
def test_a_holding_calibration_names_a_chi2_outside_its_range(where: str, gate: str,
                                                              meaning: str | None) -> None:
    """The note on a chi2 outside its range under the old calibration follows the file's
    ``[noise] gate``, as its solve's gate does: ``"upper"`` names only a chi2 above the
    range (noise-free poses fit far better than their noise), ``"off"`` neither side."""
    v = _fresh(evaluation={"chi2": 45.678, "range": [2.0, 29.5], "status": where})
    v.spec.noise.gate = gate
    v.changes = [c for c in CHANGES if not c.moved]
    decide(v)
    assert v.status == "holds"
    notes = [n for n in v.notes if "under the old calibration" in n]
    if meaning is None:
        assert notes == []
    else:
        assert notes == [f"under the old calibration the new recording's chi2 45.68 is {where} "
                         f"its range [2, 29.5]: {meaning}"]
    if where == "below" and meaning is not None:
        # the new problem reads the old fit's own recordings: below its range as expected
        own = _fresh(evaluation={"chi2": 1.5, "range": [2.0, 29.5], "status": where})
        own.spec.noise.gate, own.changes, own.shared_inputs = gate, v.changes, ["arm.bag"]
        assert [n for n in decide(own).notes if "under the old calibration" in n] == [
            "under the old calibration the new recording's chi2 1.5 is below its range [2, "
            "29.5]: as expected of recordings the old calibration was fitted to (their "
            "residuals have fewer degrees of freedom than the range assumes)"]
    quiet = _fresh(evaluation={"chi2": 12.0, "range": [2.0, 29.5], "status": "ok"})
    quiet.changes = v.changes
    assert not any("under the old calibration" in n for n in decide(quiet).notes)


def test_a_doubtful_new_fit_is_suspect_with_its_first_two_warnings() -> None:
    v = _fresh()
    v.solved = Solved(spec=v.spec, estimates=Estimates(), warnings=["w1", "w2", "w3"],
                      uses_suspect=True)
    assert decide(v).status == "suspect"
    assert v.reasons == ["the new recording's own fit is doubtful (its fit-quality gate: w1; w2)"]
    bare = _fresh()
    bare.solved = Solved(spec=bare.spec, estimates=Estimates(), uses_suspect=True)
    assert decide(bare).reasons == [
        "the new recording's own fit is doubtful (its fit-quality gate: suspect)"]


def _result(tmp_path: Path, document: Any) -> Path:
    folder = tmp_path / "old"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(document))
    return folder


def test_a_result_json_that_is_not_an_arm_result_is_one_line(tmp_path: Path) -> None:
    spec: Any = SimpleNamespace(kind="arm", path=Path("arm.toml"))
    folder = _result(tmp_path, [1, 2])
    with pytest.raises(InputError) as raised:
        load_old(folder, spec)
    assert str(raised.value) == (f"verify: {folder / 'result.json'}: format 'list', expected "
                                 "'casadi_calib.result/1' (a result.json of casadi-calib solve)")
    other = _result(tmp_path / "b", {"format": "casadi_calib.result/1", "kind": "arm",
                                     "estimates": {"C_bf": {}}})
    with pytest.raises(InputError) as raised:
        load_old(other, spec)
    assert str(raised.value) == (f"verify: {other / 'result.json'}: key 'estimates' has none of "
                                 "T_ba, T_et, r_e_me (a result of another problem?)")


def test_a_ros2_bag_folder_read_by_both_is_shared(tmp_path: Path) -> None:
    bag = tmp_path / "arm_mcap"
    bag.mkdir()
    (bag / "arm_mcap_0.mcap").write_bytes(b"messages")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    other = tmp_path / "other.bag"
    other.write_bytes(b"other messages")
    digest = hashlib.sha256(b"messages").hexdigest()
    spec: Any = SimpleNamespace(bags={"bags": [bag, other]})
    old = OldResult(tmp_path, {"inputs": [{"path": "recordings/arm_mcap/arm_mcap_0.mcap",
                                           "sha256": digest}]})
    assert shared_inputs(spec, old) == [str(bag)]


def test_each_result_s_shared_variance_or_the_new_one_for_an_old_result_without_it() -> None:
    """Per label ``(c_old, c_new)`` over the shared roles: the old result.json's
    ``uses_variances`` where it has them, the new result's for both where it does not (a
    result written before they were recorded), nothing for a role not shared; what of the
    record is not a finite variance is not read."""
    new = {"base": {"T_ba.x": 4e-8, "T_ba.rz": 9e-8}, "other": {"T_ba.x": 1e-8}}
    document = {"uses_variances": {"base": {"T_ba.x": 5e-8, "T_ba.rz": "?", "T_ba.y": -1.0,
                                            "T_ba.z": float("nan"), "T_et.x": True},
                                   "bad": [1.0]}}
    old = recorded_uses_variances(document)
    assert old == {"base": {"T_ba.x": 5e-8}}
    assert shared_variances(["base"], old, new) == {"T_ba.x": (5e-8, 4e-8),
                                                    "T_ba.rz": (9e-8, 9e-8)}
    assert shared_variances(["base"], {}, new) == {"T_ba.x": (4e-8, 4e-8),
                                                   "T_ba.rz": (9e-8, 9e-8)}
    assert shared_variances(["base", "other"], {}, new)["T_ba.x"] == pytest.approx(
        (5e-8, 5e-8), rel=1e-15)
    assert shared_variances([], old, new) == {}
    assert recorded_uses_variances({}) == {} == recorded_uses_variances({"uses_variances": 3})


def test_an_estimate_of_one_result_only_is_named_not_compared() -> None:
    old = {"T_ba": {}, "r_e_a": {}, "r_e_b": {}}
    new = {"T_ba": {}, "r_e_b": {}, "r_e_c": {}}
    assert one_sided(["T_ba", "r_e_a", "r_e_b", "r_e_c", "T_et"], old, new) == [
        "r_e_a: in the old result only, not compared",
        "r_e_c: in the new result only, not compared"]


@pytest.mark.parametrize(("status", "noted"), [("ok", False), (None, False), ("weak", True),
                                                ("suspect", True)])
def test_an_old_result_that_was_not_ok_is_noted(status: str | None, noted: bool) -> None:
    v = _fresh(old={"status": status} if status is not None else {})
    note = f"the old result was itself {status}"
    assert (note in decide(v).notes) == noted

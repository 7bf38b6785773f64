"""verify/write.py on a hand-built Verification (no solve): verify.json's fields, the command's
table (a line per component, its flag, the evaluation's line, the decision), verify.html (the
status's colour, the rows, one figure per estimate and unit with the plotted numbers in mm and
deg by hand, the per-sample errors) and both files written."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from unittest import mock

import numpy as np
import pytest

from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.records.estimates import Estimates
from casadi_calib.records.solved import Solved
from casadi_calib.verify import write
from casadi_calib.verify.compare import Change
from casadi_calib.verify.run import OldResult, Verification

DEG = 180.0 / math.pi


def _change(component: str, unit: str, change: float, sigma_old: float | None,
            sigma_new: float | None, tolerance: float, estimate: str = "T_et") -> Change:
    """A component's change as compare.py computes it: the combined sigma sqrt(old^2 + new^2),
    the threshold max(3 sigma, tolerance), moved beyond it, 3 sigma detectable."""
    if sigma_old is None or sigma_new is None:
        return Change(estimate, component, unit, None, None, change, sigma_old, sigma_new, None,
                      None, tolerance, None, False, None, False)
    sigma = math.hypot(sigma_old, sigma_new)
    threshold = max(3 * sigma, tolerance)
    return Change(estimate, component, unit, None, None, change, sigma_old, sigma_new, sigma,
                  abs(change) / sigma if sigma else None, tolerance, threshold,
                  abs(change) > threshold, 3 * sigma, 3 * sigma > tolerance)


CHANGES = [
    _change("x", "m", 1.2e-3, 8e-5, 1e-4, 5e-4),          # moved: 1.2 mm > 0.5 mm, 9.4 sigma
    _change("y", "m", -1e-4, 8e-5, 1e-4, 5e-4),           # ok
    _change("z", "m", 2e-4, None, 1e-4, 5e-4),            # undetermined
    _change("rz", "rad", 1e-4, 4e-4, 5e-4, 1.745e-3),     # too weak: 3 sigma 1.92 mrad
    _change("f", "N", 0.0, 0.0, 0.0, 0.1, "force"),       # held (not SI: shown in N)
]
EVALUATION = {"chi2": 12.345, "dof": 10, "range": [2.0, 29.5], "status": "ok",
              "rms_mm": 0.4123, "rms_deg": 0.0214,
              "per_sample": {"position_mm": [0.3, 0.5], "rotation_deg": [0.01, 0.03]},
              "expected_mm": 0.4, "expected_deg": 0.025}
OLD = {"file": "arm.toml", "status": "ok", "created_utc": "2026-12-24T10:00:00Z",
       "solves": {"arm": {"model_error": {"position_m": 1e-4}}, "base": {"chi2": 3.0}}}


def _verification(status: str = "drifted", evaluation: Any = EVALUATION,
                  old: dict[str, Any] = OLD) -> Verification:
    spec: Any = SimpleNamespace(name="arm", kind="arm", path=Path("labs/arm_new.toml"),
                                noise=SimpleNamespace(gate="two-sided"))
    solved = Solved(spec=spec, estimates=Estimates(), warnings=["a new-fit warning"])
    return Verification(spec, OldResult(Path("results/arm"), old), solved,
                        Tolerance(0.5, 0.1), list(CHANGES), evaluation, status,
                        reasons=["T_et.x moved by 1.2 mm (6.7 sigma)"],
                        replace=["calibration.yaml"], notes=["the recordings share no file"],
                        shared_inputs=[], time_s=1.5)


def test_verify_json_says_what_moved_and_what_to_replace() -> None:
    doc = write.document(_verification())
    assert doc["format"] == "casadi_calib.verify/1"
    assert (doc["problem"], doc["kind"], doc["file"]) == ("arm", "arm", "labs/arm_new.toml")
    assert (doc["status"], doc["exit_code"]) == ("drifted", 4)
    assert doc["reasons"] == ["T_et.x moved by 1.2 mm (6.7 sigma)"]
    assert doc["notes"] == ["the recordings share no file"]
    assert doc["moved"] == ["T_et.x"]
    assert doc["too_weak"] == ["T_et.rz"]  # the undetermined z has no sigma to be weak by
    assert doc["replace"] == ["calibration.yaml"]
    assert doc["tolerance"] == {"position_mm": 0.5, "rotation_deg": 0.1}
    assert doc["changes"] == [json.loads(json.dumps(c.as_dict())) for c in CHANGES]
    assert doc["evaluation"] == EVALUATION
    assert doc["new_fit"] == {"status": "ok", "warnings": ["a new-fit warning"],
                              "fit_quality": {}, "estimates": {}}
    assert doc["old"] == {"folder": "results/arm", "file": "arm.toml", "status": "ok",
                          "created_utc": "2026-12-24T10:00:00Z",
                          "model_error": {"arm": {"position_m": 1e-4}}}
    assert doc["time_s"] == 1.5 and doc["units"].startswith("SI (m, rad) in change")
    bare = write.document(_verification(evaluation=None, old={"solves": {"arm": {}}}))
    assert bare["evaluation"] == {"available": False,
                                  "reason": "a arm problem is compared by its components only"}
    assert bare["old"]["model_error"] is None and bare["old"]["file"] is None


def test_the_table_a_line_per_component_then_the_decision() -> None:
    lines = write.table(_verification()).splitlines()
    header = lines[0].split("  ")
    assert [h.strip() for h in header if h.strip()] == [
        "component", "change", "combined 1-sigma", "n sigma", "threshold",
        "3-sigma detectable"]
    rows = {line.split()[0]: line for line in lines[1:6]}
    assert rows["T_et.x"].split("  ")[0] == "T_et.x" and rows["T_et.x"].endswith("MOVED")
    assert "1.2 mm" in rows["T_et.x"] and f" {1.2 / math.hypot(0.08, 0.1):.1f} " in rows["T_et.x"]
    assert f"{math.hypot(0.08, 0.1):.4g} mm" in rows["T_et.x"]
    assert rows["T_et.y"].endswith("ok") and rows["T_et.z"].endswith("undetermined")
    assert rows["T_et.rz"].endswith("too weak") and rows["force.f"].endswith("held")
    assert f"{1e-4 * DEG:.4g} deg" in rows["T_et.rz"] and "0 N" in rows["force.f"]
    # the columns line up: each starts where its header does; no line ends in spaces
    starts = [lines[0].index(h) for h in ("change", "combined 1-sigma", "n sigma")]
    for line in lines[1:6]:
        assert all(line[s - 2:s] == "  " and line[s] != " " for s in starts), line
    assert all(line == line.rstrip() for line in lines)
    assert lines[6] == ("under the old calibration: chi2 12.35 for 10 dof, range [2, 29.5] "
                        "(ok); per-sample RMS 0.412 mm, 0.0214 deg")
    assert lines[7:] == ["arm: DRIFTED against results/arm",
                         "  T_et.x moved by 1.2 mm (6.7 sigma)",
                         "note: the recordings share no file"]
    without = write.table(_verification(evaluation={"available": False, "reason": "x"}))
    assert "under the old calibration" not in without


def test_verify_html_rows_colours_and_figures() -> None:
    bars: list[tuple[Any, ...]] = []
    points: list[tuple[Any, ...]] = []

    def errorbars(*args: Any, **kwargs: Any) -> str:
        bars.append(args)
        return "<svg>bars</svg>"

    def scatter(*args: Any, **kwargs: Any) -> str:
        points.append((*args, kwargs))
        return "<svg>points</svg>"

    with mock.patch.object(write.svg, "errorbars", errorbars), \
            mock.patch.object(write.svg, "scatter", scatter):
        page = write.html(_verification())
    assert page.startswith('<!DOCTYPE html><html><head><meta charset="utf-8">\n'
                           "<title>verify arm: drifted</title>")
    assert '<span style="color:#d62728">drifted</span></h1>' in page
    assert ("<p>New recording: labs/arm_new.toml; old result: results/arm (created "
            "2026-12-24T10:00:00Z).</p>") in page
    assert "<li>T_et.x moved by 1.2 mm (6.7 sigma)</li><li>the recordings share no file</li>" \
        in page
    assert ('<tr><td class="l">T_et.x</td><td>1.2 mm</td><td>0.08 mm</td><td>0.1 mm</td>'
            f"<td>{math.hypot(0.08, 0.1):.4g} mm</td><td>{1.2 / math.hypot(0.08, 0.1):.2f}</td>"
            "<td>0.5 mm</td><td>yes</td></tr>") in page
    assert '<tr><td class="l">T_et.z</td>' in page and "<td>-</td><td>-</td><td>no</td>" in page
    assert page.count("<figure>") == page.count("</figure>") == 5 and "XX" not in page
    assert page.endswith("</body></html>\n")
    # one figure per estimate and unit: T_et in mm, T_et in deg, force in N
    assert [(b[0], b[2], b[3]) for b in bars] == [
        (["x", "y", "z"], "T_et: new minus old, +-1 sigma", "mm"),
        (["rz"], "T_et: new minus old, +-1 sigma", "deg"),
        (["f"], "force: new minus old, +-1 sigma", "N")]
    (old_label, old, s_old), (new_label, new, s_new) = bars[0][1]
    assert (old_label, new_label) == ("old (at 0)", "new")
    np.testing.assert_array_equal(old, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(new, [1.2, -0.1, 0.2], rtol=1e-12)
    np.testing.assert_allclose(s_old, [0.08, 0.08, np.nan], rtol=1e-12)
    np.testing.assert_allclose(s_new, [0.1, 0.1, 0.1], rtol=1e-12)
    np.testing.assert_allclose(bars[0][4], [0.5, 0.5, np.nan], rtol=1e-12)
    assert bars[0][5] == "threshold max(3 sigma, tolerance)"
    np.testing.assert_allclose(bars[1][1][1][1], [1e-4 * DEG], rtol=1e-12)
    np.testing.assert_allclose(bars[2][4], [0.1], rtol=1e-12)  # N, unscaled
    (pos, rot) = points
    assert pos[1:4] == ("per-sample position error under the old calibration", "sample", "mm")
    assert rot[1:4] == ("per-sample rotation error under the old calibration", "sample", "deg")
    np.testing.assert_array_equal(pos[0][0][2], [0.3, 0.5])
    assert pos[4]["hline"] == (0.4, "expected RMS") and rot[4]["hline"] == (0.025,
                                                                             "expected RMS")
    # an evaluation without its expected RMS draws the line at 0
    bare = {k: v for k, v in EVALUATION.items() if not k.startswith("expected")}
    points.clear()
    with mock.patch.object(write.svg, "scatter", scatter):
        write.html(_verification(evaluation=bare))
    assert [p[4]["hline"] for p in points] == [(0.0, "expected RMS")] * 2


@pytest.mark.parametrize(("status", "colour"), [("holds", "#2ca02c"), ("suspect", "#ff7f0e")])
def test_verify_html_status_colours(status: str, colour: str) -> None:
    page = write.html(_verification(status=status, evaluation=None))
    assert f'<span style="color:{colour}">{status}</span>' in page
    assert "<p>Not available for a arm problem (the components above decide).</p>" in page


def test_both_files_are_written(tmp_path: Path) -> None:
    v = _verification()
    paths = write.write(v, tmp_path)
    assert paths == [tmp_path / "verify.json", tmp_path / "verify.html"]
    doc = json.loads(paths[0].read_text())
    assert doc["status"] == "drifted" and doc["moved"] == ["T_et.x"]
    assert paths[1].read_text().startswith("<!DOCTYPE html>")

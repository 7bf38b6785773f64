"""batch.py's text for the user, on stand-in outcomes: the summary table's columns
padded to their widest cell, a failed problem's dashes and where its error went, the estimates
under their row and the warnings after the table; the progress and status lines; an outcome
as ``--json`` gives it (every expected line written out by hand, the padding counted); and
result.json's first entries, of the bundled zero-pose problem (no recording to solve)."""

from __future__ import annotations

from pathlib import Path

import pytest

from casadi_calib.batch import Outcome, _status_line, print_progress, summary_table


def _outcomes() -> list[Outcome]:
    """A solved arm (its estimates and a two-line warning), a failed force, and a base that
    solved but whose folder could not be written (its estimates kept, the error elsewhere)."""
    return [
        Outcome(Path("a.toml"), "arm", "arm", "ok", time_s=12.34, headline="T_ba z 1.0 mm",
                chi2="1.02", estimates=["T_ba: x +1.0 mm"], warnings=["weak\n   component"]),
        Outcome(Path("f.toml"), "force", "force", "failed", error="f.toml: bad"),
        Outcome(Path("b.toml"), "base_long_name", "base", "failed", headline="r 1 mm",
                estimates=["r: 1 mm"], warnings=["first", "second"]),
    ]


def test_the_summary_table_pads_each_column_to_its_widest_cell() -> None:
    """Widths (counted by hand): problem 14 ("base_long_name"), kind 5 ("force"), status 6,
    chi2/dof 8 (the heading), time 6 ("12.3 s"); two spaces between columns; the result
    column unpadded; a warning's whitespace made one line."""
    assert summary_table(_outcomes()).split("\n") == [
        "problem" + " " * 9 + "kind" + " " * 3 + "status" + " " * 2 + "chi2/dof" + " " * 2
        + "time" + " " * 4 + "result",
        "arm" + " " * 13 + "arm" + " " * 4 + "ok" + " " * 6 + "1.02" + " " * 6 + "12.3 s"
        + " " * 2 + "T_ba z 1.0 mm",
        "    T_ba: x +1.0 mm",
        "force" + " " * 11 + "force" + " " * 2 + "failed" + " " * 2 + "-" + " " * 9 + "-"
        + " " * 7 + "(error on stderr)",
        "base_long_name" + " " * 2 + "base" + " " * 3 + "failed" + " " * 2 + "-" + " " * 9
        + "-" + " " * 7 + "r 1 mm (not saved: error on stderr)",
        "    r: 1 mm",
        "warning: arm: weak component",
        "warning: base_long_name: first",
        "warning: base_long_name: second",
    ]


def test_the_status_and_progress_lines(capsys: pytest.CaptureFixture[str]) -> None:
    """A solved problem's status line gives its status and time (to 0.1 s), a failed one's says
    FAILED; progress goes to stderr after the command's name."""
    solved, failed, _ = _outcomes()
    assert _status_line(solved) == "      arm: ok in 12.3 s"
    assert _status_line(failed) == "      force: FAILED"
    print_progress("[1/2] solving arm")
    out, err = capsys.readouterr()
    assert (out, err) == ("", "casadi-calib: [1/2] solving arm\n")


def test_an_outcome_as_json() -> None:
    """``--json``'s record of an outcome: the time to the millisecond, an empty error or
    chi2 as null, the folder as text (null for a failed problem)."""
    solved, failed, _ = _outcomes()
    solved.folder = Path("out/arm")
    solved.time_s = 12.34567
    assert solved.as_dict() == {
        "file": "a.toml", "name": "arm", "kind": "arm", "status": "ok", "error": None,
        "folder": "out/arm", "time_s": 12.346, "headline": "T_ba z 1.0 mm",
        "warnings": ["weak\n   component"], "chi2_per_dof": "1.02", "not_written": {}}
    assert failed.as_dict() == {
        "file": "f.toml", "name": "force", "kind": "force", "status": "failed",
        "error": "f.toml: bad", "folder": None, "time_s": 0.0, "headline": "",
        "warnings": [], "chi2_per_dof": None, "not_written": {}}


def test_result_json_opens_with_the_documented_entries(tmp_path: Path) -> None:
    """result.json's first entries as docs/problem-files.md names them, for the bundled
    zero-pose problem (no recording: the one solve here, milliseconds): its format, name,
    kind, file, status and an empty ``weak``."""
    import json

    from casadi_calib.batch import run_batch

    problem = Path(__file__).resolve().parents[1] / "problems" / "zero_pose.toml"
    (outcome,) = run_batch([problem], tmp_path, report=False)
    document = json.loads((tmp_path / "zero_pose" / "result.json").read_text())
    assert list(document)[:7] == ["format", "casadi_calib", "problem", "kind", "file", "status",
                                  "weak"]
    assert {k: document[k] for k in ("format", "problem", "kind", "file", "status", "weak")} == {
        "format": "casadi_calib.result/1", "problem": "zero_pose", "kind": "zero_pose",
        "file": str(problem), "status": "ok", "weak": []}
    assert outcome.status == "ok"

"""batch.py's text for the user, on stand-in outcomes: the summary table's columns
padded to their widest cell, a failed problem's dashes and where its error went, the estimates
under their row and the warnings after the table; the progress and status lines; an outcome
as ``--json`` gives it (every expected line written out by hand, the padding counted); and
result.json's first entries, of the bundled zero-pose problem (no recording to solve)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from casadi_calib.batch import Outcome, _status_line, print_progress, sha256, summary_table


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
    kind, file, status and an empty ``weak``; every key the documentation's table names; the
    input's size and hash."""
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
    # the table of docs/problem-files.md ("result.json"), its keys written out
    documented = {"format", "casadi_calib", "problem", "kind", "file", "status", "weak",
                  "inputs", "uses", "samples", "noise", "estimates", "solves", "sampling",
                  "warnings", "outputs", "outputs_not_written", "time_s", "created_utc",
                  "versions", "file_relative", "units", "frames", "time_offsets",
                  "cross_covariance", "fit_quality", "validation"}
    assert documented <= set(document), documented - set(document)
    data = problem.read_bytes()  # its one input, the file itself: size and hash by hashlib
    assert document["inputs"] == [{"path": str(problem), "bytes": len(data),
                                   "sha256": hashlib.sha256(data).hexdigest()}]


PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def test_the_progress_of_a_batch_and_its_refusals_in_one_line(tmp_path: Path) -> None:
    """run_batch's progress: the count, name, kind and file before the solve, the status line
    after; a file whose path loops is "cannot read" with the system's reason (os.strerror);
    two files of one name: the second refused, naming the first."""
    import errno
    import os
    import re

    from casadi_calib.batch import load_batch, run_batch

    said: list[str] = []
    run_batch([PROBLEMS / "zero_pose.toml"], tmp_path / "out", progress=said.append,
              report=False)
    assert said[0] == "[1/1] solving zero_pose (zero_pose, zero_pose.toml)"
    assert re.fullmatch(r" {6}zero_pose: ok in [0-9]+\.[0-9] s", said[1]) and len(said) == 2
    loop = tmp_path / "loop.toml"
    loop.symlink_to(loop)
    _, (failed,) = load_batch([loop])
    assert (failed.name, failed.kind, failed.status) == ("loop", "?", "failed")
    assert failed.error == f"{loop}: cannot read: {os.strerror(errno.ELOOP)}"
    (tmp_path / "a").mkdir()
    again = tmp_path / "a" / "zero_pose.toml"
    again.write_text((PROBLEMS / "zero_pose.toml").read_text())
    specs, (twice,) = load_batch([PROBLEMS / "zero_pose.toml", again])
    assert [s.path for s in specs] == [PROBLEMS / "zero_pose.toml"]
    assert twice.error == (f"{again}: name 'zero_pose' is also the name of "
                           f"{PROBLEMS / 'zero_pose.toml'}: their result folders would collide")


@pytest.mark.parametrize(("raised", "error"), [
    ("data", "{path}: too few windows"),
    ("os", "{path}: [Errno 2] No such file or directory: 'x.bag'"),
    ("bug", "internal error (please report): KeyError: 'T_ba'"),
])
def test_a_failed_solve_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    raised: str, error: str) -> None:
    """The solve stood in by one raising: the package's error as its message on one line (its
    line break and indent one space); a
    file the system cannot read, the problem file first; anything else, an internal error
    with the exception's type. The status failed, no folder."""
    from casadi_calib import batch
    from casadi_calib.errors import DataError
    from casadi_calib.pipeline import load_problem

    spec = load_problem(PROBLEMS / "zero_pose.toml")
    errors = {"data": DataError(f"{spec.path}: too few\n  windows"),
              "os": FileNotFoundError(2, "No such file or directory", "x.bag"),
              "bug": KeyError("T_ba")}

    def solve(*args: object) -> None:
        raise errors[raised]

    monkeypatch.setattr(batch, "solve_problem", solve)
    outcome = batch._solve_and_write(spec, {}, tmp_path)
    assert (outcome.status, outcome.folder, outcome.name) == ("failed", None, "zero_pose")
    assert outcome.error == error.format(path=spec.path)


def test_a_serial_batch_solves_each_in_turn(tmp_path: Path) -> None:
    """One job, two files: each one's progress then its status line before the next starts
    (solved here, in turn: no worker pool, whose lines would come out of order)."""
    import re
    import shutil

    from casadi_calib.batch import run_batch

    shutil.copy(PROBLEMS / "zero_pose.toml", tmp_path / "second.toml")
    said: list[str] = []
    run_batch([PROBLEMS / "zero_pose.toml", tmp_path / "second.toml"], tmp_path / "out",
              progress=said.append, report=False)
    assert [re.sub(r"[0-9]+\.[0-9] s$", "T s", line) for line in said] == [
        "[1/2] solving zero_pose (zero_pose, zero_pose.toml)", "      zero_pose: ok in T s",
        "[2/2] solving second (zero_pose, second.toml)", "      second: ok in T s"]


def test_what_could_not_be_written_is_in_result_json_and_the_outcome(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An output file the disk refused (Solved.write stood in to report one): named with why
    in result.json's ``outputs_not_written`` and the outcome's ``unwritten``, the others
    written. A result folder that cannot be written at all: failed, one line saying so, no
    folder, the solve's time and headline kept for the table (zero pose: the inverse of the
    file's T_vr = (Rz(90 deg), [12, -4, 153] mm) is -Rz(-90 deg) t = [+4, +12, -153] mm)."""
    import json

    from casadi_calib import batch
    from casadi_calib.records.solved import Solved

    original = Solved.write

    def refusing(self: Solved, tmp: Path) -> tuple[list[str], dict[str, str]]:
        names, failed = original(self, tmp)
        (tmp / "zero_pose.yaml").unlink()
        return [n for n in names if n != "zero_pose.yaml"], {
            **failed, "zero_pose.yaml": "No space left on device"}

    monkeypatch.setattr(Solved, "write", refusing)
    (outcome,) = batch.run_batch([PROBLEMS / "zero_pose.toml"], tmp_path / "out", report=False)
    document = json.loads((tmp_path / "out" / "zero_pose" / "result.json").read_text())
    assert document["outputs_not_written"] == {"zero_pose.yaml": "No space left on device"}
    assert outcome.unwritten == {"zero_pose.yaml": "No space left on device"}
    folder = tmp_path / "ro" / "zero_pose"

    def cannot(target: Path, fill: object, ours: object) -> None:
        raise PermissionError(13, "Permission denied", str(target))

    monkeypatch.setattr(batch, "write_folder", cannot)
    (outcome,) = batch.run_batch([PROBLEMS / "zero_pose.toml"], tmp_path / "ro", report=False)
    assert outcome.error == (
        f"{PROBLEMS / 'zero_pose.toml'}: cannot write the result folder {folder}: [Errno 13] "
        f"Permission denied: '{folder}' (the problem solved: its estimates are in the summary, "
        "nothing was saved)")
    assert (outcome.status, outcome.folder) == ("failed", None)
    assert isinstance(outcome.time_s, float) and outcome.time_s >= 0.0
    assert outcome.headline == "zero pose xyz [+4.0, +12.0, -153.0] mm"


def test_a_file_that_fails_validation_is_a_failed_outcome_of_its_own(tmp_path: Path) -> None:
    """load_batch: a file the parser refuses (no such file; a key of the wrong type) is a
    failed outcome for that file, named by its stem, kind unknown, the parser's one line."""
    from casadi_calib.batch import load_batch

    missing, wrong = tmp_path / "missing.toml", tmp_path / "wrong.toml"
    wrong.write_text('kind = "force"\ndescription = 3\n')
    specs, failed = load_batch([missing, wrong])
    assert specs == []
    assert [(o.file, o.name, o.kind, o.status, o.error) for o in failed] == [
        (missing, "missing", "?", "failed", f"{missing}: no such problem file"),
        (wrong, "wrong", "?", "failed",
         f"{wrong}:2: description: expected a string, got integer 3")]


def test_a_worker_that_died_fails_its_problem_only(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Two jobs, two files; the pool stood in by one whose first worker dies (a pool's
    BrokenProcessPool, as when the system kills it for memory): that problem fails with one
    line naming it, the other is solved here (a real pool is seconds of process starts)."""
    import concurrent.futures
    import shutil
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool
    from typing import Any

    from casadi_calib.batch import run_batch

    class Pool:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            self.calls = 0

        def submit(self, fn: Any, *args: Any) -> Future[Any]:
            future: Future[Any] = Future()
            self.calls += 1
            if self.calls == 1:
                future.set_exception(BrokenProcessPool("a worker was killed"))
            else:
                future.set_result(fn(*args))
            return future

        def shutdown(self, cancel_futures: bool = False) -> None:
            pass

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", Pool)
    shutil.copy(PROBLEMS / "zero_pose.toml", tmp_path / "second.toml")
    outcomes = run_batch([PROBLEMS / "zero_pose.toml", tmp_path / "second.toml"],
                         tmp_path / "out", jobs=2, report=False)
    by_name = {o.name: o for o in outcomes}
    assert (by_name["zero_pose"].status, by_name["zero_pose"].error) == (
        "failed", f"{PROBLEMS / 'zero_pose.toml'}: worker failed: a worker was killed")
    assert by_name["second"].status == "ok" and len(outcomes) == 2


def test_a_file_rewritten_since_it_was_hashed_hashes_anew(tmp_path: Path) -> None:
    """``batch.sha256`` keeps what it read per file while the file is unchanged; a file
    rewritten (another size and modification time) is read again: hashlib's digest of each
    content, never the first one's."""
    f = tmp_path / "rec.bag"
    f.write_bytes(b"first")
    assert sha256(f) == hashlib.sha256(b"first").hexdigest()
    assert sha256(f) == hashlib.sha256(b"first").hexdigest()
    f.write_bytes(b"second, longer")
    assert sha256(f) == hashlib.sha256(b"second, longer").hexdigest()

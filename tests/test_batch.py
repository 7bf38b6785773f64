"""The batch runner and the Python API: dependencies, parallel jobs, atomic result folders."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import casadi_calib
from casadi_calib.batch import load_batch, run_batch
from casadi_calib.outputs.folders import write_folder

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


def test_load_problem_and_solve_it_in_python() -> None:
    spec = casadi_calib.load_problem(PROBLEMS / "base_centre.toml")
    assert spec.kind == "base_centre" and spec.uses["yaw"] == PROBLEMS / "base_yaw.toml"
    solved = casadi_calib.solve_problem(spec)  # solves base_yaw first
    result = solved.results["centre"]
    assert isinstance(result, casadi_calib.Result)
    assert result["r_v_bv"].fixed == ("z",)
    # the simulated centre (problems/base_centre.truth.json), x and y within 4 sigma
    truth = json.loads((PROBLEMS / "base_centre.truth.json").read_text())["expected"]["r_v_bv"]
    r = result["r_v_bv"]
    assert all(abs(r.value.ravel()[k] - truth[k]) < 4 * r.std[k] for k in (0, 1))
    assert r.value.ravel()[2] == truth[2]  # the file's height, held fixed
    assert solved.estimates.zero_pose is not None and solved.exports.zero_pose is not None


def test_dependencies_come_first_and_a_failed_one_stops_its_dependents(tmp_path: Path) -> None:
    specs, failed = load_batch([PROBLEMS / "arm.toml"])
    assert [s.name for s in specs] == ["base", "arm"] and not failed
    base = (PROBLEMS / "base.toml").read_text().replace(
        '"recordings/', f'"{PROBLEMS}/recordings/'
    ).replace('base_topic = "/vicon/base/base"', 'base_topic = "/vicon/nobody/nobody"')
    (tmp_path / "base.toml").write_text(base)
    arm = (PROBLEMS / "arm.toml").read_text().replace(
        '"recordings/', f'"{PROBLEMS}/recordings/')
    (tmp_path / "arm.toml").write_text(arm)
    outcomes = run_batch([tmp_path / "arm.toml"], tmp_path / "out")
    by_name = {o.name: o for o in outcomes}
    assert by_name["base"].status == "failed" and "/vicon/nobody/nobody" in by_name["base"].error
    assert by_name["arm"].error == (
        f"{tmp_path / 'arm.toml'}: not solved: it uses base, which failed"
    )
    assert (by_name["arm"].status, by_name["arm"].folder) == ("failed", None)


def test_parallel_jobs_give_the_same_results(tmp_path: Path) -> None:
    files = [PROBLEMS / "base_yaw.toml", PROBLEMS / "force.toml", PROBLEMS / "base_centre.toml"]
    serial = run_batch(files, tmp_path / "serial")
    parallel = run_batch(files, tmp_path / "parallel", jobs=2)
    assert all(o.status == "ok" for o in serial + parallel), [o.error for o in parallel]
    for name in ("base_yaw", "force", "base_centre"):
        a = json.loads((tmp_path / "serial" / name / "result.json").read_text())["estimates"]
        b = json.loads((tmp_path / "parallel" / name / "result.json").read_text())["estimates"]
        assert a == b


def test_duplicate_names_are_refused(tmp_path: Path) -> None:
    text = (PROBLEMS / "force.toml").read_text().replace('"recordings/', f'"{PROBLEMS}/recordings/')
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "force.toml").write_text(text)
    specs, failed = load_batch([PROBLEMS / "force.toml", tmp_path / "a" / "force.toml"])
    assert len(specs) == 1
    (outcome,) = failed
    assert "name 'force' is also the name of" in outcome.error


def test_result_folder_is_replaced_whole_or_not_at_all(tmp_path: Path) -> None:
    folder = tmp_path / "out" / "arm"

    def fill(text: str) -> object:
        def write(tmp: Path) -> None:
            (tmp / "a.txt").write_text(text)
            (tmp / "b.txt").write_text(text)

        return write

    write_folder(folder, fill("old"))  # type: ignore[arg-type]

    def broken(tmp: Path) -> None:
        (tmp / "a.txt").write_text("new")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_folder(folder, broken)
    assert {p.name: p.read_text() for p in folder.iterdir()} == {"a.txt": "old", "b.txt": "old"}
    write_folder(folder, fill("new"))  # type: ignore[arg-type]
    assert {p.name: p.read_text() for p in folder.iterdir()} == {"a.txt": "new", "b.txt": "new"}
    assert [p.name for p in folder.parent.iterdir()] == ["arm"]  # no temporary folders left


def test_a_scripted_casadi_constraint_joins_the_files(tmp_path: Path) -> None:
    spec = casadi_calib.load_problem(PROBLEMS / "arm.toml")
    free = casadi_calib.solve_problem(spec)
    tool_length = float(free.estimates.T_et.xyz[2])
    limit = tool_length - 0.002
    reach = casadi_calib.Constraint("tool length", lambda v: v["T_et"][2, 3], upper=limit)
    uses = {"base": casadi_calib.solve_problem(casadi_calib.load_problem(PROBLEMS / "base.toml"))}
    held = casadi_calib.solve_problem(spec, uses, constraints=[reach])
    assert held.estimates.T_et.xyz[2] <= limit + 1e-8
    assert abs(held.estimates.T_ba.xyz[2] - free.estimates.T_ba.xyz[2]) < 1e-8
    with pytest.raises(casadi_calib.CalibError, match="a force problem takes no constraints"):
        casadi_calib.solve_problem(casadi_calib.load_problem(PROBLEMS / "force.toml"),
                                   constraints=[reach])


def test_an_active_zero_pose_while_recording_is_composed(tmp_path: Path) -> None:
    """Poses recorded under vicon_bridge zero pose Z_0: the zero pose to set is T_vb^-1 Z_0."""
    from dataclasses import replace

    import numpy as np

    from casadi_calib import lie

    spec = casadi_calib.load_problem(PROBLEMS / "base.toml")
    plain = casadi_calib.solve_problem(spec)
    xyz, quat = (0.1, -0.2, 0.05), (0.0, 0.0, np.sin(0.15), np.cos(0.15))
    # the recordings are raw: declaring Z_0 only changes the zero pose to set, Z -> Z Z_0
    active = replace(spec, options=replace(spec.options, active_zero_pose=(xyz, quat)))
    composed = casadi_calib.solve_problem(active)
    Z0 = lie.transform(lie.quat_xyzw_to_rotation(np.asarray(quat)), np.asarray(xyz))
    Z = plain.exports.zero_pose.T
    np.testing.assert_allclose(composed.exports.zero_pose.T, Z @ Z0, atol=1e-12)
    text = (PROBLEMS / "base.toml").read_text() + (
        "[options.active_zero_pose]\nxyz = [0.1, -0.2, 0.05]\nquat_xyzw = [0, 0, 0.5, 0.5]\n"
    )
    (tmp_path / "z.toml").write_text(text.replace('"recordings/', f'"{PROBLEMS}/recordings/'))
    with pytest.raises(casadi_calib.SpecError, match=r"quat_xyzw: expected a unit quaternion"):
        casadi_calib.load_problem(tmp_path / "z.toml")


def test_the_bundled_examples_are_what_the_generator_writes(tmp_path: Path) -> None:
    from casadi_calib.simulate.scenarios import EXAMPLES, write_examples

    write_examples(EXAMPLES, tmp_path)  # as problems/generate.py: urdf "bundled:mobile_ur10"
    made = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    bundled = sorted(
        p.relative_to(PROBLEMS) for p in PROBLEMS.rglob("*")
        if p.is_file() and p.name != "generate.py" and "__pycache__" not in p.parts
    )
    assert made == bundled
    stale = [
        f"{p}: {moved}" for p in made
        if (moved := _first_difference(tmp_path / p, PROBLEMS / p)) is not None
    ]
    assert not stale, f"{stale}: regenerate with python problems/generate.py"


def test_the_generated_files_are_compared_by_their_numbers(tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    b.write_text('{"x": [0.3796496537842096, 2], "n": "tool"}')
    a.write_text('{"x": [0.37964965378420973, 2], "n": "tool"}')  # the last bit: agree
    assert _first_difference(a, b) is None
    a.write_text('{"x": [0.3796496637842096, 2], "n": "tool"}')  # 1e-8 moved: named
    assert _first_difference(a, b) == "number 0: 0.3796496637842096 against 0.3796496537842096"
    a.write_text('{"x": [0.3796496537842096, 2], "n": "base"}')
    assert _first_difference(a, b) == "the text differs (not only in numbers)"


# Two CPUs or OpenBLAS kernels differ in the last bits of the simulator's numbers; the largest
# such difference is a wheel's velocity, a 1 ms finite difference of a 32 rad angle: 2 ulp / 1 ms
# = 7e-12 rad/s. 1e-9 is well above that and well below any change the generator could make
# that a user would see (the simulated noise is 1e-4 to 1e-3; 1e-9 is 1 nm, 1 nrad).
_RTOL = _ATOL = 1e-9
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _first_difference(made: Path, bundled: Path) -> str | None:
    """The first number or text in which two generated files differ, or None when they agree."""
    if made.suffix == ".bag":
        return _first_difference_in_bags(made, bundled)
    a, b = made.read_text(), bundled.read_text()
    if _NUMBER.split(a) != _NUMBER.split(b):
        return "the text differs (not only in numbers)"
    return _first_difference_in_numbers(
        [float(x) for x in _NUMBER.findall(a)], [float(x) for x in _NUMBER.findall(b)], "number"
    )


def _first_difference_in_numbers(a: list[float], b: list[float], what: str) -> str | None:
    if len(a) != len(b):
        return f"{len(a)} numbers against {len(b)}"
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if not abs(x - y) <= _ATOL + _RTOL * abs(y):
            return f"{what} {k}: {x!r} against {y!r}"
    return None


def _first_difference_in_bags(made: Path, bundled: Path) -> str | None:
    """Topics, types, stamps and strings exactly; every float field within the tolerance."""
    from rosbags.highlevel import AnyReader

    def load(path: Path) -> list[tuple[str, str, int, list[object]]]:
        with AnyReader([path]) as reader:
            return [
                (c.topic, c.msgtype, t, _leaves(reader.deserialize(raw, c.msgtype)))
                for c, t, raw in reader.messages()
            ]

    a, b = load(made), load(bundled)
    if len(a) != len(b):
        return f"{len(a)} messages against {len(b)}"
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if x[:3] != y[:3] or [v for v in x[3] if not isinstance(v, float)] != [
            v for v in y[3] if not isinstance(v, float)
        ]:
            return f"message {k} ({y[0]}): topic, type, stamp or a non-float field differ"
        floats = [[v for v in m[3] if isinstance(v, float)] for m in (x, y)]
        moved = _first_difference_in_numbers(floats[0], floats[1], f"message {k} ({y[0]}) float")
        if moved is not None:
            return moved
    return None


def _leaves(message: object) -> list[object]:
    """A deserialised message's fields, depth first: floats, ints, strings."""
    if isinstance(message, np.ndarray):
        return [float(v) if message.dtype.kind == "f" else v.item() for v in message.ravel()]
    if isinstance(message, (list, tuple)):
        return [leaf for item in message for leaf in _leaves(item)]
    fields = getattr(message, "__dataclass_fields__", None)
    if fields is None:
        return [message]
    return [leaf for name in fields for leaf in _leaves(getattr(message, name))]


_KILLED_WRITER = """
import os, sys
from pathlib import Path
from casadi_calib.outputs import folders
step = sys.argv[2]
if step == "between renames":
    folders._exchange = lambda a, b: False  # the two-rename swap
    calls = []
    real = os.replace
    def replace(a, b):
        calls.append(a)
        if len(calls) == 2:
            os._exit(9)  # killed after moving the old folder aside, before the new one is in
        real(a, b)
    folders.os.replace = replace
else:  # "after exchange": killed before the old folder, swapped out, is removed
    folders.shutil.rmtree = lambda *a, **k: os._exit(9)
folders.write_folder(Path(sys.argv[1]), lambda tmp: (tmp / "a.txt").write_text("new"))
"""


@pytest.mark.parametrize("step", ["between renames", "after exchange"])
def test_a_writer_killed_mid_swap_is_recovered(tmp_path: Path, step: str) -> None:
    import subprocess
    import sys

    from casadi_calib.outputs.folders import recover_folder

    folder = tmp_path / "out" / "arm"
    write_folder(folder, lambda tmp: (tmp / "a.txt").write_text("old"))
    run = subprocess.run(
        [sys.executable, "-c", _KILLED_WRITER, str(folder), step], cwd=ROOT, capture_output=True
    )
    assert run.returncode == 9, run.stderr.decode()
    left = sorted(p.name for p in folder.parent.iterdir())
    if step == "between renames":
        assert "arm" not in left and any(n.endswith(".old") for n in left), left
        recover_folder(folder)  # what the next write of it does first
        assert (folder / "a.txt").read_text() == "old"
    else:
        assert (folder / "a.txt").read_text() == "new" and any(n.endswith(".tmp") for n in left)
        recover_folder(folder)
        assert (folder / "a.txt").read_text() == "new"
    assert [p.name for p in folder.parent.iterdir()] == ["arm"]


def test_recovery_leaves_a_live_writers_folder_alone(tmp_path: Path) -> None:
    from casadi_calib.outputs.folders import _locked, recover_folder

    folder = tmp_path / "arm"
    live, dead = tmp_path / ".arm.live.tmp", tmp_path / ".arm.dead.tmp"
    live.mkdir()
    dead.mkdir()
    (tmp_path / ".armature.x.tmp").mkdir()  # another folder's, even when its name starts alike
    with _locked(live):
        recover_folder(folder)
        write_folder(folder, lambda tmp: (tmp / "a.txt").write_text("new"))
        assert sorted(p.name for p in tmp_path.iterdir()) == [".arm.live.tmp", ".armature.x.tmp",
                                                              "arm"]


def test_a_folder_write_never_changes_the_process_umask(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A host thread creating a file while a result folder is written gets the host's umask:
    the write reads the mask without setting it. The race is made certain: should the write
    set the mask (``os.umask``), the second thread creates its file right then."""
    import os
    import stat
    import threading

    from casadi_calib.outputs.folders import process_umask

    real_umask = os.umask
    set_to: list[int] = []
    changed, created = threading.Event(), threading.Event()

    def spying_umask(mask: int) -> int:
        old = real_umask(mask)
        set_to.append(mask)
        if len(set_to) == 1:
            changed.set()
            created.wait(5)
        return old

    def host_thread() -> None:
        changed.wait(2)  # the write's umask call if there is one, else after it
        os.close(os.open(tmp_path / "host.txt", os.O_WRONLY | os.O_CREAT, 0o666))
        created.set()

    def fill(tmp: Path) -> None:
        (tmp / "a.txt").write_text("a")

    previous = real_umask(0o027)
    try:
        assert process_umask() == 0o027
        monkeypatch.setattr(os, "umask", spying_umask)
        thread = threading.Thread(target=host_thread)
        thread.start()
        folder = write_folder(tmp_path / "out" / "arm", fill)
        thread.join()
        monkeypatch.undo()
    finally:
        real_umask(previous)
    assert stat.S_IMODE((tmp_path / "host.txt").stat().st_mode) == 0o640
    assert set_to == []
    assert stat.S_IMODE(folder.stat().st_mode) == 0o750
    assert stat.S_IMODE((folder / "a.txt").stat().st_mode) == 0o640


def test_the_umask_is_read_without_proc(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where /proc is missing, the mask comes from a probe file's mode (and still unchanged)."""
    import builtins
    import os

    from casadi_calib.outputs.folders import process_umask

    real_open = builtins.open

    def no_proc(file: object, *args: object, **kwargs: object) -> object:
        if str(file).startswith("/proc/"):
            raise FileNotFoundError(2, "No such file or directory", str(file))
        return real_open(file, *args, **kwargs)  # type: ignore[call-overload]

    previous = os.umask(0o077)
    try:
        monkeypatch.setattr(builtins, "open", no_proc)
        assert process_umask() == 0o077
        monkeypatch.undo()
        assert os.umask(0o077) == 0o077
    finally:
        os.umask(previous)


ATEXIT = r"""
import atexit, sys, tempfile
from pathlib import Path
import casadi_calib
before = atexit._ncallbacks()
from casadi_calib.batch import run_batch
(outcome,) = run_batch([sys.argv[1]], Path(tempfile.mkdtemp()), report=False)
print(outcome.status, atexit._ncallbacks() - before)
"""


def test_an_in_process_batch_adds_no_atexit_handler(tmp_path: Path) -> None:
    """Importing and running a batch in one process registers nothing to run at the host's
    exit (multiprocessing, which registers its handler, is imported for jobs > 1 only)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", ATEXIT, str(PROBLEMS / "zero_pose.toml")],
                         capture_output=True, text=True, timeout=300, check=True, env=env,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.split() == ["ok", "0"], out.stdout + out.stderr


def test_a_full_disk_under_the_report_is_an_error_not_ok(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """report.html failing with ENOSPC: the calibration is kept (result.json and the outputs),
    the outcome names the missing file, and the command exits 5 (solved, an output not
    written; it was exit 0, status "ok", a warning only)."""
    import errno

    from casadi_calib import batch, cli

    def full(*_: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(batch, "write_report", full)
    (outcome,) = run_batch([PROBLEMS / "zero_pose.toml"], tmp_path / "out")
    folder = tmp_path / "out" / "zero_pose"
    assert outcome.status == "ok" and outcome.folder == folder
    assert outcome.unwritten == {"report.html": "No space left on device"}
    assert (folder / "result.json").is_file() and not (folder / "report.html").exists()
    assert json.loads((folder / "result.json").read_text())["status"] == "ok"
    assert cli.main(["solve", "--out", str(tmp_path / "again"),
                     str(PROBLEMS / "zero_pose.toml")]) == cli.EXIT_NOT_WRITTEN == 5


def test_a_full_disk_under_the_index_is_named(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from casadi_calib import batch

    def full(*_: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(batch, "write_index", full)
    (outcome,) = run_batch([PROBLEMS / "zero_pose.toml"], tmp_path / "out")
    assert outcome.unwritten == {str(tmp_path / "out" / "index.html"): "No space left on device"}


@pytest.mark.parametrize("what", ["file", "folder", "symlink"])
def test_what_is_not_a_result_folder_of_ours_is_never_replaced(tmp_path: Path, what: str) -> None:
    """A user's file, folder or symbolic link where a result folder goes: the problem fails
    unsolved with one line, the thing is untouched and nothing hidden is left (a file was
    moved to a hidden .force.*.tmp and never cleaned up); a result folder of ours is
    replaced."""
    out = tmp_path / "out"
    out.mkdir()
    target = out / "zero_pose"
    if what == "file":
        target.write_text("mine")
    elif what == "folder":
        target.mkdir()
        (target / "notes.txt").write_text("mine")
    else:
        (tmp_path / "elsewhere").mkdir()
        target.symlink_to(tmp_path / "elsewhere")
    (outcome,) = run_batch([PROBLEMS / "zero_pose.toml"], out)
    assert outcome.status == "failed"
    kind = {"file": "a file", "folder": "a folder", "symlink": "a symbolic link"}[what]
    assert outcome.error == (f"{PROBLEMS / 'zero_pose.toml'}: {target} is {kind} that is not a "
                             "casadi_calib result folder: not replaced (move it, or give "
                             "another --out)")
    assert sorted(p.name for p in out.iterdir()) == ["zero_pose"]
    if what == "file":
        assert target.read_text() == "mine"
    elif what == "folder":
        assert [p.name for p in target.iterdir()] == ["notes.txt"]
    else:
        assert target.is_symlink() and not list((tmp_path / "elsewhere").iterdir())
    with pytest.raises(casadi_calib.errors.InputError, match="is a file: not replaced"):
        (out / "x").write_text("mine")
        write_folder(out / "x", lambda tmp: None)
    assert (out / "x").read_text() == "mine"


def test_a_result_folder_of_ours_is_replaced(tmp_path: Path) -> None:
    (first,) = run_batch([PROBLEMS / "zero_pose.toml"], tmp_path)
    (second,) = run_batch([PROBLEMS / "zero_pose.toml"], tmp_path)
    assert first.status == second.status == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.html", "zero_pose"]

"""errors: the package's warnings are collected per context, never through the process's
warnings filters (a host's other threads keep theirs during a solve)."""

from __future__ import annotations

import threading
import warnings
from pathlib import Path

import pytest

from casadi_calib import load_problem, solve_problem
from casadi_calib.errors import CalibWarning, collecting, silenced, warn

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


class HostWarning(UserWarning):
    """A warning of the host's own thread, not the package's."""


def _force_problem(tmp_path: Path) -> Path:
    """The bundled force problem with a mass 10 % off: its solve warns (force magnitude)."""
    text = (PROBLEMS / "force.toml").read_text(encoding="utf-8")
    bag = (PROBLEMS / "recordings" / "force.bag").as_posix()
    path = tmp_path / "force.toml"
    path.write_text(text.replace('"recordings/force.bag"', f'"{bag}"')
                    .replace("mass_kg = 2.0", "mass_kg = 2.2"), encoding="utf-8")
    return path


def test_a_solve_leaves_another_threads_warnings_to_the_host(tmp_path: Path) -> None:
    """A second thread warns every 10 ms during solves: every one of its warnings reaches the
    host's filters (recorded here by the host's own catch_warnings), none lands in the
    calibration's warnings, the calibration's own warning is in its result and not the host's,
    and the process's filter list is the same object with the same entries afterwards."""
    spec = load_problem(_force_problem(tmp_path))
    solve_problem(spec)  # compiled once, so the timed solves below are short and many
    stop = threading.Event()
    issued: list[int] = []

    def chatter() -> None:
        while not stop.is_set():
            warnings.warn(f"host {len(issued)}", HostWarning, stacklevel=1)
            issued.append(len(issued))
            stop.wait(0.01)

    with warnings.catch_warnings(record=True) as host:
        warnings.simplefilter("always")
        filters = warnings.filters
        entries = list(warnings.filters)
        thread = threading.Thread(target=chatter)
        thread.start()
        try:
            solved = [solve_problem(spec) for _ in range(4)]
            while len(issued) < 10:  # at least ten warnings while solving or just after
                stop.wait(0.01)
        finally:
            stop.set()
            thread.join()
        assert warnings.filters is filters and list(warnings.filters) == entries
    host_messages = [str(w.message) for w in host if issubclass(w.category, HostWarning)]
    assert host_messages == [f"host {k}" for k in issued]
    assert not [w for w in host if not issubclass(w.category, HostWarning)]
    for s in solved:
        assert not [w for w in s.warnings if w.startswith("host ")]
        assert any("mean force magnitude" in w for w in s.warnings), s.warnings


def test_collectors_nest_and_are_per_thread() -> None:
    """The innermost collector of the running context takes a warning; a thread started inside
    a collector has none (its warnings are the host's); outside any, an ordinary warning with
    the caller's line."""
    seen: list[str] = []

    def other() -> None:
        with pytest.warns(CalibWarning, match="other thread"):
            warn("other thread")
        seen.append("done")

    with collecting() as outer:
        warn("outer")
        with collecting() as inner:
            warn("inner")
        with silenced():
            warn("dropped")
        thread = threading.Thread(target=other)
        thread.start()
        thread.join()
    assert [n.message for n in outer] == ["outer"]
    assert [n.message for n in inner] == ["inner"]
    assert seen == ["done"]
    with pytest.warns(CalibWarning, match="plain") as record:
        warn("plain")
    # the caller's file (under tools/mutation.py a mutmut trampoline frame sits in between:
    # not checkable there)
    if "mutmut" not in record[0].filename:
        assert record[0].filename == __file__


def test_the_errors_say_what_kind_of_input_was_wrong() -> None:
    """Every error derives from CalibError (the command's one catch); an argument's error is
    also a ValueError; a problem file's carries where; the solver's its statistics."""
    from casadi_calib import errors

    for cls in (errors.InputError, errors.ModelError, errors.DataError, errors.ProblemError,
                errors.IdentifiabilityError, errors.SolveFailed, errors.SpecError):
        assert issubclass(cls, errors.CalibError)
    assert issubclass(errors.InputError, ValueError)
    assert issubclass(errors.SpecError, errors.InputError)
    assert issubclass(errors.IdentifiabilityError, errors.ProblemError)
    for cls in (errors.IdentifiabilityWarning, errors.FitQualityWarning,
                errors.WeakParameterWarning, errors.PlausibilityWarning, errors.GaugeWarning,
                errors.ChainWarning):
        assert issubclass(cls, CalibWarning) and not issubclass(cls, errors.CalibError)
    assert issubclass(CalibWarning, UserWarning)
    spec = errors.SpecError("arm.toml:3: data.bags: missing", path="arm.toml", key="data.bags",
                            line=3)
    assert (str(spec), spec.path, spec.key, spec.line) == (
        "arm.toml:3: data.bags: missing", "arm.toml", "data.bags", 3)
    bare = errors.SpecError("bad")
    assert (bare.path, bare.key, bare.line) == (None, None, None)
    report = object()
    weak = errors.IdentifiabilityError("T_ba.z undetermined", report)
    assert str(weak) == "T_ba.z undetermined" and weak.report is report
    assert errors.IdentifiabilityError("x").report is None
    failed = errors.SolveFailed("no convergence", {"iter_count": 3000})
    assert str(failed) == "no convergence" and failed.stats == {"iter_count": 3000}
    assert errors.SolveFailed("no convergence").stats == {}


def test_a_warning_is_attributed_to_the_caller_stacklevel_frames_up() -> None:
    """Outside a collector, ``warn(stacklevel=k)`` is ``warnings.warn`` from the caller's
    view: k = 1 the line calling warn, k = 2 the line calling that function; its category;
    inside one, a Notice of the category whose str is the message."""
    import inspect

    from casadi_calib.errors import FitQualityWarning, Notice

    def library(level: int) -> None:
        warn("where", FitQualityWarning, stacklevel=level)

    here = inspect.currentframe()
    assert here is not None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        library(1)
        line_2 = here.f_lineno + 1
        library(2)
    assert [w.category for w in caught] == [FitQualityWarning, FitQualityWarning]
    if "mutmut" not in caught[0].filename:  # a mutmut trampoline frame in between: see above
        assert caught[0].lineno == library.__code__.co_firstlineno + 1
        assert caught[1].lineno == line_2
    with collecting() as sink:
        warn("kept", FitQualityWarning)
        warn("plain")
    assert sink == [Notice(FitQualityWarning, "kept"), Notice(CalibWarning, "plain")]
    assert str(sink[0]) == "kept"
    with warnings.catch_warnings(record=True) as after:
        warnings.simplefilter("always")
        warn("again")
    assert len(after) == 1  # the collector is gone after its block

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
    assert record[0].filename == __file__

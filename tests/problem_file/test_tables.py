"""problem_file/tables.py on its own: ranges, typed reads and the line an error names, each
against a table parsed from a few lines of TOML and the message written by hand."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.problem_file.tables import File, Range, Table

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+


def table(text: str, path: Path = Path("p.toml")) -> Table:
    """Table ``[t]`` of the TOML ``text`` (with its header prepended)."""
    full = f"[t]\n{text}"
    return Table(File(path, full), "t", tomllib.loads(full)["t"])


def test_a_range_holds_its_low_end_unless_open() -> None:
    assert Range(0.0, 1.0).holds(0.0) and Range(0.0, 1.0).holds(1.0)
    assert not Range(0.0, 1.0, open_low=True).holds(0.0)
    assert Range(0.0, 1.0, open_low=True).holds(1e-300)
    assert not Range(0.0, 1.0).holds(-1e-300) and not Range(0.0, 1.0).holds(1.0 + 1e-15)


@pytest.mark.parametrize(("text", "read", "message"), [
    ("x = nan\n", lambda t: t.number("x", 0.0), "p.toml:2: t.x: expected a number, got nan"),
    ('v = "a"\n', lambda t: t.vector("v", 3),
     "p.toml:2: t.v: expected a list of 3 numbers, got string 'a'"),
    ("sub = 1\n", lambda t: t.table("sub"), "p.toml:2: t.sub: expected a table, got integer 1"),
])
def test_a_value_of_the_wrong_type_is_named_with_what_was_expected(
        text: str, read: object, message: str) -> None:
    with pytest.raises(SpecError) as info:
        read(table(text))  # type: ignore[operator]
    assert str(info.value) == message


def test_a_folder_resolves_where_a_folder_may_be_given(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    t = table('bags = ["rec"]\n', tmp_path / "p.toml")
    assert t.resolve("bags", "rec") == tmp_path / "rec"
    with pytest.raises(SpecError) as info:
        t.resolve("bags", "rec", directory=False)
    assert str(info.value) == (f"{tmp_path / 'p.toml'}:2: t.bags: 'rec' is a directory, "
                               "expected a file")


def test_an_error_names_the_line_of_its_key_or_of_the_inline_table_holding_it() -> None:
    file = File(Path("p.toml"), "[t]\na = 1\ne = { x = 1 }\n[[c]]\nk = 1\n[[c]]\nk = { y = 2 }\n")
    assert str(file.error("t", "e.x", "m")) == "p.toml:3: t.e.x: m"
    assert str(file.error("t.e", "x", "m")) == "p.toml:3: t.e.x: m"
    assert str(file.error("c.k", "y", "m", 1)) == "p.toml:7: c.k.y: m"
    assert str(file.error("c", "k", "m", 0)) == "p.toml:5: c.k: m"

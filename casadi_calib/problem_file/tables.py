"""The tables of a TOML problem file, read with their line numbers: every error names the
file, the line where the key (or its table) is, the key's full name and what was expected."""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from casadi_calib.errors import SpecError
from casadi_calib.io.paths import resolved, unreadable


@dataclass(frozen=True)
class Range:
    """The documented range of a number in a problem file: ``low <= x <= high`` (``low < x``
    when ``open_low``), in the key's unit. Every number has one, so that no value can reach
    the solver as an overflow, a zero or a nonsense scale."""

    low: float
    high: float
    open_low: bool = False

    @property
    def text(self) -> str:
        return f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}]"

    def holds(self, value: float) -> bool:
        above = value > self.low if self.open_low else value >= self.low
        return above and value <= self.high


ANY = Range(-1e6, 1e6)
"""The range of numbers with no narrower one of their own."""
POSITIVE = Range(0.0, 1e6, open_low=True)


def find_line(text: str, table: str, key: str, entry: int = 0) -> int | None:
    """Line (1-based) of ``key = ...`` inside ``[table]`` (``""``: the top level), if found;
    ``entry`` picks the entry of an array of tables ``[[table]]``; ``key=""`` the header."""
    current, seen = "", 0 if table == "" else -1
    pattern = re.compile(rf"^\s*(\"?){re.escape(key)}\1\s*=")
    header = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?")
    for number, line in enumerate(text.splitlines(), 1):
        m = header.match(line)
        if m:
            current = m.group(1).replace('"', "").replace(" ", "")
            seen += current == table
            if not key and current == table and seen == entry:
                return number
            continue
        if key and current == table and seen == entry and pattern.match(line):
            return number
    return None


def nearest(name: str, known: set[str] | list[str]) -> str | None:
    """The known key spelled most like ``name`` (:func:`difflib.get_close_matches`, its ratio
    ``2 M / T`` of matching characters at least 0.6), or None."""
    found = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return found[0] if found else None


class Table:
    """One table of the file: typed access to its keys, and unknown keys reported at the end
    (named with the nearest known key), or before a missing key they may be a misspelling of."""

    def __init__(self, file: File, name: str, data: Mapping[str, Any], entry: int = 0) -> None:
        self.file, self.name, self.data, self.entry = file, name, dict(data), entry
        self.seen: set[str] = set()
        self.declared: set[str] = set()

    def fail(self, key: str, message: str) -> SpecError:
        return self.file.error(self.name, key, message, self.entry)

    def expect(self, names: Iterable[str]) -> None:
        """Declare the keys this table may hold before reading them, so that :meth:`missing`
        does not take one read later for a misspelling (:meth:`finish` still refuses any key
        not read)."""
        self.declared.update(names)

    def missing(self, key: str, what: str) -> SpecError:
        """The error of a key that must be given and is not: an unknown key of the table spelled
        like it, as ``unknown key (did you mean KEY?)`` at its own line, else ``missing:
        what``."""
        unknown = [k for k in self.data if k not in self.seen | self.declared]
        near = nearest(key, unknown)
        if near is not None:
            return self.fail(near, f"unknown key (did you mean {key}?)")
        return self.fail(key, f"missing: {what}")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, kind: type | tuple[type, ...], default: Any, what: str) -> Any:
        self.seen.add(key)
        if key not in self.data:
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if not ok:
            raise self.fail(key, f"expected {what}, got {describe(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(key, f"expected {what}, got {value}")
        return float(value) if kinds == (int, float) else value

    def number(
        self, key: str, default: float, positive: bool = False, within: Range | None = None
    ) -> float:
        value = float(self.get(key, (int, float), default, "a number"))
        if positive and not value > 0:
            raise self.fail(key, f"expected a positive number, got {value}")
        self.check_range(key, value, within or (POSITIVE if positive else ANY))
        return value

    def check_range(self, key: str, value: float, within: Range) -> None:
        if not within.holds(value):
            raise self.fail(key, f"expected a number in {within.text}, got {value:g}")

    def string(self, key: str, default: str | None, choices: tuple[str, ...] = ()) -> Any:
        value = self.get(key, str, default, "a string")
        if choices and value is not None and value not in choices:
            raise self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, key: str, default: tuple[str, ...] = ()) -> tuple[str, ...]:
        value = self.get(key, list, None, "a list of strings")
        if value is None:
            return default
        if not all(isinstance(v, str) for v in value):
            raise self.fail(key, f"expected a list of strings, got {describe(value)}")
        return tuple(value)

    def vector(self, key: str, size: int, within: Range = ANY) -> tuple[float, ...] | None:
        value = self.get(key, list, None, f"a list of {size} numbers")
        if value is None:
            return None
        if len(value) != size or not all(_is_number(v) for v in value):
            raise self.fail(key, f"expected a list of {size} numbers, got {describe(value)}")
        for v in value:
            if not within.holds(float(v)):
                raise self.fail(key, f"expected numbers in {within.text}, got {float(v):g}")
        return tuple(float(v) for v in value)

    def components(
        self, key: str, allowed: tuple[str, ...], positive: bool = False, within: Range = ANY
    ) -> dict:
        value = self.get(key, dict, {}, "a table of component = number")
        out = {}
        for name, v in value.items():
            if name not in allowed:
                raise self.fail(key, f"unknown component {name!r}; expected {', '.join(allowed)}")
            if not _is_number(v) or (positive and not v > 0):
                raise self.fail(
                    f"{key}.{name}", f"expected a {'positive ' if positive else ''}number, "
                    f"got {describe(v)}"
                )
            self.check_range(f"{key}.{name}", float(v), within)
            out[name] = float(v)
        return out

    def table(self, key: str) -> Table:
        value = self.get(key, dict, {}, "a table")
        return Table(self.file, f"{self.name}.{key}" if self.name else key, value)

    def resolve(self, key: str, value: str, directory: bool = True) -> Path:
        return self.file.resolve(self, key, value, directory)

    def finish(self, allowed_elsewhere: tuple[str, ...] = ()) -> None:
        known = self.seen | set(allowed_elsewhere)  # declared but not read: not allowed here
        for key in self.data:
            if key not in known:
                near = nearest(key, known - set(self.data))
                if near is not None:
                    raise self.fail(key, f"unknown key (did you mean {near}?)")
                hint = f"; known keys: {', '.join(sorted(known))}" if known else ""
                raise self.fail(key, f"unknown key{hint}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def describe(value: Any) -> str:
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list",
            dict: "table"}.get(type(value), type(value).__name__)
    return f"{kind} {value!r}" if not isinstance(value, dict) else kind


class File:
    def __init__(self, path: Path, text: str) -> None:
        self.path, self.text = path, text

    def error(self, table: str, key: str, message: str, entry: int = 0) -> SpecError:
        top = key.split(".")[0]
        line = find_line(self.text, table, top, entry)
        if line is None and table:
            line = find_line(self.text, table, "", entry)
        if line is None and "." in table:  # an inline table: the line of its key
            parent, name = table.rsplit(".", 1)
            line = find_line(self.text, parent, name, entry)
        where = f"{self.path}:{line}" if line else str(self.path)
        full = f"{table}.{key}" if table else key
        return SpecError(f"{where}: {full}: {message}", path=self.path, key=full, line=line)

    def resolve(self, table: Table, key: str, value: str, directory: bool = True) -> Path:
        path = Path(value).expanduser()
        path = path if path.is_absolute() else (self.path.parent / path)
        try:
            path = resolved(path)
        except OSError as err:
            raise table.fail(key, f"{value!r}: {err.strerror or err}") from err
        reason = unreadable(path, directory)
        if reason == "no such file":
            raise table.fail(key, f"{value!r}: no such file ({path})")
        if reason is not None:
            raise table.fail(key, f"{value!r} {reason}" if reason.startswith("is ")
                             else f"{value!r}: {reason}")
        return path

"""``[verify] tolerance`` (problem_file/verify_keys.py) read on its own: a table parsed from a
few lines of TOML, each value and message against what was written by hand."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.problem_file.tables import File, Table
from casadi_calib.problem_file.verify_keys import Tolerance, ToleranceTable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+


def table(text: str) -> Table:
    full = f"[verify]\n{text}"
    return Table(File(Path("p.toml"), full), "verify", tomllib.loads(full)["verify"])


def test_a_tolerance_is_read_in_mm_and_deg_and_converted_on_use() -> None:
    t = table("tolerance = { position_mm = 2, rotation_deg = 0.5 }\n")
    tolerance = ToleranceTable().read(t, "tolerance", None)
    assert tolerance == Tolerance(position_mm=2.0, rotation_deg=0.5)
    assert type(tolerance.position_mm) is float
    assert tolerance.position_m == pytest.approx(2e-3, rel=1e-15)
    assert tolerance.rotation_rad == pytest.approx(0.5 * math.pi / 180, rel=1e-15)


def test_an_entry_left_out_keeps_its_default_and_an_absent_table_is_the_default() -> None:
    t = table("tolerance = { rotation_deg = 0.25 }\n")
    assert ToleranceTable().read(t, "tolerance", None) == Tolerance(0.5, 0.25)
    t = table("tolerance = { position_mm = 1e4 }\n")
    assert ToleranceTable().read(t, "tolerance", None) == Tolerance(1e4, 0.1)
    assert ToleranceTable().read(table("other = 1\n"), "tolerance", "absent") == "absent"


@pytest.mark.parametrize(("text", "message"), [
    ("tolerance = 1\n",
     "p.toml:2: verify.tolerance: expected a table { position_mm, rotation_deg }, got integer 1"),
    ("tolerance = { position = 1 }\n",
     "p.toml:2: verify.tolerance.position: unknown entry; expected position_mm, rotation_deg"),
    ('tolerance = { position_mm = "1" }\n',
     "p.toml:2: verify.tolerance.position_mm: expected a number, got '1'"),
    ("tolerance = { rotation_deg = true }\n",
     "p.toml:2: verify.tolerance.rotation_deg: expected a number, got True"),
    ("tolerance = { rotation_deg = inf }\n",
     "p.toml:2: verify.tolerance.rotation_deg: expected a number, got inf"),
    ("tolerance = { position_mm = 0 }\n",
     "p.toml:2: verify.tolerance.position_mm: expected a number in (0, 10000], got 0"),
    ("tolerance = { rotation_deg = 10001 }\n",
     "p.toml:2: verify.tolerance.rotation_deg: expected a number in (0, 10000], got 10001"),
])
def test_a_tolerance_that_is_not_two_positive_numbers_is_refused(text: str,
                                                                  message: str) -> None:
    with pytest.raises(SpecError) as info:
        ToleranceTable().read(table(text), "tolerance", None)
    assert str(info.value) == message

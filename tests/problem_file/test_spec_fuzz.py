"""Fuzzing the problem-file loader (issue 16): whatever the text, loading gives a ProblemSpec
or one SpecError line naming the file, never another exception."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from casadi_calib.errors import CalibError, SpecError
from casadi_calib.kinds import KINDS
from casadi_calib.problem_file.spec import parse_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
TEXTS = {p.name: p.read_text(encoding="utf-8") for p in sorted(PROBLEMS.glob("*.toml"))}

VALUES = st.one_of(
    st.integers(-10**30, 10**30).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda f: {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(f), repr(f))
    ),
    st.sampled_from(['""', '"estimate"', "true", "[]", "[1, 2]", "{}", '{ x = 0 }', "[[1]]",
                     '"bundled:nope"', '"../nope.bag"', "1e300", "-1e-300", "0"]),
    st.text(max_size=12).map(lambda s: '"' + s.replace("\\", "").replace('"', "") + '"'),
)
KEYS = st.sampled_from([
    "kind", "name", "bags", "drive_bags", "rotation_bags", "base_topic", "tool_topic",
    "joints_topic", "wrench_topic", "time_offset", "stamp", "dwell_s", "span_s", "urdf",
    "joints", "mode", "mass_kg", "gravity", "sensor_rpy", "sigma_position", "sigma_force",
    "loss", "loss_scale", "files", "height", "T_vr", "target", "equals", "xyz", "prior_sigma",
    "unknown",
])


def _check(name: str, text: str) -> None:
    path = PROBLEMS / name  # relative paths resolve against the bundled recordings
    try:
        parse_problem(path, text, KINDS)
    except SpecError as err:
        message = str(err)
        assert message.startswith(str(path)) and "\n" not in message, message
    except CalibError:  # the package's own errors only
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(TEXTS)), st.integers(0, 40), KEYS, VALUES)
def test_a_changed_line_is_a_spec_or_one_error(name: str, line: int, key: str, value: str) -> None:
    lines = TEXTS[name].splitlines()
    lines.insert(min(line, len(lines)), f"{key} = {value}")
    _check(name, "\n".join(lines) + "\n")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(TEXTS)), st.data())
def test_cut_or_garbled_text_is_a_spec_or_one_error(name: str, data: st.DataObject) -> None:
    text = TEXTS[name]
    cut = data.draw(st.integers(0, len(text)))
    noise = data.draw(st.text(max_size=8))
    _check(name, text[:cut] + noise + text[cut + data.draw(st.integers(0, 5)):])

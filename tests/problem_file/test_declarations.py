"""The key types of problem_file/declarations.py read on their own: a table parsed from a few
lines of TOML, each value and each message against what was written by hand (no solve, no
kind)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import pytest

from casadi_calib.errors import SpecError
from casadi_calib.problem_file.declarations import (
    REQUIRED,
    Bags,
    ErrorSizes,
    ModelPath,
    Names,
    NumberTable,
    PayloadMass,
    Pose,
    ProblemSpec,
    TfSource,
    TimeOffset,
)
from casadi_calib.problem_file.tables import ANY, File, Table

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

DATA = Path(__file__).resolve().parents[2] / "casadi_calib" / "data"


def table(text: str, name: str = "t", path: Path = Path("p.toml")) -> Table:
    """Table ``[name]`` of the TOML ``text`` (with its header prepended)."""
    full = f"[{name}]\n{text}"
    return Table(File(path, full), name, tomllib.loads(full)[name])


def refused(read: Any, *args: Any) -> str:
    with pytest.raises(SpecError) as info:
        read(*args)
    return str(info.value)


def test_a_pose_with_only_its_position_gets_the_identity_rotation() -> None:
    t = table("pose = { xyz = [0.5, -1.0, 2.0] }\n")
    assert Pose().read(t, "pose", None) == ((0.5, -1.0, 2.0), (0.0, 0.0, 0.0, 1.0))
    t = table("pose = { quat_xyzw = [0.0, 0.0, 0.6, 0.8] }\n")
    assert Pose().read(t, "pose", None) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.6, 0.8))
    assert Pose().read(table("pose = {}\n"), "pose", "absent") == "absent"


def test_a_payload_is_its_mass_and_centre() -> None:
    t = table("payload = { mass_kg = 1.5, com_m = [0.0, 0.01, 0.1] }\n")
    assert PayloadMass().read(t, "payload", None) == (1.5, (0.0, 0.01, 0.1))
    t = table("payload = { mass_kg = 1000 }\n")
    assert PayloadMass().read(t, "payload", None) == (1000.0, (0.0, 0.0, 0.0))
    assert PayloadMass().read(table("other = 1\n"), "payload", "absent") == "absent"


@pytest.mark.parametrize(("text", "message"), [
    ("payload = { com_m = [0.0, 0.0, 0.1] }\n",
     "p.toml:2: t.payload.mass_kg: missing: the payload's mass (kg)"),
    ("payload = { mass_kg = 0 }\n",
     "p.toml:2: t.payload.mass_kg: expected a positive number, got 0.0"),
    ("payload = { mass_kg = 1001 }\n",
     "p.toml:2: t.payload.mass_kg: expected a number in (0, 1000], got 1001"),
])
def test_a_payload_without_a_mass_or_with_none_is_refused(text: str, message: str) -> None:
    assert refused(PayloadMass().read, table(text), "payload", None) == message


def test_a_number_table_reads_each_number_as_a_float() -> None:
    t = table("fixed = { finger_1 = 0, finger_2 = 0.04 }\n")
    out = NumberTable(ANY).read(t, "fixed", {})
    assert out == {"finger_1": 0.0, "finger_2": 0.04}
    assert all(type(v) is float for v in out.values())
    assert NumberTable(ANY).read(table("other = 1\n"), "fixed", {"d": 1.0}) == {"d": 1.0}


def test_error_sizes_are_read_in_metres_and_radians() -> None:
    t = table("e = { position_mm = 0.5, rotation_deg = 180 }\n")
    assert ErrorSizes().read(t, "e", None) == (0.5e-3, math.pi)
    assert ErrorSizes().read(table("e = { position_mm = 2 }\n"), "e", None) == (2e-3, None)
    assert refused(ErrorSizes().read, table("e = { rotation_deg = 180.5 }\n"), "e", None) == (
        "p.toml:2: t.e.rotation_deg: expected a number in [0, 180], got 180.5")


def test_a_tf_source_drops_leading_slashes_and_defaults_its_topics() -> None:
    t = table('tool_tf = { frame = "/tool", reference = "//world" }\n')
    assert TfSource().read(t, "tool_tf", None) == ("tool", "world", ("/tf", "/tf_static"))
    t = table('tool_tf = { frame = "tool", reference = "world", topics = ["/a"] }\n')
    assert TfSource().read(t, "tool_tf", None) == ("tool", "world", ("/a",))
    absent = table("other = 1\n")
    assert TfSource().read(absent, "tool_tf", None) is None
    absent.finish(("other",))  # an absent TF source is a key read: no "unknown key" for it


@pytest.mark.parametrize(("text", "message"), [
    ('tool_tf = { reference = "world" }\n', "t.tool_tf.frame: missing: a TF frame name"),
    ('tool_tf = { frame = "tool" }\n', "t.tool_tf.reference: missing: a TF frame name"),
    ('tool_tf = { frame = "/", reference = "world" }\n',
     "t.tool_tf.frame: missing: a TF frame name"),
    ('tool_tf = { frame = "tool", reference = "world", topics = [] }\n',
     "t.tool_tf.topics: expected at least one TF topic"),
])
def test_a_tf_source_without_a_frame_or_a_topic_is_refused(text: str, message: str) -> None:
    assert refused(TfSource().read, table(text), "tool_tf", None) == f"p.toml:2: {message}"


def test_bags_are_required_unless_optional(tmp_path: Path) -> None:
    (tmp_path / "a.bag").write_bytes(b"")
    t = table('bags = ["a.bag"]\n', "data", tmp_path / "p.toml")
    assert Bags().read(t, "bags", REQUIRED) == (tmp_path / "a.bag",)
    assert Bags().read(table("x = 1\n", "data"), "bags", None) == ()
    assert refused(Bags().read, table("x = 1\n", "data"), "bags", REQUIRED) == (
        "p.toml:1: data.bags: missing: the recording's bag files (relative to this file)")
    assert refused(Bags().read, table("bags = []\n", "data"), "bags", REQUIRED) == (
        "p.toml:2: data.bags: expected at least one bag")


def test_a_time_offset_word_other_than_estimate_is_refused() -> None:
    t = table('time_offset = "soon"\n', "data")
    assert refused(TimeOffset().read, t, "time_offset", 0) == (
        "p.toml:2: data.time_offset: expected \"estimate\" or seconds, got 'soon'")
    assert TimeOffset().read(table('time_offset = "estimate"\n'), "time_offset", 0) == "estimate"


def test_a_bundled_model_is_found_by_name_and_an_unknown_one_named() -> None:
    t = table('urdf = "bundled:ur10"\n', "robot")
    assert ModelPath().read(t, "urdf", None) == DATA / "ur10.urdf"
    t = table('urdf = "bundled:nope"\n', "robot")
    assert refused(ModelPath().read, t, "urdf", None) == (
        "p.toml:2: robot.urdf: no bundled model 'nope'; bundled: ur10, arm7_prismatic, "
        "mobile_ur10")


def test_names_map_transforms_to_yaml_keys() -> None:
    t = table('names = { T_ba = "base_to_arm", T_et = "tool/offset" }\n', "outputs")
    assert Names(("T_ba", "T_vb", "T_et")).read(t, "names", {}) == {
        "T_ba": "base_to_arm", "T_et": "tool/offset"}
    t = table('names = { T_ba = "9 lives" }\n', "outputs")
    assert refused(Names(("T_ba",)).read, t, "names", {}) == (
        "p.toml:2: outputs.names.T_ba: '9 lives': a YAML key of letters, digits, '_', '-', "
        "'.', '/'")


def test_the_input_files_are_the_file_its_bags_and_its_urdf(tmp_path: Path) -> None:
    folder = tmp_path / "rec"
    folder.mkdir()
    for name in ("b.db3", "a.yaml"):
        (folder / name).write_text("x")
    single = tmp_path / "one.bag"
    urdf = tmp_path / "robot.urdf"
    spec: ProblemSpec[Any, Any, Any, Any, Any, Any] = ProblemSpec(
        path=tmp_path / "p.toml", name="p", kind="arm",
        bags={"bags": (folder, single)}, topics={}, time_offset=0, static={}, uses={},
        urdf=urdf, robot=None, options=None, parameters={}, constraints=(), noise=None,
        outputs=(), output_options=None, given=frozenset(), plan=None, joints={}, data=None,
        verify=None)  # type: ignore[arg-type]
    assert spec.input_files() == [tmp_path / "p.toml", folder / "a.yaml", folder / "b.db3",
                                  single, urdf]

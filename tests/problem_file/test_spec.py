"""Problem files: every bundled one validates; each kind of mistake is one error naming the
file, the key, its line and what was expected."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import load_problem
from casadi_calib.errors import SpecError
from casadi_calib.kinds import KINDS
from casadi_calib.problem_file.declarations import REQUIRED, ProblemSpec
from casadi_calib.problem_file.spec import LOSS_KEYS, find_line, parse_problem, read_problem
from casadi_calib.problem_file.tables import File, Table
from casadi_calib.problem_file.verify_keys import Tolerance

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
URDF = Path(__file__).resolve().parents[2] / "casadi_calib" / "data" / "mobile_ur10.urdf"


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    path = tmp_path / "rec.bag"
    path.write_bytes(b"")
    return path


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


FORCE = """kind = "force"
[data]
bags = ["rec.bag"]
wrench_topic = "/ft"
[options]
mass_kg = 2.0
"""

ARM = f"""kind = "arm"
[data]
bags = ["rec.bag"]
joints_topic = "/joint_states"
tool_topic = "/vicon/tool/tool"
[robot]
urdf = "{URDF}"
"""


@pytest.mark.parametrize("path", sorted(PROBLEMS.glob("*.toml")), ids=lambda p: p.stem)
def test_bundled_problems_validate(path: Path) -> None:
    spec = load_problem(path)
    assert spec.name == path.stem
    assert all(p.is_absolute() and p.exists() for ps in spec.bags.values() for p in ps)


def test_bundled_arm_problem_says_what_it_uses() -> None:
    spec = load_problem(PROBLEMS / "arm.toml")
    assert spec.uses == {"base": PROBLEMS / "base.toml"}
    assert spec.urdf == URDF
    (c,) = spec.constraints
    assert c.target == "T_ba.z" and c.lower == c.upper


def test_relative_bag_paths_resolve_against_the_file(tmp_path: Path, bag: Path) -> None:
    (tmp_path / "sub").mkdir()
    path = write(tmp_path / "sub", FORCE.replace('"rec.bag"', '"../rec.bag"'))
    assert load_problem(path).bags["bags"] == (bag.resolve(),)


def error(path: Path) -> str:
    with pytest.raises(SpecError) as info:
        load_problem(path)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda t: t + "colour = 3\n", ":7: options.colour: unknown key; known keys: "),
        (
            lambda t: t.replace("mass_kg = 2.0", 'mass_kg = "two"'),
            ":6: options.mass_kg: expected a number, got string 'two'",
        ),
        (
            lambda t: t.replace("mass_kg = 2.0", "mass_kg = -1"),
            ":6: options.mass_kg: expected a positive number, got -1.0",
        ),
        (lambda t: t.replace("mass_kg = 2.0\n", ""), "options.mass_kg: missing: the hanging mass"),
        (
            lambda t: t.replace('"rec.bag"', '"missing.bag"'),
            ":3: data.bags: 'missing.bag': no such file",
        ),
        (
            lambda t: t.replace('kind = "force"', 'kind = "forse"'),
            ":1: kind: expected one of base_yaw, base_centre, base, arm, force, zero_pose, "
            "whole_robot, got 'forse'",
        ),
        (lambda t: t.replace('kind = "force"\n', ""), "kind: missing: one of base_yaw"),
        (
            lambda t: t.replace('bags = ["rec.bag"]', 'bags = "rec.bag"'),
            ":3: data.bags: expected a list of strings, got string 'rec.bag'",
        ),
        (lambda t: t + "[data.static]\ndwell = 2\n", ":8: data.static.dwell: unknown key"),
        (
            lambda t: t + '[noise]\nloss = "l1"\n',
            ":8: noise.loss: expected one of squared, huber, cauchy, got 'l1'",
        ),
        (
            lambda t: t + '[[constraints]]\ntarget = "T_ba.z"\nequals = 1\n',
            "constraints: a force problem takes no constraints",
        ),
        (
            lambda t: t + '[outputs]\nfiles = ["zero_pose.yaml"]\n',
            "outputs.files: 'zero_pose.yaml': this force problem writes force.yaml",
        ),
        (
            lambda t: t.replace("[options]", "time_offset = 0.01\n[options]"),
            ":5: data.time_offset: a force problem reads one sensor: no time offset",
        ),
        (
            lambda t: t + '[uses]\nbase = "b.toml"\n',
            ":8: uses.base: unknown dependency; a force problem uses none",
        ),
        (lambda t: t.replace("[options]", "[options\n"), "not valid TOML"),
    ],
)
def test_each_mistake_is_one_error_with_file_key_and_line(
    tmp_path: Path, bag: Path, edit: object, expected: str
) -> None:
    path = write(tmp_path, edit(FORCE))  # type: ignore[operator]
    message = error(path)
    assert message.startswith(str(path)), message
    assert expected in message, message


@pytest.mark.parametrize(
    ("text", "expected"),
    [  # issue 30: the misspelling named at its line, with the key it may stand for
        (ARM.replace("joints_topic", "joint_topic"),
         ":4: data.joint_topic: unknown key (did you mean joints_topic?)"),
        (FORCE.replace("mass_kg", "mass"), ":6: options.mass: unknown key (did you mean mass_kg?)"),
        (FORCE.replace("kind =", "knd ="), ":1: knd: unknown key (did you mean kind?)"),
        (FORCE.replace("bags =", "bag ="), ":3: data.bag: unknown key (did you mean bags?)"),
        (FORCE + "[noise]\nloss_scal = 2\n",
         ":8: noise.loss_scal: unknown key (did you mean loss_scale?)"),
        (ARM + '[[constraints]]\ntargte = "T_ba.z"\nequals = 1\n',
         ":9: constraints.targte: unknown key (did you mean target?)"),
        (ARM + "[parameters.T_ba]\nprior_intend = true\n",
         ":9: parameters.T_ba.prior_intend: unknown key (did you mean prior_intended?)"),
    ],
)
def test_an_unknown_key_is_named_with_the_nearest_known_key(
        tmp_path: Path, bag: Path, text: str, expected: str) -> None:
    path = write(tmp_path, text)
    assert error(path) == f"{path}{expected}"


def test_a_missing_key_is_not_blamed_on_a_declared_key_spelled_like_it() -> None:
    """``missing`` names an unknown key only: one the table declares (read later) is not a
    misspelling, however close."""
    file = File(Path("p.toml"), "[t]\nrotation_bag = 1\n")
    table = Table(file, "t", {"rotation_bag": 1})
    assert str(table.missing("rotation_bags", "the bags")) == (
        "p.toml:2: t.rotation_bag: unknown key (did you mean rotation_bags?)")
    table.expect(("rotation_bag", "rotation_bags"))
    assert str(table.missing("rotation_bags", "the bags")) == (
        "p.toml:1: t.rotation_bags: missing: the bags")
    far = Table(file, "t", {"colour": 1})
    assert str(far.missing("rotation_bags", "the bags")).endswith("missing: the bags")


def urdf_frames(path: Path) -> tuple[list[str], list[str]]:
    """The links and the joints of a URDF, in the file's order (read with ElementTree)."""
    root = ET.parse(path).getroot()
    return ([e.attrib["name"] for e in root.iter("link")],
            [e.attrib["name"] for e in root.iter("joint")])


def test_unknown_frame_and_joint_are_named(tmp_path: Path, bag: Path) -> None:
    links, joints = urdf_frames(URDF)
    path = write(tmp_path, ARM + 'ee = "flange"\n')
    # no frame is spelled like it: the links first, then the joints, twelve of them
    listed = [*links, *joints]
    assert error(path) == (f"{path}:8: robot.ee: frame 'flange' is not in mobile_ur10.urdf "
                           f"(its frames, nearest first: {', '.join(listed[:12])} "
                           f"({len(listed) - 12} more))")
    # issue 30: a misspelling's frame first ("tol": one letter short of "tool")
    path = write(tmp_path, ARM + 'ee = "tol"\n')
    listed = ["tool", *(n for n in links if n != "tool"), *joints]
    assert error(path) == (f"{path}:8: robot.ee: frame 'tol' is not in mobile_ur10.urdf "
                           f"(its frames, nearest first: {', '.join(listed[:12])} "
                           f"({len(listed) - 12} more))")
    assert len(listed) == 19 and "tool" in links and "universe" not in listed
    path = write(tmp_path, ARM + 'joints = ["elbow"]\n')
    assert "robot.joints: expected 6 names, one per coordinate of mobile_ur10.urdf" in error(path)
    path = write(tmp_path, ARM.replace(str(URDF), "robot.urdf"))
    assert ":7: robot.urdf: 'robot.urdf': no such file" in error(path)


@pytest.mark.parametrize(
    ("constraint", "expected"),
    [
        ('target = "T_ba.w"\nequals = 1', "constraints.target: 'T_ba.w': expected T_ba or T_et"),
        ('target = "T_ba.z"', "constraints.target: T_ba.z: needs equals, lower or upper"),
        ('target = "T_ba.z"\nequals = 1\nlower = 0', "give equals, or lower and/or upper"),
        ('target = "T_ba.z"\nlower = 2\nupper = 1', "T_ba.z: lower 2.0 is above upper 1.0"),
        ('target = "T_ba.z"\nequal = 1', "constraints.equal: unknown key"),
    ],
)
def test_constraint_mistakes(tmp_path: Path, bag: Path, constraint: str, expected: str) -> None:
    path = write(tmp_path, ARM + f"[[constraints]]\n{constraint}\n")
    assert expected in error(path)


def test_parameter_mistakes(tmp_path: Path, bag: Path) -> None:
    path = write(tmp_path, ARM + '[parameters.T_ba]\nfixed = ["w"]\n')
    assert ":9: parameters.T_ba.fixed: unknown component 'w'" in error(path)
    path = write(tmp_path, ARM + "[parameters.T_ba]\nxyz = [1, 2]\n")
    assert "parameters.T_ba.xyz: expected a list of 3 numbers" in error(path)
    path = write(tmp_path, ARM + "[parameters.T_ab]\nfixed = []\n")
    assert "parameters.T_ab: unknown key (did you mean T_ba?)" in error(path)
    path = write(tmp_path, ARM + "[parameters.T_et]\nprior_sigma = { x = 0 }\n")
    assert "parameters.T_et.prior_sigma.x: expected a positive number, got integer 0" in error(path)


def test_dependencies_are_checked(tmp_path: Path, bag: Path) -> None:
    write(tmp_path, FORCE, "force.toml")
    arm = write(tmp_path, ARM.replace("[data]", '[uses]\nbase = "force.toml"\n[data]'))
    assert "data.base_topic: missing: [uses] base needs the base's Vicon topic" in error(arm)
    arm = write(
        tmp_path,
        ARM.replace(
            "[data]", '[uses]\nbase = "force.toml"\n[data]\nbase_topic = "/vicon/base/base"'
        ),
    )
    assert f"{arm}:3: uses.base: force.toml is a force problem, expected base or base_centre" in (
        error(arm)
    )
    arm = write(tmp_path, ARM.replace("[data]", '[uses]\nbase = "nope.toml"\n[data]'))
    assert ":3: uses.base: 'nope.toml': no such file" in error(arm)


def test_dependency_cycles_are_named(tmp_path: Path, bag: Path) -> None:
    centre = """kind = "base_centre"
[data]
rotation_bags = ["rec.bag"]
base_topic = "/b"
[uses]
yaw = "yaw.toml"
"""
    # only a base_centre uses a base_yaw, which uses nothing: a cycle is a file naming itself
    looped = write(tmp_path, centre.replace("yaw.toml", "loop.toml"), "loop.toml")
    assert "dependency cycle loop.toml -> loop.toml" in error(looped)


def test_find_line() -> None:
    text = 'kind = "arm"\n[data]\nbags = []\n[[constraints]]\ntarget = "x"\n'
    assert find_line(text, "", "kind") == 1
    assert find_line(text, "data", "bags") == 3
    assert find_line(text, "constraints", "target") == 5
    assert find_line(text, "data", "") == 2
    assert find_line(text, "data", "nothing") is None


def test_the_documented_full_example_is_valid() -> None:
    doc = (PROBLEMS.parent / "docs" / "problem-files.md").read_text()
    example = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    # as if it were problems/arm.toml: its relative paths resolve there
    spec = parse_problem(PROBLEMS / "arm.toml", example, KINDS)
    assert spec.kind == "arm" and spec.uses["base"] == PROBLEMS / "base.toml"
    # it is problems/arm.toml itself (tests/test_docs_examples.py), so every output by default
    assert spec.outputs == parse_problem(PROBLEMS / "arm.toml",
                                         (PROBLEMS / "arm.toml").read_text(), KINDS).outputs


def test_a_base_centre_without_yaw_writes_no_zero_pose(tmp_path: Path, bag: Path) -> None:
    text = 'kind = "base_centre"\n[data]\nrotation_bags = ["rec.bag"]\nbase_topic = "/b"\n'
    assert load_problem(write(tmp_path, text)).outputs == ("calibration.yaml",)
    path = write(tmp_path, text + '[outputs]\nfiles = ["zero_pose.yaml"]\n')
    assert (
        "outputs.files: 'zero_pose.yaml': this base_centre problem writes calibration.yaml "
        "(the zero pose needs [uses] yaw)" in error(path)
    )


def test_errors_in_a_later_constraint_name_its_line(tmp_path: Path, bag: Path) -> None:
    text = (
        ARM + '[[constraints]]\ntarget = "T_ba.z"\nequals = 0.7\n\n[[constraints]]\n'
        'target = "T_et.q"\nupper = 0.2\n'
    )
    path = write(tmp_path, text)
    assert f"{path}:13: constraints.target: 'T_et.q'" in error(path)


ZERO = """kind = "zero_pose"
[options]
T_vr = { xyz = [0.1, 0.0, 0.2], quat_xyzw = [0.0, 0.0, 0.0, 1.0] }
"""


def test_zero_pose_needs_exactly_one_source(tmp_path: Path, bag: Path) -> None:
    spec = load_problem(write(tmp_path, ZERO))
    assert spec.kind == "zero_pose" and spec.bags == {}
    with pytest.raises(SpecError, match="exactly one"):
        load_problem(write(tmp_path, 'kind = "zero_pose"\n', "none.toml"))
    (tmp_path / "base.toml").write_text(
        (PROBLEMS / "base.toml").read_text().replace('"recordings/', f'"{PROBLEMS}/recordings/')
    )
    both = ZERO + '[uses]\nbase = "base.toml"\n'
    with pytest.raises(SpecError, match="exactly one"):
        load_problem(write(tmp_path, both, "both.toml"))
    with pytest.raises(SpecError, match="reads no recordings"):
        load_problem(write(tmp_path, ZERO + '[data]\nbags = ["rec.bag"]\n', "d.toml"))
    uses = 'kind = "zero_pose"\n[uses]\nbase = "base.toml"\n'
    assert load_problem(write(tmp_path, uses, "u.toml")).uses


@pytest.mark.parametrize(
    ("base", "table", "line", "expected"),
    [
        (ARM, "[data]\ntime_offset = 1e300", "data.time_offset", "in [-600, 600], got 1e+300"),
        (ARM, "[data]\ntime_offset = 1e12", "data.time_offset", "in [-600, 600], got 1e+12"),
        (ARM, "[data.static]\ndwell_s = 1e300", "data.static.dwell_s", "in [0.05, 3600]"),
        (ARM, "[data.static]\nspan_s = 1e-300", "data.static.span_s", "in [0.001, 60]"),
        (ARM, "[noise]\nsigma_position = 1e-300", "noise.sigma_position", "in [1e-07, 1]"),
        (FORCE, "[noise]\nsigma_force = 1e300", "noise.sigma_force", "in [1e-06, 10000]"),
        (FORCE.replace("mass_kg = 2.0", "mass_kg = 1e9"), "", "options.mass_kg",
         "in (0, 10000]"),
        (ARM, "[parameters.T_ba]\nxyz = [0, 0, 1e5]", "parameters.T_ba.xyz", "in [-100, 100]"),
        (ARM, "[parameters.T_et]\nprior_sigma = { x = 1e9 }", "parameters.T_et.prior_sigma.x",
         "in (0, 100]"),
        (ARM, '[[constraints]]\ntarget = "T_ba.z"\nequals = 1e20', "constraints.equals",
         "in [-100, 100]"),
    ],
)
def test_numbers_outside_their_documented_range_are_named(
    tmp_path: Path, bag: Path, base: str, table: str, line: str, expected: str
) -> None:
    """Issue 16: numbers that reached the solver as overflows or nonsense scales are refused
    with the file, line and key (the range is the one the generated docs show)."""
    header, _, body = table.partition("\n")
    text = base.replace("[data]\n", "[data]\n" + body + "\n") if header == "[data]" else (
        base + table + "\n"
    )
    path = write(tmp_path, text)
    message = error(path)
    assert message.startswith(f"{path}:") and f": {line}: expected " in message, message
    assert expected in message, message


def test_a_named_frame_the_urdf_lacks_is_an_error(tmp_path: Path, bag: Path) -> None:
    """Issue 16: an explicit tool_frame or base_frame missing from the URDF was taken silently
    as an identity nominal."""
    nominal = ARM.replace("[robot]", '[options]\nstart = "nominal"\n[robot]')
    path = write(tmp_path, nominal + 'tool_frame = "gripper"\n')
    assert f"{path}:10: robot.tool_frame: frame 'gripper' is not in mobile_ur10.urdf" in error(
        path)
    # issue 34: the closed-form start needs no nominal T_et; the calibrated URDF adds the frame
    assert load_problem(write(tmp_path, ARM + 'tool_frame = "gripper"\n')
                        ).robot.tool_frame == "gripper"
    path = write(tmp_path, ARM + 'tool_frame = "gripper"\n[parameters.T_et]\n'
                 'prior_sigma = { x = 0.05 }\n')
    assert "robot.tool_frame: frame 'gripper' is not in mobile_ur10.urdf" in error(path)
    path = write(tmp_path, ARM + 'base_frame = "chassis"\n')
    assert "robot.base_frame: frame 'chassis' is not in mobile_ur10.urdf" in error(path)
    assert load_problem(write(tmp_path, ARM + 'tool_frame = "tool"\n')).robot.tool_frame == (
        "tool"
    )


@pytest.mark.parametrize(("given", "ns"), [("0.0125", 12_500_000), ("-3e-3", -3_000_000),
                                          ("2", 2_000_000_000), ("0.000001", 1_000)])
def test_a_given_time_offset_in_seconds_is_read_as_nanoseconds(
    tmp_path: Path, bag: Path, given: str, ns: int
) -> None:
    """``time_offset`` is seconds (12.5 ms = 12,500,000 ns, by hand); read as an integer."""
    spec = load_problem(write(tmp_path, ARM.replace("[robot]", f"time_offset = {given}\n[robot]")))
    assert spec.time_offset == ns and isinstance(spec.time_offset, int)


def test_symlink_loops_are_named_with_their_key_and_line(tmp_path: Path, bag: Path) -> None:
    """A problem file, bag, [uses] file or URDF that is a symbolic-link loop: one SpecError
    with the key and line that name it (Path.resolve raised RuntimeError)."""
    for name in ("loop.toml", "loop.bag", "loop.urdf"):
        (tmp_path / name).symlink_to(tmp_path / name)
    loops = "Too many levels of symbolic links"
    assert error(tmp_path / "loop.toml") == f"{tmp_path / 'loop.toml'}: cannot read: {loops}"
    path = write(tmp_path, FORCE.replace('"rec.bag"', '"loop.bag"'))
    assert error(path) == f"{path}:3: data.bags: 'loop.bag': {loops}"
    path = write(tmp_path, ARM.replace(f'"{URDF}"', '"loop.urdf"'))
    assert error(path) == f"{path}:7: robot.urdf: 'loop.urdf': {loops}"
    path = write(tmp_path, ARM.replace("[data]", '[uses]\nbase = "loop.toml"\n[data]'))
    assert error(path) == f"{path}:3: uses.base: 'loop.toml': {loops}"


def test_a_name_too_long_and_a_fifo_are_refused_unopened(tmp_path: Path, bag: Path) -> None:
    """A bag path longer than the file system allows, and a FIFO given as a bag (opening it
    would block for ever): one error each, naming the key and line."""
    import os

    long_name = "x" * 300 + ".bag"
    path = write(tmp_path, FORCE.replace('"rec.bag"', f'"{long_name}"'))
    assert error(path) == f"{path}:3: data.bags: {long_name!r}: File name too long"
    deep = "/".join(["d" * 200] * 25) + "/rec.bag"  # each part allowed, the whole too long
    path = write(tmp_path, FORCE.replace('"rec.bag"', f'"{deep}"'))
    assert error(path) == f"{path}:3: data.bags: {deep!r}: File name too long"
    os.mkfifo(tmp_path / "fifo.bag")
    path = write(tmp_path, FORCE.replace('"rec.bag"', '"fifo.bag"'))
    assert error(path) == f"{path}:3: data.bags: 'fifo.bag' is a FIFO, not a regular file"
    os.mkfifo(tmp_path / "fifo.toml")
    assert error(tmp_path / "fifo.toml") == (f"{tmp_path / 'fifo.toml'}: cannot read: it is a "
                                             "FIFO, not a regular file")


def test_a_nul_in_a_path_is_named_with_its_key_and_line(tmp_path: Path, bag: Path) -> None:
    """TOML's ``\\u0000`` in a bag's or a URDF's name: Python refuses such a path with a
    ValueError (a traceback before); now one line naming the key."""
    path = write(tmp_path, FORCE.replace('"rec.bag"', '"rec\\u0000.bag"'))
    assert error(path) == f"{path}:3: data.bags: 'rec\\x00.bag': the name holds a NUL character"
    path = write(tmp_path, ARM.replace(f'"{URDF}"', '"a\\u0000.urdf"'))
    assert error(path) == f"{path}:7: robot.urdf: 'a\\x00.urdf': the name holds a NUL character"


def test_a_byte_order_mark_is_named(tmp_path: Path, bag: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_bytes(b"\xef\xbb\xbf" + FORCE.encode())
    assert error(path) == (f"{path}:1: the file begins with a UTF-8 byte-order mark (BOM), which "
                           "TOML does not allow: save it as UTF-8 without a BOM")


def test_one_topic_for_two_roles_is_named(tmp_path: Path, bag: Path) -> None:
    """tool_topic naming the joints' topic was "requested twice in different ways"; naming the
    base's topic reached the solver ("IPOPT did not converge")."""
    arm = ARM.replace("[data]", '[data]\nbase_topic = "/vicon/base/base"')
    path = write(tmp_path, arm.replace('tool_topic = "/vicon/tool/tool"',
                                       'tool_topic = "/joint_states"'))
    assert error(path) == (f"{path}:6: data.tool_topic: '/joint_states' is also "
                           "data.joints_topic: each role reads its own topic (the tool's and "
                           "the base's poses, the joints are different streams)")
    path = write(tmp_path, arm.replace('tool_topic = "/vicon/tool/tool"',
                                       'tool_topic = "/vicon/base/base"'))
    assert error(path).startswith(f"{path}:6: data.tool_topic: '/vicon/base/base' is also "
                                  "data.base_topic: ")


def test_an_ee_off_the_arms_end_is_named_with_its_key(tmp_path: Path, bag: Path) -> None:
    """[robot] ee where joints move between it and the tool frame (the solve failed at the
    end, naming the URDF), or that no joint moves (it failed aligning clocks): robot.ee."""
    path = write(tmp_path, ARM + 'ee = "upper_arm_link"\n')
    assert error(path) == (f"{path}:8: robot.ee: joint 'elbow_joint' of mobile_ur10.urdf moves "
                           "between ee 'upper_arm_link' and tool_frame 'tool': T_et is a fixed "
                           "transform (name the link 'tool' is fixed to)")
    path = write(tmp_path, ARM + 'ee = "base_link"\n')
    assert error(path) == (f"{path}:8: robot.ee: no joint of mobile_ur10.urdf moves 'base_link' "
                           "relative to arm_base 'arm_base': ee is the link at the end of the "
                           "arm (its flange)")


@pytest.mark.parametrize(
    ("noise", "expected"),
    [
        ("", ("estimate", (0.01, math.radians(1.0)))),
        ('model_error = "none"', (None, (0.01, math.radians(1.0)))),
        ("model_error = { position_mm = 2.5, rotation_deg = 0.3 }",
         ((2.5e-3, math.radians(0.3)), (0.01, math.radians(1.0)))),
        ("model_error = { position_mm = 2.5 }\nmax_model_error = { rotation_deg = 2 }",
         ((2.5e-3, 0.0), (0.01, math.radians(2.0)))),
    ],
)
def test_the_arm_s_model_error_keys(tmp_path: Path, bag: Path, noise: str,
                                    expected: tuple[object, object]) -> None:
    """Issue 28: [noise] model_error ("estimate" by default, "none", or given in mm / deg) and
    max_model_error (a component left out keeps its default), as the calibrator takes them."""
    from casadi_calib.kinds.arm import max_model_error_of, model_error_of

    spec = load_problem(write(tmp_path, ARM + "[noise]\n" + noise + "\n"))
    got = (model_error_of(spec), max_model_error_of(spec))
    assert got[0] == expected[0] or np.allclose(got[0], expected[0])  # type: ignore[arg-type]
    assert np.allclose(got[1], expected[1])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("noise", "expected"),
    [
        ('model_error = "guess"', ':9: noise.model_error: expected "estimate" or "none" or '
                                  "{ position_mm, rotation_deg }, got 'guess'"),
        ("model_error = 3", ":9: noise.model_error: expected"),
        ("model_error = { position = 3 }", "noise.model_error: unknown component 'position'"),
        ("model_error = { position_mm = -1 }", "noise.model_error.position_mm: expected a number "
                                               "in [0, 1000]"),
        ("max_model_error = { rotation_deg = 200 }", "noise.max_model_error.rotation_deg: "
                                                     "expected a number in [0, 180]"),
        ('max_model_error = "none"', "noise.max_model_error: expected { position_mm, "
                                     "rotation_deg }"),
        ("model_error = {}", "noise.model_error: expected position_mm and/or rotation_deg"),
    ],
)
def test_model_error_mistakes_are_one_line(tmp_path: Path, bag: Path, noise: str,
                                           expected: str) -> None:
    path = write(tmp_path, ARM + "[noise]\n" + noise + "\n")
    message = error(path)
    assert message.startswith(f"{path}:") and expected in message, message


def _defaults_taken(spec: ProblemSpec) -> list[str]:
    """Each settings field whose key the file leaves out, checked to hold the key's declared
    default (``loss_scale``'s None is the loss's own: ``test_loss_scale_defaults_to_the_loss``);
    the keys checked."""
    kind = KINDS[spec.kind]
    records = {"data": spec.data, "robot": spec.robot, "options": spec.options,
               "noise": spec.noise, "outputs": spec.output_options, "plan": spec.plan}
    checked = []
    for table, record in records.items():
        if record is None:
            continue
        for key in (*kind.table_keys(table), *(LOSS_KEYS if table == "noise" else ())):
            if (not hasattr(record, key.name) or f"{table}.{key.name}" in spec.given
                    or key.default is REQUIRED or key.name == "loss_scale"):
                continue
            assert getattr(record, key.name) == key.default, (spec.kind, table, key.name)
            checked.append(f"{table}.{key.name}")
    assert spec.verify.tolerance == Tolerance()  # its keys' defaults, 0.5 mm and 0.1 deg
    return checked


@pytest.mark.parametrize("name", ["base_yaw", "base_centre", "base", "arm", "force",
                                  "zero_pose"])
def test_a_keys_declared_default_reaches_its_settings_field(name: str) -> None:
    """Issue 26: the bundled files set few keys; every other field of the kind's settings
    holds its key's declared default (the records have none of their own)."""
    spec = load_problem(PROBLEMS / f"{name}.toml")
    checked = _defaults_taken(spec)
    expected = {"base_yaw": "options.frame", "base_centre": "options.planar",
                "base": "options.command_direction", "arm": "robot.tool_frame",
                "force": "options.gravity", "zero_pose": "options.active_zero_pose"}
    assert expected[name] in checked and "noise.gate" in checked, checked


def test_a_plans_declared_defaults_reach_its_settings(tmp_path: Path) -> None:
    """A plan without a recording: [data]'s settings are its declared defaults too, and the
    plan's keys not given take theirs (candidates 2000, seed 0, criterion A, no tool box)."""
    path = write(tmp_path, 'kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n[plan]\n'
                 "poses = 4\nhome = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]\nspan = 0.5\n")
    spec = load_problem(path)
    checked = _defaults_taken(spec)
    assert {"plan.candidates", "plan.seed", "plan.criterion", "plan.tool_box",
            "data.sampling", "data.stamps"} <= set(checked), checked
    assert (spec.plan.candidates, spec.plan.seed, spec.plan.criterion) == (2000, 0, "A")
    assert (spec.data.sampling, spec.data.stamps, spec.data.tool_pose) == (
        "static", "strict", "tool")


def test_loss_scale_defaults_to_the_loss(tmp_path: Path) -> None:
    """``loss_scale`` not given is the loss's own (docs: 1.345 huber, 2.385 cauchy); given,
    it is the file's."""
    path = PROBLEMS / "force.toml"
    text = path.read_text()
    found = []
    for extra in ('loss = "huber"', 'loss = "cauchy"', 'loss = "huber"\nloss_scale = 3.0'):
        spec = parse_problem(path, text.replace("[noise]\n", f"[noise]\n{extra}\n"), KINDS)
        found.append((spec.noise.loss, spec.noise.loss_scale))
    assert found == [("huber", 1.345), ("cauchy", 2.385), ("huber", 3.0)]


def test_the_stamp_choice_reaches_the_topics(tmp_path: Path, bag: Path) -> None:
    assert load_problem(write(tmp_path, FORCE)).topics["stamp"] == "header"
    path = write(tmp_path, FORCE.replace("[options]", 'stamp = "receive"\n[options]'))
    assert load_problem(path).topics["stamp"] == "receive"


@pytest.mark.parametrize(("text", "expected"), [
    (FORCE + f'[robot]\nurdf = "{URDF}"\n', ": robot: a force problem takes no robot model"),
    (ARM + "[parameters.T_ba]\nlower = { x = 0.2 }\nupper = { x = 0.1 }\n",
     ":9: parameters.T_ba.lower: x: lower 0.2 is above upper 0.1"),
    (ARM + '[[constraints]]\ntarget = "T_ba.z"\nlower = "low"\n',
     ":10: constraints.lower: expected a number, got string 'low'"),
    (ARM + '[[constraints]]\ntarget = "T_ba.z"\nlower = -200\n',
     ":10: constraints.lower: expected a number in [-100, 100], got -200"),
    (ARM + '[uses]\nyaw = "y.toml"\n', ":9: uses.yaw: unknown dependency; expected base"),
])
def test_each_table_s_own_mistake_is_named_exactly(
        tmp_path: Path, bag: Path, text: str, expected: str) -> None:
    path = write(tmp_path, text)
    assert error(path) == f"{path}{expected}"


def test_a_dependency_of_the_right_kind_that_cannot_fill_its_role(tmp_path: Path,
                                                                  bag: Path) -> None:
    """A base_centre without ``[uses] yaw`` has no zero pose to give an arm."""
    write(tmp_path, 'kind = "base_centre"\n[data]\nrotation_bags = ["rec.bag"]\n'
          'base_topic = "/b"\n', "centre.toml")
    arm = write(tmp_path, ARM.replace(
        "[data]", '[uses]\nbase = "centre.toml"\n[data]\nbase_topic = "/vicon/base/base"'))
    assert error(arm) == (f"{arm}:3: uses.base: centre.toml is a base_centre problem, expected "
                          "base or base_centre (with [uses] yaw)")


def test_an_unreadable_problem_file_is_named_in_the_error(tmp_path: Path) -> None:
    path = tmp_path / "a\u0000.toml"
    with pytest.raises(SpecError) as info:
        read_problem(path, KINDS)
    assert str(info.value) == f"{path}: cannot read: the name holds a NUL character"
    assert info.value.path == path

"""check.py on the bundled force recording (three static poses; 0.2 s to read): the summary
line, a missing topic and a topic of the wrong type named with the file, key and the
recording's topics; the package's warnings kept from the host, others forwarded; repaired
stamps counted (the kind's samples replaced by a stand-in that issues them)."""

from __future__ import annotations

import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from unittest import mock

import pytest

from casadi_calib import check
from casadi_calib.check import check_data
from casadi_calib.errors import CalibWarning, DataError, warn
from casadi_calib.pipeline import load_problem

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
BAG = PROBLEMS / "recordings" / "force.bag"


def _force(tmp_path: Path, **replace: str) -> Any:
    text = (PROBLEMS / "force.toml").read_text().replace('"recordings/', f'"{PROBLEMS}/recordings/')
    for old, new in replace.items():
        text = text.replace(old, new)
    path = tmp_path / "force.toml"
    path.write_text(text)
    return load_problem(path)


def test_a_recording_s_summary(tmp_path: Path) -> None:
    assert check_data(_force(tmp_path)) == "1 bag in data.bags, topics found; 3 force samples"
    assert check_data(load_problem(PROBLEMS / "zero_pose.toml")) == "no recordings"
    two = _force(tmp_path, **{f'bags = ["{PROBLEMS}/recordings/force.bag"]':
                              f'bags = ["{PROBLEMS}/recordings/force.bag", '
                              f'"{PROBLEMS}/recordings/force.bag"]'})
    assert len(two.bags["bags"]) == 2
    with mock.patch.object(check, "kind_named", _stand_in(two, [])):
        assert check_data(two) == "2 bags in data.bags, topics found; 3 force samples"


def test_a_missing_topic_and_a_wrong_type_are_named(tmp_path: Path) -> None:
    spec = _force(tmp_path, **{'"/ft_sensor/wrench"': '"/ft/wrench"'})
    with pytest.raises(DataError) as err:
        check_data(spec)
    assert str(err.value) == (
        f"{spec.path}: data.wrench_topic: topic '/ft/wrench' is not in {BAG} (data.bags); it "
        "has /ft_sensor/wrench, /joint_states, /vicon/base/base")
    spec = _force(tmp_path, **{'"/ft_sensor/wrench"': '"/vicon/base/base"'})
    with pytest.raises(DataError) as err:
        check_data(spec)
    assert str(err.value) == (
        f"{spec.path}: data.wrench_topic: topic /vicon/base/base in {BAG} has type "
        "geometry_msgs/msg/TransformStamped, expected geometry_msgs/msg/WrenchStamped")


def _stand_in(spec: Any, issued: list[tuple[str, type[Warning]]]) -> Any:
    """``kind_named`` answering with the real kind's keys and a ``samples`` that issues
    ``issued`` through the package's ``warn`` and returns three windows."""
    from casadi_calib.kinds import kind_named
    real = kind_named(spec.kind)

    def samples(spec: Any) -> dict[str, Any]:
        for message, category in issued:
            warn(message, category)
        return {"force": SimpleNamespace(windows=[1, 2, 3])}

    return lambda name: SimpleNamespace(table_keys=real.table_keys, samples=samples)


def test_warnings_the_package_s_kept_others_forwarded_repaired_stamps_counted(
        tmp_path: Path) -> None:
    spec = _force(tmp_path)
    issued = [("/a: 2 stamps repaired", CalibWarning), ("/b: 1 stamps repaired", CalibWarning),
              ("no C compiler", RuntimeWarning), ("weak", CalibWarning)]
    with mock.patch.object(check, "kind_named", _stand_in(spec, issued)), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        line = check_data(spec)
    assert line == ("1 bag in data.bags, topics found; 3 force samples (stamps repaired on 2 "
                    "topics: see solve)")
    assert [(str(w.message), w.category) for w in caught] == [("no C compiler", RuntimeWarning)]
    # stacklevel 2: the caller of check_data (under tools/mutation.py a mutmut trampoline
    # frame sits in between: not checkable there)
    if "mutmut" not in caught[0].filename:
        assert caught[0].filename == __file__


def _samples_of(spec: Any, samples: Any) -> Any:
    """``kind_named`` answering with the real kind's keys and a ``samples`` stand-in."""
    from casadi_calib.kinds import kind_named
    real = kind_named(spec.kind)
    return lambda name: SimpleNamespace(table_keys=real.table_keys, samples=samples)


def test_every_type_a_role_accepts_is_named(tmp_path: Path) -> None:
    """A role that accepts several message types (the arm's tool: any pose message, a point or
    markers) names every one of them, " or " between, in the order the kind declares them
    (kinds/arm: the pose types of io, then a point, then Vicon's markers); the file's roles
    are the arm's, the bag the force recording's, whose wrench topic no pose role accepts."""
    text = (PROBLEMS / "arm.toml").read_text().replace(
        '"recordings/arm.bag"', f'"{BAG}"').replace('"/vicon/tool/tool"', '"/ft_sensor/wrench"')
    path = tmp_path / "arm.toml"
    path.write_text(text.replace('base = "base.toml"', f'base = "{PROBLEMS}/base.toml"'))
    spec = load_problem(path)
    with pytest.raises(DataError) as err:
        check_data(spec)
    assert str(err.value) == (
        f"{spec.path}: data.tool_topic: topic /ft_sensor/wrench in {BAG} has type "
        "geometry_msgs/msg/WrenchStamped, expected geometry_msgs/msg/TransformStamped or "
        "geometry_msgs/msg/PoseStamped or geometry_msgs/msg/PoseWithCovarianceStamped or "
        "nav_msgs/msg/Odometry or geometry_msgs/msg/PointStamped or vicon_bridge/msg/Markers")


def test_each_sample_set_counted_and_a_samples_error_named_with_the_file(
        tmp_path: Path) -> None:
    """Two sample sets (a kind with two stages): each counted, ", " between; an error raised
    while cutting samples that does not name the file is given the file first (as solve's)."""
    spec = _force(tmp_path)

    def two(spec: Any) -> dict[str, Any]:
        return {"force": SimpleNamespace(windows=[1, 2, 3]),
                "joint": SimpleNamespace(windows=[1, 2])}

    with mock.patch.object(check, "kind_named", _samples_of(spec, two)):
        assert check_data(spec) == (
            "1 bag in data.bags, topics found; 3 force samples, 2 joint samples")

    def too_few(spec: Any) -> dict[str, Any]:
        raise DataError("2 static windows, 3 needed")

    with mock.patch.object(check, "kind_named", _samples_of(spec, too_few)), \
            pytest.raises(DataError) as err:
        check_data(spec)
    assert str(err.value) == f"{spec.path}: 2 static windows, 3 needed"

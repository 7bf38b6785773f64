"""Real recordings' layouts (simulate/layouts.py, simulate/markers.py) through problem files:
TF-only with continuous motion and finger joints, one unlabelled marker, snapshot JointState
bags, repaired stamps, and the shared real JointState bag in ``messages`` mode."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.batch import result_document
from casadi_calib.cli import main
from casadi_calib.errors import CalibError, CalibWarning, DataError, SpecError
from casadi_calib.io import JointTopic, Recording
from casadi_calib.io.sampling import message_samples
from casadi_calib.io.streams import PoseStream
from casadi_calib.outputs.report import build_report
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.simulate.markers import SIGMA_MARKER

# one worker runs this module (--dist loadgroup), with tests/outputs/test_result_json.py's
# layouts: the run's layouts (conftest's simulated_layouts, ~10 s) and this module's fixtures
# are written once
pytestmark = pytest.mark.xdist_group("layouts")

REAL_BAG = Path("/work/shared/data/robot_calibration/ubr1_calibration_poses.bag")


@pytest.fixture(scope="module")
def layouts(simulated_layouts: Path) -> Path:
    """The run's simulated layouts (conftest); this module's rewrites go beside them."""
    return simulated_layouts


def _errors(result: Any, truth: dict[str, Any], name: str) -> tuple[float, float]:
    """Position (mm) and rotation (deg) error of an estimated transform against the truth."""
    xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                @ np.asarray(result[name].value))).ravel()
    return 1e3 * float(np.linalg.norm(xi[:3])), float(np.degrees(np.linalg.norm(xi[3:])))


def _rewrite(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text
    dst.write_text(text.replace(old, new))
    return dst


@pytest.mark.parametrize("offset", ["0", '"estimate"'])
def test_tf_only_recording_calibrates_back_to_the_urdf(layouts: Path, offset: str) -> None:
    path = _rewrite(layouts / "tf.toml", layouts / f"tf_{len(offset)}.toml",
                    "time_offset = 0", f"time_offset = {offset}")
    solved = solve_problem(load_problem(path))
    truth = json.loads((layouts / "tf.truth.json").read_text())
    for name in ("T_ba", "T_et"):
        mm, deg = _errors(solved.results["arm"], truth, name)
        assert mm < 0.01 and deg < 0.001, (name, mm, deg)
    sampling = solved.sampling["arm"].to_json()
    assert sampling["mode"] == "motion"
    assert sampling["messages_per_source"]["base"] == 1  # /tf_static, held throughout
    assert sampling["samples"] > 1000
    if offset != "0":
        assert abs(sampling["time_offset_s"]) < 1e-5
        assert sampling["time_offset_std_s"] is not None and sampling["time_offset_std_s"] < 1e-4


def test_continuously_moving_arm_seen_by_vicon(layouts: Path) -> None:
    """Motion sampling with Vicon noise and a clock offset: the offset from the turning speed,
    refined by the fit (calibrations/clock.py) to a sigma below the speeds' correlation's, within
    4 of its sigmas, and result.json's time_offsets the same; the transforms within 5 of theirs,
    chi2 in its range."""
    solved = solve_problem(load_problem(layouts / "vicon.toml"))
    truth = json.loads((layouts / "vicon.truth.json").read_text())
    sampling = solved.sampling["arm"].to_json()
    std = sampling["time_offset_std_s"]
    assert std is not None and std < 1e-3
    assert sampling["time_offset_method"].startswith("fit")
    assert std < sampling["time_offset_from_speeds_std_s"]
    assert abs(sampling["time_offset_s"] - truth["time_offset_s"]) < 4 * std
    assert solved.time_offsets["arm"].value_s == pytest.approx(sampling["time_offset_s"],
                                                                abs=1e-15)
    result = solved.results["arm"]
    assert result.status == "ok"
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        assert np.all(np.abs(xi) < 5 * np.asarray(result[name].std)), (name, xi)


def test_tf_layout_needs_the_fingers_held(layouts: Path, tmp_path: Path) -> None:
    text = (layouts / "tf.toml").read_text()
    no_fingers = re.sub(r"fixed_joints = .*\n", "", text)
    path = tmp_path / "tf.toml"
    path.write_text(no_fingers)
    (tmp_path / "tf.bag").symlink_to(layouts / "tf.bag")
    (tmp_path / "panda.urdf").symlink_to(layouts / "panda.urdf")
    with pytest.raises(SpecError, match=r"tf.toml:\d+: robot.joints: expected 9 names.*"
                                        r"fixed_joints = \{ panda_finger_joint1 = \.\.\. \}"):
        load_problem(path)
    path.write_text(text.replace("panda_finger_joint2 = 0.04", "panda_thumb = 0.04"))
    with pytest.raises(SpecError, match=r"robot.fixed_joints: 'panda_thumb' is not a coordinate"):
        load_problem(path)
    path.write_text(text.replace('tool_tf = { frame = "panda_hand", reference = "world" }',
                                 'tool_topic = "/tf"'))
    with pytest.raises(SpecError, match=r"data.tool_topic: /tf is the TF tree.*use tool_tf"):
        load_problem(path)


@pytest.mark.slow  # ~9 s on a loaded machine: a second recording, then the 1500-sample fit
def test_markers_only_recording_fits_at_the_marker_noise(layouts: Path) -> None:  # and 10 folds
    """The marker fit at its noise, and (issue 27: a point measurement wrote validation = {})
    held-out validation in mm, of the folds and of a separate recording (the same robot an
    hour later, another seed), each at the RMS the noise model predicts: the 3-D error's RMS
    norm, within the chi spread of 3 N components (3 sigma) and 5 % for the correlation."""
    from casadi_calib.simulate.layouts import T0_NS
    from casadi_calib.simulate.markers import write_markers

    write_markers(layouts, seed=1, name="markers_later", start_ns=T0_NS + 3600 * 10**9)
    path = _rewrite(layouts / "markers.toml", layouts / "markers_validated.toml",
                    'bags = ["markers.bag"]',
                    'bags = ["markers.bag"]\nvalidation_bags = ["markers_later.bag"]')
    solved = solve_problem(load_problem(path))
    validation = solved.validation["arm"].to_json()
    for doc in (validation, validation["separate_recording"]):
        n = doc["samples"]
        assert n > 1000 and doc["units"] == {"x": "mm", "y": "mm", "z": "mm"}
        assert abs(doc["position_predicted_rms_mm"] - 1e3 * np.sqrt(3) * SIGMA_MARKER) < (
            0.05 * 1e3 * np.sqrt(3) * SIGMA_MARKER)
        assert abs(doc["position_ratio"] - 1.0) < 3.0 / np.sqrt(2 * 3 * n) + 0.05, doc
        assert not doc["warnings"]
    assert validation["method"] == "10-fold" and validation["skipped_folds"] == 0
    result = solved.results["arm"]
    truth = json.loads((layouts / "markers.truth.json").read_text())
    figures = result_document(solved, [])["solves"]["arm"]
    # the 3-D residual's RMS norm at sqrt(3) sigma (minus the few fitted directions)
    expected = 1e3 * np.sqrt(3) * SIGMA_MARKER
    assert abs(figures["residual_rms_mm"] - expected) < 0.05 * expected
    # translation only: T_ba's rotation is determined, its translation trades with r_e_me
    C = np.asarray(result["T_ba"].value)[:3, :3].T @ np.asarray(truth["T_ba"])[:3, :3]
    assert np.degrees(np.linalg.norm(np.asarray(lie.so3_log(C)))) < 0.05
    text = " ".join(solved.warnings)
    for pair in (("r_e_me.z", "T_ba.z"), ("r_e_me.x", "T_ba.y"), ("r_e_me.y", "T_ba.x")):
        assert all(p in text for p in pair)
    assert "determined by the prior only" in text
    assert solved.sampling["arm"].mode == "motion"
    # motion samples are solved with their stamps: the residuals' autocorrelation is found at
    # the solution (the simulator's marker noise is white: g near 1)
    correlation = solved.sampling["arm"].correlation
    assert correlation is not None
    assert correlation.source == "residuals at the solution, in time order"
    assert abs(correlation.inefficiency_g - 1.0) < 0.1
    # the frames alone are the fit: no frames-only comparison with themselves
    assert "frames_only" not in validation


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory,
            copy_simulated_layout: Callable[[str, Path], Path]) -> Path:
    from casadi_calib.simulate.layouts import T0_NS
    from casadi_calib.simulate.markers import write_marker_cluster

    out = tmp_path_factory.mktemp("cluster")
    copy_simulated_layout("marker_cluster", out)  # write_layout("marker_cluster", out)
    # the same robot an hour later, another seed: a separate recording to validate with
    write_marker_cluster(out, seed=1, name="cluster_later", start_ns=T0_NS + 3600 * 10**9)
    return out


CLUSTER_BLOCKS = ["r_e_tool_a", "r_e_tool_b", "r_e_tool_c", "r_e_tool_d"]


def _cluster_nees(result: Any, truth: dict[str, Any], zero: tuple[str, ...] = ()
                  ) -> tuple[float, np.ndarray]:
    """NEES ``e^T P^-1 e`` of T_ba (log(T_true^-1 T)), the four offsets and the labels in
    ``zero`` (true value 0), against the truth; and ``e / sigma``."""
    xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth["T_ba"]))
                                @ np.asarray(result["T_ba"].value))).ravel()
    e = np.concatenate([xi, *(np.asarray(result[n].value).ravel() - np.asarray(truth[n])
                              for n in CLUSTER_BLOCKS)])
    labels = list(result.labels)
    rows = [labels.index(c) for c in (*labels[:6 + 12], *zero)]
    if zero:
        dq = result["dq"]
        e = np.concatenate([e, [float(np.ravel(dq.value)[list(dq.components).index(
            c.split(".", 1)[1])]) for c in zero]])
    P = np.asarray(result.covariance)[np.ix_(rows, rows)]
    return float(e @ np.linalg.solve(P, e)), e / np.sqrt(np.diag(P))


@pytest.mark.slow  # ~15 s on a loaded machine: 3,100 samples, the REML, then 10 folds
def test_a_marker_cluster_recovers_its_offsets_within_the_cramer_rao_sigma(
        cluster: Path) -> None:
    """Four labelled markers on a turning tool (tool_d occluded 1 s, skipped): T_ba and the
    four offsets against the simulated truth, their joint NEES ``e^T P^-1 e`` (18 components,
    T_ba's as log(T_true^-1 T)) below chi2(18)'s 99.9 % quantile (seed 0), each component
    within 4 sigma, the sigmas near ``SIGMA_MARKER / sqrt(N)``-sized figures (below 0.05 mm),
    and the held-out marker positions at the noise's sqrt(3) sigma, of the folds and of a
    separate recording (validation_bags, each sample predicted with its own marker's
    offset)."""
    from tests.stats import chi2_quantile

    path = _rewrite(cluster / "marker_cluster.toml", cluster / "validated.toml",
                    'bags = ["marker_cluster.bag"]',
                    'bags = ["marker_cluster.bag"]\nvalidation_bags = ["cluster_later.bag"]')
    solved = solve_problem(load_problem(path))
    truth = json.loads((cluster / "marker_cluster.truth.json").read_text())
    result = solved.results["arm"]
    names = CLUSTER_BLOCKS
    assert list(result.labels) == [f"T_ba.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")] + [
        f"{n}.{c}" for n in names for c in "xyz"]
    nees, z = _cluster_nees(result, truth)
    assert nees < chi2_quantile(0.999, 18), (nees, z)
    assert np.all(np.abs(z) < 4)
    assert np.all(np.sqrt(np.diag(result.covariance))[6:] < 5e-5)
    assert set(solved.estimates.names()) >= {"T_ba", *names}
    assert any("marker 'tool_d' occluded in 100 of 799 messages" in w for w in solved.warnings)
    doc = solved.validation["arm"].to_json()
    # 4 x 799 messages, tool_d's 100 occluded ones skipped, a few dropped (joints' ends)
    assert 3050 < doc["samples"] == solved.sampling["arm"].samples <= 4 * 799 - 100
    for part in (doc, doc["separate_recording"]):
        n = part["samples"]
        assert n > 3050 and not part["warnings"]
        assert abs(part["position_predicted_rms_mm"] - 1e3 * np.sqrt(3) * SIGMA_MARKER) < (
            0.05 * 1e3 * np.sqrt(3) * SIGMA_MARKER)
        assert abs(part["position_ratio"] - 1.0) < 3.0 / np.sqrt(2 * 3 * n) + 0.05, part


@pytest.mark.slow  # ~20 s CPU: the fit with the joint offsets, then 20 folds (with, without)
def test_a_marker_cluster_estimates_the_joint_offsets(cluster: Path, tmp_path: Path) -> None:
    """Points with kinematics = "offsets" (issue 27: refused before): the first and last
    joints' offsets held as gauges (T_ba turns with shoulder_pan; the offsets in {e} with
    wrist_3, hand-derived), the four others estimated; the NEES of T_ba, the four offsets and
    the four dq (true 0) below chi2(22)'s 99.9 % quantile; calibration.yaml's joint offsets are
    the estimates; held-out validation at the noise, and the frames alone's beside it."""
    from tests.stats import chi2_quantile

    for name in ("marker_cluster.bag",):
        (tmp_path / name).symlink_to(cluster / name)
    path = _rewrite(cluster / "marker_cluster.toml", tmp_path / "kin.toml",
                    'measurement = "point"', 'measurement = "point"\nkinematics = "offsets"')
    solved = solve_problem(load_problem(path))
    truth = json.loads((cluster / "marker_cluster.truth.json").read_text())
    result = solved.results["arm"]
    assert solved.estimates.to_json()["dq_held"] == ["shoulder_pan_joint", "wrist_3_joint"]
    free = ("dq.shoulder_lift_joint", "dq.elbow_joint", "dq.wrist_1_joint", "dq.wrist_2_joint")
    assert tuple(result.labels[18:]) == free
    nees, z = _cluster_nees(result, truth, free)
    assert nees < chi2_quantile(0.999, 22), (nees, z)
    assert any("dq.shoulder_pan_joint, dq.wrist_3_joint" in w for w in solved.warnings)
    folder = tmp_path / "out"
    folder.mkdir()
    for name, write in solved.writers:
        if name == "calibration.yaml":
            write(folder / name)
    import yaml

    offsets = yaml.safe_load((folder / "calibration.yaml").read_text())["joint_offsets"]
    dq = result["dq"]
    for c, v in zip(dq.components, np.ravel(dq.value), strict=True):
        assert offsets[c]["offset"] == pytest.approx(float(v), abs=1e-12)
    doc = solved.validation["arm"].to_json()
    assert abs(doc["position_ratio"] - 1.0) < 3.0 / np.sqrt(2 * 3 * doc["samples"]) + 0.05
    # the frames alone on the same folds: the joints are exact here (dq = 0), so the same
    frames = doc["frames_only"]
    assert frames["method"] == doc["method"] and frames["samples"] == doc["samples"]
    assert abs(frames["position_ratio"] - 1.0) < 3.0 / np.sqrt(2 * 3 * doc["samples"]) + 0.05


def test_a_marker_cluster_at_stops_in_static_windows(tmp_path: Path) -> None:
    """The cluster with the arm stopping at 8 poses (``sampling = "static"``, the default):
    each marker's own static windows, one per stop (tool_d's occlusion a gap in one), and
    T_ba with the four offsets within chi2(18)'s 99.9 % NEES of the truth (seed 0)."""
    from casadi_calib.simulate.markers import write_marker_cluster
    from tests.stats import chi2_quantile

    solved = solve_problem(load_problem(write_marker_cluster(tmp_path, stops=8)))
    record = solved.sampling["arm"]
    # tool_d's occlusion (3-4 s) is a gap in the first stop's window (1-3.5 s): dropped
    assert record.mode == "static" and record.samples == 4 * 8 - 1
    parts = record.summary.split("; marker ")
    assert [p.split(":")[0].removeprefix("marker ") for p in parts] == [
        f"tool_{c}" for c in "abcd"]
    assert all("8 kept" in p for p in parts[:3])
    assert "1 dropped for gaps or missing messages; 7 kept" in parts[3]
    truth = json.loads((tmp_path / "marker_cluster.truth.json").read_text())
    nees, z = _cluster_nees(solved.results["arm"], truth)
    assert nees < chi2_quantile(0.999, 18), (nees, z)


def test_a_cluster_on_pointstamped_topics_gives_the_markers_samples(tmp_path: Path) -> None:
    """The cluster as one PointStamped topic per marker (m) and as one Markers topic (mm):
    the same samples, grouped by marker in the listed order, each marker's offset its own
    block; the problem file's key errors are one line with file, line and key."""
    from casadi_calib.kinds import KINDS

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    from casadi_calib.simulate.markers import write_marker_cluster

    markers = load_problem(write_marker_cluster(tmp_path / "a"))
    topics = load_problem(write_marker_cluster(tmp_path / "b", topics=True))
    with pytest.warns(CalibWarning, match=r"marker 'tool_d' occluded in 100 of 799 messages"):
        one = KINDS["arm"].samples(markers)["arm"]
    other = KINDS["arm"].samples(topics)["arm"]
    assert one.marker is not None and other.marker is not None
    np.testing.assert_array_equal(one.marker, other.marker)
    counts = np.bincount(one.marker).tolist()
    # tool_d occluded 1 s: 699 messages, the one after its gap taken for a jump (its
    # midpoint deviation spans the gap's motion)
    assert counts[:3] == [799] * 3 and counts[3] == 698
    np.testing.assert_array_equal(one.q_a, other.q_a)
    np.testing.assert_allclose(one.T_wt[:, :3, 3], other.T_wt[:, :3, 3], rtol=0, atol=1e-12)
    assert set(one.noise) == {"tool", *(f"marker tool_{c}" for c in "abcd")}
    from casadi_calib.kinds.arm import point_calibrator

    assert point_calibrator(topics).offsets == tuple(f"r_e_vicon_tool_{c}" for c in "abcd")
    typo = _rewrite(tmp_path / "b" / "marker_cluster.toml", tmp_path / "b" / "typo.toml",
                    '"/vicon/tool_b"', '"/vicon/tool_x"')
    with pytest.raises(DataError, match=r"^data\.tool_topics: .*marker_cluster\.bag: no topic "
                                        r"/vicon/tool_x; the recording has: "):
        KINDS["arm"].samples(load_problem(typo))
    path = tmp_path / "a" / "marker_cluster.toml"
    for old, new, message in [
        ('measurement = "point"', 'measurement = "pose"',
         r"data.tool_markers: needs \[options\] measurement = \"point\""),
        ('tool_markers = [', 'tool_marker = "tool_a"\ntool_markers = [',
         r"data.tool_markers: give tool_marker \(one\) or tool_markers, not both"),
        ('"tool_b", ', '"tool/b", "tool_b", ',
         r"data.tool_markers: 'tool_b' and 'tool/b' give the same offset r_e_tool_b"),
        ('tool_markers = [', 'tool_topics = ["/a"]\ntool_markers = [',
         r"data.tool_topics: give tool_topic or tool_topics, not both"),
    ]:
        bad = _rewrite(path, tmp_path / "a" / "bad.toml", old, new)
        with pytest.raises(SpecError, match=r"bad.toml:\d+: " + message) as err:
            load_problem(bad)
        assert "\n" not in str(err.value)


def test_snapshot_bag_in_messages_mode(layouts: Path) -> None:
    solved = solve_problem(load_problem(layouts / "snapshot.toml"))
    result = solved.results["arm"]
    truth = json.loads((layouts / "snapshot.truth.json").read_text())
    assert solved.sampling["arm"].samples == 12
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        std = np.asarray(result[name].std)
        assert np.all(np.abs(xi) < 5 * std + 1e-9), (name, xi, std)
    # issue 30: the report's truth table reads the layout's truth file (it said "cannot be
    # read"): each transform's position error |r_true - r_est| (mm, numpy) to the 3
    # significant digits printed
    page = build_report(solved, result_document(solved, []))
    section = page[page.index("<h2>Against the truth</h2>"):]
    assert "cannot be read" not in section and "snapshot.truth.json" in section
    for name in ("T_ba", "T_et"):
        (cell,) = re.findall(rf'<td class="l">{name}</td><td class="">([^<]*) mm, ', section)
        error = 1e3 * np.linalg.norm(np.asarray(truth[name])[:3, 3]
                                     - np.asarray(result[name].value)[:3, 3])
        assert float(cell) == pytest.approx(error, rel=5e-3), (name, cell, error)
    assert truth["problem"] == "snapshot" and truth["expected"]["T_ba"] == truth["T_ba"]


def test_folds_start_from_the_nominal_as_the_full_solve(layouts: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 27: with [options] start = "nominal" every held-out fold re-ran the closed-form
    start and validation said "method": "none". Here the closed form refuses every sample set
    (as it does samples turning about one axis): the full solve starts from the file's nominal
    (1 cm / 0.6 deg off the truth) and so does every fold, each of the 12 left out in turn."""
    from casadi_calib.calibrations.arm import ArmCalibrator
    from casadi_calib.errors import DataError

    def refuse(self: Any, sums: Any) -> Any:
        raise DataError("the closed-form start needs arm orientations that differ about two "
                        "axes (refused for this test)")

    monkeypatch.setattr(ArmCalibrator, "_hand_eye", refuse)
    truth = json.loads((layouts / "snapshot.truth.json").read_text())
    lines = ['[options]', 'start = "nominal"']
    for name in ("T_ba", "T_et"):
        T = np.asarray(truth[name]) @ np.asarray(lie.se3_exp(np.r_[[0.01] * 3, [0.01] * 3]))
        rpy = np.asarray(lie.rotation_to_rpy(T[:3, :3])).ravel()
        lines += [f"[parameters.{name}]", f"xyz = {T[:3, 3].tolist()}", f"rpy = {rpy.tolist()}"]
    path = layouts / "snapshot_nominal.toml"
    path.write_text((layouts / "snapshot.toml").read_text() + "\n".join(lines) + "\n")
    solved = solve_problem(load_problem(path))
    doc = solved.validation["arm"].to_json()
    assert doc["method"] == "leave-one-window-out" and doc["skipped_folds"] == 0, doc
    assert doc["samples"] == 12 and doc["position_ratio"] < 2.0 and not doc["warnings"]
    with pytest.raises(DataError, match="refused for this test"):
        solve_problem(load_problem(layouts / "snapshot.toml"))


def test_repaired_stamps_are_counted_and_strict_refuses(layouts: Path, tmp_path: Path) -> None:
    solved = solve_problem(load_problem(layouts / "repair.toml"))
    (note,) = [w for w in solved.warnings if "stamps repaired" in w]
    assert re.search(r"topic /vicon/tool/tool: message 50 .*dropped 62 of 6000 messages "
                     r"\(31 duplicate, 31 decreasing", note)
    strict = _rewrite(layouts / "repair.toml", layouts / "strict.toml", 'stamps = "repair"', "")
    with pytest.raises(DataError, match=r"repair.bag: topic /vicon/tool/tool: message 50 .*"
                                        r"duplicate stamp .*\(62 such messages\)") as err:
        solve_problem(load_problem(strict))
    assert "\n" not in str(err.value)
    # the error names the key that repairs it, and check refuses as solve does
    assert '[data] stamps = "repair"' in str(err.value)
    from casadi_calib.check import check_data

    with pytest.raises(DataError, match=r'duplicate stamp .*\[data\] stamps = "repair"'):
        check_data(load_problem(strict))


def test_constant_windows_need_the_noise_given(layouts: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """The ``table`` layout replays one logged pose per arm pose: with its [noise] sigmas it
    solves to the truth (within 5 sigma); without them check and solve both refuse, naming
    the cause and the keys, instead of 'sample 0 covariance is not positive definite'."""
    solved = solve_problem(load_problem(layouts / "table.toml"))
    result = solved.results["arm"]
    truth = json.loads((layouts / "table.truth.json").read_text())
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        std = np.asarray(result[name].std)
        assert np.all(np.abs(xi) < 5 * std), (name, xi, std)
    text = (layouts / "table.toml").read_text()
    start, stop = text.index("[noise]"), text.index("sigma_rotation = 5e-4") + 21
    bare = layouts / "table_bare.toml"
    bare.write_text(text[:start] + text[stop:])
    pattern = (r"table_bare.toml: data.tool_topic: topic /vicon/tool/tool in .*table.bag: the "
               r"messages averaged into each of the 12 samples are all the same \(its x, y, z, "
               r"rx, ry, rz never change\): a logged table of poses replayed, or a driver "
               r"repeating its last value; .* give \[noise\] sigma_position \(m\) and "
               r"sigma_rotation \(rad\)")
    with pytest.raises(DataError, match=pattern) as err:
        solve_problem(load_problem(bare))
    assert "\n" not in str(err.value)
    capsys.readouterr()
    assert main(["check", str(bare)]) == 1
    assert re.search(pattern, capsys.readouterr().err)


@pytest.mark.parametrize("variant", ["topic", "tf", "sigmas"])
def test_wrist_camera_seeing_a_fixed_target(layouts: Path, variant: str,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A camera on the wrist reports a fixed target in the camera frame: with tool_pose =
    "inverse" each message is inverted and T_ba (the arm base in the target's frame) and T_et
    (the camera on the flange) come out within 5 sigma, from the topic or from /tf (camera ->
    target). With the camera's sigmas given in [noise], the inversion carries them through the
    adjoint (the rotation noise times the 0.5-0.9 m to the target joins the position's): the
    fit's chi2 is then within its range (status ok); taken as the inverted pose's own sigmas,
    the position noise is understated (the rotation's lever) and the fit suspect. The given
    sigmas are a sample's: the white per-message noise over the windows' median count. The
    sigmas variant judges the given noise model alone (``model_error = "none"``: an estimated
    unmodelled error would absorb the understated noise, which is its job, not this test's)."""
    from casadi_calib.kinds import arm, kind_named
    from casadi_calib.simulate.layouts import CAMERA_SIGMA

    text = (layouts / "wrist_camera.toml").read_text()
    if variant == "tf":
        text = text.replace('tool_topic = "/camera/target_pose"\n', "").replace(
            "# or: tool_tf", "tool_tf")
    if variant == "sigmas":
        samples = kind_named("arm").samples(load_problem(layouts / "wrist_camera.toml"))["arm"]
        n = float(np.median(samples.n_tool))
        sp, sr = (s / np.sqrt(n) for s in CAMERA_SIGMA)
        text += (f"\n[noise]\nsigma_position = {sp:.6g}\nsigma_rotation = {sr:.6g}\n"
                 'model_error = "none"\n')
    path = layouts / f"wrist_camera_{variant}.toml"
    path.write_text(text)
    solved = solve_problem(load_problem(path))
    assert solved.status == "ok", solved.warnings
    result = solved.results["arm"]
    truth = json.loads((layouts / "wrist_camera.truth.json").read_text())
    for name in ("T_ba", "T_et"):
        xi = np.asarray(lie.se3_log(np.linalg.inv(np.asarray(truth[name]))
                                    @ np.asarray(result[name].value))).ravel()
        std = np.asarray(result[name].std)
        assert np.all(np.abs(xi) < 5 * std), (name, xi / std)
        assert np.all(std[:3] < 1e-4) and np.all(std[3:] < 1e-4), (name, std)
    if variant == "sigmas":
        assert solved.noise["arm"].source == "problem file"
        monkeypatch.setattr(arm, "hand_tool_covariance", lambda spec, samples: None)
        assert solve_problem(load_problem(path)).status == "suspect"
        monkeypatch.undo()
    if variant != "topic":
        return
    without = path.with_name("wrist_camera_plain.toml")
    without.write_text(text.replace('tool_pose = "inverse"\n', ""))
    try:  # the camera's view taken as the tool's pose: no rigid chain fits it
        status = solve_problem(load_problem(without)).status
    except CalibError:
        status = "failed"
    assert status in ("suspect", "failed")


def test_a_clock_that_jumps_is_named(layouts: Path) -> None:
    """The clock_jump layout's Vicon stamps are 0.3 s later from 18 s on (of 36): one offset
    was estimated (the issue's 309.8 +- 1.1 ms) without a word. Each part's offset is its own
    (12.3 and 312.3 ms within 5 sigma plus 0.2 ms, but the part holding the jump), a
    warning names the time within one part of 18 s; the vicon layout (one clock, too short
    for two parts of 6 moves) and the bundled arm (one clock, 6 parts) have no such warning.
    Read as the solve reads (the arm's forward kinematics for the offset), without the solve."""
    import warnings

    from casadi_calib.errors import CalibWarning
    from casadi_calib.kinds.arm import arm_calibrator
    from casadi_calib.kinds.arm_samples import ReadRecord, read_samples

    truth = json.loads((layouts / "clock_jump.truth.json").read_text())

    def read(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
        spec = load_problem(path)
        calibrator = arm_calibrator(spec)
        record = ReadRecord()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CalibWarning)
            read_samples(spec, calibrator.model, record, calibrator.fk_poses)
        changes = [str(w.message) for w in caught if "clock offset changes" in str(w.message)]
        return [s.to_json() for s in record.done().time_offset_segments], changes

    segments, changes = read(layouts / "clock_jump.toml")
    assert len(segments) >= 2
    width = segments[0]["stop_s"] - segments[0]["start_s"]
    for g in segments:
        if g["start_s"] < truth["jump_at_s"] < g["stop_s"]:
            continue  # the part holding the jump mixes both offsets
        later = g["start_s"] >= truth["jump_at_s"]
        expected = truth["time_offset_s"] + (truth["jump_s"] if later else 0.0)
        assert abs(g["offset_s"] - expected) < 5 * g["std_s"] + 2e-4, g
    (warning,) = changes
    found = re.search(r"clock_jump.bag: topics /joint_states and /vicon/hand/hand: the clock "
                      r"offset changes near ([\d.]+) s into the recording", warning)
    assert found, warning
    assert abs(float(found.group(1)) - truth["jump_at_s"]) <= width, warning
    parts, changes = read(layouts / "vicon.toml")
    assert not changes and not parts
    parts, changes = read(Path(__file__).resolve().parents[2] / "problems" / "arm.toml")
    assert not changes and len(parts) == 6, parts


def test_cli_writes_and_solves_a_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    assert main(["simulate", "--layout", "snapshot", "--out", str(tmp_path)]) == 0
    assert main(["solve", str(tmp_path / "snapshot.toml"), "--out", str(tmp_path / "r")]) == 0
    doc = json.loads((tmp_path / "r" / "snapshot" / "result.json").read_text())
    assert doc["sampling"]["arm"]["mode"] == "messages"
    assert doc["solves"]["arm"]["residual_rms_mm"] > 0
    assert doc["solves"]["arm"]["residual_rms_deg"] > 0
    with pytest.raises(SystemExit):
        main(["simulate", "--out", str(tmp_path)])
    assert main(["simulate", "--layout", "nope", "--out", str(tmp_path)]) == 1
    assert "unknown layout 'nope'" in capsys.readouterr().err


@pytest.mark.skipif(not REAL_BAG.exists(), reason="the shared real bag is not here")
def test_real_jointstate_bag_in_messages_mode() -> None:
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
             "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"]
    with Recording(REAL_BAG) as rec:
        joints = rec.read({"q": JointTopic("calibration_joint_states", names)})["q"]
    assert len(joints) == 61 and joints.names == tuple(names)
    # a still tool pose seen at 100 Hz for 2 s about each message, minutes apart
    rng = np.random.default_rng(0)
    t = np.concatenate([np.arange(-100, 101) * 10_000_000 + s for s in joints.t_ns])
    xyz = np.repeat(joints.position[:, :3], 201, axis=0) + rng.normal(0, 2e-4, (t.size, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    tool = PoseStream(t.astype(np.int64), xyz, quat, "world", "tool", "/vicon/tool/tool", "sim")
    samples = message_samples(joints, tool, None, 0)
    assert len(samples.q_a) == 61
    assert np.array_equal(samples.q_a, joints.position)
    assert np.allclose(samples.T_wt[:, :3, 3], joints.position[:, :3], atol=1e-4)
    assert "61 of 61 joint-state messages" in samples.summary


def test_bad_marker_input_is_one_line(layouts: Path, tmp_path: Path) -> None:
    path = _rewrite(layouts / "markers.toml", layouts / "named.toml", 'sampling = "motion"',
                    'sampling = "motion"\ntool_marker = "tip"')
    with pytest.raises(CalibError, match=r"markers.bag: topic /vicon/markers: no message with "
                                         r"marker 'tip'") as err:
        solve_problem(load_problem(path))
    assert "\n" not in str(err.value)
    wrong = _rewrite(layouts / "markers.toml", layouts / "wrong.toml", 'measurement = "point"',
                     'measurement = "pose"')
    with pytest.raises(CalibError, match=r"topic /vicon/markers has type "
                                         r"vicon_bridge/msg/Markers; expected"):
        solve_problem(load_problem(wrong))


@pytest.mark.parametrize(("old", "new", "message"), [
    ('tool_tf = { frame = "panda_hand", reference = "world" }', 'tool_tf = { reference = "w" }',
     r"tf.toml:7: data.tool_tf.frame: missing: a TF frame name"),
    ('reference = "world" }', 'reference = "world", topic = "/tf" }',
     r"tf.toml:7: data.tool_tf.topic: unknown key \(did you mean topics\?\)"),
    ("panda_finger_joint1 = 0.04", 'panda_finger_joint1 = "open"',
     r"tf.toml:\d+: robot.fixed_joints.panda_finger_joint1: expected a number, got 'open'"),
    ('sampling = "motion"', 'sampling = "moving"',
     r"tf.toml:\d+: data.sampling: expected one of static, motion, messages, got 'moving'"),
    ('sampling = "motion"', 'sampling = "motion"\ntool_topic = "/vicon/x"',
     r"tf.toml:\d+: data.tool_tf: give tool_topic or tool_tf, not both"),
    ("[noise]", '[options]\nmeasurement = "point"\n[noise]',
     r"tf.toml:\d+: data.tool_tf: measurement = \"point\" reads a point topic"),
    ('sampling = "motion"', 'sampling = "motion"\ntool_pose = "inverted"',
     r"tf.toml:\d+: data.tool_pose: expected one of tool, inverse, got 'inverted'"),
])
def test_bad_new_keys_are_one_line_with_file_line_key(
    layouts: Path, tmp_path: Path, old: str, new: str, message: str
) -> None:
    for name in ("tf.bag", "panda.urdf"):
        (tmp_path / name).symlink_to(layouts / name)
    path = _rewrite(layouts / "tf.toml", tmp_path / "tf.toml", old, new)
    with pytest.raises(SpecError, match=message) as err:
        load_problem(path)
    assert "\n" not in str(err.value)


REPO = Path(__file__).resolve().parents[2]
FRANKA = REPO / "tests" / "data" / "franka_tf.toml"
FRANKA_BAG = REPO.parent / "shared" / "data" / "franka_tf" / "rosbagFrankaPanda.bag"


@pytest.mark.skipif(not FRANKA_BAG.exists(),
                    reason=f"the real Franka TF bag is not at {FRANKA_BAG} (../shared/data "
                    "beside the repository)")
def test_real_franka_tf_bag_solves_from_its_problem_file_with_the_default_outputs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 27: a real Panda TF bag (its /tf is the robot's own FK, noise-free) solved from
    tests/data/franka_tf.toml with the default outputs: exit 0, T_ba = I and T_et = the URDF's
    panda_link7 -> panda_hand (Pinocchio, at zero motion: fixed joints only) within 0.01 mm and
    0.001 deg, every default file written, and Pinocchio's FK of robot_calibrated.urdf from
    its new root equal to T_ba T_ae(q) T_et within 1e-9."""
    from casadi_calib.kinds import kind_named
    from casadi_calib.robot.kinematics import pinocchio_pose
    from casadi_calib.robot.model import load_urdf

    assert main(["check", str(FRANKA)]) == 0, capsys.readouterr().err
    code = main(["solve", str(FRANKA), "--out", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "Traceback" not in out.err + out.out
    folder = tmp_path / "franka_tf"
    doc = json.loads((folder / "result.json").read_text())
    assert doc["status"] == "ok" and doc["outputs_not_written"] == {}
    assert sorted(doc["outputs"]) == sorted(kind_named("arm").outputs)
    urdf = FRANKA.parent / "panda_description" / "panda.urdf"
    model = load_urdf(urdf)
    q0 = np.zeros(model.nv)
    truth = {"T_ba": np.eye(4),
             "T_et": np.asarray(pinocchio_pose(model, "panda_hand", q0, base="panda_link7"))}
    assert np.allclose(truth["T_et"][:3, 3], [0, 0, 0.107], atol=1e-12)  # the bag's README
    for name, T in truth.items():
        T_est = np.asarray(doc["estimates"][name]["matrix"])
        xi = np.asarray(lie.se3_log(np.linalg.inv(T) @ T_est)).ravel()
        mm, deg = 1e3 * np.linalg.norm(xi[:3]), np.degrees(np.linalg.norm(xi[3:]))
        assert mm < 0.01 and deg < 0.001, (name, mm, deg)
    calibrated = load_urdf(folder / "robot_calibrated.urdf")
    assert calibrated.frames[1].name == "calibration_base"
    # the launch files publish T_ba from the same new root: never panda_link0 -> panda_link0
    launch = ET.parse(folder / "static_transforms.launch").getroot()
    (node,) = [n for n in launch.iter("node") if "T_ba" in n.get("name", "")]
    assert node.get("args", "").split()[-2:] == ["calibration_base", "panda_link0"]
    T_ba, T_et = (np.asarray(doc["estimates"][n]["matrix"]) for n in ("T_ba", "T_et"))
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, model.nv)
        expected = T_ba @ pinocchio_pose(model, "panda_link7", q, base="panda_link0") @ T_et
        got = pinocchio_pose(calibrated, "panda_hand", q, base="calibration_base")
        assert np.abs(got - expected).max() < 1e-9

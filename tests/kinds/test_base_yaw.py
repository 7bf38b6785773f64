"""kinds/base_yaw.py in process on the bundled drive recording (two drives): theta_vb against
the simulator's truth within its sigma, in rad; the headline in deg; the drives kept for the
joint problem; the picture's base orientation ``C_wv Rz(theta)`` by scipy at the first pose;
the leave-one-drive-out validation, whose two errors are one difference with both signs; the
weights of the fit and of each fold against fits done here with the calibration itself (the
covariances the noise model gives, or the file's sigmas); the texts users see."""

from __future__ import annotations

import json
import math
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from casadi_calib.calibrations import BaseYaw, calibrate_base_yaw
from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.engine.residuals import Loss
from casadi_calib.errors import DataError, FitQualityWarning, SpecError
from casadi_calib.io.drives import drive_covariances
from casadi_calib.kinds import base_yaw
from casadi_calib.pipeline import load_problem
from casadi_calib.records.frames import FramePair
from casadi_calib.records.recording import TimeOffsetRecord
from casadi_calib.simulate.encode import transform_stamped
from casadi_calib.simulate.sensors import Recorded
from casadi_calib.simulate.write import write_bag

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
DRIVE_BAG = PROBLEMS / "recordings" / "base_drive.bag"
CAPTION = ("From above, in {w}: {v}'s origin at every pose of every drive, and the base's "
           "orientation through the calibrated yaw at the first one: its x axis (red) runs "
           "along the drives when the base drove forward.")


@pytest.fixture
def solved() -> Any:
    """Solved for each test (0.3 s): mutmut runs only the test it attributes a call to."""
    return base_yaw.KIND.solve(load_problem(PROBLEMS / "base_yaw.toml"), {}, [])


def test_the_yaw_is_the_truth_within_its_sigma_in_rad(solved: Any) -> None:
    truth = json.loads((PROBLEMS / "base_yaw.truth.json").read_text())["expected"]["theta_vb"]
    est = solved.estimates.theta_vb
    assert est.unit == "rad" and est.std is not None and 0 < est.std < 1e-3
    assert abs(est.value - truth) < 4 * est.std, (est.value, truth, est.std)
    assert solved.exports.yaw.theta_vb == est.value and solved.exports.yaw.std == est.std
    headline = solved.estimates.headline()
    assert headline.startswith(f"theta_vb {math.degrees(est.value):+.4f}".replace("+", ""))
    assert headline.endswith(" deg")


def test_the_drives_are_kept_and_drawn_with_the_yaw(solved: Any) -> None:
    samples = base_yaw.KIND.samples(load_problem(PROBLEMS / "base_yaw.toml"))["drive"]
    kept = solved.arrays["yaw"]
    assert isinstance(kept, base_yaw.YawArrays) and len(kept.drives) == len(samples.drives) == 2
    for a, b in zip(kept.drives, samples.drives, strict=True):
        assert a.dtype == np.float64
        np.testing.assert_array_equal(a, b)
    picture = solved.estimates.picture(solved.arrays)
    assert picture is not None
    ((name, T_wb),) = picture.frames
    first = kept.drives[0][0]
    theta = solved.estimates.theta_vb.value
    C_want = first[:3, :3] @ Rotation.from_euler("z", theta).as_matrix()
    assert name == "{b}"
    np.testing.assert_allclose(T_wb[:3, :3], C_want, atol=1e-12)
    np.testing.assert_array_equal(T_wb[:3, 3], first[:3, 3])
    ((label, origins),) = picture.points
    assert label == "{v} origins"
    assert picture.caption == CAPTION and picture.views == ("xy",)
    np.testing.assert_array_equal(origins, np.concatenate([d[:, :3, 3] for d in kept.drives]))


def test_each_drive_is_held_out_once(solved: Any) -> None:
    """Two drives: drive k's own yaw less the other's, so the two errors are one difference
    with both signs (equal norms), in deg."""
    held = solved.validation["yaw"]
    assert isinstance(held, HeldOut) and held.method == "leave-one-drive-out"
    assert held.skipped_folds == 0  # both one-drive fits solve
    ((group_name, unit),) = [(g.name, g.unit) for g in held.groups]
    assert (group_name, unit) == ("direction", "deg")
    norms = [s.norms[0] for s in held.per_sample]
    assert len(norms) == 2 and norms[0] is not None and norms[0] > 0
    assert norms[1] == pytest.approx(norms[0], rel=1e-9)
    assert held.groups[0].rms == pytest.approx(norms[0], rel=1e-9)


def _degrees_wrapped(angle: float) -> float:
    return math.degrees(math.remainder(angle, math.tau))


def _check_folds(held: Any, own: Sequence[BaseYaw]) -> None:
    """Two drives: fold k holds drive k out, fits the other alone (the same fit as ``own`` of
    it), and compares drive k's own direction with it: error ``theta_k - theta_j`` (deg) against
    ``std_k^2 + std_j^2``, the same for both folds. Fits of the same inputs: rel 1e-9 (the
    folds' arithmetic, and IPOPT's stopping point on the same problem)."""
    assert isinstance(held, HeldOut)
    want = _degrees_wrapped(own[0].theta_vb - own[1].theta_vb)
    errors = [dict(s.error)["theta_vb"] for s in held.per_sample]
    assert errors == [pytest.approx(want, rel=1e-9), pytest.approx(-want, rel=1e-9)]
    predicted = math.degrees(math.hypot(own[0].std, own[1].std))
    assert held.groups[0].predicted_rms == pytest.approx(predicted, rel=1e-9)


def test_the_estimated_noise_weights_the_fit_and_each_fold(solved: Any, tmp_path: Path) -> None:
    """No [noise] sigmas: the fit and each fold weighted by the covariances the noise model gives
    each pose (io.drives.drive_covariances), as calibrate_base_yaw fits them here; the noise
    record says "data" with the recording's estimate; the offset recorded as the file's 0 s;
    calibration.yaml's C_vb is Rz(theta) (scipy), the frames named as users read them."""
    spec = load_problem(PROBLEMS / "base_yaw.toml")
    samples = base_yaw.KIND.samples(spec)["drive"]
    covs = drive_covariances(samples)
    loss = Loss(spec.noise.loss, spec.noise.loss_scale)
    full = calibrate_base_yaw(list(samples.drives), covariances=covs, loss=loss,
                              noise_dof=samples.static.noise.dof)
    est = solved.estimates.theta_vb
    assert est.value == pytest.approx(full.theta_vb, rel=1e-9)
    assert est.std == pytest.approx(full.std, rel=1e-9)
    own = [calibrate_base_yaw([d], covariances=[c], loss=loss, gate="off")
           for d, c in zip(samples.drives, covs, strict=True)]
    _check_folds(solved.validation["yaw"], own)
    record = solved.noise["drive"]
    assert (record.source, dict(record.given)) == ("data", {})
    assert dict(record.estimated) == {"base": samples.static.noise.summary()}
    assert solved.time_offsets == {"drive": TimeOffsetRecord(0.0, False)}
    assert solved.samples["drive"].count == len(samples.windows) == 3  # the three stops
    assert solved.frames == {"C_vb": FramePair("Vicon model {v} of the base", "base {b}")}
    ((name, write),) = solved.writers
    write(tmp_path / name)
    written = yaml.safe_load((tmp_path / name).read_text())
    assert list(written) == ["C_vb"]
    C = Rotation.from_euler("z", est.value).as_matrix()
    np.testing.assert_allclose(np.array(written["C_vb"]["matrix"])[:3, :3], C, atol=1e-12)
    assert written["C_vb"]["xyz"] == [0.0, 0.0, 0.0]


@pytest.fixture
def given(tmp_path: Path) -> Any:
    """base_yaw.toml with the file's sigmas (10x below the recording's noise, so a gated fit
    would be suspect), the gate off, a commanded direction of 0.1 rad and C_vb renamed; solved
    for each test (0.2 s, and 1 s once per run to compile the sigma-weighted drive fit)."""
    problem = tmp_path / "given.toml"
    problem.write_text(
        f'kind = "base_yaw"\n[data]\ndrive_bags = [{json.dumps(str(DRIVE_BAG))}]\n'
        'base_topic = "/vicon/base/base"\njoints_topic = "/joint_states"\n'
        "[options]\ncommand_direction = 0.1\n"
        '[noise]\nsigma_position = 3e-5\nsigma_rotation = 1e-4\ngate = "off"\n'
        '[outputs]\nnames = {C_vb = "base_rotation"}\n')
    spec = load_problem(problem)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitQualityWarning)  # gate = "off": the folds' too
        return base_yaw.KIND.solve(spec, {}, [])


def test_the_file_s_sigmas_and_options_weight_the_fit_and_each_fold(given: Any,
                                                                   tmp_path: Path) -> None:
    """[noise] sigmas: the fit and each fold weighted by them, with the file's commanded
    direction, as calibrate_base_yaw fits the kept drives here (no covariances); the noise
    record says "problem file" with the sigmas given; calibration.yaml writes C_vb under the
    file's name."""
    solved = given
    drives = list(solved.arrays["yaw"].drives)
    options: dict[str, Any] = {"command_direction": 0.1, "sigma_position": 3e-5,
                               "sigma_rotation": 1e-4, "loss": Loss("squared", 2.385),
                               "gate": "off"}
    full = calibrate_base_yaw(drives, **options)
    est = solved.estimates.theta_vb
    assert est.value == pytest.approx(full.theta_vb, rel=1e-9)
    assert est.std == pytest.approx(full.std, rel=1e-9)
    _check_folds(solved.validation["yaw"], [calibrate_base_yaw([d], **options) for d in drives])
    record = solved.noise["drive"]
    assert record.source == "problem file"
    assert dict(record.given) == {"sigma_position": 3e-5, "sigma_rotation": 1e-4}
    ((name, write),) = solved.writers
    write(tmp_path / name)
    assert list(yaml.safe_load((tmp_path / name).read_text())) == ["base_rotation"]


def test_the_file_s_static_config_finds_the_stops(tmp_path: Path) -> None:
    """[data.static] dwell_s = 3: every still window kept lasts at least 3 s (the key's
    meaning), and the window search's summary names that dwell; the default 2 s keeps the
    recording's middle stop too, 2.9 s still (the three windows of
    test_the_estimated_noise_weights_the_fit_and_each_fold)."""
    problem = tmp_path / "dwell.toml"
    problem.write_text(
        f'kind = "base_yaw"\n[data]\ndrive_bags = [{json.dumps(str(DRIVE_BAG))}]\n'
        'base_topic = "/vicon/base/base"\njoints_topic = "/joint_states"\n'
        "[data.static]\ndwell_s = 3.0\n")
    samples = base_yaw.KIND.samples(load_problem(problem))["drive"]
    durations = np.diff(np.asarray(samples.windows, dtype=np.int64), axis=1)[:, 0] / 1e9
    assert len(durations) == 2 and np.all(durations >= 3.0), durations
    assert "1 shorter than dwell 3 s after settling" in str(samples.summary)


def test_a_drive_recording_without_noise_is_refused_naming_the_topic_key(
        tmp_path: Path) -> None:
    """A mocap driver repeating its last pose: 3 s still, 1 s straight at 0.3 m/s, 3 s still
    at 50 Hz, every still message the same. No noise to weight the drive with: the error
    names the file, data.base_topic, the topic and the bag."""
    t = np.arange(350) * 0.02
    position = np.zeros((t.size, 3))
    position[:, 0] = np.clip(0.3 * (t - 3.0), 0.0, 0.3)
    stamps = (1_700_000_000_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    rows = transform_stamped(stamps, position, np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1)),
                             "world", "base", False)
    bag = write_bag(tmp_path / "still.bag", "ros1", [Recorded(
        "/vicon/base/base", "geometry_msgs/msg/TransformStamped", stamps, stamps, rows)])
    problem = tmp_path / "still.toml"
    problem.write_text(f'kind = "base_yaw"\n[data]\ndrive_bags = [{json.dumps(str(bag))}]\n'
                       'base_topic = "/vicon/base/base"\n')
    with pytest.raises(DataError) as raised:
        base_yaw.KIND.samples(load_problem(problem))
    message = str(raised.value)
    assert message.startswith(f"{problem}: data.base_topic: topic /vicon/base/base in {bag}: ")
    assert "(its x, y, z, rx, ry, rz never change)" in message


def test_an_estimated_offset_without_joints_is_refused_with_the_key(tmp_path: Path) -> None:
    """time_offset = "estimate" needs the joints' motion: the error names the file, its line
    and data.time_offset, and says what to give instead."""
    problem = tmp_path / "offset.toml"
    problem.write_text(f'kind = "base_yaw"\n[data]\ndrive_bags = [{json.dumps(str(DRIVE_BAG))}]'
                       '\nbase_topic = "/vicon/base/base"\ntime_offset = "estimate"\n')
    with pytest.raises(SpecError) as raised:
        load_problem(problem)
    assert str(raised.value) == (
        f'{problem}:5: data.time_offset: "estimate" needs joints_topic (without joints, give '
        "the offset in seconds, e.g. 0)")


def test_the_example_s_bags_are_a_toml_list_of_paths() -> None:
    """The example's [data] lines read back by tomllib as the bag paths given (quoted as
    JSON strings: a space or a quote in a path stays one path)."""
    bags = {"drive_bags": ["recordings/base drive.bag", 'b"2.bag']}
    lines = base_yaw.example_data(bags, ["drive_bags"])
    assert lines[0] == "[data]"
    assert tomllib.loads("\n".join(lines)) == {"data": bags}

"""kinds/arm_flange.py solved in this process on a small recording, each solve in its test (what
mutation testing sees: test_arm_kind_flange.py solves in a module fixture, whose work mutmut
credits to its first test alone): simulate/flange.py's layout with 5 stops of 1.4 s, flange
poses five times noisier than the tracker and a still base tracked too, read with
``[data.static] dwell_s = 0.5``. The expectations are the simulated truth (within 4 sigma of
the estimates), its message counts and stamps, and scipy's chi-square quantiles; the
refusals' texts are compared as text."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.errors import DataError, SpecError
from casadi_calib.kinds import arm
from casadi_calib.pipeline import load_problem, solve_problem
from casadi_calib.robot.model import load_urdf_string
from casadi_calib.simulate.flange import (
    EE_TOPIC,
    T_BA,
    T_ET,
    VICON_SIGMA,
    _pose_stamped,
)
from casadi_calib.simulate.lab import T0_NS, fk_of, ros1_typestore, tf_msg, write_ros1
from casadi_calib.simulate.panda import PANDA_HOME, panda_urdf

# one worker runs this module (--dist loadgroup): its fixture writes the recording once
pytestmark = pytest.mark.xdist_group("test_arm_kind_flange_small")

STOPS, DWELL_S, TRAVEL_S = 5, 1.4, 0.2
EE_SIGMA = (5 * VICON_SIGMA[0], 5 * VICON_SIGMA[1])
"""m, rad per message: the controller's flange poses, five times the tracker's noise."""
T_WB = np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.01, 0.4])),
                                np.array([1.0, 2.0, 0.1])))
"""The still base's Vicon model {b} in the world {w}: the arm's base {a} is T_wb T_ba there."""
PROBLEM = f"""kind = "arm"
[data]
bags = ["flange.bag"]
ee_topic = "{EE_TOPIC}"
tool_topic = "/vicon/hand/hand"
base_topic = "/vicon/base/base"
time_offset = 0
[robot]
arm_base = "panda_link0"
ee = "panda_link8"
tool_frame = "vicon_hand"
[data.static]
settle_s = 0.1
dwell_s = 0.5
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """simulate/flange.py's layout (its Panda, T_ba and T_et, stops moved to linearly in joint
    space) with a still base tracked too: ``T_wt = T_wb T_ba T_ae T_et exp(n)`` and the base
    ``T_wb exp(n_b)``, both with the tracker's noise, the flange poses ``T_ae exp(n_e)``
    with ``EE_SIGMA``, at 100 Hz on one clock (``exact.bag``: the same, the flange poses
    without noise); about 0.7 s to write, shared: the solves are the tests'."""
    out = tmp_path_factory.mktemp("flange_small")
    rng = np.random.default_rng(3)
    store = ros1_typestore()
    fk = fk_of(load_urdf_string(panda_urdf()), "panda_link8", "panda_link0")
    postures = PANDA_HOME + rng.uniform(-0.6, 0.6, (STOPS, 7))
    period = DWELL_S + TRAVEL_S
    messages: list[tuple[str, str, int, Any]] = []
    exact: list[tuple[str, str, int, Any]] = []  # the same, the flange poses without noise

    def noise(sigma: tuple[float, float]) -> np.ndarray:
        xi = np.r_[rng.normal(0, sigma[0], 3), rng.normal(0, sigma[1], 3)]
        return np.asarray(lie.se3_exp(xi))

    for k in range(round(STOPS * period / 0.01)):
        t = 0.01 * k
        i = int(t // period)
        u = min((t - period * i) / TRAVEL_S, 1.0)
        q = (postures[i - 1] if i else postures[0]) * (1 - u) + postures[i] * u
        T_ae = fk(np.r_[q, 0.04, 0.04])
        t_ns = T0_NS + 10_000_000 * k
        messages.append((EE_TOPIC, "geometry_msgs/msg/PoseStamped", t_ns + 1_000_000,
                         _pose_stamped(store, t_ns, "panda_link0", T_ae @ noise(EE_SIGMA))))
        exact.append((EE_TOPIC, "geometry_msgs/msg/PoseStamped", t_ns + 1_000_000,
                      _pose_stamped(store, t_ns, "panda_link0", T_ae)))
        T_wt = T_WB @ T_BA @ T_ae @ T_ET @ noise(VICON_SIGMA)
        messages.append(("/vicon/hand/hand", "geometry_msgs/msg/TransformStamped",
                         t_ns + 3_000_000, tf_msg(store, t_ns, "world", "vicon/hand/hand", T_wt)))
        messages.append(("/vicon/base/base", "geometry_msgs/msg/TransformStamped",
                         t_ns + 3_000_000, tf_msg(store, t_ns, "world", "vicon/base/base",
                                                  T_WB @ noise(VICON_SIGMA))))
        exact += messages[-2:]
    write_ros1(out / "flange.bag", messages, store)
    write_ros1(out / "exact.bag", exact, store)
    (out / "flange.toml").write_text(PROBLEM)
    return out


def _solve(small: Path, tmp_path: Path, extra: str, old: str = "", new: str = "") -> Any:
    """``flange.toml`` with ``extra`` appended (and ``old`` replaced by ``new``), solved on
    CasADi's virtual machine (compiling the few functions to C would be most of the time)."""
    text = (small / "flange.toml").read_text()
    if old:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "flange.toml"
    path.write_text(text + extra)
    (tmp_path / "flange.bag").symlink_to(small / "flange.bag")
    return solve_problem(load_problem(path))


def _truth_within_4_sigma(result: Any) -> None:
    for name, truth in (("T_ba", T_BA), ("T_et", T_ET)):
        z = np.asarray(lie.pose_error(result[name].value, truth)).ravel()
        assert np.all(np.abs(z) < 4 * result[name].std), (name, z / result[name].std)


@pytest.fixture(autouse=True)
def _vm(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CASADI_CALIB_NATIVE", "0")


def test_noisy_flange_poses_are_weighed_and_their_noise_widens_the_gate(
        small: Path, tmp_path: Path) -> None:
    """The sensors' noise alone (``model_error = "none"``): the flange poses' scatter in the
    weights keeps the fit within the gate's range (without it, a variance 25 times the
    tracker's left out of the weights would put chi2 far above) and the truth within 4
    sigma; the gate's range is wider than chi-square's own 99.9 % (scipy), both noises being
    estimated from a finite number of messages; result.json's sampling is the simulator's:
    5 windows, 100 Hz over 5 x 1.6 s = 800 messages of each of the three streams, the file's
    time offset 0; the held-out validation has no frames-only comparison (the fit is the
    frames alone)."""
    solved = _solve(small, tmp_path, '[noise]\nmodel_error = "none"\n')
    assert solved.status == "ok"
    result = solved.results["arm"]
    _truth_within_4_sigma(result)
    lo, hi = result.chi2_range
    dof = result.degrees_of_freedom
    assert dof == 6 * STOPS - 12  # 6 residuals a sample, T_ba and T_et fitted
    assert lo < result.chi2 < hi
    assert math.isfinite(result.gate_noise_dof)
    # a finite noise dof widens the range beyond chi2(dof)'s on both sides
    assert lo < stats.chi2.ppf(5e-4, dof) and hi > stats.chi2.ppf(1 - 5e-4, dof)
    sampling = solved.sampling["arm"]
    assert sampling.mode == "static"
    assert sampling.samples == STOPS
    count = round(STOPS * (DWELL_S + TRAVEL_S) / 0.01)
    assert sampling.messages_per_source == {"ee": count, "tool": count, "base": count}
    assert sampling.time_offset_s == 0.0 and sampling.time_offset_std_s is None
    assert sampling.time_offset_source == "problem file"
    assert solved.validation["arm"].frames_only is None


def test_given_tracker_sigmas_and_an_estimated_clock_offset(small: Path, tmp_path: Path) -> None:
    """``[noise] sigma_position``, ``sigma_rotation``: the tracker's per-message noise over the
    windows' mean count (800 / 5 less the travel, about 118 messages: 2e-4 / sqrt(118) m,
    5e-4 / sqrt(118) rad) with the flange's scatter added: the fit within its gate (a
    rotation variance mistaken by orders of magnitude would put its chi2 outside) and the
    truth within 4 sigma. ``time_offset = "estimate"`` too: the simulator stamps every stream
    on one clock, so the estimate is 0 within 4 of its sigma (positive, below the 10 ms
    message period), and result.json says it was estimated."""
    n = 118.0
    solved = _solve(small, tmp_path, f'[noise]\nmodel_error = "none"\n'
                    f"sigma_position = {VICON_SIGMA[0] / math.sqrt(n):.3g}\n"
                    f"sigma_rotation = {VICON_SIGMA[1] / math.sqrt(n):.3g}\n",
                    "time_offset = 0\n", 'time_offset = "estimate"\n')
    assert solved.status == "ok"
    result = solved.results["arm"]
    lo, hi = result.chi2_range
    assert lo < result.chi2 < hi
    _truth_within_4_sigma(result)
    sampling = solved.sampling["arm"]
    assert sampling.time_offset_source == "estimated"
    std = sampling.time_offset_std_s
    assert std is not None and 0.0 < std < 0.01
    assert abs(sampling.time_offset_s) < 4 * std


def test_a_copy_of_the_recording_cannot_validate_it(small: Path, tmp_path: Path) -> None:
    """``validation_bags`` naming a copy of the training bag: refused naming the key, since
    its receive times overlap the training bag's (the simulator's: the flange poses received
    1 ms after T0, the last tracker message 3 ms after the last tick at 7.99 s), when
    ``check`` reads the samples (the solve reads them alike)."""
    import re
    import shutil

    shutil.copy(small / "flange.bag", tmp_path / "copy.bag")
    path = tmp_path / "flange.toml"
    text = (small / "flange.toml").read_text()
    path.write_text(text.replace('bags = ["flange.bag"]\n', 'bags = ["flange.bag"]\n'
                                 'validation_bags = ["copy.bag"]\n'))
    (tmp_path / "flange.bag").symlink_to(small / "flange.bag")
    spec = load_problem(path)
    start = T0_NS / 1e9 + 0.001
    stop = T0_NS / 1e9 + round(STOPS * (DWELL_S + TRAVEL_S) / 0.01 - 1) * 0.01 + 0.003
    span = r"([\d.]+)-([\d.]+) s"
    with pytest.raises(DataError) as err:
        arm.KIND.samples(spec)
    found = re.search(rf"flange.toml: data.validation_bags: recorded {span}, overlapping "
                      rf"data.bags' {span} \(receive times\): the same recording",
                      str(err.value))
    assert found, str(err.value)
    # printed to 1 ms: within half of it
    np.testing.assert_allclose([float(v) for v in found.groups()],
                               [start, stop, start, stop], rtol=0, atol=5e-4)


@pytest.mark.parametrize("old, new, expected", [
    (f'ee_topic = "{EE_TOPIC}"', 'ee_topic = "/tf"',
     r'data.ee_topic: /tf is the TF tree, not a pose topic: use ee_tf = \{ frame = "...", '
     r'reference = "..." \}$'),
    ("[robot]\n", '[robot]\njoints = ["panda_joint1"]\n',
     r"robot.joints: not with the flange poses \(ee_topic or ee_tf\): there are no joint "
     r"states to read$"),
    ("[robot]\n", "[robot]\nfixed_joints = { panda_joint1 = 0.0 }\n",
     r"robot.fixed_joints: not with the flange poses \(ee_topic or ee_tf\): there are no "
     r"joint states to read$"),
    ("[robot]\n", '[options]\nmeasurement = "point"\n[robot]\n',
     r"options.measurement: flange poses \(ee_topic or ee_tf\) are read with a tool pose, "
     r'measurement = "pose"$'),
    ("[data.static]", '[parameters.joints.panda_joint1]\nfixed = ["dq"]\n[data.static]',
     r"parameters.joints.panda_joint1.fixed: no joints with flange poses \(ee_topic or "
     r"ee_tf\)$"),
])
def test_more_keys_that_do_not_go_with_flange_poses(small: Path, tmp_path: Path, old: str,
                                                    new: str, expected: str) -> None:
    """Refusals test_arm_kind_flange.py does not try: each one line naming the file, its
    section.key and why (the texts users read)."""
    import re

    text = PROBLEM.replace(old, new)
    assert text != PROBLEM
    path = tmp_path / "flange.toml"
    path.write_text(text)
    (tmp_path / "flange.bag").symlink_to(small / "flange.bag")
    with pytest.raises(SpecError) as err:
        load_problem(path)
    message = str(err.value)
    assert re.match(r".*flange.toml:\d+: " + expected, message), message


def test_flange_poses_from_tf_load(small: Path, tmp_path: Path) -> None:
    """``ee_tf`` instead of ``ee_topic`` (no pose topic to check for the TF tree): the file
    loads, reading {e} in {a} from TF."""
    path = tmp_path / "flange.toml"
    path.write_text(PROBLEM.replace(f'ee_topic = "{EE_TOPIC}"',
                                    'ee_tf = { frame = "panda_link8", reference = '
                                    '"panda_link0" }'))
    (tmp_path / "flange.bag").symlink_to(small / "flange.bag")
    spec = load_problem(path)
    assert "ee_topic" not in spec.topics
    assert spec.data.ee_tf[:2] == ("panda_link8", "panda_link0")


def test_noise_free_flange_poses_weigh_by_the_given_sigmas(small: Path, tmp_path: Path) -> None:
    """Flange poses without noise (a controller's FK, float rounding only: no flange term)
    and ``[noise] sigma_position``, ``sigma_rotation`` given a third of the tracker's
    per-sample noise (2e-4 / sqrt(118) m, 5e-4 / sqrt(118) rad: see above): the given sigmas
    weigh (and the base's poses, whose noise they leave out, are not weighted), so chi2 is
    about 2 x 9 times its dof, far above the gate's range: suspect. The truth within 4 true
    sigma, 12 of the understated ones, with the base's poses through the fit."""
    n = 118.0
    path = tmp_path / "flange.toml"
    path.write_text(PROBLEM.replace('"flange.bag"', '"exact.bag"')
                    + f'[noise]\nmodel_error = "none"\n'
                    f"sigma_position = {VICON_SIGMA[0] / math.sqrt(n) / 3:.3g}\n"
                    f"sigma_rotation = {VICON_SIGMA[1] / math.sqrt(n) / 3:.3g}\n")
    (tmp_path / "exact.bag").symlink_to(small / "exact.bag")
    solved = solve_problem(load_problem(path))
    result = solved.results["arm"]
    assert result.chi2 > result.chi2_range[1]
    assert solved.status == "suspect"
    for name, truth in (("T_ba", T_BA), ("T_et", T_ET)):
        z = np.asarray(lie.pose_error(result[name].value, truth)).ravel()
        assert np.all(np.abs(z) < 12 * result[name].std), (name, z / result[name].std)

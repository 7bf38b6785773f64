"""``casadi-calib plan``: the [plan] table, the chosen poses, their files, and the loop closed.

Statistical check: the Monte Carlo spread of the arm calibration on the planned poses matches
the predicted 1-sigma per component, within the chi-square sampling distribution of an RMS of
``DRAWS`` errors about the known truth (``DRAWS s^2 / sigma^2 ~ chi2(DRAWS)``), two-sided at
1e-3 overall (Bonferroni over the components).
"""

from __future__ import annotations

import csv
import itertools
import warnings
from pathlib import Path

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.cli import main
from casadi_calib.errors import DataError
from casadi_calib.kinds import KINDS
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.kinds.arm_plan import span_vector
from casadi_calib.pipeline import load_problem
from casadi_calib.plan.arm import information, plan_arm, sample_candidates, summary_rows
from casadi_calib.plan.check import monte_carlo
from casadi_calib.plan.design import path_length, path_order
from casadi_calib.robot.kinematics import pinocchio_pose

ROOT = Path(__file__).resolve().parents[2]
HOME_Q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
HOME = str(HOME_Q)
DRAWS = 100


def problem(tmp_path: Path, plan: str, extra: str = "", name: str = "plan.toml") -> Path:
    path = tmp_path / name
    path.write_text(
        'kind = "arm"\n[robot]\nurdf = "bundled:mobile_ur10"\n' + extra
        + "[noise]\nsigma_position = 0.0005\nsigma_rotation = 0.001\n[plan]\n" + plan
    )
    return path


def test_plan_writes_poses_yaml_csv_and_joint_state_bags(tmp_path: Path) -> None:
    yaml = pytest.importorskip("yaml")
    from rosbags.highlevel import AnyReader

    box = "tool_box = { min = [-1.5, -1.5, 0.6], max = [1.5, 1.5, 2.0] }\n"
    path = problem(tmp_path, f"poses = 4\nhome = {HOME}\nspan = 0.5\ncandidates = 400\n{box}"
                   "min_distance = 0.3\n")
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 0
    doc = yaml.safe_load((out / "poses.yaml").read_text())
    joints = doc["joints"]
    poses = np.array(doc["poses"])
    assert joints[0] == "shoulder_pan_joint" and len(joints) == 6 and poses.shape == (4, 6)
    with (out / "poses.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["pose", *joints]
    np.testing.assert_array_equal(np.array(rows[1:], dtype=float)[:, 1:], poses)
    home = np.array(HOME_Q)
    assert np.all(np.abs(poses - home) <= 0.5)
    d = np.linalg.norm(poses[:, None] - poses[None], axis=2)
    assert np.all(d[~np.eye(4, dtype=bool)] >= 0.3)
    spec = load_problem(path)
    cal = arm_calibrator(spec)
    for q in poses:  # the tool in the box, by Pinocchio's kinematics
        T_bt = cal.blocks[0].nominal @ pinocchio_pose(cal.model, "ee", q, base="arm_base") \
            @ cal.blocks[1].nominal
        assert np.all(T_bt[:3, 3] >= [-1.5, -1.5, 0.6]) and np.all(T_bt[:3, 3] <= [1.5, 1.5, 2])
    assert set(doc["predicted_std"]) == {f"{b}.{c}" for b in ("T_ba", "T_et")
                                         for c in ("x", "y", "z", "rx", "ry", "rz")}
    assert doc["predicted_std"]["T_ba.x"]["unit"] == "mm"
    assert doc["predicted_std"]["T_et.rz"]["unit"] == "deg"
    curve = doc["predicted_std_vs_poses"]
    assert [c["poses"] for c in curve] == list(range(1, 9))
    assert curve[0]["T_ba xyz"] == float("inf")
    position = [c["T_et xyz"] for c in curve[3:]]  # the plan, then plan + more: no worse
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(position))
    for bag in (out / "poses.bag", out / "poses_ros2"):
        with AnyReader([bag]) as reader:
            messages = [reader.deserialize(raw, c.msgtype)
                        for c, _, raw in reader.messages()]
            assert [c.topic for c in reader.connections] == ["/joint_states"]
        assert [list(m.name) for m in messages] == [joints] * 4
        np.testing.assert_array_equal(np.array([m.position for m in messages]), poses)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "plan.toml"]


@pytest.mark.parametrize(
    ("plan", "key", "line", "says"),
    [
        ("poses = 6\nhome = [0.0, 1.0]\nspan = 0.5\n", "home", 9,
         "expected 6 numbers, one per coordinate"),
        ("poses = 6\nhome = [0.0, -1.57, 3.0, -1.57, -1.57, 0.0]\nspan = 0.5\n", "span", 10,
         "elbow_joint: home 3 +- 0.5 leaves the URDF's limits"),
        ("poses = 6\nhome = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]\nspan = { elbow = 0.5 }\n",
         "span", 10, "unknown coordinate 'elbow'"),
        (f"poses = 6\nhome = {HOME}\nspan = 0.5\n"
         "tool_box = { min = [0, 0, 1], max = [1, 1, 1] }\n", "tool_box", 11,
         "empty box: min is not below max in z"),
        (f"poses = 6\nhome = {HOME}\nspan = 0.5\ncandidates = 100\n"
         "tool_box = { min = [5, 5, 5], max = [6, 6, 6] }\n", "tool_box", 12,
         "no candidate puts the tool inside the box"),
        (f"home = {HOME}\nspan = 0.5\n", "poses", 7, "missing: how many poses"),
        (f"poses = 6\nhome = {HOME}\nspan = 0.05\ncandidates = 100\nmin_distance = 1.0\n",
         "min_distance", 12, "6 poses at least 1 apart do not fit among the 100 candidates"),
    ],
)
def test_bad_plan_is_one_line_with_file_line_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], plan: str, key: str, line: int | None,
    says: str,
) -> None:
    path = problem(tmp_path, plan)
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 1
    (err,) = capsys.readouterr().err.strip().splitlines()
    where = f"{path}:{line}" if line else f"{path}"
    assert err.startswith(f"casadi-calib: error: {where}: plan.{key}: "), err
    assert says in err
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["plan.toml"]


def test_a_file_without_plan_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = ROOT / "problems" / "arm.toml"
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 1
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert err == f"casadi-calib: error: {path}: plan: missing: a [plan] table (poses, home, span)"
    assert not (tmp_path / "out").exists()


def test_a_plan_file_has_nothing_to_solve_yet(tmp_path: Path) -> None:
    spec = load_problem(problem(tmp_path, f"poses = 6\nhome = {HOME}\nspan = 0.5\n"))
    assert spec.bags == {}
    with pytest.raises(DataError, match="data: missing: nothing is recorded yet"):
        KINDS[spec.kind].samples(spec)


def _positions(labels: tuple[str, ...], units: tuple[str, ...], std: np.ndarray) -> np.ndarray:
    rows = summary_rows(labels, units, std)
    return np.array([rows["T_ba xyz"], rows["T_et xyz"]])


@pytest.mark.parametrize("criterion", ["A", "D"])
def test_planned_poses_beat_random_ones_near_home(tmp_path: Path, criterion: str) -> None:
    path = problem(tmp_path, f'poses = 6\nhome = {HOME}\nspan = 0.5\ncandidates = 1000\n'
                   f'criterion = "{criterion}"\n')
    spec = load_problem(path)
    cal = arm_calibrator(spec)
    plan = plan_arm(spec, cal)
    q = sample_candidates(np.array(HOME_Q), span_vector(spec.plan, list(plan.joints)),
                          1000, 0)
    info = information(cal, q)
    rng = np.random.default_rng(3)
    random = np.array([_positions(info.labels, plan.units, info.std(rng.choice(1000, 6, False)))
                       for _ in range(50)])
    planned = _positions(plan.labels, plan.units, plan.std)
    assert np.all(planned <= 0.6 * np.median(random, axis=0))


def test_poses_are_ordered_to_shorten_the_path_from_home() -> None:
    rng = np.random.default_rng(0)
    home = np.zeros(6)
    for _ in range(20):
        q = rng.uniform(-1, 1, (8, 6))
        ordered = q[path_order(q, home)]
        assert sorted(map(tuple, ordered)) == sorted(map(tuple, q))
        assert path_length(ordered, home) <= path_length(q, home) + 1e-12
        for _ in range(20):  # never worse than a random order by more than 2-opt's slack
            assert path_length(ordered, home) <= 1.5 * path_length(q[rng.permutation(8)], home)


def test_monte_carlo_spread_matches_the_predicted_sigma(tmp_path: Path) -> None:
    from scipy.stats import chi2  # the test extra
    constraint = '[[constraints]]\ntarget = "T_ba.z"\nequals = 0.55\n'  # the URDF's nominal
    spec = load_problem(problem(tmp_path, f"poses = 6\nhome = {HOME}\nspan = 0.5\n"
                                "candidates = 1000\n", constraint))
    cal = arm_calibrator(spec)
    plan = plan_arm(spec, cal)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mc = monte_carlo(cal, plan.q, DRAWS, 7, 5e-4, 1e-3)
    predicted = dict(zip(plan.labels, plan.std, strict=True))
    free = [i for i, label in enumerate(mc.labels) if predicted[label] > 0]
    assert len(free) == 11  # T_ba.z is held by the constraint
    alpha = 1e-3 / len(free)
    low, high = (np.sqrt(chi2.ppf(p, DRAWS) / DRAWS) for p in (alpha / 2, 1 - alpha / 2))
    for i in free:
        ratio = mc.rms[i] / predicted[mc.labels[i]]
        assert low < ratio < high, (mc.labels[i], ratio, low, high)
    z = mc.labels.index("T_ba.z")
    assert mc.rms[z] < 1e-6


def test_tool_poses_follow_the_noise_model() -> None:
    """The simulated tool poses scatter about the chain with the problem's sigmas."""
    from casadi_calib.calibrations.arm import ArmCalibrator
    from casadi_calib.plan.check import tool_poses
    from casadi_calib.robot.model import bundled_urdf, load_urdf

    cal = ArmCalibrator(load_urdf(bundled_urdf("mobile_ur10")))
    q = np.tile(np.array(HOME_Q), (4000, 1))
    T = tool_poses(cal, q[:1], 0.0, 0.0, np.random.default_rng(0))[0]
    noisy = tool_poses(cal, q, 5e-4, 1e-3, np.random.default_rng(1))
    xi = np.asarray(lie.se3_log(lie.se3_inverse(T) @ noisy))
    np.testing.assert_allclose(xi.std(axis=0), [5e-4] * 3 + [1e-3] * 3, rtol=0.05)


def test_the_predicted_sigma_is_the_one_solve_reports(tmp_path: Path) -> None:
    """On noise-free samples of the planned poses, the arm calibration's own covariance (its
    priors and constraints included) is the plan's prediction."""
    from casadi_calib.plan.check import tool_poses

    extra = ('[parameters.T_et]\nprior_sigma = { x = 0.001, rz = 0.002 }\n'
             '[[constraints]]\ntarget = "T_ba.z"\nequals = 0.55\n')
    spec = load_problem(problem(tmp_path, f"poses = 5\nhome = {HOME}\nspan = 0.5\n"
                                "candidates = 300\n", extra))
    cal = arm_calibrator(spec)
    plan = plan_arm(spec, cal)
    T_wt = tool_poses(cal, plan.q, 0.0, 0.0, np.random.default_rng(0))
    with warnings.catch_warnings():  # noise-free: a fit-quality check may say chi2 is too small
        warnings.simplefilter("ignore")
        result = cal.solve(plan.q, T_wt, initial="nominal").result
    reported = np.concatenate([result["T_ba"].std, result["T_et"].std])
    np.testing.assert_allclose(reported, plan.std, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("seed", [9, 21])
def test_each_criterion_picks_its_own_optimum(seed: int) -> None:
    """10 candidates of 3 parameters (m = 2 rows each, columns scaled 1 : 5 : 0.2 so A and D
    disagree), 3 to choose: by exhaustion over the 120 sets (numpy), the A-optimal set minimises
    ``sum_j Sigma_jj(S) / Sigma_jj(all)`` and the D-optimal ``log det Sigma(S)``; they differ
    here (seeds where greedy + exchange reaches both optima: it is not guaranteed to), and
    ``select`` returns each for its criterion, so swapping A and D picks the other's set. The
    exchange step's criterion (``Selector.value``) is that A value over n (the reference is
    ``Sigma_jj(all)`` scaled to one sample) and the D value up to a constant (the scaling),
    to the ridge's 1e-8."""
    from casadi_calib.plan.design import Information, Selector, select

    rng = np.random.default_rng(seed)
    n, k = 10, 3
    J = rng.normal(size=(n, 2, 3)) * np.array([1.0, 5.0, 0.2]) * rng.uniform(0.3, 2, (n, 1, 1))
    var_all = np.diag(np.linalg.inv(np.einsum("kmi,kmj->ij", J, J)))
    sets = list(itertools.combinations(range(n), k))

    def sigma(chosen: tuple[int, ...]) -> np.ndarray:
        Js = J[list(chosen)]
        return np.asarray(np.linalg.inv(np.einsum("kmi,kmj->ij", Js, Js)))

    a_value = [float(np.sum(np.diag(sigma(s)) / var_all)) for s in sets]
    d_value = [float(np.linalg.slogdet(sigma(s))[1]) for s in sets]
    a_best, d_best = sets[int(np.argmin(a_value))], sets[int(np.argmin(d_value))]
    assert a_best != d_best
    info = Information(("a", "b", "c"), J, np.zeros((3, 3)), np.zeros((0, 3)))
    q = np.zeros((n, 1))
    assert tuple(sorted(select(info, k, q, criterion="A").by_count[k])) == a_best
    assert tuple(sorted(select(info, k, q, criterion="D").by_count[k])) == d_best
    a, d = Selector(info, "A"), Selector(info, "D")
    got_a = [a.value(a.information(list(s))) for s in sets]
    np.testing.assert_allclose(got_a, np.array(a_value) / n, rtol=1e-6)
    got_d = np.array([d.value(d.information(list(s))) for s in sets])
    np.testing.assert_allclose(got_d - got_d[0], np.array(d_value) - d_value[0], atol=1e-6)


def test_the_tool_box_keeps_only_candidates_inside_on_every_axis(tmp_path: Path) -> None:
    """The candidates, drawn as documented (``home + span U(-1, 1)``, numpy's generator of the
    seed), their tool positions in {b} by Pinocchio at the nominal frames, and a box of each
    axis' 20-80 % quantiles: the plan counts exactly the candidates inside on all three axes
    (some 20 % of them; inside on any axis would keep nearly all), and every planned pose is."""
    spec0 = load_problem(problem(tmp_path, f"poses = 4\nhome = {HOME}\nspan = 0.5\n"
                                 "candidates = 300\n", name="free.toml"))
    cal = arm_calibrator(spec0)
    T_ba, T_et = cal.blocks[0].nominal, cal.blocks[1].nominal

    def tool(q: np.ndarray) -> np.ndarray:
        return np.asarray(T_ba @ pinocchio_pose(cal.model, "ee", q, base="arm_base") @ T_et)[:3, 3]

    q = np.array(HOME_Q) + 0.5 * np.random.default_rng(0).uniform(-1.0, 1.0, (300, 6))
    r = np.array([tool(qi) for qi in q])
    low, high = np.quantile(r, 0.2, axis=0), np.quantile(r, 0.8, axis=0)
    inside = np.all((r >= low) & (r <= high), axis=1)
    assert 20 <= inside.sum() <= 150 and np.any((r >= low) & (r <= high), axis=1).sum() > 250
    box = (f"tool_box = {{ min = [{', '.join(map(repr, low.tolist()))}], "
           f"max = [{', '.join(map(repr, high.tolist()))}] }}\n")
    spec = load_problem(problem(tmp_path, f"poses = 4\nhome = {HOME}\nspan = 0.5\n"
                                f"candidates = 300\n{box}"))
    plan = plan_arm(spec, cal)
    assert plan.candidates == int(inside.sum())
    for qi in plan.q:
        assert np.all(tool(qi) >= low - 1e-12) and np.all(tool(qi) <= high + 1e-12), tool(qi)


def test_a_given_unmodelled_error_is_in_the_plan_s_prediction(tmp_path: Path) -> None:
    """Issue 28: with [noise] model_error given, the plan predicts the 1-sigma the solve then
    reports with that error in every sample's covariance (noise-free samples of the planned
    poses), larger than the plan without it."""
    from casadi_calib.plan.check import tool_poses

    plan_table = f"poses = 5\nhome = {HOME}\nspan = 0.5\ncandidates = 300\n"
    path = problem(tmp_path, plan_table, name="given.toml")
    path.write_text(path.read_text().replace(
        "[noise]\n", "[noise]\nmodel_error = { position_mm = 2.0, rotation_deg = 0.2 }\n"))
    spec = load_problem(path)
    plain = plan_arm(load_problem(problem(tmp_path, plan_table)))
    plan = plan_arm(spec)
    cal = arm_calibrator(spec)  # the file's sensor sigmas; the solve adds the model error
    T_wt = tool_poses(cal, plan.q, 0.0, 0.0, np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cal.solve(plan.q, T_wt, initial="nominal",
                           model_error=(2e-3, float(np.radians(0.2)))).result
    reported = np.concatenate([result["T_ba"].std, result["T_et"].std])
    np.testing.assert_allclose(reported, plan.std, rtol=1e-6, atol=1e-12)
    assert np.all(plan.std > 2 * plain.std)

"""outputs/report.py's sections on hand-built records, no solve: the units of the Estimates
table's vector and SO(3) rows, the residual figures' grouping by unit, the whitened residuals'
Q-Q plot or histogram against N(0, 1), the correlation heatmap of the free components, the
held-out table, the warnings, the base-parameter reduction's reasons, the truth table, a
report of a problem that solves nothing from a document without the optional keys, and the
index. Every expectation is the hand-built input converted by hand (m -> mm x 1e3, rad -> deg
x 180 / pi), numpy or scipy; the page's tests on solved problems are in test_report.py."""

from __future__ import annotations

import dataclasses
import html
import json
import math
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import norm

from casadi_calib.calibrations.validation import HeldOut, HeldOutGroup, HeldOutSample, NotValidated
from casadi_calib.engine.result import BlockEstimate, TermResiduals
from casadi_calib.engine.variance import ModelError
from casadi_calib.outputs import report
from casadi_calib.records.estimates import (
    Estimates,
    ReductionEstimate,
    ScalarEstimate,
    TransformEstimate,
)
from casadi_calib.records.solved import Solved

DEG = 180.0 / math.pi
ITEM = re.compile(r"^(\S+) (\S+) ± (\S+) (.+)$")
FIXED = re.compile(r"^(\S+) (\S+) (\S+) \(fixed\)$")


@dataclass(frozen=True)
class _Estimates(Estimates):
    T_a: TransformEstimate | None = None
    T_b: TransformEstimate | None = None
    T_c: TransformEstimate | None = None
    theta: ScalarEstimate | None = None
    mass: ScalarEstimate | None = None
    reduction: ReductionEstimate | None = None


def _spec(path: Path | None = None, constraints: tuple[Any, ...] = ()) -> Any:
    """A problem's stand-in: what the report reads of it."""
    return SimpleNamespace(name="given", kind="zero_pose", path=path or Path("given.toml"),
                           constraints=list(constraints), parameters={})


def _solved(results: dict[str, Any] | None = None, path: Path | None = None,
            constraints: tuple[Any, ...] = (), **kw: Any) -> Solved:
    return Solved(spec=_spec(path, constraints), results=results or {}, **kw)


def _half_step(text: str) -> float:
    """Half a unit of the last digit printed (``"0.035"``: 0.0005)."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0 ** -decimals * (1 + 1e-9)


def _cells(page: str) -> list[list[str]]:
    """The rows of the first table in ``page`` (header included), cell texts unescaped."""
    table = re.search(r"<table>(.*?)</table>", page, re.S)
    assert table, page
    return [[html.unescape(re.sub(r"<[^>]+>", "", c)) for c in
             re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", row)]
            for row in re.findall(r"<tr>(.*?)</tr>", table.group(1))]


def test_vector_units_and_an_so3_block_s_angles_in_the_estimates_table() -> None:
    """A vector block's components in their own units (m -> mm x 1e3, rad -> deg, rad/(N m)
    -> urad/(N m) x 1e6, none -> "1"), and an SO(3) block's roll, pitch, yaw in deg (the
    description's angles x 180 / pi) with the held pitch marked "(fixed)"; each sigma from
    the covariance's diagonal converted alike. Half a unit of the printed last digit."""
    std = np.array([1.3e-4, 2.1e-4, 1.7e-6, 0.031])
    vector = BlockEstimate("v", "vector", np.array([0.01234, 0.04567, 2.345e-5, 3.21]),
                           np.zeros(4), ("a", "b", "c", "d"), ("m", "rad", "rad/(N m)", ""), (),
                           np.diag(std**2), {})
    roll, pitch, yaw = 0.12, -0.34, 1.05
    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    so3 = BlockEstimate("C", "so3", R, np.eye(3), ("rx", "ry", "rz"), ("rad",) * 3, ("ry",),
                        np.diag([4e-6, 0.0, 9e-6]), {"rpy": [roll, pitch, yaw]})
    result = SimpleNamespace(residuals={}, blocks={"v": vector, "C": so3})
    rows = {r[1]: r[2] for r in _cells(report._estimates(_solved({"s": result})))[1:]}
    items = rows["v"].split(", ")
    expected = [(1e3, "mm"), (DEG, "deg"), (1e6, "urad/(N m)"), (1.0, "1")]
    assert len(items) == 4, rows["v"]
    for k, (item, (scale, unit)) in enumerate(zip(items, expected, strict=True)):
        m = ITEM.match(item)
        assert m and m[1] == "abcd"[k] and m[4] == unit, item
        step = _half_step(m[3])
        assert float(m[2]) == pytest.approx(scale * vector.value[k], abs=step), item
        assert float(m[3]) == pytest.approx(scale * std[k], abs=step), item
    roll_text, pitch_text, yaw_text = rows["C"].split(", ")
    for text, name, angle, sigma in ((roll_text, "roll", roll, 2e-3),
                                     (yaw_text, "yaw", yaw, 3e-3)):
        m = ITEM.match(text)
        assert m and m[1] == name and m[4] == "deg", text
        assert float(m[2]) == pytest.approx(DEG * angle, abs=_half_step(m[3])), text
        assert float(m[3]) == pytest.approx(DEG * sigma, abs=_half_step(m[3])), text
    m = FIXED.match(pitch_text)
    assert m and m[1] == "pitch" and m[3] == "deg", pitch_text
    assert float(m[2]) == pytest.approx(DEG * pitch, abs=_half_step(m[2])), pitch_text


def test_a_placement_cell_ends_with_its_urdf_origin_in_mm_and_deg() -> None:
    """The placement cell's URDF origin: x, y, z (the value's translation x 1e3, mm) and
    roll, pitch, yaw (scipy's intrinsic ZYX of its rotation, deg), comma separated, to the
    6 significant digits printed (relative 5e-6)."""
    from tests.outputs.test_provenance import _placement

    block, _ = _placement(0.2)
    origin = report._placement(block).split("; URDF origin: ")[1]
    items = origin.split(", ")
    rpy = Rotation.from_matrix(block.value[:3, :3]).as_euler("ZYX")[::-1] * DEG
    expected = [*(1e3 * block.value[:3, 3]), *rpy]
    assert len(items) == 6, origin
    for k, (item, value) in enumerate(zip(items, expected, strict=True)):
        name, number, unit = item.split(" ")
        assert (name, unit) == (("x", "y", "z", "roll", "pitch", "yaw")[k],
                                "mm" if k < 3 else "deg"), item
        assert float(number) == pytest.approx(value, rel=5e-6, abs=1e-9), item


def _term(components: tuple[str, ...], raw: np.ndarray, sigma: np.ndarray) -> TermResiduals:
    """A residual term's residuals: before twice those after, whitened by ``sigma``."""
    n = len(raw)
    return TermResiduals(components, 2.0 * raw, raw, 2.0 * raw / sigma, raw / sigma,
                         np.ones(n), np.ones(n, dtype=bool))


def test_residual_figures_put_a_yaw_in_deg_beside_the_position_in_mm(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The base yaw's drive term (components "perpendicular" in m and "yaw" in rad,
    calibrations/base_yaw.py) gets two figures: |perpendicular| x 1e3 in mm and |yaw| x
    180 / pi in deg, each with its noise model's band (sigma x the same scale). Straight
    arithmetic: relative 1e-12."""
    rng = np.random.default_rng(1)
    sigma = np.array([2e-3, 5e-3])
    raw = sigma * rng.normal(size=(7, 2))
    result = SimpleNamespace(residuals={"drive": _term(("perpendicular", "yaw"), raw, sigma)})
    plotted: dict[str, tuple[str, dict[str, np.ndarray], np.ndarray]] = {}

    def scatter(series: Any, title: str, xlabel: str, ylabel: str, band: Any = None,
                **_: Any) -> str:
        plotted[title] = (ylabel, {s[0]: s[2] for s in series}, band[2])
        return "<svg></svg>"

    monkeypatch.setattr(report.svg, "scatter", scatter)
    report._residual_figures(_solved({"yaw": result}))
    assert set(plotted) == {"yaw/drive: |residual| (perpendicular) per sample",
                            "yaw/drive: |residual| (yaw) per sample"}
    for k, (name, scale, unit) in enumerate((("perpendicular", 1e3, "mm"), ("yaw", DEG, "deg"))):
        ylabel, series, band = plotted[f"yaw/drive: |residual| ({name}) per sample"]
        assert ylabel == unit
        np.testing.assert_allclose(series["after"], scale * np.abs(raw[:, k]), rtol=1e-12)
        np.testing.assert_allclose(series["before"], 2 * scale * np.abs(raw[:, k]), rtol=1e-12)
        np.testing.assert_allclose(band, np.full(7, scale * sigma[k]), rtol=1e-12)


def test_whitened_residuals_get_a_qq_plot_below_50_and_a_normal_histogram_above(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """8 whitened residuals per component go to a Q-Q plot, 60 to a histogram whose density
    is N(0, 1)'s (scipy's norm.pdf, relative 1e-12), each the component's column of the
    included samples' whitened residuals after the solve."""
    rng = np.random.default_rng(2)
    few, many = rng.normal(size=(8, 1)), rng.normal(size=(60, 1))
    result = SimpleNamespace(residuals={"few": _term(("x",), few, np.ones(1)),
                                        "many": _term(("x",), many, np.ones(1))})
    drawn: dict[str, tuple[np.ndarray, Any]] = {}

    def qq(values: np.ndarray, title: str, ylabel: str) -> str:
        drawn[title] = (values, None)
        return "<svg></svg>"

    def histogram(values: np.ndarray, title: str, xlabel: str, density: Any,
                  label: str) -> str:
        drawn[title] = (values, density)
        return "<svg></svg>"

    monkeypatch.setattr(report.svg, "qq", qq)
    monkeypatch.setattr(report.svg, "histogram", histogram)
    report._histograms(_solved({"s": result}))
    values, density = drawn["s/few: whitened residual x"]
    assert density is None
    np.testing.assert_array_equal(values, few[:, 0])
    values, density = drawn["s/many: whitened residual x"]
    np.testing.assert_array_equal(values, many[:, 0])
    x = np.linspace(-4.0, 4.0, 17)
    np.testing.assert_allclose(density(x), norm.pdf(x), rtol=1e-12)


def test_the_heatmap_is_the_correlation_of_the_free_components_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Of T.x, T.y, T.z, T.rx, T.ry: T.z and T.roll (T.rx) set by equality constraints and
    T.ry fixed (variance 0) are left out; an inequality on T.y keeps it. The heatmap gets
    [T.x, T.y] and their 2x2 correlation, C_ij / (s_i s_j) by numpy (relative 1e-12)."""
    A = np.random.default_rng(3).normal(size=(5, 5))
    C = A @ A.T
    C[4, :] = C[:, 4] = 0.0
    result = SimpleNamespace(labels=("T.x", "T.y", "T.z", "T.rx", "T.ry"), covariance=C)
    constraints = (SimpleNamespace(target="T.z", lower=0.1, upper=0.1),
                   SimpleNamespace(target="T.roll", lower=0.0, upper=0.0),
                   SimpleNamespace(target="T.y", lower=-1.0, upper=1.0))
    drawn: list[tuple[list[str], np.ndarray]] = []

    def heatmap(labels: list[str], matrix: np.ndarray, title: str) -> str:
        drawn.append((list(labels), np.asarray(matrix)))
        return "<svg></svg>"

    monkeypatch.setattr(report.svg, "heatmap", heatmap)
    report._correlations(_solved({"s": result}, constraints=constraints))
    ((labels, R),) = drawn
    assert labels == ["T.x", "T.y"]
    s = np.sqrt(np.diag(C)[:2])
    np.testing.assert_allclose(R, C[:2, :2] / np.outer(s, s), rtol=1e-12)


def test_the_held_out_table_marks_only_a_ratio_above_2(monkeypatch: pytest.MonkeyPatch) -> None:
    """The held-out table's columns; a ratio of 1.25 unmarked, 2.5 marked "(> 2)", an
    undefined one "-"; a solve not validated gets its reason."""
    monkeypatch.setattr(report.svg, "scatter", lambda *a, **k: "<svg></svg>")
    groups = (HeldOutGroup("position", "mm", 1.0, 0.8, 1.25, 0.9),
              HeldOutGroup("rotation", "deg", 0.5, 0.2, 2.5, None),
              HeldOutGroup("force", "N", None, None, None, None))
    samples = (HeldOutSample(0, (1.1, 0.4, None), ()), HeldOutSample(1, (0.9, None, None), ()))
    validation: dict[str, Any] = {
        "arm": HeldOut("leave-one-out", 2, 0, [], groups=groups, per_sample=samples),
        "yaw": NotValidated("one drive")}
    table, figures = report._validation(_solved(validation=validation))
    header, *rows = _cells(table)
    assert header == ["solve", "method", "quantity", "held-out RMS", "predicted RMS", "ratio",
                      "predicted, noise rescaled by chi2/dof"]
    assert [r[5] for r in rows[:3]] == ["1.25", "2.5 (> 2)", "-"]
    assert rows[3][:3] == ["yaw", "none", "one drive"]
    assert len(figures) == 3


def test_every_warning_is_listed_problem_first_then_each_solve_s() -> None:
    """The warnings list: the problem's own, each solve's held-out validation warnings (the
    separate recording's marked so), then each output file not written with why."""
    validation: dict[str, Any] = {
        "arm": HeldOut("leave-one-out", 3, 0, ["fold 2 skipped"],
                       separate_recording=HeldOut("recording", 4, 0, ["ratio 3"])),
        "yaw": NotValidated("one drive", ("one drive only",))}
    solved = _solved(validation=validation, warnings=["no force recorded"])
    page = report._identifiability(solved, {"outputs_not_written": {"robot.urdf": "no URDF"}})
    items = [html.unescape(w) for w in re.findall(r'<li class="warn">(.*?)</li>', page)]
    assert items == ["no force recorded", "arm: fold 2 skipped",
                     "arm (separate recording): ratio 3", "yaw: one drive only",
                     "robot.urdf not written: no URDF"]


def test_each_held_kinematic_parameter_says_why() -> None:
    """The reduction table: a held joint offset of a prismatic joint (the solve's dq block
    says m) and a translation give their 1-sigma x 1e3 in mm, a revolute joint's x 180 / pi
    in deg (3 significant digits: relative 5e-3); one the recording cannot determine says
    so; one the others absorb is just "held at nominal"."""
    reduction = ReductionEstimate(
        retained=("dq.j1",), held=("dq.j2", "dq.j3", "T_ba.x", "dq.j4", "T_ba.rz"),
        undetermined_by_data=(), held_by_data=("dq.j4",),
        combinations={"dq.j1": {"T_ba.rz": 0.5}},
        held_uncertain={"dq.j2": 2.34e-3, "dq.j3": 0.0123, "T_ba.x": 4.56e-3})
    dq = SimpleNamespace(components=("j1", "j2", "j3", "j4"), units=("rad", "m", "rad", "rad"))
    solved = _solved({"arm": SimpleNamespace(blocks={"dq": dq})},
                     estimates=_Estimates(reduction=reduction))
    rows = {r[0]: r[1] for r in _cells(report._reduction(solved))[1:]}
    assert rows["dq.j1"] == "estimated"
    uncertain = re.compile(r"held at nominal \(its 1-sigma (\S+) (mm|deg) exceeded its limit\)")
    for label, value, unit in (("dq.j2", 1e3 * 2.34e-3, "mm"), ("dq.j3", DEG * 0.0123, "deg"),
                               ("T_ba.x", 1e3 * 4.56e-3, "mm")):
        m = uncertain.fullmatch(rows[label])
        assert m and m[2] == unit, (label, rows[label])
        assert float(m[1]) == pytest.approx(value, rel=5e-3), label
    assert rows["dq.j4"] == "held at nominal (the recording cannot determine it)"
    assert rows["T_ba.rz"] == "held at nominal"


def _moved(T: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``T`` moved on the right by a translation ``d`` (m) then a rotation ``w`` (rad)."""
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(w).as_matrix()
    M[:3, 3] = d
    return T @ M


def test_the_truth_table_in_mm_deg_and_sigmas(tmp_path: Path) -> None:
    """Against ``<problem>.truth.json``: a transform whose truth is its estimate moved by d
    (no rotation) is |d| x 1e3 mm and 0 deg off, its largest error / sigma max |d_k| / std_k
    (log(T_est^-1 T_true) = (d, 0)); one turned by w about its origin is 0 mm and |w| x 180 /
    pi deg off (the log: (0, w)); one without a sigma gives "-"; an angle's error in deg, a
    mass's in kg, each with error / sigma. 3 significant digits: relative 5e-3."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [0.7, -0.2, 0.4]).as_matrix()
    T[:3, 3] = [0.4, -0.1, 0.9]
    d, w = np.array([1e-3, -2e-3, 2e-3]), np.array([0.01, -0.02, 0.005])
    std = (1e-3, 1e-3, 4e-4, 2e-3, 5e-3, 1e-3)
    estimates = _Estimates(T_a=TransformEstimate(T, std), T_b=TransformEstimate(T, std),
                           T_c=TransformEstimate(T, (0.0,) * 6),
                           theta=ScalarEstimate(0.0349, 0.002, "rad"),
                           mass=ScalarEstimate(1.5, 0.01, "kg"))
    truth = {"T_a": _moved(T, d, np.zeros(3)).tolist(), "T_b": _moved(T, np.zeros(3), w).tolist(),
             "T_c": _moved(T, d, np.zeros(3)).tolist(), "theta": 0.0349 - 0.004, "mass": 1.48,
             "other": 1.0}
    problem = tmp_path / "given.toml"
    solved = _solved(path=problem, estimates=estimates)
    assert "No truth file" in report._truth(solved)
    (tmp_path / "given.truth.json").write_text(json.dumps({"expected": truth}))
    page = report._truth(solved)
    assert "Against given.truth.json (the simulator's truth)." in html.unescape(page)
    rows = {r[0]: r[1:] for r in _cells(page)[1:]}
    assert list(rows) == ["T_a", "T_b", "T_c", "theta", "mass"]
    pose = re.compile(r"(\S+) mm, (\S+) deg")
    expected = {"T_a": (1e3 * np.linalg.norm(d), 0.0, np.max(np.abs(d) / std[:3])),
                "T_b": (0.0, DEG * np.linalg.norm(w), np.max(np.abs(w) / std[3:])),
                "T_c": (1e3 * np.linalg.norm(d), 0.0, None)}
    for key, (dp, dr, z) in expected.items():
        m = pose.fullmatch(rows[key][0])
        assert m, rows[key]
        # an exact zero comes out of the log as rounding (1e-14 of the scale)
        assert float(m[1]) == pytest.approx(dp, rel=5e-3, abs=1e-9), key
        assert float(m[2]) == pytest.approx(dr, rel=5e-3, abs=1e-9), key
        if z is None:
            assert rows[key][1] == "-"
        else:
            text = rows[key][1].removeprefix("largest component ")
            assert float(text) == pytest.approx(z, rel=5e-3), key
    for key, error, unit, z in (("theta", DEG * 0.004, "deg", 2.0), ("mass", 0.02, "kg", 2.0)):
        value, shown = rows[key][0].split(" ")
        assert shown == unit
        assert float(value) == pytest.approx(error, rel=5e-3), key
        assert float(rows[key][1]) == pytest.approx(z, rel=5e-3), key
    (tmp_path / "given.truth.json").write_text('{"expected": {"other": 1.0}}')
    assert report._truth(solved) == ('<p class="note">The truth file names none of the '
                                     "estimates.</p>")


def test_a_report_of_nothing_solved_from_a_document_without_its_optional_keys(
        tmp_path: Path) -> None:
    """A problem that solves nothing, its document without status, weak or outputs: the
    status is the problem's own (ok, nothing solved), no Frames section (nothing drawn),
    the sections in order, and write_report writes that page to report.html."""
    solved = _solved(path=tmp_path / "given.toml",
                     estimates=_Estimates(mass=ScalarEstimate(1.5, 0.01, "kg")))
    page = report.build_report(solved, {})
    assert re.findall(r"<h2>([^<]*)</h2>", page) == [
        "Calibration", "Solve", "Held-out validation", "Identifiability and warnings",
        "Against the truth"]
    assert ('<p>Fit: <span class="ok">ok</span>; nothing solved here: computed from the '
            "given values or a used problem&#x27;s.</p>") in page
    path = report.write_report(tmp_path, solved, {})
    assert path == tmp_path / "report.html"
    assert path.read_text(encoding="utf-8") == page


def test_the_index_lists_each_problem_with_its_report_link(tmp_path: Path) -> None:
    """index.html: its title, the columns, a solved problem's row with its warnings counted
    and its report linked, a failed one's with "-" and its error; readable by all (0644
    under the usual umask 022, whatever the umask: 0666 less it)."""
    folder = tmp_path / "arm"
    folder.mkdir()
    (folder / "report.html").write_text("<html></html>", encoding="utf-8")
    rows = [SimpleNamespace(name="arm", kind="arm", status="weak", folder=folder,
                            headline="T_ba 1 mm", error="", chi2="1.02 [0.74-1.31]",
                            warnings=["a", "b"], created_utc="2026-01-01T00:00:00Z"),
            SimpleNamespace(name="base", kind="base", status="failed", folder=None,
                            headline="", error="no samples", chi2="", warnings=[],
                            created_utc="")]
    path = report.write_index(tmp_path, rows)
    page = path.read_text(encoding="utf-8")
    assert "<h1>casadi_calib results</h1>" in page
    header, arm, base = _cells(page)
    assert header == ["problem", "kind", "status", "chi2/dof [99.9 % range]", "warnings",
                      "solved (UTC)", "report", "result"]
    assert arm == ["arm", "arm", "weak", "1.02 [0.74-1.31]", "2", "2026-01-01T00:00:00Z",
                   "report", "T_ba 1 mm"]
    assert '<a href="arm/report.html">report</a>' in page
    assert base == ["base", "base", "failed", "-", "-", "-", "-", "no samples"]
    umask = report.process_umask()
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_a_weak_solve_s_page_names_the_weak_component_and_the_unmodelled_error(
        tmp_path: Path) -> None:
    """A solved page (an SE(3) block fitted to 40 poses, test_report.py's, a tenth of a
    second) marked weak on T.x, with a given unmodelled error of 1.5 mm / 2 mrad on its
    term: the status line names the weak component, a line gives the unmodelled error in mm
    and deg (x 1e3, x 180 / pi; 3 significant digits: relative 5e-3), the sections come in
    order and the residual distribution opens with its note on N(0, 1)."""
    from tests.outputs.test_report import _pose_result

    error = ModelError(("position", "rotation"), ("m", "rad"), np.array([1.5e-3, 2e-3]),
                       "given")
    result = dataclasses.replace(_pose_result(), weak=("T.x",), model_error={"pose": error})
    page = report.build_report(_solved({"pose": result}, path=tmp_path / "given.toml"), {})
    assert '<p>Fit: <span class="weak">weak</span>; pose: T.x.</p>' in page
    (m,) = re.findall(r"<p>pose: unmodelled error (\S+) mm / (\S+) deg per sample \(given\); "
                      r"in every 1-sigma and held-out prediction below\.</p>", page)
    assert float(m[0]) == pytest.approx(1e3 * 1.5e-3, rel=5e-3)
    assert float(m[1]) == pytest.approx(DEG * 2e-3, rel=5e-3)
    assert re.findall(r"<h2>([^<]*)</h2>", page) == [
        "Calibration", "Estimates", "Fit quality (chi2 test)", "Residuals per sample",
        "Residual distribution", "Held-out validation", "Parameter correlation",
        "Identifiability and warnings", "Against the truth"]
    assert ('<h2>Residual distribution</h2>\n<p class="note">Whitened residuals (residual / '
            "noise sigma) after the solve; with the right noise model they follow N(0, 1)"
            ) in page

"""report.html (outputs/report.py): the numbers it prints, parsed from the page, against the
result they come from converted by hand (m -> mm x 1e3, rad -> deg x 180 / pi, roll-pitch-yaw
by scipy), to the digits printed: 6 significant for an estimate, 3 for its sigma and an error."""

from __future__ import annotations

import copy
import dataclasses
import html
import json
import re
import sys
import warnings
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib import lie, load_problem, solve_problem
from casadi_calib.batch import result_document
from casadi_calib.engine import Noise, Prior, Problem, Residual, SE3Block
from casadi_calib.outputs import report

if sys.version_info >= (3, 11):
    import tomllib
else:  # the package's own dependency there
    import tomli as tomllib  # type: ignore[import-not-found]  # not installed on 3.11+

ROOT = Path(__file__).resolve().parents[2]
DEG = 180.0 / np.pi
ITEM = re.compile(r"^(\S+) (\S+) ± (\S+) (\S+)$")
HELD = re.compile(r"^(\S+) (\S+) (\S+) \(fixed\)$")


def _pose_result() -> Any:
    """An SE(3) block fitted to 40 noisy poses (mm-sized sigmas, a pose 1.2 m away)."""
    rng = np.random.default_rng(4)
    T_true = np.asarray(lie.se3_exp(np.array([1.2, -0.4, 0.7, 0.3, -0.2, 1.1])))
    sigma = np.array([2e-3] * 3 + [4e-3] * 3)
    T = np.array([T_true @ np.asarray(lie.se3_exp(sigma * rng.normal(size=6)))
                  for _ in range(40)])
    fit = Residual("pose", ("T",), data_size=16, size=6,
                   function=lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
                   noise=Noise(sigma=list(sigma)), components=("x", "y", "z", "rx", "ry", "rz"),
                   units=("m",) * 3 + ("rad",) * 3)
    problem = Problem([SE3Block("T", T_true, prior=Prior(sigma=[0.1] * 6))], [fit],
                      backend="vm")
    return problem.solve({"pose": T.transpose(0, 2, 1).reshape(-1, 16)})


@pytest.fixture(scope="module")
def page() -> tuple[Any, str]:
    """The bundled base centre problem (a vector block in m, a truth file beside it), with an
    SE(3) solve added, and its report."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solved = solve_problem(load_problem(ROOT / "problems" / "base_centre.toml"))
        solved.results["pose"] = _pose_result()
    document = result_document(solved, [])
    return solved, report.build_report(solved, document)


def _half_step(text: str) -> float:
    """Half a unit of the last digit printed: how far the printed number may be from the
    one it rounds (``"0.035"``: 0.0005)."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0 ** -decimals * (1 + 1e-9)


def _estimates(html: str) -> dict[tuple[str, str], dict[str, tuple[float, float, str]]]:
    """(solve, block) -> component -> (value, sigma, unit) from the Estimates table, with the
    half-step of the printed digits in RESOLUTION (the value to the digits of its sigma)."""
    section = html[html.index("<h2>Estimates</h2>"):html.index("<h2>Fit quality")]
    rows = re.findall(r'<tr><td class="l">([^<]*)</td><td class="l">([^<]*)</td>'
                      r'<td class="l">([^<]*)</td>', section)
    out: dict[tuple[str, str], dict[str, tuple[float, float, str]]] = {}
    for solve, block, text in rows:
        items = {}
        for item in text.split(", "):
            held = HELD.match(item)
            if held:  # a fixed component: its value, no sigma
                items[held[1]] = (float(held[2]), 0.0, held[3])
                RESOLUTION[(solve, block, held[1])] = _half_step(held[2])
                FIXED.add((solve, block, held[1]))
                continue
            m = ITEM.match(item)
            assert m, item
            items[m[1]] = (float(m[2]), float(m[3]), m[4])
            RESOLUTION[(solve, block, m[1])] = _half_step(m[3])
        out[(solve, block)] = items
    return out


RESOLUTION: dict[tuple[str, str, str], float] = {}
FIXED: set[tuple[str, str, str]] = set()


def test_estimates_are_printed_in_mm_and_deg_with_their_1_sigma(page: tuple[Any, str]) -> None:
    """Each estimate and its 1-sigma as printed, against the result's value and standard
    deviation (m, rad) converted by hand; the SE(3) block's roll, pitch, yaw by scipy
    (``R = Rz(yaw) Ry(pitch) Rx(roll)``, intrinsic ZYX). Metres printed as mm would be 1000
    times off, a 3-sigma 3 times."""
    solved, html = page
    table = _estimates(html)
    assert set(table) == {("centre", "r_v_bv"), ("centre", "r_w_bw"), ("pose", "T")}
    for name in ("r_v_bv", "r_w_bw"):
        block = solved.results["centre"][name]
        printed = table[("centre", name)]
        assert list(printed) == list(block.components)
        for k, c in enumerate(block.components):
            value, sd, unit = printed[c]
            assert unit == "mm"
            step = RESOLUTION[("centre", name, c)]
            assert value == pytest.approx(1e3 * float(np.ravel(block.value)[k]), abs=step)
            # a fixed component says so instead of "± 0"; the others carry their sigma
            assert (("centre", name, c) in FIXED) == (c in block.fixed), (name, c)
            if c not in block.fixed:
                assert sd == pytest.approx(1e3 * float(block.std[k]), abs=step)
    block = solved.results["pose"]["T"]
    T = np.asarray(block.value)
    yaw, pitch, roll = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")
    std = dict(zip(block.components, block.std, strict=True))
    expected = {"x": (1e3 * T[0, 3], 1e3 * std["x"], "mm"),
                "y": (1e3 * T[1, 3], 1e3 * std["y"], "mm"),
                "z": (1e3 * T[2, 3], 1e3 * std["z"], "mm"),
                "roll": (DEG * roll, DEG * std["rx"], "deg"),
                "pitch": (DEG * pitch, DEG * std["ry"], "deg"),
                "yaw": (DEG * yaw, DEG * std["rz"], "deg")}
    printed = table[("pose", "T")]
    assert list(printed) == list(expected)
    for c, (value, sd, unit) in expected.items():
        step = RESOLUTION[("pose", "T", c)]
        assert printed[c][2] == unit
        assert printed[c][0] == pytest.approx(value, abs=step), c
        assert printed[c][1] == pytest.approx(sd, abs=step), c
    # and the sigmas are those of 40 poses, sigma / sqrt(40) (the prior's 0.1 adds 1e-5 of it;
    # the sigma is printed to two significant digits)
    assert printed["x"][1] == pytest.approx(2.0 / np.sqrt(40), abs=RESOLUTION[("pose", "T", "x")])
    assert printed["yaw"][1] == pytest.approx(DEG * 4e-3 / np.sqrt(40),
                                              abs=RESOLUTION[("pose", "T", "yaw")])


def test_the_error_against_the_truth_is_printed_in_mm(page: tuple[Any, str]) -> None:
    """The truth table's ``estimate - truth`` of the centre, from result.json's estimate and
    the truth file, in mm (x 1e3), with error / sigma."""
    solved, html = page
    section = html[html.index("<h2>Against the truth</h2>"):]
    (row,) = re.findall(r'<tr><td class="l">r_v_bv</td><td class="">([^<]*)</td>'
                        r'<td class="">([^<]*)</td>', section)
    truth = json.loads((ROOT / "problems" / "base_centre.truth.json").read_text())["expected"]
    est = solved.estimates.to_json()["r_v_bv"]
    errors = dict(item.split(" ")[:2] for item in row[0].split(", "))
    assert all(item.endswith(" mm") for item in row[0].split(", ")), row[0]
    z_scores = row[1].split(", ")
    for k, c in enumerate(("x", "y")):
        d = est["value"][c] - truth["r_v_bv"][k]
        assert float(errors[c]) == pytest.approx(1e3 * d, rel=5e-3)
        assert float(z_scores[k]) == pytest.approx(d / est["std"][c], rel=5e-3)


def test_residual_figures_plot_mm_and_deg(page: tuple[Any, str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The per-sample residual figures get the norm of the position residuals x 1e3 (mm) and
    of the rotation residuals x 180 / pi (deg), as the result holds them in m and rad."""
    solved, _ = page
    plotted: dict[str, tuple[str, np.ndarray]] = {}

    def scatter(series: Any, title: str, xlabel: str, ylabel: str, **_: Any) -> str:
        plotted[title] = (ylabel, dict((s[0], s[2]) for s in series)["after"])
        return "<svg></svg>"

    monkeypatch.setattr(report.svg, "scatter", scatter)
    report._residual_figures(solved)
    raw = np.asarray(solved.results["pose"].residuals["pose"].raw_after)
    unit, y = plotted["pose/pose: |residual| (xyz) per sample"]
    assert unit == "mm"
    np.testing.assert_allclose(y, 1e3 * np.linalg.norm(raw[:, :3], axis=1), rtol=1e-12)
    unit, y = plotted["pose/pose: |residual| (rxryrz) per sample"]
    assert unit == "deg"
    np.testing.assert_allclose(y, DEG * np.linalg.norm(raw[:, 3:], axis=1), rtol=1e-12)
    raw = np.asarray(solved.results["centre"].residuals["centre"].raw_after)
    unit, y = plotted["centre/centre: |residual| (xy) per sample"]
    assert unit == "mm"
    np.testing.assert_allclose(y, 1e3 * np.linalg.norm(raw, axis=1), rtol=1e-12)


def test_a_placement_cell_shows_its_perturbation_in_the_joint_frame() -> None:
    """Issue 34: a joint placement's row gives the perturbation of its URDF origin, each
    component with its own sigma (mm, deg by hand), held components as such, then the origin;
    a pitch within 5 deg of 90 deg is flagged."""
    from tests.outputs.test_provenance import _placement

    for pitch, flagged in ((0.2, False), (np.radians(88.0), True)):
        block, xi = _placement(pitch)
        cell = report._placement(block)
        head = cell.split("; URDF origin: ")[0].removeprefix("perturbation (joint frame): ")
        items = head.split(", ")
        assert items[-1] == "rz held"
        for k, item in enumerate(items[:-1]):
            m = ITEM.match(item)
            assert m and m[1] == ("x", "y", "z", "rx", "ry")[k], item
            scale = 1e3 if k < 3 else DEG
            assert m[4] == ("mm" if k < 3 else "deg")
            assert float(m[2]) == pytest.approx(scale * xi[k], rel=5e-4)
            assert float(m[3]) == pytest.approx(scale * np.sqrt(block.covariance[k, k]),
                                                rel=5e-3)
        rpy = Rotation.from_matrix(block.value[:3, :3]).as_euler("ZYX")[::-1] * DEG
        assert f"pitch {float(f'{rpy[1]:.6g}'):.6g} deg" in cell
        assert ("ill-conditioned" in cell) is flagged


class _Tables(HTMLParser):
    """The tables of a piece of HTML: each a list of rows, each a list of cell texts
    (entities decoded, tags dropped); ``details`` counts the tables inside ``<details>``."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.in_details: list[bool] = []
        self._cell: list[str] | None = None
        self._depth = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "details":
            self._depth += 1
        elif tag == "table":
            self.tables.append([])
            self.in_details.append(self._depth > 0)
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "details":
            self._depth -= 1
        elif tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def _tables(html: str, section: str) -> _Tables:
    """The tables of the ``<h2>`` section ``section`` (up to the next ``<h2>``)."""
    start = html.index(f"<h2>{section}</h2>")
    end = html.find("<h2>", start + 1)
    parser = _Tables()
    parser.feed(html[start:end if end > 0 else len(html)])
    return parser


VALUE = re.compile(r"^(\S+) ± (\S+)$")


def _check_cell(text: str, value: float, sigma: float | None, where: str) -> None:
    """A printed ``v ± s`` (or ``v (fixed)``, ``v (no sigma)``) against the value and sigma
    converted by hand, within half a unit of the last printed digit."""
    if sigma is None:
        assert text.endswith(" (no sigma)"), (where, text)
        printed = text.removesuffix(" (no sigma)")
        assert float(printed) == pytest.approx(value, abs=_half_step(printed)), where
        return
    if sigma == 0.0:
        assert text.endswith(" (fixed)"), (where, text)
        printed = text.removesuffix(" (fixed)")
        assert float(printed) == pytest.approx(value, abs=_half_step(printed)), where
        return
    m = VALUE.match(text)
    assert m, (where, text)
    step = _half_step(m[2])
    assert float(m[1]) == pytest.approx(value, abs=step), (where, text, value)
    assert float(m[2]) == pytest.approx(sigma, abs=step), (where, text, sigma)


def _pose_expected(matrix: np.ndarray, std: dict[str, float | None]
                   ) -> list[tuple[float, float | None]]:
    """x, y, z (mm) and roll, pitch, yaw (deg, scipy's intrinsic ZYX) with the sigmas."""
    yaw, pitch, roll = Rotation.from_matrix(matrix[:3, :3]).as_euler("ZYX")
    values = [*(1e3 * matrix[:3, 3]), DEG * roll, DEG * pitch, DEG * yaw]
    scales = [1e3] * 3 + [DEG] * 3
    return [(v, None if (s := std[c]) is None else k * s)
            for v, c, k in zip(values, ("x", "y", "z", "rx", "ry", "rz"), scales, strict=True)]


def test_each_report_opens_with_its_transforms_in_mm_and_deg(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the Calibration section, first after the status, prints each transform of
    result.json as x, y, z (m x 1e3) and roll, pitch, yaw (scipy's ZYX of the matrix, or of
    the zero pose's quaternion) with its 1-sigma, "fixed" for a held component and "(no
    sigma)" for a zero pose given without one; the yaw theta_vb in deg."""
    out, _ = bundled_solved
    seen = set()
    for name in ("arm", "base", "base_centre", "base_yaw", "force", "zero_pose"):
        html = (out / name / "report.html").read_text(encoding="utf-8")
        doc = json.loads((out / name / "result.json").read_text(encoding="utf-8"))
        assert html.index("<h2>Calibration</h2>") < html.index("<h2>", html.index("<h1>") + 4
                                                               ) + 1
        tables = _tables(html, "Calibration").tables
        rows = {r[0]: r for t in tables for r in t[1:]}
        for key, est in doc["estimates"].items():
            where = f"{name}.{key}"
            if isinstance(est, dict) and "matrix" in est:
                expected = _pose_expected(np.asarray(est["matrix"]), est["std"])
            elif isinstance(est, dict) and "orientation_xyzw" in est:
                T = np.eye(4)
                T[:3, :3] = Rotation.from_quat(est["orientation_xyzw"]).as_matrix()
                T[:3, 3] = est["position"]
                expected = _pose_expected(T, est["std"])
            elif isinstance(est, dict) and est.get("unit") == "m":
                expected = [(1e3 * est["value"][c], None if est["std"][c] is None
                             else 1e3 * est["std"][c]) for c in est["value"]]
            elif key == "theta_vb":
                text = rows[key][2]
                assert text.endswith(" deg"), text
                _check_cell(text.removesuffix(" deg"), DEG * est["value"], DEG * est["std"],
                            where)
                seen.add("scalar")
                continue
            else:
                continue
            cells = [c for c in rows[key][2:] if c != "-"]
            assert len(cells) == len(expected), (where, rows[key])
            set_by = _equality_constraints(name, key)
            for k, (text, (value, sigma)) in enumerate(zip(cells, expected, strict=True)):
                if k in set_by:  # the constraint's value, from the problem file, in mm / deg
                    assert text.endswith(" (constraint)"), (where, k, text)
                    printed = text.removesuffix(" (constraint)")
                    assert float(printed) == pytest.approx(set_by[k], abs=_half_step(printed))
                    assert set_by[k] == pytest.approx(value, abs=_half_step(printed))
                    seen.add("constraint")
                    continue
                _check_cell(text, value, sigma, f"{where}[{k}]")
                seen.add("fixed" if sigma == 0.0 else "none" if sigma is None else "sigma")
    # every kind of cell was checked
    assert seen == {"fixed", "none", "sigma", "scalar", "constraint"}


def _equality_constraints(problem: str, block: str) -> dict[int, float]:
    """The bundled problem file's ``[[constraints]]`` with ``equals`` on ``block``: the
    column of the Calibration table (x, y, z, roll, pitch, yaw) and its value in mm or deg."""
    spec = tomllib.loads((ROOT / "problems" / f"{problem}.toml").read_text(encoding="utf-8"))
    columns = ("x", "y", "z", "roll", "pitch", "yaw")
    out = {}
    for c in spec.get("constraints", []):
        owner, _, part = c["target"].partition(".")
        if owner == block and "equals" in c and part in columns:
            k = columns.index(part)
            out[k] = c["equals"] * (1e3 if k < 3 else DEG)
    return out


def test_nuisance_parameters_are_in_a_collapsed_section(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """The base yaw's per-run heading and per-line offset are not among the results: the
    Estimates section's first table lacks them, a table inside ``<details>`` has them (with
    their values from result.json, deg and mm)."""
    out, _ = bundled_solved
    for name in ("base", "base_yaw"):
        html = (out / name / "report.html").read_text(encoding="utf-8")
        doc = json.loads((out / name / "result.json").read_text(encoding="utf-8"))
        blocks = doc["solves"]["yaw"]["blocks"]
        parser = _tables(html, "Estimates")
        results = [t for t, d in zip(parser.tables, parser.in_details, strict=True) if not d]
        nuisance = [t for t, d in zip(parser.tables, parser.in_details, strict=True) if d]
        shown = [r[1] for r in results[0][1:] if r[0] == "yaw"]
        assert shown == ["theta"], shown
        (table,) = nuisance
        printed = {r[1]: r[2] for r in table[1:]}
        assert set(printed) == {"heading", "offset"}
        for block, scale, unit in (("heading", DEG, "deg"), ("offset", 1e3, "mm")):
            (component,) = blocks[block]["components"]
            m = ITEM.match(printed[block])
            assert m and m[1] == component and m[4] == unit, printed[block]
            value, sigma = blocks[block]["value"][component], blocks[block]["std"][component]
            assert float(m[2]) == pytest.approx(scale * value, abs=_half_step(m[3]))
            assert float(m[3]) == pytest.approx(scale * sigma, abs=_half_step(m[3]))
        assert "<details>" not in html[:html.index("<h2>Estimates</h2>")]


DESTINATION_WORDS = {
    # the word each file's own header (or docs/problem-files.md) says it goes to
    "calibration.yaml": "xacro", "robot_calibrated.urdf": "URDF",
    "urdf_origins.xml": "replaces", "static_transforms.launch": "calibrated URDF, not both",
    "static_transforms.launch.py": "calibrated URDF, not both",
    "zero_pose.yaml": "vicon_bridge", "zero_pose.launch": "inside vicon_bridge's <node>",
    "force.yaml": "force_sensor",
}


def test_each_output_file_says_where_it_goes(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Every file of result.json's ``outputs`` has a row in "Where the files go" naming the
    destination its own header gives (or, for calibration.yaml, docs/problem-files.md)."""
    out, _ = bundled_solved
    docs = (ROOT / "docs" / "problem-files.md").read_text(encoding="utf-8")
    for name in ("arm", "base", "base_centre", "base_yaw", "force", "zero_pose"):
        html = (out / name / "report.html").read_text(encoding="utf-8")
        doc = json.loads((out / name / "result.json").read_text(encoding="utf-8"))
        (table,) = [t for t in _tables(html, "Calibration").tables if t[0][0] == "file"]
        where = {r[0]: r[1] for r in table[1:]}
        assert list(where) == doc["outputs"], name
        for file, text in where.items():
            word = DESTINATION_WORDS[file]
            header = (out / name / file).read_text(encoding="utf-8")[:600]
            source = docs if file == "calibration.yaml" else header
            assert word.lower() in source.lower(), (file, word)
            assert word.lower() in text.lower(), (file, text)


def test_the_status_names_the_failed_test_or_the_weak_component(
        page: tuple[Any, str]) -> None:
    """ok says every test passed; a suspect solve (its chi2 set above its range) is named
    with the side it failed on; weak names the weak components."""
    from casadi_calib.outputs.report_calibration import status_reason

    solved, _ = page
    assert status_reason(solved, "ok", []).startswith("every solve's chi2 inside")
    result = solved.results["pose"]
    _, hi = result.chi2_range
    bad = dataclasses.replace(result, chi2=2.0 * hi, status="suspect")
    suspect = copy.copy(solved)
    suspect.results = {**solved.results, "pose": bad}
    reason = status_reason(suspect, "suspect", [])
    assert reason.startswith("pose: chi2 ") and reason.endswith(": above"), reason
    assert status_reason(solved, "weak", ["pose: T.x"]) == "pose: T.x"


def test_the_zero_pose_is_shown_as_zero_pose_yaml_writes_it(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the zero_pose, base and base_centre reports show the zero pose they write:
    its position (m) and quaternion (x, y, z, w) against zero_pose.yaml parsed by PyYAML, to
    the 6 decimals printed, under the file's subject and segment."""
    import yaml

    out, _ = bundled_solved
    line = re.compile(r"<p>zero_pose as zero_pose.yaml writes it under (\w+)/(\w+)/zero_pose: "
                      r"position \[([^\]]*)\] m, orientation \(x, y, z, w\) \[([^\]]*)\]\.</p>")
    for name in ("base", "base_centre", "zero_pose"):
        html = (out / name / "report.html").read_text(encoding="utf-8")
        section = html[html.index("<h2>Calibration</h2>"):html.index("<h2>", html.index(
            "<h2>Calibration</h2>") + 1)]
        (m,) = line.findall(section)
        written = yaml.safe_load((out / name / "zero_pose.yaml").read_text(encoding="utf-8"))
        pose = written[m[0]][m[1]]["zero_pose"]
        position = [float(v) for v in m[2].split(", ")]
        quat = [float(v) for v in m[3].split(", ")]
        np.testing.assert_allclose(position, [pose["position"][c] for c in "xyz"], atol=5e-7)
        np.testing.assert_allclose(quat, [pose["orientation"][c] for c in "xyzw"], atol=5e-7)


def test_the_chi2_table_gives_its_range_and_the_side_that_failed(
        bundled_solved: tuple[Path, dict[str, Any]], page: tuple[Any, str]) -> None:
    """Issue 30: each solve's row has the two-sided 99.9 % range of result.json's
    ``chi2_range`` (4 significant digits) and where chi2 fell; a chi2 set above or below its
    range is named "above" or "below", and the status is suspect."""
    out, _ = bundled_solved
    for name in ("arm", "base", "base_centre", "base_yaw", "force"):
        html = (out / name / "report.html").read_text(encoding="utf-8")
        doc = json.loads((out / name / "result.json").read_text(encoding="utf-8"))
        (table,) = _tables(html, "Fit quality (chi2 test)").tables
        assert table[0][4:6] == ["99.9 % range (two-sided)", "chi2 is"]
        rows = {r[0]: r for r in table[1:]}
        assert set(rows) == set(doc["solves"]), name
        for solve, r in doc["solves"].items():
            lo, hi = r["chi2_range"]
            printed = [float(v) for v in rows[solve][4].strip("[]").split(", ")]
            assert printed == pytest.approx([lo, hi], rel=5e-4), (name, solve)
            side = "above" if r["chi2"] > hi else "below" if r["chi2"] < lo else "inside"
            assert rows[solve][5].split(":")[0] == side, (name, solve)
    solved, _ = page
    result = solved.results["pose"]
    lo, hi = result.chi2_range
    for chi2, side in ((2.0 * hi, "above"), (0.5 * lo, "below")):
        changed = copy.copy(solved)
        changed.results = {"pose": dataclasses.replace(result, chi2=chi2, status="suspect")}
        parser = _Tables()
        parser.feed(report._chi2(changed))
        (row,) = parser.tables[0][1:]
        assert row[5].split(":")[0] == side and row[6] == "suspect", row


def test_the_index_gives_status_chi2_warnings_date_and_headline(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: index.html's row per problem: its status, each solve's chi2/dof (against
    result.json's chi2 / dof, 3 significant digits) with the range over dof, the number of
    warnings --json prints, result.json's created_utc and the headline."""
    out, printed = bundled_solved
    html = (out / "index.html").read_text(encoding="utf-8")
    parser = _Tables()
    parser.feed(html)
    (table,) = parser.tables
    assert table[0] == ["problem", "kind", "status", "chi2/dof [99.9 % range]", "warnings",
                        "solved (UTC)", "report", "result"]
    rows = {r[0]: r for r in table[1:]}
    assert set(rows) == {p["name"] for p in printed["problems"]}
    for p in printed["problems"]:
        row = rows[p["name"]]
        doc = json.loads((out / p["name"] / "result.json").read_text(encoding="utf-8"))
        assert row[2] == doc["status"] == p["status"]
        assert int(row[4]) == len(p["warnings"])
        assert row[5] == doc["created_utc"]
        assert row[7] == p["headline"]
        cells = [] if row[3] == "-" else row[3].split(", ")
        assert len(cells) == len(doc["solves"]), row
        for text, solve in zip(cells, doc["solves"].values(), strict=True):
            m = re.fullmatch(r"(\S+) \[(\S+)-(\S+)\]", text)
            assert m, text
            dof = solve["degrees_of_freedom"]
            assert float(m[1]) == pytest.approx(solve["chi2"] / dof, rel=5e-3)
            lo, hi = solve["chi2_range"]
            assert float(m[2]) == pytest.approx(lo / dof, abs=0.005 + 1e-9)
            assert float(m[3]) == pytest.approx(hi / dof, abs=0.005 + 1e-9)


def _labels(svg_text: str) -> dict[str, tuple[float, float]]:
    """A frames_view's frame names -> their origins in px (a name is written 5 px right of and
    5 px above its origin)."""
    return {html.unescape(name): (float(x) - 5.0, float(y) + 5.0) for x, y, name in re.findall(
        r'<text x="([-0-9.]+)" y="([-0-9.]+)">(\{\w\})</text>', svg_text)}


def test_the_arm_report_draws_its_frames_and_tool_positions(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the arm report's Frames section, a top (x-y) and a side (x-z) view in {b}:
    {b}, {a}, {e}, {t} drawn, {a} where result.json's T_ba puts it (the drawing's vector
    {b} -> {a} along (x, -y) and (x, -z) of T_ba's translation: both axes have one scale and
    SVG's y points down), and one dot per sample (result.json's sample count)."""
    out, _ = bundled_solved
    page = (out / "arm" / "report.html").read_text(encoding="utf-8")
    doc = json.loads((out / "arm" / "result.json").read_text(encoding="utf-8"))
    section = page[page.index("<h2>Frames</h2>"):page.index("<h2>", page.index(
        "<h2>Frames</h2>") + 1)]
    views = re.findall(r"<svg.*?</svg>", section, re.S)
    assert len(views) == 2 and "top view" in views[0] and "side view" in views[1]
    x, y, z = doc["estimates"]["T_ba"]["xyz"]
    for view, (h, v) in zip(views, ((x, y), (x, z)), strict=True):
        origins = _labels(view)
        assert set(origins) == {"{b}", "{a}", "{e}", "{t}"}
        (bx, by), (ax, ay) = origins["{b}"], origins["{a}"]
        drawn = np.array([ax - bx, -(ay - by)])
        expected = np.array([h, v])
        # the px coordinates are printed to 0.1 px: the direction to 0.15 px over the length
        cos = drawn @ expected / np.linalg.norm(drawn) / np.linalg.norm(expected)
        assert np.arccos(min(cos, 1.0)) < 0.15 / np.linalg.norm(drawn) + 1e-9, (drawn, expected)
        assert len(re.findall(r'<circle [^>]*r="2"', view)) == doc["samples"]["arm"]["count"]


def test_few_residuals_get_a_qq_plot_and_the_heatmap_only_free_components(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the arm's 8 whitened residuals per component are a normal Q-Q plot (8 points
    against the standard normal quantiles), the yaw's 207 drives a histogram; the arm's
    correlation heatmap labels every component of result.json's labels but T_ba.z (set by
    an equality constraint in problems/arm.toml), with its colour scale from -1 to +1."""
    out, _ = bundled_solved
    page = (out / "arm" / "report.html").read_text(encoding="utf-8")
    doc = json.loads((out / "arm" / "result.json").read_text(encoding="utf-8"))
    start = page.index("<h2>Residual distribution</h2>")
    section = page[start:page.index("<h2>", start + 1)]
    views = re.findall(r"<svg.*?</svg>", section, re.S)
    assert len(views) == 6  # x, y, z, rx, ry, rz of the tool term
    for view in views:
        assert "standard normal quantile" in view
        assert len(re.findall(r'<circle [^>]*fill-opacity="0.7"', view)) == 8
    yaw = (out / "base_yaw" / "report.html").read_text(encoding="utf-8")
    start = yaw.index("<h2>Residual distribution</h2>")
    assert "density" in yaw[start:yaw.index("<h2>", start + 1)]
    start = page.index("<h2>Parameter correlation</h2>")
    (heatmap,) = re.findall(r"<svg.*?</svg>", page[start:page.index("<h2>", start + 1)], re.S)
    rows = re.findall(r'<text x="[0-9.]+" y="[0-9.]+" text-anchor="end">([^<]+)</text>',
                      heatmap)
    labels = doc["solves"]["arm"]["labels"]
    assert rows == [label for label in labels if label != "T_ba.z"]
    assert ">+1</text>" in heatmap and ">-1</text>" in heatmap


def test_the_base_reports_draw_the_rotation_circle_on_the_fitted_centre(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the base and base_centre reports draw, from above in {w}, the circle the
    model's origin turned on: its centre at result.json's r_w_bw and its radius |r_v_bv|
    (x, y), both read back through the axis ticks' scale (px per m), and each still heading's
    origin on it (the fit's residuals are ~0.02 mm, far below a px)."""
    out, _ = bundled_solved
    for name in ("base", "base_centre"):
        page = (out / name / "report.html").read_text(encoding="utf-8")
        doc = json.loads((out / name / "result.json").read_text(encoding="utf-8"))
        start = page.index("<h2>Frames</h2>")
        (view,) = re.findall(r"<svg.*?</svg>", page[start:page.index("<h2>", start + 1)],
                             re.S)
        row = report.svg.HEIGHT - report.svg.BOTTOM + 14  # the x axis's tick labels
        ticks = [(float(px), float(v)) for px, v in re.findall(
            rf'<text x="([0-9.]+)" y="{row}" text-anchor="middle">([-0-9.]+)</text>', view)]
        (p0, v0), (p1, v1) = ticks[0], ticks[-1]
        scale = (p1 - p0) / (v1 - v0)  # px per m
        (cx, cy, r), = [tuple(map(float, m)) for m in re.findall(
            r'<circle cx="([0-9.]+)" cy="([0-9.]+)" r="([0-9.]+)" fill="none"', view)]
        centre = doc["estimates"]["r_w_bw"]["value"]
        r_v_bv = doc["estimates"]["r_v_bv"]["value"]
        px = 0.1  # coordinates are printed to 0.1 px
        assert v0 + (cx - p0) / scale == pytest.approx(centre["x"], abs=2 * px / scale)
        assert r == pytest.approx(np.hypot(r_v_bv["x"], r_v_bv["y"]) * scale, abs=2 * px)
        dots = [(float(x), float(y)) for x, y in re.findall(
            r'<circle cx="([0-9.]+)" cy="([0-9.]+)" r="2"', view)]
        assert len(dots) == doc["samples"]["rotation"]["count"]
        for x, y in dots:
            assert np.hypot(x - cx, y - cy) == pytest.approx(r, abs=3 * px)


def test_the_yaw_report_draws_the_base_heading_along_its_drives(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """Issue 30: the base_yaw report draws, from above, {v}'s origin along the drives and
    the base's x axis through the calibrated yaw: the axis runs along the drives' principal
    direction (numpy's SVD of the dots) to the rounding of the printed px (0.05 px per
    coordinate over the axis's length); without the yaw (C_wv for C_wb) it would be
    theta_vb (-2 deg) off."""
    out, _ = bundled_solved
    page = (out / "base_yaw" / "report.html").read_text(encoding="utf-8")
    doc = json.loads((out / "base_yaw" / "result.json").read_text(encoding="utf-8"))
    start = page.index("<h2>Frames</h2>")
    (view,) = re.findall(r"<svg.*?</svg>", page[start:page.index("<h2>", start + 1)], re.S)
    x1, y1, x2, y2 = map(float, re.search(
        r'<line x1="([-0-9.]+)" y1="([-0-9.]+)" x2="([-0-9.]+)" y2="([-0-9.]+)" '
        r'stroke="#d62728" stroke-width="2"', view).groups())  # {b}'s x axis (red)
    axis = np.array([x2 - x1, y2 - y1])
    dots = np.array([(float(x), float(y)) for x, y in re.findall(
        r'<circle cx="([-0-9.]+)" cy="([-0-9.]+)" r="2"', view)])
    direction = np.linalg.svd(dots - dots.mean(axis=0))[2][0]
    length = np.linalg.norm(axis)
    angle = np.arccos(min(1.0, abs(axis @ direction) / length))
    span = np.linalg.norm(np.ptp(dots, axis=0))
    bound = 2 * np.hypot(0.05, 0.05) / length + 2 * np.hypot(0.05, 0.05) / span
    assert angle < bound, (np.degrees(angle), np.degrees(bound))
    assert abs(doc["estimates"]["theta_vb"]["value"]) > 5 * bound  # the test can tell


ARM_SECTIONS = ["Calibration", "Frames", "Estimates", "Fit quality (chi2 test)",
                "Residuals per sample", "Residual distribution", "Held-out validation",
                "Parameter correlation", "Identifiability and warnings", "Against the truth"]


def test_the_arm_report_s_sections_notes_and_validation_table(
        bundled_solved: tuple[Path, dict[str, Any]]) -> None:
    """The bundled arm's report: its sections in order, the residuals' note, the held-out
    table's columns, a ratio of 2 or less unmarked and one above marked "(> 2)"; the index's
    title. Every report has the identifiability section."""
    out, _ = bundled_solved
    arm = (out / "arm" / "report.html").read_text(encoding="utf-8")
    assert re.findall(r"<h2>([^<]*)</h2>", arm) == ARM_SECTIONS
    assert ('<p class="note">Whitened residuals (residual / noise sigma) after the solve; with '
            "the right noise model") in arm
    table = re.search(r"Held-out validation</h2>\s*(<table>.*?</table>)", arm, re.S)
    assert table, "no held-out table"
    header, *rows = re.findall(r"<tr>(.*?)</tr>", table.group(1))
    assert re.findall(r"<th[^>]*>([^<]*)</th>", header) == [
        "solve", "method", "quantity", "held-out RMS", "predicted RMS", "ratio",
        "predicted, noise rescaled by chi2/dof"]
    for row in rows:
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
        held_out, predicted, ratio = float(cells[3]), float(cells[4]), cells[5]
        value = float(ratio.split()[0])
        assert value == pytest.approx(held_out / predicted, rel=0.01)
        assert ("(&gt; 2)" in ratio or "(> 2)" in ratio) == (value > 2.0), row
    index = (out / "index.html").read_text(encoding="utf-8")
    assert "<h1>casadi_calib results</h1>" in index
    for page_path in sorted(out.glob("*/report.html")):
        assert "<h2>Identifiability and warnings</h2>" in page_path.read_text(encoding="utf-8")

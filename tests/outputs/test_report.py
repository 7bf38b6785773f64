"""report.html (outputs/report.py): the numbers it prints, parsed from the page, against the
result they come from converted by hand (m -> mm x 1e3, rad -> deg x 180 / pi, roll-pitch-yaw
by scipy), to the digits printed: 6 significant for an estimate, 3 for its sigma and an error."""

from __future__ import annotations

import json
import re
import warnings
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

"""The report's figures (outputs/svg.py), parsed as XML: every mark inside the axes box, the
legend beside it, integer ticks on sample axes, one error band per sample, the Q-Q plot's
points at scipy's normal quantiles, the heat map's labels, values and scale, and the frames
view drawn to one scale."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy import stats

from casadi_calib import lie
from casadi_calib.outputs import svg

NS = "{http://www.w3.org/2000/svg}"
BOX = (svg.LEFT, svg.WIDTH - svg.RIGHT, svg.TOP, svg.HEIGHT - svg.BOTTOM)


def parse(text: str) -> ET.Element:
    return ET.fromstring(text)


def circles(root: ET.Element) -> list[tuple[float, float, float]]:
    return [(float(c.get("cx", "nan")), float(c.get("cy", "nan")), float(c.get("r", "nan")))
            for c in root.iter(f"{NS}circle")]


def inside_box(x: float, y: float, r: float) -> bool:
    x0, x1, y0, y1 = BOX
    return x0 <= x - r and x + r <= x1 and y0 <= y - r and y + r <= y1


def tick_labels(root: ET.Element, y: float) -> list[str]:
    return [t.text or "" for t in root.iter(f"{NS}text") if t.get("y") == f"{y}"]


def test_scatter_keeps_every_point_in_the_box_and_the_legend_beside_it() -> None:
    x = np.arange(9.0)
    y = np.array([0.0, 1.0, 5.0, -3.0, 2.0, 8.0, 1.0, 0.5, 7.9])
    band = (x, y - 1.0, y + np.linspace(0.5, 2.0, 9), "1-sigma band")
    root = parse(svg.scatter([("after", x, y)], "t", "sample", "mm", band=band))
    marks = circles(root)
    assert len(marks) == 9 and all(inside_box(*m) for m in marks)
    legend = [t for t in root.iter(f"{NS}text") if (t.text or "") in ("after", "1-sigma band")]
    assert len(legend) == 2 and all(float(t.get("x", "0")) > BOX[1] for t in legend)
    # sample indices: integer ticks only
    ticks = tick_labels(root, svg.HEIGHT - svg.BOTTOM + 14)
    assert ticks and all(float(t) == int(float(t)) for t in ticks), ticks


def test_the_band_is_one_bar_per_sample_as_tall_as_its_interval() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0])
    lo, hi = np.array([-1.0, -2.0, -0.5, np.nan]), np.array([1.0, 2.0, 0.5, 1.0])
    root = parse(svg.scatter([("after", x, np.zeros(4))], "t", "sample", "mm",
                             band=(x, lo, hi, "band")))
    bars = [r for r in root.iter(f"{NS}rect") if r.get("fill") == "#2ca02c"]
    assert len(bars) == 3  # the sample without a lower bound draws none
    heights = np.array([float(r.get("height", "nan")) for r in bars])
    np.testing.assert_allclose(heights / heights[0], (hi - lo)[:3] / (hi - lo)[0], rtol=2e-2)
    assert not list(root.iter(f"{NS}polygon"))  # no filled curve joining separate samples


@pytest.mark.parametrize("n", [8, 40])
def test_qq_points_sit_at_the_normal_quantiles(n: int) -> None:
    rng = np.random.default_rng(5)
    v = rng.normal(size=n) * 1.7 + 0.3
    root = parse(svg.qq(v, "t"))
    points = [(x, y) for x, y, r in circles(root)]
    assert len(points) == n and all(inside_box(x, y, svg.RADIUS) for x, y in points)
    px, py = np.array(points).T
    q = stats.norm.ppf((np.arange(n) + 0.5) / n)
    # the pixels are an affine map of (quantile, sorted value), to the 0.05 px of the text
    for pixels, expected in ((px, q), (py, np.sort(v))):
        A = np.column_stack([expected, np.ones(n)])
        fit, *_ = np.linalg.lstsq(A, pixels, rcond=None)
        assert np.max(np.abs(A @ fit - pixels)) < 0.06


def test_heatmap_labels_rows_and_columns_writes_values_and_a_scale() -> None:
    labels = ["T_ba.x", "T_ba.y", "T_et.rz"]
    R = np.array([[1.0, -0.5, 0.25], [-0.5, 1.0, np.nan], [0.25, np.nan, 1.0]])
    root = parse(svg.heatmap(labels, R, "correlation"))
    texts = [t.text or "" for t in root.iter(f"{NS}text")]
    for label in labels:
        assert texts.count(label) == 2  # the row's and the column's
    values = [t for t in root.iter(f"{NS}text") if (t.text or "").startswith(("+", "-"))
              and "." in (t.text or "")]
    assert sorted(t.text or "" for t in values) == sorted(
        f"{v:+.2f}" for v in R.ravel() if np.isfinite(v))
    assert all(float(t.get("font-size", "0")) >= 10 for t in values)
    assert {"+1", "+0", "-1"} <= set(texts)  # the colour scale's ends and middle
    w = float(root.get("width", "0"))
    assert all(float(r.get("x", "0")) + float(r.get("width", "0")) <= w
               for r in root.iter(f"{NS}rect"))


def test_frames_view_draws_to_one_scale_and_turns_with_the_frame() -> None:
    T_wb = np.eye(4)
    T_wa = lie.transform(lie.rpy_to_rotation(np.array([0.0, 0.0, np.pi / 2])),
                         np.array([0.4, 0.0, 0.3]))
    T_wt = lie.transform(np.eye(3), np.array([0.4, 0.3, 0.8]))
    text = svg.frames_view([("{b}", T_wb), ("{a}", T_wa), ("{t}", T_wt)], "plan", "xy",
                           points=[("tool", np.array([[0.4, 0.3, 0.8], [0.5, 0.2, 0.8]]))],
                           axis_length=0.1)
    root = parse(text)
    origin = {t.text: (float(t.get("x", "nan")) - 5, float(t.get("y", "nan")) + 5)
              for t in root.iter(f"{NS}text") if t.text in ("{b}", "{a}", "{t}")}
    (bx, by), (ax_, ay), (tx, ty) = origin["{b}"], origin["{a}"], origin["{t}"]
    scale_x = (ax_ - bx) / 0.4  # px per m along x
    scale_y = (ay - ty) / 0.3  # px per m along y (up on the page)
    assert scale_x > 0 and scale_y == pytest.approx(scale_x, rel=2e-3)
    assert by == pytest.approx(ay, abs=0.1) and tx == pytest.approx(ax_, abs=0.1)
    # {a} is turned 90 deg about z: its x axis (red) points up the page, 0.1 m long
    red = [ln for ln in root.iter(f"{NS}line") if ln.get("stroke") == svg.AXIS_COLORS[0]]
    a_red = min(red, key=lambda ln: abs(float(ln.get("x1", "0")) - ax_)
                + abs(float(ln.get("y1", "0")) - ay))
    dx = float(a_red.get("x2", "0")) - float(a_red.get("x1", "0"))
    dy = float(a_red.get("y2", "0")) - float(a_red.get("y1", "0"))
    assert abs(dx) < 0.2 and dy == pytest.approx(-0.1 * scale_x, rel=2e-2)
    assert all(inside_box(x, y, r) for x, y, r in circles(root))

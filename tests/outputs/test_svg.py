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


PLOT_W, PLOT_H = svg.WIDTH - svg.LEFT - svg.RIGHT, svg.HEIGHT - svg.TOP - svg.BOTTOM


def _px(x: float, x0: float, x1: float) -> float:
    return svg.LEFT + (x - x0) / (x1 - x0) * PLOT_W


def _py(y: float, y0: float, y1: float) -> float:
    return svg.HEIGHT - svg.BOTTOM - (y - y0) / (y1 - y0) * PLOT_H


def test_a_histogram_s_bars_are_the_density_of_its_bins() -> None:
    """16 values 0, 0.1, ..., 1.5: 2 sqrt(16) = 8 bins over the span widened by 2 % (-0.03 to
    1.53), each bar's height its count / (16 width), the axis to 1.1 times the tallest; with a
    density, the span takes in [-3, 3] and the curve is 121 points of it."""
    v = np.arange(16) * 0.1
    root = parse(svg.histogram(np.r_[v, np.nan], "t", "x"))
    lo, hi = -0.03, 1.53
    width = (hi - lo) / 8
    counts = [sum(lo + k * width <= x < lo + (k + 1) * width for x in v) for k in range(8)]
    assert sum(counts) == 16
    dens = np.array(counts) / 16 / width
    bars = [r for r in root.iter(f"{NS}rect") if r.get("fill-opacity") == "0.7"]
    assert len(bars) == 8
    x = [float(r.get("x", "nan")) for r in bars]
    np.testing.assert_allclose(x, [_px(lo + k * width, lo, hi) for k in range(8)], atol=0.051)
    heights = [float(r.get("height", "nan")) for r in bars]
    np.testing.assert_allclose(heights, dens / (1.1 * dens.max()) * PLOT_H, atol=0.11)
    assert "16 samples" in [t.text for t in root.iter(f"{NS}text")]
    assert not list(root.iter(f"{NS}polyline"))
    normal = parse(svg.histogram(v - 0.75, "t", "x", stats.norm.pdf, "N(0, 1)"))
    (line,) = normal.iter(f"{NS}polyline")
    points = [tuple(map(float, p.split(","))) for p in line.get("points", "").split()]
    assert len(points) == 121
    lo, hi = -3.12, 3.12  # [-3, 3] widened by 2 % of its 6
    xs = np.linspace(lo, hi, 121)
    np.testing.assert_allclose([p[0] for p in points], [_px(t, lo, hi) for t in xs], atol=0.051)
    assert "N(0, 1)" in [t.text for t in normal.iter(f"{NS}text")]


def test_error_bars_sit_side_by_side_in_their_category() -> None:
    """Three categories, two series: x = i - 0.3 + 0.3 (j + 0.5) on the axis -0.5 .. 2.5; the
    y axis spans every y +- sigma and +-limit, widened by 8 %; the limits' dashes 0.8 wide."""
    y1, e1 = np.array([1.0, -2.0, 0.5]), np.array([0.5, 1.0, 0.25])
    y2, e2 = np.array([0.0, 1.0, np.nan]), np.array([1.0, 0.5, 1.0])
    limits = np.array([4.0, 3.0, np.inf])
    root = parse(svg.errorbars(["tx", "ty", "r<z"], [("old", y1, e1), ("new", y2, e2)], "t",
                               "mm", limits=limits))
    texts = {t.text: t for t in root.iter(f"{NS}text")}
    for i, label in enumerate(["tx", "ty", "r<z"]):
        assert float(texts[label].get("x", "nan")) == pytest.approx(_px(i, -0.5, 2.5), abs=0.051)
    span = 8.0  # -4 .. 4, the first limit
    y0, y1_ = -4.0 - 0.08 * span, 4.0 + 0.08 * span
    dots = [(x, y) for x, y, _ in circles(root)]
    want = [(_px(i - 0.3 + 0.3 * (j + 0.5), -0.5, 2.5), _py(y[i], y0, y1_))
            for j, y in enumerate((y1, y2)) for i in range(3) if np.isfinite(y[i])]
    np.testing.assert_allclose(dots, want, atol=0.051)
    dashes = [(float(d.get("x1", "nan")), float(d.get("x2", "nan")), float(d.get("y1", "nan")))
              for d in root.iter(f"{NS}line") if d.get("stroke-dasharray")]
    np.testing.assert_allclose(dashes, [
        (_px(i - 0.4, -0.5, 2.5), _px(i + 0.4, -0.5, 2.5), _py(s * lim, y0, y1_))
        for i, lim in enumerate(limits[:2]) for s in (-1.0, 1.0)], atol=0.051)


def test_ticks_and_a_degenerate_axis() -> None:
    """Round ticks upward from the first multiple of the step; an axis of zero width is
    centred on its value (+-0.5 in x, +-1 in y); the legend starts 8 px right of the box."""
    assert svg._ticks(0.05, 1.0) == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    ax = svg._Axes((2.0, 2.0), (3.0, 3.0), "t", "x", "y")
    assert (ax.x0, ax.x1, ax.y0, ax.y1) == (1.5, 2.5, 2.0, 4.0)
    ax.legend([("a", "#000")])
    (rect,) = [p for p in ax.parts if 'fill="#000"' in p]
    assert f'x="{svg.WIDTH - svg.RIGHT + 8}"' in rect


def test_a_dashed_level_without_a_band_and_the_q_q_legend() -> None:
    """Values 1, 2, 3 and the level 5 with 0: the y axis -0.4 .. 5.4 (8 % of 5 each side)."""
    root = parse(svg.scatter([("a", np.arange(3.0), np.array([1.0, 2.0, 3.0]))], "t", "x",
                             "mm", hline=(5.0, "limit")))
    (dash,) = [d for d in root.iter(f"{NS}line") if d.get("stroke-dasharray") == "5,3"]
    assert float(dash.get("y1", "nan")) == pytest.approx(_py(5.0, -0.4, 5.4), abs=0.051)
    qq = parse(svg.qq(np.array([-1.0, 0.0, 2.0]), "t"))
    legend = [r.get("fill") for r in qq.iter(f"{NS}rect") if r.get("width") == "10"]
    assert legend == [svg.COLORS[0], svg.COLORS[1]]
    assert {c.get("fill") for c in qq.iter(f"{NS}circle")} == {svg.COLORS[0]}


def test_a_circle_in_the_frames_view_is_drawn_to_the_frames_scale() -> None:
    """Frames 1 m apart along x and a ring of 0.25 m radius: its radius in px is a quarter of
    the origins' distance in px."""
    far = np.eye(4)
    far[0, 3] = 1.0
    root = parse(svg.frames_view([("{a}", np.eye(4)), ("{b}", far)], "t",
                                 circles=[("ring", np.array([0.5, 0.0, 0.0]), 0.25)]))
    origins = [(x, y) for x, y, r in circles(root) if r == svg.RADIUS]
    ring = [r for x, y, r in circles(root) if r != svg.RADIUS]
    assert len(origins) == 2 and len(ring) == 1
    distance = abs(origins[1][0] - origins[0][0])
    assert ring[0] == pytest.approx(0.25 * distance, abs=0.1)

"""Small SVG figures written by hand: per-sample points with error bands, histogram with a
density, normal Q-Q plot, error bars per category, heat map with its colour scale, and a plan
or side view of frames and points. No plotting library: a report of a batch of 100 problems
must cost little next to the solves (``benchmarks/bench_report.py``; matplotlib alone takes
longer to import than a report takes to write), and the text is the same on every machine.

Every function returns one ``<svg>`` element (a string). The plots are ``WIDTH`` x ``HEIGHT``
pixels: the axes box, then the legend in its own column on the right, so that it never covers
a point; every mark lies inside the axes box (values are padded by more than a marker's
radius), and an axis of sample indices has integer ticks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from html import escape
from statistics import NormalDist

import numpy as np

WIDTH, HEIGHT = 640, 260
LEFT, RIGHT, TOP, BOTTOM = 62, 140, 26, 40
"""The axes box: ``LEFT..WIDTH - RIGHT`` by ``TOP..HEIGHT - BOTTOM``; the legend right of it."""
RADIUS = 3.0
"""A point's radius (px)."""
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _ticks(lo: float, hi: float, n: int = 5, integer: bool = False) -> list[float]:
    """At most about ``n`` round ticks (1, 2 or 5 times a power of ten) in ``[lo, hi]``; with
    ``integer`` the step is a whole number (sample indices)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    step = 10 ** math.floor(math.log10((hi - lo) / n))
    if integer:
        step = max(step, 1.0)
    for m in (1, 2, 5, 10):
        if (hi - lo) / (step * m) <= n:
            step *= m
            break
    start = math.ceil(lo / step) * step
    return [start + k * step for k in range(int((hi - start) / step + 1e-9) + 1)]


class _Axes:
    def __init__(self, x: tuple[float, float], y: tuple[float, float], title: str,
                 xlabel: str, ylabel: str, integer_x: bool = False) -> None:
        self.x0, self.x1 = x if x[1] > x[0] else (x[0] - 0.5, x[0] + 0.5)
        self.y0, self.y1 = y if y[1] > y[0] else (y[0] - 1.0, y[0] + 1.0)
        self.parts = [
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
            f'viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="11">',
            f"<title>{escape(title)}</title>",
            f'<text x="{WIDTH / 2}" y="15" text-anchor="middle" font-size="12">'
            f"{escape(title)}</text>",
            f'<rect x="{LEFT}" y="{TOP}" width="{WIDTH - LEFT - RIGHT}" '
            f'height="{HEIGHT - TOP - BOTTOM}" fill="none" stroke="#444"/>',
            f'<text x="{WIDTH / 2}" y="{HEIGHT - 6}" text-anchor="middle">{escape(xlabel)}</text>',
            f'<text x="12" y="{HEIGHT / 2}" text-anchor="middle" '
            f'transform="rotate(-90 12 {HEIGHT / 2})">{escape(ylabel)}</text>',
        ]
        for t in _ticks(self.x0, self.x1, integer=integer_x):
            px = self.px(t)
            self.parts.append(f'<text x="{px:.1f}" y="{HEIGHT - BOTTOM + 14}" '
                              f'text-anchor="middle">{_fmt(t)}</text>')
        for t in _ticks(self.y0, self.y1):
            py = self.py(t)
            self.parts.append(f'<line x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{py:.1f}" '
                              f'y2="{py:.1f}" stroke="#ddd"/>')
            self.parts.append(f'<text x="{LEFT - 4}" y="{py + 4:.1f}" text-anchor="end">'
                              f"{_fmt(t)}</text>")

    def px(self, x: float) -> float:
        return LEFT + (x - self.x0) / (self.x1 - self.x0) * (WIDTH - LEFT - RIGHT)

    def py(self, y: float) -> float:
        y = min(max(y, self.y0), self.y1)
        return HEIGHT - BOTTOM - (y - self.y0) / (self.y1 - self.y0) * (HEIGHT - TOP - BOTTOM)

    def legend(self, labels: Sequence[tuple[str, str]]) -> None:
        """One line per (label, colour) in the column right of the axes box; a label longer
        than the column is cut with an ellipsis (the whole of it in the tooltip)."""
        x = WIDTH - RIGHT + 8
        width = int((RIGHT - 26) / 6.2)
        for k, (label, color) in enumerate(labels):
            y = TOP + 12 + 14 * k
            short = label if len(label) <= width else label[: width - 1] + "\u2026"
            self.parts.append(f'<rect x="{x}" y="{y - 8}" width="10" height="8" '
                              f'fill="{color}"/>')
            self.parts.append(f'<text x="{x + 14}" y="{y}">{escape(short)}'
                              f"<title>{escape(label)}</title></text>")

    def done(self) -> str:
        return "\n".join([*self.parts, "</svg>"])


def _range(values: Sequence[np.ndarray], pad: float = 0.08) -> tuple[float, float]:
    """The values' span widened by ``pad`` of it on each side (8 % of the 194 px box is 15 px,
    more than a point's radius: no mark touches the box)."""
    finite = np.concatenate([np.asarray(v, float).ravel() for v in values] or [np.zeros(1)])
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    span = hi - lo or max(abs(hi), 1e-12)
    return lo - pad * span, hi + pad * span


def scatter(
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    title: str,
    xlabel: str,
    ylabel: str,
    band: tuple[np.ndarray, np.ndarray, np.ndarray, str] | None = None,
    hline: tuple[float, str] | None = None,
    integer_x: bool = True,
) -> str:
    """Points (label, x, y) per series; ``band`` (x, lower, upper, label) drawn as a shaded bar
    from lower to upper at each of its x (one per sample: the samples are separate, a filled
    curve would join them); ``hline`` (y, label) a dashed line; ``integer_x``: x is a sample
    index (integer ticks)."""
    ys = [s[2] for s in series]
    if band is not None:
        ys += [band[1], band[2]]
    if hline is not None:
        ys.append(np.array([hline[0], 0.0]))
    xs = [s[1] for s in series] + ([band[0]] if band is not None else [])
    ax = _Axes(_range(xs, 0.04), _range(ys), title, xlabel, ylabel, integer_x=integer_x)
    labels = []
    if band is not None:
        bx, lo, hi = (np.asarray(v, float) for v in band[:3])
        label = band[3]
        finite = np.sort(bx[np.isfinite(bx)])
        gaps = np.diff(finite)
        step = float(gaps[gaps > 0].min()) if (gaps > 0).any() else 1.0
        half = max(1.0, min(5.0, 0.35 * abs(ax.px(step) - ax.px(0.0))))
        for x, y0, y1 in zip(bx, lo, hi, strict=True):
            if not (math.isfinite(x) and math.isfinite(y0) and math.isfinite(y1)):
                continue
            top, bottom = ax.py(max(y0, y1)), ax.py(min(y0, y1))
            ax.parts.append(f'<rect x="{ax.px(x) - half:.1f}" y="{top:.1f}" '
                            f'width="{2 * half:.1f}" height="{bottom - top:.1f}" '
                            'fill="#2ca02c" fill-opacity="0.25" stroke="none"/>')
        labels.append((label, "#9fd49f"))
    if hline is not None:
        py = ax.py(hline[0])
        ax.parts.append(f'<line x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{py:.1f}" y2="{py:.1f}" '
                        'stroke="#2ca02c" stroke-dasharray="5,3"/>')
        labels.append((hline[1], "#2ca02c"))
    for k, (label, x, y) in enumerate(series):
        color = COLORS[k % len(COLORS)]
        for xi, yi in zip(np.asarray(x, float), np.asarray(y, float), strict=True):
            if math.isfinite(xi) and math.isfinite(yi):
                ax.parts.append(f'<circle cx="{ax.px(xi):.1f}" cy="{ax.py(yi):.1f}" '
                                f'r="{RADIUS:g}" fill="{color}"/>')
        labels.append((label, color))
    ax.legend(labels)
    return ax.done()


def qq(values: np.ndarray, title: str, ylabel: str = "whitened residual") -> str:
    """Normal Q-Q plot: the sorted ``values`` (whitened residuals: N(0, 1) when the noise model
    holds) against the standard normal quantiles ``Phi^-1((i - 1/2) / n)``, i = 1..n, with the
    line y = x. Points off the line at the ends are heavy tails (outliers); a slope above 1 is
    noise larger than modelled."""
    v = np.sort(np.asarray(values, float)[np.isfinite(np.asarray(values, float))])
    n = len(v)
    normal = NormalDist()
    q = np.array([normal.inv_cdf((i + 0.5) / n) for i in range(n)]) if n else np.zeros(0)
    span = _range([q, v, np.array([-2.0, 2.0])])
    ax = _Axes(span, span, title, "standard normal quantile", ylabel)
    x0, x1 = max(ax.x0, ax.y0), min(ax.x1, ax.y1)
    ax.parts.append(f'<line x1="{ax.px(x0):.1f}" y1="{ax.py(x0):.1f}" x2="{ax.px(x1):.1f}" '
                    f'y2="{ax.py(x1):.1f}" stroke="{COLORS[1]}" stroke-dasharray="5,3"/>')
    for qi, vi in zip(q, v, strict=True):
        ax.parts.append(f'<circle cx="{ax.px(qi):.1f}" cy="{ax.py(vi):.1f}" r="{RADIUS:g}" '
                        f'fill="{COLORS[0]}" fill-opacity="0.7"/>')
    ax.legend([(f"{n} residuals", COLORS[0]), ("y = x: N(0, 1)", COLORS[1])])
    return ax.done()


def histogram(values: np.ndarray, title: str, xlabel: str,
              density: Callable[[np.ndarray], np.ndarray] | None = None,
              density_label: str = "") -> str:
    """A histogram of ``values`` normalised as a density, with ``density`` drawn over it."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    lo, hi = _range([v, np.array([-3.0, 3.0])] if density is not None else [v], 0.02)
    bins = max(5, min(25, int(np.sqrt(max(len(v), 1))) * 2))
    counts, edges = np.histogram(v, bins=bins, range=(lo, hi))
    width = edges[1] - edges[0]
    dens = counts / max(len(v), 1) / width
    xs = np.linspace(lo, hi, 121)
    curve = density(xs) if density is not None else np.zeros(1)
    ax = _Axes((lo, hi), (0.0, float(max(dens.max(initial=0), curve.max(initial=0))) * 1.1),
               title, xlabel, "density")
    for c, e in zip(dens, edges[:-1], strict=True):
        x0, x1 = ax.px(e), ax.px(e + width)
        ax.parts.append(f'<rect x="{x0:.1f}" y="{ax.py(c):.1f}" width="{x1 - x0 - 1:.1f}" '
                        f'height="{ax.py(0) - ax.py(c):.1f}" fill="{COLORS[0]}" '
                        'fill-opacity="0.7"/>')
    labels = [(f"{len(v)} samples", COLORS[0])]
    if density is not None:
        pts = " ".join(f"{ax.px(x):.1f},{ax.py(y):.1f}" for x, y in zip(xs, curve, strict=True))
        ax.parts.append(f'<polyline points="{pts}" fill="none" stroke="{COLORS[1]}" '
                        'stroke-width="1.5"/>')
        labels.append((density_label, COLORS[1]))
    ax.legend(labels)
    return ax.done()


def _color(v: float) -> str:
    """White at 0, red towards +1, blue towards -1; grey where undefined."""
    if not math.isfinite(v):
        return "#ccc"
    a = min(abs(v), 1.0)
    fade = round(255 * (1 - a))
    return f"rgb(255,{fade},{fade})" if v > 0 else f"rgb({fade},{fade},255)"


def heatmap(labels: Sequence[str], matrix: np.ndarray, title: str) -> str:
    """A correlation matrix in [-1, 1] (blue negative, red positive; grey: undefined), its
    labels on the rows and, turned, over the columns, each cell's value written in it (10 px)
    when the cells are large enough and in its tooltip always, and the colour scale beside it."""
    n = len(labels)
    cell = max(26.0, min(40.0, 420.0 / max(n, 1)))
    size = cell * n
    longest = max((len(label) for label in labels), default=1)
    left = 12 + 6.2 * longest
    top = 30 + 6.2 * longest * 0.75
    scale_x = left + size + 24
    w, h = scale_x + 60, top + max(size, 120) + 16
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0f}" height="{h:.0f}" '
             f'viewBox="0 0 {w:.0f} {h:.0f}" font-family="sans-serif" font-size="10">',
             f"<title>{escape(title)}</title>",
             f'<text x="{w / 2:.1f}" y="14" text-anchor="middle" font-size="12">'
             f"{escape(title)}</text>"]
    for i in range(n):
        parts.append(f'<text x="{left - 4:.1f}" y="{top + (i + 0.6) * cell:.1f}" '
                     f'text-anchor="end">{escape(labels[i])}</text>')
        cx, cy = left + (i + 0.5) * cell, top - 4
        parts.append(f'<text x="{cx:.1f}" y="{cy:.1f}" text-anchor="start" '
                     f'transform="rotate(-45 {cx:.1f} {cy:.1f})">{escape(labels[i])}</text>')
        for j in range(n):
            v = float(matrix[i, j])
            parts.append(f'<rect x="{left + j * cell:.1f}" y="{top + i * cell:.1f}" '
                         f'width="{cell:.1f}" height="{cell:.1f}" fill="{_color(v)}" '
                         f'stroke="#fff"><title>{escape(labels[i])} / {escape(labels[j])}: '
                         f"{v:+.3f}</title></rect>")
            if math.isfinite(v):
                parts.append(f'<text x="{left + (j + 0.5) * cell:.1f}" '
                             f'y="{top + (i + 0.5) * cell + 3.5:.1f}" text-anchor="middle" '
                             f'font-size="10">{v:+.2f}</text>')
    steps = 20
    bar = max(size, 120) / steps
    for k in range(steps):
        v = 1.0 - 2.0 * (k + 0.5) / steps
        parts.append(f'<rect x="{scale_x:.1f}" y="{top + k * bar:.1f}" width="12" '
                     f'height="{bar + 0.5:.1f}" fill="{_color(v)}"/>')
    for v, y in ((1.0, top), (0.0, top + 10 * bar), (-1.0, top + steps * bar)):
        parts.append(f'<text x="{scale_x + 16:.1f}" y="{y + 3.5:.1f}">{v:+.0f}</text>')
    parts.append("</svg>")
    return "\n".join(parts)


def errorbars(
    labels: Sequence[str],
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    title: str,
    ylabel: str,
    limits: np.ndarray | None = None,
    limits_label: str = "threshold",
) -> str:
    """Per category of ``labels`` a point with a +-1-sigma bar for each series (label, y,
    sigma), side by side; ``limits`` (per category, >= 0) drawn as dashed marks at +-limit."""
    k = len(labels)
    ys = [np.asarray(y, float) + s * np.nan_to_num(np.asarray(e, float))
          for _, y, e in series for s in (-1.0, 1.0)]
    if limits is not None:
        ys += [np.asarray(limits, float), -np.asarray(limits, float)]
    ax = _Axes((-0.5, k - 0.5), _range(ys), title, "", ylabel)
    tick = f'y="{HEIGHT - BOTTOM + 14}" text-anchor="middle">'
    ax.parts = [p for p in ax.parts if tick not in p]  # categories, not numbers, on x
    for i, label in enumerate(labels):
        ax.parts.append(f'<text x="{ax.px(i):.1f}" y="{HEIGHT - BOTTOM + 14}" '
                        f'text-anchor="middle">{escape(label)}</text>')
    legend = []
    width = 0.6 / max(len(series), 1)
    for j, (label, y, e) in enumerate(series):
        color = COLORS[j % len(COLORS)]
        for i, (yi, ei) in enumerate(zip(np.asarray(y, float), np.asarray(e, float),
                                         strict=True)):
            if not math.isfinite(yi):
                continue
            x = ax.px(i - 0.3 + width * (j + 0.5))
            if math.isfinite(ei):
                ax.parts.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{ax.py(yi - ei):.1f}" '
                                f'y2="{ax.py(yi + ei):.1f}" stroke="{color}" stroke-width="2"/>')
            ax.parts.append(f'<circle cx="{x:.1f}" cy="{ax.py(yi):.1f}" r="3" fill="{color}"/>')
        legend.append((label, color))
    if limits is not None:
        for i, lim in enumerate(np.asarray(limits, float)):
            if not math.isfinite(lim):
                continue
            for s in (-1.0, 1.0):
                py = ax.py(s * lim)
                ax.parts.append(f'<line x1="{ax.px(i - 0.4):.1f}" x2="{ax.px(i + 0.4):.1f}" '
                                f'y1="{py:.1f}" y2="{py:.1f}" stroke="#d62728" '
                                'stroke-dasharray="4,3"/>')
        legend.append((limits_label, "#d62728"))
    ax.legend(legend)
    return ax.done()


PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
"""A view's horizontal and vertical world axes: ``"xy"`` from above, ``"xz"`` from the side."""
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")
"""A frame's x, y, z axes: red, green, blue (as RViz draws them)."""


def frames_view(
    frames: Sequence[tuple[str, np.ndarray]],
    title: str,
    plane: str = "xy",
    points: Sequence[tuple[str, np.ndarray]] = (),
    circles: Sequence[tuple[str, np.ndarray, float]] = (),
    axis_length: float | None = None,
) -> str:
    """A plan (``plane="xy"``) or side view (``"xz"``) of ``frames`` (name, T_wf: the frame's
    4x4 pose in the drawing's frame, m), each drawn as its origin, its x/y/z axes projected
    (``axis_length`` m long, default 12 % of the drawing's span; red, green, blue) and its name;
    ``points`` (label, an (N, 3) array of positions, m) as dots; ``circles`` (label, centre (3),
    radius, m) in the view's plane. Both axes have the same scale (mm), so angles and lengths
    read true."""
    h_axis, v_axis = PLANES[plane]
    names = "xyz"
    origins = [np.asarray(T, float)[:3, 3] for _, T in frames]
    clouds = [np.asarray(p, float).reshape(-1, 3) for _, p in points]
    rings = [(np.asarray(c, float).ravel(), float(r)) for _, c, r in circles]
    xs = [o[h_axis] for o in origins] + [c[h_axis] + s * r for c, r in rings for s in (-1, 1)]
    ys = [o[v_axis] for o in origins] + [c[v_axis] + s * r for c, r in rings for s in (-1, 1)]
    for cloud in clouds:
        xs += list(cloud[:, h_axis])
        ys += list(cloud[:, v_axis])
    finite = [(x, y) for x, y in zip(xs, ys, strict=True) if math.isfinite(x) and math.isfinite(y)]
    x_lo, x_hi = (min(x for x, _ in finite), max(x for x, _ in finite)) if finite else (0, 1)
    y_lo, y_hi = (min(y for _, y in finite), max(y for _, y in finite)) if finite else (0, 1)
    span = max(x_hi - x_lo, y_hi - y_lo, 1e-3)
    length = 0.12 * span if axis_length is None else axis_length
    pad = 0.1 * span + length
    box_w, box_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    scale = min(box_w / (x_hi - x_lo + 2 * pad), box_h / (y_hi - y_lo + 2 * pad))  # px per m
    cx, cy = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
    ax = _Axes((cx - box_w / 2 / scale, cx + box_w / 2 / scale),
               (cy - box_h / 2 / scale, cy + box_h / 2 / scale),
               title, f"{names[h_axis]} (m)", f"{names[v_axis]} (m)")
    legend: list[tuple[str, str]] = []
    for k, ((label, _), cloud) in enumerate(zip(points, clouds, strict=True)):
        color = COLORS[(k + 3) % len(COLORS)]
        for p in cloud:
            if math.isfinite(p[h_axis]) and math.isfinite(p[v_axis]):
                ax.parts.append(f'<circle cx="{ax.px(p[h_axis]):.1f}" '
                                f'cy="{ax.py(p[v_axis]):.1f}" r="2" fill="{color}" '
                                'fill-opacity="0.6"/>')
        legend.append((label, color))
    for label, (c, r) in zip((c[0] for c in circles), rings, strict=True):
        ax.parts.append(f'<circle cx="{ax.px(c[h_axis]):.1f}" cy="{ax.py(c[v_axis]):.1f}" '
                        f'r="{r * scale:.1f}" fill="none" stroke="#8c564b" '
                        'stroke-dasharray="5,3"/>')
        legend.append((label, "#8c564b"))
    for (name, T), o in zip(frames, origins, strict=True):
        R = np.asarray(T, float)[:3, :3]
        x0, y0 = ax.px(o[h_axis]), ax.py(o[v_axis])
        for axis in range(3):
            tip = o + length * R[:, axis]
            ax.parts.append(f'<line x1="{x0:.1f}" y1="{y0:.1f}" x2="{ax.px(tip[h_axis]):.1f}" '
                            f'y2="{ax.py(tip[v_axis]):.1f}" stroke="{AXIS_COLORS[axis]}" '
                            'stroke-width="2"/>')
        ax.parts.append(f'<circle cx="{x0:.1f}" cy="{y0:.1f}" r="{RADIUS:g}" fill="#222"/>')
        ax.parts.append(f'<text x="{x0 + 5:.1f}" y="{y0 - 5:.1f}">{escape(name)}</text>')
    legend += [(f"{n} axis", c) for n, c in zip("xyz", AXIS_COLORS, strict=True)]
    ax.legend(legend)
    return ax.done()

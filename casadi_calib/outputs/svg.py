"""Small SVG figures written by hand: scatter with a band, histogram with a density, bars,
heat map. No plotting library: a report of a batch of 100 problems must cost little next to
the solves (``benchmarks/bench_report.py``), and the text is the same on every machine.

Every function returns one ``<svg>`` element (a string) sized ``WIDTH`` x ``HEIGHT`` pixels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from html import escape

import numpy as np

WIDTH, HEIGHT = 560, 260
LEFT, RIGHT, TOP, BOTTOM = 62, 14, 26, 40
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    step = 10 ** math.floor(math.log10((hi - lo) / n))
    for m in (1, 2, 5, 10):
        if (hi - lo) / (step * m) <= n:
            step *= m
            break
    start = math.ceil(lo / step) * step
    return [start + k * step for k in range(int((hi - start) / step + 1e-9) + 1)]


class _Axes:
    def __init__(self, x: tuple[float, float], y: tuple[float, float], title: str,
                 xlabel: str, ylabel: str) -> None:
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
        for t in _ticks(self.x0, self.x1):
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
        for k, (label, color) in enumerate(labels):
            y = TOP + 12 + 13 * k
            self.parts.append(f'<rect x="{WIDTH - RIGHT - 150}" y="{y - 8}" width="10" '
                              f'height="8" fill="{color}"/>')
            self.parts.append(f'<text x="{WIDTH - RIGHT - 136}" y="{y}">{escape(label)}</text>')

    def done(self) -> str:
        return "\n".join([*self.parts, "</svg>"])


def _range(values: Sequence[np.ndarray], pad: float = 0.08) -> tuple[float, float]:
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
) -> str:
    """Points (label, x, y) per series; ``band`` (x, lower, upper, label) shaded behind them;
    ``hline`` (y, label) a dashed line."""
    ys = [s[2] for s in series]
    if band is not None:
        ys += [band[1], band[2]]
    if hline is not None:
        ys.append(np.array([hline[0], 0.0]))
    ax = _Axes(_range([s[1] for s in series], 0.04), _range(ys), title, xlabel, ylabel)
    labels = []
    if band is not None:
        bx, lo, hi, label = band
        order = np.argsort(bx)
        pts = [f"{ax.px(x):.1f},{ax.py(y):.1f}" for x, y in zip(bx[order], hi[order],
                                                                  strict=True)]
        pts += [f"{ax.px(x):.1f},{ax.py(y):.1f}" for x, y in zip(bx[order][::-1],
                                                                  lo[order][::-1], strict=True)]
        ax.parts.append(f'<polygon points="{" ".join(pts)}" fill="#2ca02c" fill-opacity="0.15" '
                        'stroke="none"/>')
        labels.append((label, "#b8e0b8"))
    if hline is not None:
        py = ax.py(hline[0])
        ax.parts.append(f'<line x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{py:.1f}" y2="{py:.1f}" '
                        'stroke="#2ca02c" stroke-dasharray="5,3"/>')
        labels.append((hline[1], "#2ca02c"))
    for k, (label, x, y) in enumerate(series):
        color = COLORS[k % len(COLORS)]
        for xi, yi in zip(np.asarray(x, float), np.asarray(y, float), strict=True):
            if math.isfinite(xi) and math.isfinite(yi):
                ax.parts.append(f'<circle cx="{ax.px(xi):.1f}" cy="{ax.py(yi):.1f}" r="3" '
                                f'fill="{color}"/>')
        labels.append((label, color))
    ax.legend(labels)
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


def heatmap(labels: Sequence[str], matrix: np.ndarray, title: str) -> str:
    """A correlation matrix in [-1, 1] (blue negative, red positive; grey: undefined)."""
    n = len(labels)
    size = max(140, min(420, 26 * n))
    cell = size / max(n, 1)
    left, top = 90, 30
    w, h = left + size + 20, top + size + 20
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h:.0f}" '
             f'viewBox="0 0 {w} {h:.0f}" font-family="sans-serif" font-size="10">',
             f"<title>{escape(title)}</title>",
             f'<text x="{w / 2}" y="14" text-anchor="middle" font-size="12">{escape(title)}</text>']
    for i in range(n):
        parts.append(f'<text x="{left - 4}" y="{top + (i + 0.65) * cell:.1f}" '
                     f'text-anchor="end">{escape(labels[i])}</text>')
        for j in range(n):
            v = float(matrix[i, j])
            if not math.isfinite(v):
                color = "#ccc"
            else:
                a = min(abs(v), 1.0)
                r, g, b = (255, int(255 * (1 - a)), int(255 * (1 - a))) if v > 0 else (
                    int(255 * (1 - a)), int(255 * (1 - a)), 255)
                color = f"rgb({r},{g},{b})"
            parts.append(f'<rect x="{left + j * cell:.1f}" y="{top + i * cell:.1f}" '
                         f'width="{cell:.1f}" height="{cell:.1f}" fill="{color}" stroke="#fff">'
                         f"<title>{escape(labels[i])} / {escape(labels[j])}: "
                         f"{v:+.3f}</title></rect>")
            if cell >= 22 and math.isfinite(v):
                parts.append(f'<text x="{left + (j + 0.5) * cell:.1f}" '
                             f'y="{top + (i + 0.6) * cell:.1f}" text-anchor="middle" '
                             f'font-size="8">{v:+.2f}</text>')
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

"""Small SVG plots made on the server: a series of points or lines on two labelled axes."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

WIDTH_PX, HEIGHT_PX = 640.0, 320.0
PAD_LEFT_PX, PAD_RIGHT_PX, PAD_TOP_PX, PAD_BOTTOM_PX = 64.0, 16.0, 16.0, 44.0


@dataclass(frozen=True)
class Series:
    label: str
    x: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class Box:
    """A rectangle drawn under the series (a slot in plan view), its CSS class and hover title."""

    min_x: float
    min_y: float
    max_x: float
    max_y: float
    css_class: str
    title: str


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Round tick values covering ``[lo, hi]``: a step of 1, 2 or 5 times a power of ten."""
    if not math.isfinite(lo) or not math.isfinite(hi):
        return np.array([0.0])
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    raw = (hi - lo) / max(target - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first, last = math.floor(lo / step), math.ceil(hi / step)
    return np.arange(first, last + 1) * step


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def plot_svg(
    series: Sequence[Series],
    *,
    x_label: str,
    y_label: str,
    lines: bool = False,
    equal_aspect: bool = False,
    aria_label: str,
    boxes: Sequence[Box] = (),
) -> str:
    """The series as points (or polylines) with axes, ticks and a legend; ``equal_aspect`` keeps one
    metre the same length on both axes (a plan view); ``boxes`` are drawn beneath the series."""
    box_x = [v for b in boxes for v in (b.min_x, b.max_x)]
    box_y = [v for b in boxes for v in (b.min_y, b.max_y)]
    xs = np.concatenate([*(s.x for s in series), np.array(box_x, dtype=float)])
    ys = np.concatenate([*(s.y for s in series), np.array(box_y, dtype=float)])
    ok = np.isfinite(xs) & np.isfinite(ys)
    if not ok.any():
        return '<p class="empty">nothing to plot</p>'
    lo_x, hi_x, lo_y, hi_y = xs[ok].min(), xs[ok].max(), ys[ok].min(), ys[ok].max()
    if equal_aspect:
        # a thin path (one aisle) still gets a readable height: at least a quarter of its length
        half = max(hi_y - lo_y, 0.25 * (hi_x - lo_x)) / 2
        lo_y, hi_y = (lo_y + hi_y) / 2 - half, (lo_y + hi_y) / 2 + half
    xt, yt = nice_ticks(lo_x, hi_x), nice_ticks(lo_y, hi_y)
    x0, x1, y0, y1 = xt[0], xt[-1], yt[0], yt[-1]
    w = WIDTH_PX - PAD_LEFT_PX - PAD_RIGHT_PX
    h = HEIGHT_PX - PAD_TOP_PX - PAD_BOTTOM_PX
    sx, sy = w / (x1 - x0), h / (y1 - y0)
    if equal_aspect:
        sx = sy = min(sx, sy)
    height = PAD_TOP_PX + (y1 - y0) * sy + PAD_BOTTOM_PX
    px = lambda x: PAD_LEFT_PX + (x - x0) * sx
    py = lambda y: PAD_TOP_PX + (y1 - y) * sy
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="plot" viewBox="0 0 {WIDTH_PX:.0f} {height:.0f}" '
        f'width="{WIDTH_PX:.0f}" height="{height:.0f}" role="img" aria-label="{html.escape(aria_label)}">'
    ]
    for t in xt:
        out.append(
            f'<line class="grid" x1="{px(t):.1f}" y1="{py(y0):.1f}" x2="{px(t):.1f}" y2="{py(y1):.1f}"/>'
            f'<text class="tick" x="{px(t):.1f}" y="{py(y0) + 14:.1f}" text-anchor="middle">{_fmt(t)}</text>'
        )
    for t in yt:
        out.append(
            f'<line class="grid" x1="{px(x0):.1f}" y1="{py(t):.1f}" x2="{px(x1):.1f}" y2="{py(t):.1f}"/>'
            f'<text class="tick" x="{px(x0) - 4:.1f}" y="{py(t) + 4:.1f}" text-anchor="end">{_fmt(t)}</text>'
        )
    out.append(
        f'<text class="axis-label" x="{px((x0 + x1) / 2):.1f}" y="{height - 8:.1f}" text-anchor="middle">'
        f"{html.escape(x_label)}</text>"
        f'<text class="axis-label" transform="translate(14 {py((y0 + y1) / 2):.1f}) rotate(-90)" '
        f'text-anchor="middle">{html.escape(y_label)}</text>'
    )
    out.extend(
        f'<rect class="box {html.escape(b.css_class)}" x="{px(b.min_x):.1f}" y="{py(b.max_y):.1f}" '
        f'width="{(b.max_x - b.min_x) * sx:.1f}" height="{(b.max_y - b.min_y) * sy:.1f}">'
        f"<title>{html.escape(b.title)}</title></rect>"
        for b in boxes
    )
    for k, s in enumerate(series):
        good = np.isfinite(s.x) & np.isfinite(s.y)
        cls = f"series series-{k % 8}"
        label = html.escape(s.label)
        if lines:
            pts = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in zip(s.x[good], s.y[good], strict=True))
            out.append(f'<polyline class="{cls}" points="{pts}"><title>{label}</title></polyline>')
        else:
            out.extend(
                f'<circle class="{cls}" cx="{px(x):.1f}" cy="{py(y):.1f}" r="3"><title>{label}: '
                f"{_fmt(x)}, {_fmt(y)}</title></circle>"
                for x, y in zip(s.x[good], s.y[good], strict=True)
            )
        lx = PAD_LEFT_PX + 8 + 110 * k
        out.append(
            f'<rect class="{cls} legend" x="{lx:.1f}" y="{PAD_TOP_PX + 2:.1f}" width="10" height="10"/>'
            f'<text class="legend-label" x="{lx + 14:.1f}" y="{PAD_TOP_PX + 11:.1f}">{label}</text>'
        )
    out.append("</svg>")
    return "\n".join(out)

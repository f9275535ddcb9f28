"""A unit report's figures written as SVG directly: a grid of panels with their axes, ticks and labels,
point clouds, lines, bands and legends, each an element a browser, a test or a screen reader can find.

Why not matplotlib, which draws the quality studies' charts: a unit's report is drawn for every unit, on
the station's PC, while the next unit may already be moving. Its import and two figures took 1.3 CPU-s of
every ``run`` (0.8 of it the import) and held the GIL from the drivers' threads meanwhile; these figures
take milliseconds. Text stays text; the same data give the same bytes.
"""

from __future__ import annotations

import hashlib
import html
import math
from dataclasses import dataclass, field

import numpy as np

#: Figure geometry, px: width, a panel row's height, margins round the grid and between its columns.
WIDTH = 900
ROW_H = 170
MARGIN = {"left": 72, "right": 14, "top": 58, "bottom": 44, "between_columns": 76, "between_rows": 10}
#: matplotlib's tab10 names, so the colours read as before.
COLOURS = {"grey": "#999999", "blue": "#1f77b4", "green": "#2ca02c", "red": "#d62728", "purple": "#9467bd",
           "black": "#000000", "light": "#e5e5e5"}
FONT = "font-family:DejaVu Sans,Arial,sans-serif"


@dataclass
class _Layer:
    kind: str                           # points, line, hline, band, marker
    x: np.ndarray
    y: np.ndarray
    colour: str
    label: str | None = None
    gid: str | None = None
    dash: bool = False
    opacity: float = 1.0
    hollow: bool = False


@dataclass
class Panel:
    """One axes: its layers drawn in order, a y label, a title, a legend if asked for."""

    layers: list[_Layer] = field(default_factory=list)
    ylabel: str = ""
    title: str = ""
    legend: bool = False

    def points(self, x, y, colour: str, label: str | None = None) -> None:
        self.layers.append(_Layer("points", _f(x), _f(y), colour, label))

    def line(self, x, y, colour: str, label: str | None = None) -> None:
        self.layers.append(_Layer("line", _f(x), _f(y), colour, label))

    def marker(self, x, y, colour: str, hollow: bool = False) -> None:
        """A circle at each (x, y): one point or many."""
        self.layers.append(_Layer("marker", _f(x), _f(y), colour, hollow=hollow))

    def hline(self, y: float, colour: str, label: str | None = None, gid: str | None = None,
              dash: bool = False) -> None:
        self.layers.append(_Layer("hline", _f([]), _f([y]), colour, label, gid, dash))

    def band(self, low: float, high: float, colour: str, label: str | None = None, gid: str | None = None,
             opacity: float = 1.0) -> None:
        self.layers.append(_Layer("band", _f([]), _f([low, high]), colour, label, gid, opacity=opacity))

    def y_range(self) -> tuple[float, float]:
        ys = [ly.y for ly in self.layers if len(ly.y)]
        y = np.concatenate(ys) if ys else np.zeros(0)
        y = y[np.isfinite(y)]
        if not len(y):
            return -1.0, 1.0
        lo, hi = float(y.min()), float(y.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
        return lo - pad, hi + pad


def _f(values) -> np.ndarray:
    return np.asarray(values, float).ravel()


def nice_ticks(lo: float, hi: float, most: int = 6) -> list[float]:
    """Round tick values (1, 2 or 5 times a power of ten apart) inside [lo, hi], at most ``most`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(most - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.ceil(lo / step) * step
    return [round(first + i * step, 12) for i in range(int((hi - first) / step + 1e-9) + 1)]


def _num(v: float) -> str:
    return f"{v:g}"


def _e(s: str) -> str:
    return html.escape(str(s), quote=True)


class Figure:
    """``rows`` x ``cols`` panels sharing an x axis (``xlim``, ``xticks`` or round ticks), one title."""

    def __init__(self, rows: int, cols: int, title: str, xlabel: str, xlim: tuple[float, float],
                 xticks: list[float] | None = None, column_titles: tuple[str, ...] = ()):
        self.rows, self.cols, self.title, self.xlabel = rows, cols, title, xlabel
        self.xlim = (float(xlim[0]), float(xlim[1]) if xlim[1] > xlim[0] else float(xlim[0]) + 1.0)
        self.xticks = xticks if xticks is not None else nice_ticks(*self.xlim)
        self.column_titles = column_titles
        self.panels = [[Panel() for _ in range(cols)] for _ in range(rows)]
        m = MARGIN
        self.panel_w = (WIDTH - m["left"] - m["right"] - (cols - 1) * m["between_columns"]) / cols
        self.height = m["top"] + m["bottom"] + rows * ROW_H + (rows - 1) * m["between_rows"]
        # the clip paths' ids are the page's: each figure's own, the same for the same figure
        self._key = hashlib.sha1(f"{title}/{rows}x{cols}".encode()).hexdigest()[:8]

    def __getitem__(self, rc: tuple[int, int]) -> Panel:
        return self.panels[rc[0]][rc[1]]

    def svg(self) -> str:
        out = [f"<svg xmlns='http://www.w3.org/2000/svg' width='{WIDTH}' height='{self.height:.0f}' "
               f"viewBox='0 0 {WIDTH} {self.height:.0f}' style='{FONT}'>",
               f"<title>{_e(self.title)}</title>",
               f"<text x='{WIDTH / 2:.0f}' y='20' text-anchor='middle' font-size='15'>{_e(self.title)}</text>"]
        for c, t in enumerate(self.column_titles):
            x0 = MARGIN["left"] + c * (self.panel_w + MARGIN["between_columns"])
            out.append(f"<text x='{x0 + self.panel_w / 2:.1f}' y='{MARGIN['top'] - 8}' text-anchor='middle' "
                       f"font-size='13'>{_e(t)}</text>")
        for r, row in enumerate(self.panels):
            for c, panel in enumerate(row):
                out += self._panel(r, c, panel)
        out.append("</svg>")
        return "".join(out)

    def _box(self, r: int, c: int) -> tuple[float, float, float, float]:
        m = MARGIN
        x0 = m["left"] + c * (self.panel_w + m["between_columns"])
        y0 = m["top"] + r * (ROW_H + m["between_rows"])
        return x0, y0, self.panel_w, float(ROW_H)

    def _panel(self, r: int, c: int, panel: Panel) -> list[str]:
        x0, y0, w, h = self._box(r, c)
        ylo, yhi = panel.y_range()
        xlo, xhi = self.xlim

        def px(x):
            return x0 + (np.asarray(x, float) - xlo) / (xhi - xlo) * w

        def py(y):
            return y0 + h - (np.asarray(y, float) - ylo) / (yhi - ylo) * h
        clip = f"clip-{self._key}-{r}-{c}"
        out = [f"<g><clipPath id='{clip}'><rect x='{x0:.1f}' y='{y0:.1f}' width='{w:.1f}' height='{h:.1f}'/>"
               f"</clipPath><g clip-path='url(#{clip})'>"]
        for ly in panel.layers:
            out.append(_layer(ly, px, py, x0, w))
        out.append("</g>")
        out += _axes(x0, y0, w, h, panel, self.xticks, px, nice_ticks(ylo, yhi), py,
                     self.xlabel if r == self.rows - 1 else None)
        if panel.legend:
            out.append(_legend(panel, x0 + w - 6, y0 + 6))
        out.append("</g>")
        return out


def _layer(ly: _Layer, px, py, x0: float, w: float) -> str:
    gid = f" id='{_e(ly.gid)}'" if ly.gid else ""
    colour = COLOURS.get(ly.colour, ly.colour)
    if ly.kind == "band":
        top, bottom = float(py(max(ly.y))), float(py(min(ly.y)))
        return (f"<rect{gid} x='{x0:.1f}' y='{top:.1f}' width='{w:.1f}' height='{bottom - top:.1f}' "
                f"fill='{colour}' fill-opacity='{ly.opacity:g}'/>")
    if ly.kind == "hline":
        y = float(py(ly.y[0]))
        dash = " stroke-dasharray='5 3'" if ly.dash else ""
        return f"<line{gid} x1='{x0:.1f}' x2='{x0 + w:.1f}' y1='{y:.1f}' y2='{y:.1f}' stroke='{colour}'{dash}/>"
    ok = np.isfinite(ly.x) & np.isfinite(ly.y)
    xs, ys = px(ly.x[ok]), py(ly.y[ok])
    if ly.kind == "marker":
        fill = "none" if ly.hollow else colour
        r = 6 if ly.hollow else 3       # a ring round this check's own point
        return "".join(f"<circle cx='{x:.1f}' cy='{y:.1f}' r='{r}' fill='{fill}' stroke='{colour}' stroke-width='1.5'/>"
                       for x, y in zip(xs, ys, strict=True))
    if ly.kind == "line":
        d = "M" + "L".join(f"{x:.1f} {y:.1f}" for x, y in zip(xs, ys, strict=True)) if len(xs) else ""
        return f"<path d='{d}' fill='none' stroke='{colour}' stroke-width='1'/>"
    # a cloud of points as one path of zero-length strokes with round caps: one element, not thousands
    d = "".join(f"M{x:.1f} {y:.1f}h0" for x, y in zip(xs, ys, strict=True))
    return f"<path d='{d}' fill='none' stroke='{colour}' stroke-width='2.2' stroke-linecap='round'/>"


def _axes(x0, y0, w, h, panel: Panel, xticks, px, yticks, py, xlabel: str | None) -> list[str]:
    out = [f"<rect x='{x0:.1f}' y='{y0:.1f}' width='{w:.1f}' height='{h:.1f}' fill='none' stroke='#000' "
           "stroke-width='0.8'/>"]
    for t in xticks:
        x = float(px(t))
        out.append(f"<line x1='{x:.1f}' x2='{x:.1f}' y1='{y0 + h:.1f}' y2='{y0 + h + 4:.1f}' stroke='#000'/>")
        if xlabel is not None:
            out.append(f"<text x='{x:.1f}' y='{y0 + h + 16:.1f}' text-anchor='middle' font-size='10'>{_num(t)}</text>")
    for t in yticks:
        y = float(py(t))
        out.append(f"<line x1='{x0 - 4:.1f}' x2='{x0:.1f}' y1='{y:.1f}' y2='{y:.1f}' stroke='#000'/>"
                   f"<text x='{x0 - 6:.1f}' y='{y + 3.5:.1f}' text-anchor='end' font-size='10'>{_num(t)}</text>")
    if xlabel is not None:
        out.append(f"<text x='{x0 + w / 2:.1f}' y='{y0 + h + 34:.1f}' text-anchor='middle' font-size='12'>"
                   f"{_e(xlabel)}</text>")
    lines = panel.ylabel.split("\n")
    for i, text in enumerate(lines):
        x = x0 - 44 + (i - len(lines) + 1) * 13
        out.append(f"<text transform='translate({x:.1f} {y0 + h / 2:.1f}) rotate(-90)' text-anchor='middle' "
                   f"font-size='11'>{_e(text)}</text>")
    return out


def _legend(panel: Panel, right: float, top: float) -> str:
    entries = [ly for ly in panel.layers if ly.label]
    width = 16 + 6.2 * max((len(ly.label) for ly in entries), default=0)
    out = [f"<g id='legend'><rect x='{right - width - 8:.1f}' y='{top:.1f}' width='{width + 8:.1f}' "
           f"height='{6 + 14 * len(entries):.0f}' fill='#fff' fill-opacity='0.85' stroke='#ccc'/>"]
    for i, ly in enumerate(entries):
        y = top + 12 + 14 * i
        x = right - width
        colour = COLOURS.get(ly.colour, ly.colour)
        if ly.kind == "band":
            out.append(f"<rect x='{x:.1f}' y='{y - 6:.1f}' width='12' height='8' fill='{colour}' "
                       f"fill-opacity='{max(ly.opacity, 0.3):g}'/>")
        elif ly.kind == "points":
            out.append(f"<circle cx='{x + 6:.1f}' cy='{y - 2:.1f}' r='3' fill='{colour}'/>")
        else:
            dash = " stroke-dasharray='4 2'" if ly.dash else ""
            out.append(f"<line x1='{x:.1f}' x2='{x + 12:.1f}' y1='{y - 2:.1f}' y2='{y - 2:.1f}' "
                       f"stroke='{colour}'{dash}/>")
        out.append(f"<text x='{x + 16:.1f}' y='{y + 1:.1f}' font-size='10'>{_e(ly.label)}</text>")
    out.append("</g>")
    return "".join(out)

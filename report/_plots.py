"""Plots for the report, written directly as SVG (no plotting library), embedded as data URIs.

Each figure is returned as a ``data:image/svg+xml;base64,...`` URI, so the report stays one
self-contained file and the plots stay vector. The drawing is deliberately small: stacked panels
on a shared time axis, an x-y path, samples against bounds and predicted-against-measured
scatters, with axes, "nice" ticks, a grid, a legend and titles -- what the report shows, laid
out with fixed margins in inches as before. Long series are decimated by min/max buckets (peaks
survive) before drawing; markers of one series are one ``<path>`` of round dots, so a plot of
thousands of samples stays one element per series. Text from logs is written literally
(escaped, never parsed as markup or mathtext). The output is deterministic.

Why not matplotlib: the report drew about 45 axes per flight, and matplotlib's per-figure work
(tick objects, text layout, artist properties) was most of a warm report and of a fleet batch
with per-log reports (issue 15); its import alone cost about a second per process. The numbers
in ``summary.json`` never depend on the drawing.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np

__all__ = [
    "MAX_POINTS",
    "Series",
    "band_plot",
    "decimate",
    "nice_ticks",
    "scatter_plot",
    "time_plot",
    "TrendPanel",
    "trend_plot",
    "xy_plot",
]

#: points per drawn line after decimation
MAX_POINTS = 900

#: SVG user units per inch (1 unit = 1 pt, as matplotlib's SVG)
_PT = 72.0
_FONT = 9.0          # pt, tick labels and axis labels
_LEGEND_FONT = 8.0   # pt
#: matplotlib's default colour cycle ("tab10") and the single-letter colours the report uses
_CYCLE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
          "#7f7f7f", "#bcbd22", "#17becf")
_NAMED = {"tab:blue": "#1f77b4", "tab:orange": "#ff7f0e", "tab:green": "#2ca02c",
          "tab:red": "#d62728", "tab:purple": "#9467bd", "tab:brown": "#8c564b",
          "tab:pink": "#e377c2", "tab:gray": "#7f7f7f", "tab:grey": "#7f7f7f",
          "tab:olive": "#bcbd22", "tab:cyan": "#17becf", "k": "#000000", "r": "#d62728",
          "b": "#1f77b4", "g": "#2ca02c", "black": "#000000", "gray": "#808080"}
_DASH = {"-": None, "--": "3.7,1.6", ":": "1,1.65", "-.": "6.4,1.6,1,1.6"}
_LINE_W = 1.1        # pt


@dataclass(frozen=True)
class Series:
    """One line: ``x`` and ``y`` of equal length, a legend label and a matplotlib-like style.

    ``style`` is a line style (``"-"``, ``"--"``, ``":"``, ``"-."``) or ``"."`` (markers),
    optionally prefixed by a one-letter colour (``"k--"``).
    """

    x: np.ndarray
    y: np.ndarray
    label: str = ""
    style: str = "-"
    color: str | None = None
    alpha: float = 1.0
    autoscale: bool = True  # False: drawn, but the axis limits ignore it (outliers, spikes)


def decimate(x: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
             ) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a line to at most about ``max_points`` points keeping each bucket's min and max.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        The line (x increasing). NaNs are kept as gaps only where whole buckets are NaN.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if n <= max_points:
        return x, y
    nb = max(max_points // 2, 1)
    edges = np.linspace(0, n, nb + 1).astype(int)
    size = np.diff(edges)
    w = int(size.max())
    # pad each bucket to width w with NaN, then nanargmin/nanargmax row-wise
    idx = edges[:-1, None] + np.arange(w)[None, :]
    valid = idx < edges[1:, None]
    idx = np.where(valid, idx, edges[1:, None] - 1)
    yy = np.where(valid, y[idx], np.nan)
    allnan = np.all(~np.isfinite(yy), axis=1)
    yy_f = np.where(np.isfinite(yy), yy, np.inf)
    imin = np.argmin(yy_f, axis=1)
    yy_f = np.where(np.isfinite(yy), yy, -np.inf)
    imax = np.argmax(yy_f, axis=1)
    lo = np.minimum(imin, imax)
    hi = np.maximum(imin, imax)
    rows = np.arange(nb)
    i_lo = idx[rows, lo]
    i_hi = idx[rows, hi]
    order = np.column_stack([i_lo, i_hi]).ravel()
    xs = x[order]
    ys = y[order].copy()
    ys[np.repeat(allnan, 2)] = np.nan
    return xs, ys


# --------------------------------------------------------------------------- scales and ticks

def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Tick values inside [lo, hi]: multiples of 1, 2, 2.5 or 5 x 10^k, about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [k * step for k in range(first, last + 1)]


def _tick_label(v: float, ticks: Sequence[float]) -> str:
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else abs(v) or 1.0
    big = max(abs(t) for t in ticks) if ticks else abs(v)
    if big >= 1e5 or (0 < big < 1e-3):
        return f"{v:.3g}".replace("-", "\u2212")
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if abs(step * 10 ** decimals - round(step * 10 ** decimals)) > 1e-6:
        decimals += 1      # 2.5 x 10^k
    s = f"{0.0 if abs(v) < step * 1e-9 else v:.{decimals}f}"
    return s.replace("-", "\u2212")   # a true minus, as matplotlib


def _limits(arrays: Sequence[np.ndarray], margin: float = 0.05) -> tuple[float, float]:
    """Data limits of the finite values of ``arrays`` with matplotlib's 5 % margins."""
    lo, hi = math.inf, -math.inf
    for a in arrays:
        a = np.asarray(a, dtype=float)
        f = a[np.isfinite(a)]
        if f.size:
            lo, hi = min(lo, float(f.min())), max(hi, float(f.max()))
    if not math.isfinite(lo):
        return 0.0, 1.0
    if hi <= lo:
        d = abs(lo) * 0.05 or 0.05
        return lo - d, hi + d
    pad = margin * (hi - lo)
    return lo - pad, hi + pad


@dataclass
class _Axes:
    """One panel: its box in SVG units (y grows downwards) and its data limits."""

    left: float
    top: float
    width: float
    height: float
    xlim: tuple[float, float] = (0.0, 1.0)
    ylim: tuple[float, float] = (0.0, 1.0)

    def px(self, x: np.ndarray) -> np.ndarray:
        a, b = self.xlim
        return self.left + (np.asarray(x, float) - a) * (self.width / (b - a))

    def py(self, y: np.ndarray) -> np.ndarray:
        a, b = self.ylim
        return self.top + self.height - (np.asarray(y, float) - a) * (self.height / (b - a))


# --------------------------------------------------------------------------- the SVG canvas

def _f(v: float) -> str:
    return f"{v:.2f}".rstrip("0").rstrip(".")


def _parse_style(style: str, color: str | None, cycle: list[int]) -> tuple[str, str]:
    """(colour, line style) of a matplotlib-like format string; advances the colour cycle only
    when the series gives no colour (as matplotlib)."""
    s = style
    c = color
    if s[:1].isalpha():
        c = c or s[0]
        s = s[1:]
    if c is None:
        c = _CYCLE[cycle[0] % len(_CYCLE)]
        cycle[0] += 1
    return _NAMED.get(c, c), (s or "-")


class _Canvas:
    """An SVG document built as a list of strings."""

    def __init__(self, width_in: float, height_in: float) -> None:
        self.w = width_in * _PT
        self.h = height_in * _PT
        self.parts: list[str] = []
        self.clips = 0

    def text(self, x: float, y: float, s: str, *, size: float = _FONT, anchor: str = "middle",
             rotate: bool = False, weight: str = "") -> None:
        tr = f' transform="rotate(-90 {_f(x)} {_f(y)})"' if rotate else ""
        wt = f' font-weight="{weight}"' if weight else ""
        self.parts.append(f'<text x="{_f(x)}" y="{_f(y)}" font-size="{_f(size)}" '
                          f'text-anchor="{anchor}" fill="#000000"{wt}{tr}>{escape(s)}</text>')

    def line(self, x0: float, y0: float, x1: float, y1: float, *, color: str = "#000000",
             width: float = 0.8, dash: str | None = None, opacity: float = 1.0) -> None:
        d = f' stroke-dasharray="{dash}"' if dash else ""
        o = f' stroke-opacity="{_f(opacity)}"' if opacity < 1 else ""
        self.parts.append(f'<path d="M{_f(x0)} {_f(y0)}L{_f(x1)} {_f(y1)}" stroke="{color}" '
                          f'stroke-width="{_f(width)}"{d}{o}/>')

    def clip(self, ax: _Axes) -> str:
        self.clips += 1
        cid = f"c{self.clips}"
        self.parts.append(f'<clipPath id="{cid}"><rect x="{_f(ax.left)}" y="{_f(ax.top)}" '
                          f'width="{_f(ax.width)}" height="{_f(ax.height)}"/></clipPath>')
        return cid

    def uri(self) -> str:
        svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{_f(self.w)}pt" '
               f'height="{_f(self.h)}pt" viewBox="0 0 {_f(self.w)} {_f(self.h)}" '
               'font-family="DejaVu Sans, Bitstream Vera Sans, Arial, sans-serif" '
               f'fill="none"><rect width="100%" height="100%" fill="#ffffff"/>'
               + "".join(self.parts) + "</svg>")
        return "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")


def _polyline(xs: np.ndarray, ys: np.ndarray) -> str:
    """Path data of a line, broken at non-finite points."""
    ok = np.isfinite(xs) & np.isfinite(ys)
    if not ok.any():
        return ""
    idx = np.flatnonzero(ok)
    # runs of consecutive finite points, each "Mx y" then "Lx y"...: one %-format of the whole
    # line in C (the same text as a per-point f-string, about twice as fast)
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    runs = np.diff(np.concatenate(([0], breaks, [idx.size]))).tolist()
    xy = np.empty(2 * idx.size)
    xy[0::2], xy[1::2] = xs[idx], ys[idx]
    return "".join(["M%.1f %.1f" + "L%.1f %.1f" * (k - 1) for k in runs]) % tuple(xy.tolist())


def _dots(xs: np.ndarray, ys: np.ndarray) -> str:
    """Path data of round dots (zero-length segments drawn with round caps)."""
    ok = np.isfinite(xs) & np.isfinite(ys)
    xy = np.empty(2 * int(ok.sum()))
    xy[0::2], xy[1::2] = xs[ok], ys[ok]
    return ("M%.1f %.1fh0" * (xy.size // 2)) % tuple(xy.tolist())


def _draw_series(cv: _Canvas, ax: _Axes, cid: str, x: np.ndarray, y: np.ndarray, color: str,
                 ls: str, alpha: float, *, marker_pt: float = 2.0) -> None:
    px, py = ax.px(x), ax.py(y)
    op = f' stroke-opacity="{_f(alpha)}"' if alpha < 1 else ""
    if ls == ".":
        d = _dots(px, py)
        if d:
            cv.parts.append(f'<path clip-path="url(#{cid})" d="{d}" stroke="{color}" '
                            f'stroke-width="{_f(marker_pt)}" stroke-linecap="round"{op}/>')
        return
    d = _polyline(px, py)
    if d:
        dash = _DASH.get(ls)
        da = f' stroke-dasharray="{dash}"' if dash else ""
        cv.parts.append(f'<path clip-path="url(#{cid})" d="{d}" stroke="{color}" '
                        f'stroke-width="{_LINE_W}" stroke-linejoin="round"{da}{op}/>')


def _frame(cv: _Canvas, ax: _Axes, *, xlabels: bool, xlabel: str = "", ylabel: str = "",
           title: str = "") -> None:
    """Grid, left and bottom spines, ticks, tick labels and axis labels of one panel."""
    xt = [v for v in nice_ticks(*ax.xlim, target=7)]
    yt = [v for v in nice_ticks(*ax.ylim, target=4)]
    bottom = ax.top + ax.height
    for v in xt:
        x = float(ax.px(np.array(v)))
        cv.line(x, ax.top, x, bottom, color="#b0b0b0", width=0.8, opacity=0.3)
        cv.line(x, bottom, x, bottom + 3.5, width=0.8)
        if xlabels:
            cv.text(x, bottom + 3.5 + _FONT + 1, _tick_label(v, xt))
    for v in yt:
        y = float(ax.py(np.array(v)))
        cv.line(ax.left, y, ax.left + ax.width, y, color="#b0b0b0", width=0.8, opacity=0.3)
        cv.line(ax.left - 3.5, y, ax.left, y, width=0.8)
        cv.text(ax.left - 5.5, y + _FONT * 0.35, _tick_label(v, yt), anchor="end")
    cv.line(ax.left, ax.top, ax.left, bottom, width=0.8)
    cv.line(ax.left, bottom, ax.left + ax.width, bottom, width=0.8)
    if xlabel:
        cv.text(ax.left + ax.width / 2, bottom + 3.5 + 2 * _FONT + 4, xlabel)
    if ylabel:
        width = max((len(_tick_label(v, yt)) for v in yt), default=1)
        cv.text(ax.left - 9 - 0.6 * _FONT * width, ax.top + ax.height / 2, ylabel, rotate=True)
    if title:
        cv.text(ax.left + ax.width / 2, ax.top - 5, title)


def _legend(cv: _Canvas, ax: _Axes, entries: Sequence[tuple[str, str, str, float]],
            ncols: int) -> None:
    """Entries (label, colour, line style, alpha) in rows of ``ncols``, in the upper right."""
    if not entries:
        return
    ncols = max(1, min(ncols, len(entries)))
    sizes = [0.62 * _LEGEND_FONT * len(lab) + 24 for lab, *_ in entries]
    colw = [max(sizes[i::ncols]) for i in range(ncols)]
    x0 = ax.left + ax.width - sum(colw) - 4
    for i, (label, color, ls, alpha) in enumerate(entries):
        r, c = divmod(i, ncols)
        x = x0 + sum(colw[:c])
        y = ax.top + 8 + r * (_LEGEND_FONT + 3)
        op = f' stroke-opacity="{_f(alpha)}"' if alpha < 1 else ""
        if ls == ".":
            cv.parts.append(f'<path d="M{_f(x + 8)} {_f(y - 2.8)}h0" stroke="{color}" '
                            f'stroke-width="3" stroke-linecap="round"{op}/>')
        else:
            dash = _DASH.get(ls)
            da = f' stroke-dasharray="{dash}"' if dash else ""
            cv.parts.append(f'<path d="M{_f(x)} {_f(y - 2.8)}h16" stroke="{color}" '
                            f'stroke-width="{_LINE_W}"{da}{op}/>')
        cv.text(x + 19, y, label, size=_LEGEND_FONT, anchor="start")


def _layout(nrows: int, ncols: int, *, height_in: float, width_in: float) -> tuple[
        _Canvas, list[list[_Axes]]]:
    """The canvas and its grid of panels, with the report's fixed margins in inches."""
    h = height_in * nrows
    cv = _Canvas(width_in, h)
    left, right = 0.8 * _PT, cv.w - 0.15 * _PT
    top, bottom = 0.35 * _PT, cv.h - 0.5 * _PT
    hspace, wspace = 0.25 * 2.4 / height_in, 0.25
    # matplotlib's subplots_adjust: the space is a fraction of the mean panel size
    ph = (bottom - top) / (nrows + hspace * (nrows - 1))
    pw = (right - left) / (ncols + wspace * (ncols - 1))
    grid = [[_Axes(left + c * pw * (1 + wspace), top + r * ph * (1 + hspace), pw, ph)
             for c in range(ncols)] for r in range(nrows)]
    return cv, grid


# --------------------------------------------------------------------------- the plots

def _panel_lines(series: Sequence[Series]) -> list[tuple[Series, np.ndarray, np.ndarray]]:
    out = []
    for s in series:
        x, y = decimate(s.x, s.y, MAX_POINTS // 2 if s.style.endswith(".") else MAX_POINTS)
        out.append((s, x, y))
    return out


def _ylim(lines: Sequence[tuple[Series, np.ndarray, np.ndarray]]) -> tuple[float, float]:
    if any(not s.autoscale for s, _, _ in lines):
        ys = [np.asarray(s.y, float) for s, _, _ in lines if s.autoscale]
        ys = [y[np.isfinite(y)] for y in ys]
        ys = [y for y in ys if y.size]
        if ys:
            lo = min(float(y.min()) for y in ys)
            hi = max(float(y.max()) for y in ys)
            pad = 0.08 * (hi - lo) if hi > lo else 0.1
            return lo - pad, hi + pad
    return _limits([y for s, _, y in lines if s.autoscale] or [y for _, _, y in lines])


def time_plot(panels: Sequence[tuple[str, Sequence[Series]]], *, xlabel: str = "t (s)",
              title: str = "", height_in: float = 1.9,
              spans: Sequence[tuple[float, float, str]] = ()) -> str:
    """Stacked time plots sharing the time axis.

    Parameters
    ----------
    panels : sequence of (ylabel, series)
        One panel per entry.
    spans : sequence of (t_start_s, t_end_s, color)
        Shaded time spans drawn on every panel (windows, findings).
    """
    cv, grid = _layout(len(panels), 1, height_in=height_in, width_in=9.0)
    lines = [_panel_lines(series) for _, series in panels]
    xlim = _limits([x for ln in lines for _, x, _ in ln])
    for r, ((ylabel, _), ln) in enumerate(zip(panels, lines)):
        ax = grid[r][0]
        ax.xlim, ax.ylim = xlim, _ylim(ln)
        cid = cv.clip(ax)
        for a, b, c in spans:
            x0, x1 = (float(v) for v in ax.px(np.array([a, b])))
            x0, x1 = max(x0, ax.left), min(x1, ax.left + ax.width)
            if x1 > x0:
                cv.parts.append(f'<rect x="{_f(x0)}" y="{_f(ax.top)}" width="{_f(x1 - x0)}" '
                                f'height="{_f(ax.height)}" fill="{_NAMED.get(c, c)}" '
                                'fill-opacity="0.12"/>')
        last = r == len(panels) - 1
        _frame(cv, ax, xlabels=last, xlabel=xlabel if last else "", ylabel=ylabel)
        _draw_all(cv, ax, cid, ln, ncols=min(len(ln), 4))
    if title:
        cv.text(cv.w / 2, 0.2 * _PT, title, size=11)
    return cv.uri()


def _draw_all(cv: _Canvas, ax: _Axes, cid: str, drawn: Sequence[tuple[Series, np.ndarray, np.ndarray]],
              *, ncols: int) -> None:
    """Draw each (series, x, y) in the colour cycle and the legend of the labelled ones."""
    cycle = [0]
    entries = []
    for s, x, y in drawn:
        color, ls = _parse_style(s.style, s.color, cycle)
        _draw_series(cv, ax, cid, x, y, color, ls, s.alpha)
        if s.label:
            entries.append((s.label, color, ls, s.alpha))
    _legend(cv, ax, entries, ncols=ncols)


def xy_plot(series: Sequence[Series], *, xlabel: str, ylabel: str, title: str = "",
            equal: bool = True, size_in: float = 4.6) -> str:
    """One x-y plot (a path seen from above); ``equal``: one metre is as long on both axes."""
    cv, grid = _layout(1, 1, height_in=size_in, width_in=size_in * 1.15)
    ax = grid[0][0]
    drawn = []
    for s in series:
        step = max(1, np.size(s.x) // (2 * MAX_POINTS))
        drawn.append((s, np.asarray(s.x, float)[::step], np.asarray(s.y, float)[::step]))
    xlim = _limits([x for _, x, _ in drawn])
    ylim = _limits([y for _, _, y in drawn])
    if equal:  # widen the tighter axis about its centre (matplotlib's adjustable="datalim")
        sx, sy = (xlim[1] - xlim[0]) / ax.width, (ylim[1] - ylim[0]) / ax.height
        if sx > sy:
            c, half = sum(ylim) / 2, sx * ax.height / 2
            ylim = (c - half, c + half)
        else:
            c, half = sum(xlim) / 2, sy * ax.width / 2
            xlim = (c - half, c + half)
    ax.xlim, ax.ylim = xlim, ylim
    cid = cv.clip(ax)
    _frame(cv, ax, xlabels=True, xlabel=xlabel, ylabel=ylabel, title=title)
    _draw_all(cv, ax, cid, drawn, ncols=1)
    return cv.uri()


def band_plot(panels: Sequence[tuple[str, np.ndarray, np.ndarray, float, float]], *,
              title: str = "", height_in: float = 1.6) -> str:
    """NIS-style plots: samples against a lower and upper bound.

    Parameters
    ----------
    panels : sequence of (label, t_s, value, lower, upper)
        ``t_s`` and ``value`` of shape (n,); the bounds are drawn as horizontal lines.
    """
    cv, grid = _layout(len(panels), 1, height_in=height_in, width_in=9.0)
    pts = [decimate(t, v) for _, t, v, _, _ in panels]
    xlim = _limits([x for x, _ in pts])
    for r, ((label, t, v, lo, hi), (x, y)) in enumerate(zip(panels, pts)):
        ax = grid[r][0]
        v = np.asarray(v, float)
        top = float(np.nanpercentile(v, 99.5)) if np.isfinite(v).any() else hi
        ax.xlim, ax.ylim = xlim, (0.0, max(hi * 1.5, top * 1.1))
        cid = cv.clip(ax)
        last = r == len(panels) - 1
        _frame(cv, ax, xlabels=last, xlabel="t (s)" if last else "", ylabel=label)
        _draw_series(cv, ax, cid, x, y, _CYCLE[0], ".", 1.0, marker_pt=1.5)
        for b in (lo, hi):
            yb = float(ax.py(np.array(b)))
            if ax.top <= yb <= ax.top + ax.height:
                cv.line(ax.left, yb, ax.left + ax.width, yb, color=_NAMED["tab:red"],
                        width=0.8, dash=_DASH["--"])
    if title:
        cv.text(cv.w / 2, 0.2 * _PT, title, size=11)
    return cv.uri()


def scatter_plot(panels: Sequence[tuple[str, np.ndarray, np.ndarray]], *, xlabel: str,
                 ylabel: str, title: str = "") -> str:
    """Side-by-side scatter panels (predicted against measured), with the identity line."""
    cv, grid = _layout(1, len(panels), height_in=2.8, width_in=9.0)
    for c, (label, x, y) in enumerate(panels):
        ax = grid[0][c]
        x, y = np.asarray(x, float), np.asarray(y, float)
        k = np.isfinite(x) & np.isfinite(y)
        if k.sum() > 1500:
            k = np.flatnonzero(k)[:: max(1, int(k.sum()) // 1500)]
        xs, ys = x[k], y[k]
        ax.xlim, ax.ylim = _limits([xs]), _limits([ys])
        cid = cv.clip(ax)
        _frame(cv, ax, xlabels=True, xlabel=xlabel, ylabel=ylabel if c == 0 else "",
               title=label)
        _draw_series(cv, ax, cid, xs, ys, _CYCLE[0], ".", 0.5, marker_pt=1.2)
        if xs.size:
            lo = float(min(xs.min(), ys.min()))
            hi = float(max(xs.max(), ys.max()))
            _draw_series(cv, ax, cid, np.array([lo, hi]), np.array([lo, hi]), "#000000",
                         "-", 1.0)
    if title:
        cv.text(cv.w / 2, 0.2 * _PT, title, size=11)
    return cv.uri()


@dataclass(frozen=True)
class TrendPanel:
    """One parameter against flight order: values, 2-sigma half-widths, flagged flights.

    ``value`` and ``half_width`` have shape (n,) (NaN: not identified / no interval);
    ``jumped`` and ``outside`` are indices of flights marked with a square (a jump from the
    previous flight) and a cross (outside a band)."""

    ylabel: str
    value: np.ndarray
    half_width: np.ndarray
    jumped: Sequence[int] = ()
    outside: Sequence[int] = ()


def _marks(xs: np.ndarray, ys: np.ndarray, shape: str, r: float) -> str:
    """Path data of squares (``"s"``) or crosses (``"x"``) of half-size ``r`` pt."""
    ok = np.isfinite(xs) & np.isfinite(ys)
    if shape == "s":
        return "".join([f"M{x - r:.1f} {y - r:.1f}h{2 * r:.1f}v{2 * r:.1f}h{-2 * r:.1f}z"
                        for x, y in zip(xs[ok].tolist(), ys[ok].tolist())])
    return "".join([f"M{x - r:.1f} {y - r:.1f}l{2 * r:.1f} {2 * r:.1f}M{x - r:.1f} {y + r:.1f}"
                    f"l{2 * r:.1f} {-2 * r:.1f}" for x, y in zip(xs[ok].tolist(),
                                                               ys[ok].tolist())])


def _trend_panel(cv: _Canvas, ax: _Axes, p: TrendPanel, x: np.ndarray) -> None:
    v = np.asarray(p.value, float)
    e = np.where(np.isfinite(p.half_width), np.asarray(p.half_width, float), 0.0)
    ax.xlim, ax.ylim = (-0.5, max(len(x) - 0.5, 0.5)), _limits([v - e, v + e])
    cid = cv.clip(ax)
    _frame(cv, ax, xlabels=False, ylabel=p.ylabel)
    px, lo, hi, pv = ax.px(x), ax.py(v - e), ax.py(v + e), ax.py(v)
    ok = np.isfinite(pv) & (e > 0)
    bars = "".join([f"M{a:.1f} {b:.1f}V{c:.1f}M{a - 3:.1f} {b:.1f}h6M{a - 3:.1f} {c:.1f}h6"
                    for a, b, c in zip(px[ok].tolist(), lo[ok].tolist(), hi[ok].tolist())])
    if bars:
        cv.parts.append(f'<path clip-path="url(#{cid})" d="{bars}" stroke="#93c5fd" '
                        'stroke-width="1"/>')
    _draw_series(cv, ax, cid, x, v, "#2563eb", ".", 1.0, marker_pt=5.0)
    for idx, shape, color in ((p.jumped, "s", "#b42318"), (p.outside, "x", "#b45309")):
        i = np.asarray(list(idx), int)
        d = _marks(px[i], pv[i], shape, 4.5 if shape == "s" else 3.5) if i.size else ""
        if d:
            cv.parts.append(f'<path clip-path="url(#{cid})" d="{d}" stroke="{color}" '
                            'stroke-width="1.5"/>')


def trend_plot(panels: Sequence[TrendPanel], labels: Sequence[str], *, title: str = "",
               height_in: float = 1.9) -> str:
    """Stacked panels of parameters against flight order (the fleet report's trends):
    estimate dots with 2-sigma bars, squares on jumps, crosses on flights outside a band;
    ``labels`` (one per flight, ``\\n`` splits a label in lines) under the last panel."""
    n = len(labels)
    cv, grid = _layout(len(panels), 1, height_in=height_in, width_in=9.0)
    cv.h += 0.8 * _PT  # room under the last panel for the slanted flight labels
    x = np.arange(n, dtype=float)
    for r, p in enumerate(panels):
        _trend_panel(cv, grid[r][0], p, x)
    ax = grid[-1][0]
    bottom = ax.top + ax.height
    step = max(1, n // 16)
    for i in range(0, n, step):
        xi = float(ax.px(np.array(x[i])))
        for k, line in enumerate(labels[i].split("\n")):
            cv.parts.append(f'<text x="{_f(xi)}" y="{_f(bottom + 8 + 7 * k)}" font-size="6" '
                            f'text-anchor="end" fill="#000000" transform="rotate(-60 '
                            f'{_f(xi)} {_f(bottom + 8 + 7 * k)})">{escape(line)}</text>')
    legend = [("estimate +/- 2 s.e.", "#2563eb"), ("jump from the previous flight", "#b42318"),
              ("flight outside a band", "#b45309")]
    x0 = cv.w / 2 - 200
    for k, (label, color) in enumerate(legend):
        cv.parts.append(f'<path d="M{_f(x0 + 140 * k)} 19.2h0" stroke="{color}" '
                        'stroke-width="5" stroke-linecap="round"/>')
        cv.text(x0 + 140 * k + 6, 22.0, label, size=_LEGEND_FONT, anchor="start")
    if title:
        cv.text(cv.w / 2, 10.0, title, size=9)
    return cv.uri()

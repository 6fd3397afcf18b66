"""Plots for the report: matplotlib's object API (no pyplot, no global backend), embedded as SVG.

Each figure is returned as a ``data:image/svg+xml;base64,...`` URI (``image/png`` for plots of
thousands of markers), so the report stays one self-contained file, line plots stay vector and
the ids inside one SVG cannot clash with those of another. Long series are decimated by min/max buckets (peaks survive) to keep the file small and
the report fast; the SVG output is deterministic (fixed hash salt, no date).
"""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

__all__ = [
    "MAX_POINTS",
    "Series",
    "band_plot",
    "decimate",
    "figure_uri",
    "new_figure",
    "scatter_plot",
    "time_plot",
    "xy_plot",
]

#: points per drawn line after decimation
MAX_POINTS = 900

_RC: dict[str, Any] = {
    "svg.hashsalt": "taqs-report",
    "svg.fonttype": "none",
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "lines.linewidth": 1.1,
    # text from logs (a vehicle id, a file name like "$\\frac$") is never mathtext
    "text.parse_math": False,
}


def _style() -> Any:
    """The report's matplotlib style as a context (rcParams restored on exit)."""
    return matplotlib.rc_context(_RC)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Series:
    """One line: ``x`` and ``y`` of equal length, a legend label and a matplotlib style."""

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


def new_figure(nrows: int = 1, ncols: int = 1, *, height_in: float = 2.4,
               width_in: float = 9.0, sharex: bool = True) -> tuple[Figure, np.ndarray]:
    """A figure and its axes array (always 2-D), sized for the report's column."""
    with _style():
        h = height_in * nrows
        fig = Figure(figsize=(width_in, h))
        axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
        # fixed margins in inches (a layout engine costs more than drawing the lines)
        fig.subplots_adjust(left=0.8 / width_in, right=1 - 0.15 / width_in,
                            bottom=0.5 / h, top=1 - 0.35 / h,
                            hspace=0.25 * 2.4 / height_in, wspace=0.25)
    return fig, axes


#: resolution of the raster (PNG) plots, dots per inch
PNG_DPI = 110


def figure_uri(fig: Figure, raster: bool = False) -> str:
    """Render ``fig`` to SVG (or PNG when ``raster``) and return it as a base64 data URI.

    Plots of many markers (NIS, innovations, scatter) are rasterised: SVG writes every marker
    as an element, which makes them slow to write and heavy to display.
    """
    buf = io.BytesIO()
    with _style():
        if raster:
            fig.savefig(buf, format="png", dpi=PNG_DPI, metadata={"Software": None})
            mime = "image/png"
        else:
            fig.savefig(buf, format="svg", metadata={"Date": None})
            mime = "image/svg+xml"
    return f"data:{mime};base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _draw(ax, series: Sequence[Series]) -> None:
    for s in series:
        x, y = decimate(s.x, s.y, MAX_POINTS // 2 if s.style.endswith(".") else MAX_POINTS)
        kw = {"color": s.color} if s.color is not None else {}
        ax.plot(x, y, s.style, label=s.label or None, alpha=s.alpha, **kw)
    if any(not s.autoscale for s in series):
        ys = [np.asarray(s.y, float) for s in series if s.autoscale]
        ys = [y[np.isfinite(y)] for y in ys]
        ys = [y for y in ys if y.size]
        if ys:
            lo = min(float(y.min()) for y in ys)
            hi = max(float(y.max()) for y in ys)
            pad = 0.08 * (hi - lo) if hi > lo else 0.1
            ax.set_ylim(lo - pad, hi + pad)
    if any(s.label for s in series):
        ax.legend(loc="upper right", ncols=min(len(series), 4))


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
    with _style():
        fig, axes = new_figure(len(panels), 1, height_in=height_in)
        for ax, (ylabel, series) in zip(axes[:, 0], panels):
            for a, b, c in spans:
                ax.axvspan(a, b, color=c, alpha=0.12, lw=0)
            _draw(ax, series)
            ax.set_ylabel(ylabel)
        axes[-1, 0].set_xlabel(xlabel)
        if title:
            fig.suptitle(title)
        markers = sum(np.size(s.x) for _, ser in panels for s in ser if s.style.endswith("."))
        return figure_uri(fig, raster=markers > 2000)


def xy_plot(series: Sequence[Series], *, xlabel: str, ylabel: str, title: str = "",
            equal: bool = True, size_in: float = 4.6) -> str:
    """One x-y plot (a path seen from above)."""
    with _style():
        fig, axes = new_figure(1, 1, height_in=size_in, width_in=size_in * 1.15, sharex=False)
        ax = axes[0, 0]
        for s in series:
            step = max(1, np.size(s.x) // (2 * MAX_POINTS))
            kw = {"color": s.color} if s.color is not None else {}
            ax.plot(s.x[::step], s.y[::step], s.style, label=s.label or None, alpha=s.alpha,
                    **kw)
        if equal:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if any(s.label for s in series):
            ax.legend(loc="upper right")
        if title:
            ax.set_title(title)
        return figure_uri(fig)


def band_plot(panels: Sequence[tuple[str, np.ndarray, np.ndarray, float, float]], *,
              title: str = "", height_in: float = 1.6) -> str:
    """NIS-style plots: samples against a lower and upper bound.

    Parameters
    ----------
    panels : sequence of (label, t_s, value, lower, upper)
        ``t_s`` and ``value`` of shape (n,); the bounds are drawn as horizontal lines.
    """
    with _style():
        fig, axes = new_figure(len(panels), 1, height_in=height_in)
        for ax, (label, t, v, lo, hi) in zip(axes[:, 0], panels):
            x, y = decimate(t, v)
            ax.plot(x, y, ".", ms=1.5, color="tab:blue")
            ax.axhline(lo, color="tab:red", ls="--", lw=0.8)
            ax.axhline(hi, color="tab:red", ls="--", lw=0.8)
            ax.set_ylabel(label)
            top = np.nanpercentile(v, 99.5) if np.isfinite(v).any() else hi
            ax.set_ylim(0, max(hi * 1.5, float(top) * 1.1))
        axes[-1, 0].set_xlabel("t (s)")
        if title:
            fig.suptitle(title)
        return figure_uri(fig, raster=True)


def scatter_plot(panels: Sequence[tuple[str, np.ndarray, np.ndarray]], *, xlabel: str,
                 ylabel: str, title: str = "") -> str:
    """Side-by-side scatter panels (predicted against measured), with the identity line."""
    with _style():
        fig, axes = new_figure(1, len(panels), height_in=2.8, width_in=9.0, sharex=False)
        for ax, (label, x, y) in zip(axes[0, :], panels):
            k = np.isfinite(x) & np.isfinite(y)
            if k.sum() > 1500:
                k = np.flatnonzero(k)[:: max(1, int(k.sum()) // 1500)]
            ax.plot(x[k], y[k], ".", ms=1.2, alpha=0.5)
            if np.size(x[k]):
                lo = float(min(np.min(x[k]), np.min(y[k])))
                hi = float(max(np.max(x[k]), np.max(y[k])))
                ax.plot([lo, hi], [lo, hi], "k-", lw=0.7)
            ax.set_title(label)
            ax.set_xlabel(xlabel)
        axes[0, 0].set_ylabel(ylabel)
        if title:
            fig.suptitle(title)
        return figure_uri(fig, raster=True)

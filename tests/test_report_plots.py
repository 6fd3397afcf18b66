"""The report's SVG plots: well-formed, literal text, gaps kept, ticks on round numbers."""

from __future__ import annotations

import base64
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from taqs.report._plots import Series, band_plot, nice_ticks, scatter_plot, time_plot, xy_plot

_NS = "{http://www.w3.org/2000/svg}"


def _svg(uri: str) -> ET.Element:
    head, data = uri.split(",", 1)
    assert head == "data:image/svg+xml;base64"
    return ET.fromstring(base64.b64decode(data))  # raises on malformed XML


@pytest.mark.parametrize("lo, hi", [(0.0, 92.0), (-0.1, 0.107), (3.0, 3.0004), (-250.0, 10.0)])
def test_ticks_are_round_and_inside(lo: float, hi: float) -> None:
    t = nice_ticks(lo, hi, target=5)
    assert 3 <= len(t) <= 11
    assert all(lo - 1e-12 <= v <= hi + 1e-12 for v in t)
    step = np.diff(t)
    np.testing.assert_allclose(step, step[0], rtol=1e-9)   # evenly spaced
    mant = step[0] / 10 ** np.floor(np.log10(step[0]))
    assert min(abs(mant - m) for m in (1, 2, 2.5, 5, 10)) < 1e-9


def test_time_plot_text_is_escaped_and_literal() -> None:
    t = np.linspace(0, 1, 20)
    root = _svg(time_plot([("<b>&</b> $\\frac$", [Series(t, t, label="a<b")])], title="x & y"))
    texts = [e.text for e in root.iter(f"{_NS}text")]
    assert "<b>&</b> $\\frac$" in texts and "a<b" in texts and "x & y" in texts


def test_nan_splits_a_line_and_markers_are_one_path() -> None:
    t = np.arange(10.0)
    y = t.copy()
    y[4] = np.nan
    root = _svg(time_plot([("y", [Series(t, y), Series(t, t + 1, style=".")])]))
    paths = [p.get("d") for p in root.iter(f"{_NS}path") if p.get("clip-path")]
    line, dots = paths
    assert line.count("M") == 2 and line.count("L") == 7        # 9 finite points, one gap
    assert dots.count("M") == 10 and dots.count("h0") == 10     # one dot per sample


def test_every_plot_kind_renders_with_empty_and_flat_data() -> None:
    e = np.array([])
    flat = np.ones(5)
    for uri in (time_plot([("a", [Series(e, e, "empty")]), ("b", [Series(flat, flat)])]),
                xy_plot([Series(flat, flat, "p")], xlabel="x", ylabel="y"),
                band_plot([("nis", np.arange(5.0), np.full(5, np.nan), 0.1, 3.0)]),
                scatter_plot([("p", flat, flat), ("q", e, e)], xlabel="a", ylabel="b")):
        root = _svg(uri)
        assert float(root.get("width").rstrip("pt")) > 0


def test_trend_plot_marks_jumps_outside_flights_and_intervals() -> None:
    """The fleet trend figure: a dot per identified flight, a 2-sigma bar where the interval is
    known, a square on each jump, a cross on each flight outside a band, a label per flight."""
    import re

    from taqs.report import TrendPanel, trend_plot

    v = np.array([1.0, 1.1, np.nan, 2.0])
    hw = np.array([0.1, np.nan, 0.1, 0.2])   # no bar where the interval is unknown or no value
    uri = trend_plot([TrendPanel("b_phi", v, hw, jumped=[3], outside=[1])],
                     ["d1\nf1.mcap", "d2\nf2.mcap", "d3\nf3.mcap", "d4\nf4.mcap"], title="t")
    _svg(uri)  # well-formed
    svg = base64.b64decode(uri.split(",", 1)[1]).decode("utf-8")
    bars = re.search(r'd="([^"]*)" stroke="#93c5fd"', svg)
    assert bars is not None and bars.group(1).count("V") == 2        # flights 1 and 4
    dots = re.search(r'd="([^"]*)" stroke="#2563eb" stroke-width="5"', svg)
    assert dots is not None and dots.group(1).count("h0") == 3       # three finite values
    assert re.search(r'd="M[^"]*z" stroke="#b42318"', svg)            # the square of the jump
    assert re.search(r'd="M[^"]*l[^"]*" stroke="#b45309"', svg)       # the cross
    assert all(f"f{k}.mcap" in svg for k in range(1, 5))


def _per_point(xs: np.ndarray, ys: np.ndarray, dots: bool) -> str:
    """The path text written point by point (the formatting the plots had before)."""
    out, prev = [], False
    for x, y in zip(xs.tolist(), ys.tolist()):
        ok = np.isfinite(x) and np.isfinite(y)
        if ok:
            out.append(f"M{x:.1f} {y:.1f}h0" if dots else f"{'L' if prev else 'M'}{x:.1f} {y:.1f}")
        prev = ok
    return "".join(out)


def test_path_text_is_the_per_point_text() -> None:
    """The lines' and markers' path data, formatted in one go, are the text of formatting each
    point (gaps at NaN and inf, rounding to 0.1 pt, negative zero); exact, a string compare."""
    from taqs.report._plots import _dots, _polyline

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(0, 40))
        xs = rng.normal(size=n) * rng.choice([1e-3, 1.0, 300.0])
        ys = rng.normal(size=n) * 100
        ys[rng.random(n) < 0.2] = np.nan
        xs[rng.random(n) < 0.05] = np.inf
        assert _polyline(xs, ys) == _per_point(xs, ys, dots=False)
        assert _dots(xs, ys) == _per_point(xs, ys, dots=True)

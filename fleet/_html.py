"""The fleet report: one self-contained HTML page (plots embedded as SVG, no network, no JS).

Sections: the batch at a glance; logs that failed (stage, exit-code class, message); flights
outside the paper's bands; parameter jumps between consecutive flights of a vehicle (the test
and its threshold stated); per vehicle, every identified parameter against flight order with
its 2-sigma interval; the fleet table itself.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from taqs.fleet._predict import PairPrediction, prediction_cards, prediction_section
from taqs.fleet._table import parameter_names
from taqs.fleet._trends import Jump, band_failures, parameter_drifts, parameter_jumps, plain
from taqs import __version__

__all__ = ["REPORT_HTML", "TREND_PARAMETERS", "build_fleet_report"]

REPORT_HTML = "fleet.html"

#: parameters plotted per vehicle (those present, in this order); every parameter is in the
#: jump and drift tests and in the fleet table
TREND_PARAMETERS = ("b_phi", "b_theta", "b_psi", "a_phi1", "a_theta1", "a_psi1", "tau_m",
                    "delay", "thrust_to_mass", "mass_eff", "ground_effect_kappa")

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;
max-width:1200px;
color:#222;padding:0 1em}
h1{font-size:1.6em}
h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #ddd;padding:.25em .5em;text-align:right}
th{background:#f4f4f4}td.l,th.l{text-align:left}
.ok{color:#1a7f37}.bad{color:#b42318;font-weight:600}.muted{color:#777}
.cards{display:flex;gap:1em;flex-wrap:wrap}
.card{border:1px solid #ddd;border-radius:6px;padding:.6em 1em}
.card b{font-size:1.4em;display:block}.scroll{overflow-x:auto}img{max-width:100%}
"""


def _e(x: object) -> str:
    return html.escape("" if x is None else str(x))


def _fmt(x: object, digits: int = 4) -> str:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return _e(x)
    if not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


def _trend_figure(vehicle: str, g: pd.DataFrame, params: Sequence[str], units: dict[str, str],
                  jumps: Sequence[Jump], fails: set[str]) -> str:
    """The vehicle's parameters against flight order, as an SVG data URI (``report.trend_plot``:
    no plotting library, a fraction of matplotlib's time per batch)."""
    from taqs.report import TrendPanel, trend_plot

    logs = g["log"].astype(str).to_list()
    ids = (g["result"] if "result" in g.columns else g["log"]).astype(str).to_list()
    bad = [i for i, r in enumerate(ids) if r in fails]
    panels = []
    for name in params:
        s = g[f"{name}_std"].astype(float).to_numpy()
        unit = units.get(name, "")
        panels.append(TrendPanel(
            ylabel=name + (f" [{unit}]" if unit else ""),
            value=g[name].astype(float).to_numpy(), half_width=2.0 * s,
            jumped=[ids.index(j.result_after) for j in jumps
                    if j.parameter == name and j.result_after in ids], outside=bad))
    labels = [f"{d or '?'}\n{lg[:18]}" for d, lg in zip(g["date"].to_list(), logs, strict=True)]
    return trend_plot(panels, labels, title=f"vehicle {vehicle}: parameters by flight")


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{_e(h)}</th>'
                 for i, h in enumerate(headers))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>'
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f'<div class="scroll"><table><tr>{th}</tr>{body}</table></div>'


def _trend_plots(ok: pd.DataFrame, vehicles: list[str], params: list[str],
                 units: dict[str, str], jumps: list[Jump], fail_logs: set[str]) -> list[str]:
    """The per-vehicle trend figures of the analysed flights ``ok`` (HTML parts)."""
    parts = []
    any_plot = False
    for vehicle in vehicles:
        g = ok[ok["vehicle"].astype(str) == vehicle]
        g = g.assign(_k=g["t0_utc"].fillna("~") if "t0_utc" in g.columns else "~")
        g = g.sort_values(["_k", "log"], kind="stable")
        plotted = [p for p in TREND_PARAMETERS if p in params] or list(params)[:8]
        shown = [p for p in plotted if np.isfinite(g[p].astype(float)).any()] if len(g) else []
        if not shown:
            continue
        any_plot = True
        img = _trend_figure(vehicle, g, shown, units,
                            [j for j in jumps if j.vehicle == vehicle], fail_logs)
        parts.append(f"<h3>{_e(vehicle)}</h3><img alt=\"parameter trends of {_e(vehicle)}\" "
                     f'src="{img}">')
    if not any_plot:
        parts.append('<p class="muted">No identified parameters yet.</p>')
    return parts


def _borrow_section(table: pd.DataFrame) -> str:
    """The flights replayed on their vehicle's identification flight (:mod:`fleet.borrow`),
    "" when none."""
    if "params_from" not in table.columns:
        return ""
    lent = table[table["params_from"].notna()]
    if not len(lent):
        return ""
    return ("<h2>Flights replayed on their vehicle's identification flight</h2>"
            '<p class="muted">These flights do not identify b_phi, b_theta and b_psi '
            "themselves (their own identification is in their row and PARAMS.json, as it "
            "is); their replay and the figures predicted by it use the PARAMS.json of the "
            "nearest-in-time flight of the same vehicle that does.</p>"
            + _table(["log", "vehicle", "parameters from"],
                     [[_e(r["log"]), _e(r["vehicle"]), _e(r["params_from"])]
                      for _, r in lent.iterrows()], left=3))


def _head(title: str, k: float, cards: Sequence[tuple[object, str, str]]) -> str:
    """The page's head, title, summary cards (value, label, CSS class) and the tests' note."""
    head = (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{_e(title)}</title>"
            f"<style>{_CSS}</style></head><body><h1>{_e(title)}</h1>")
    cards_html = '<div class="cards">' + "".join(
        f'<div class="card"><b class="{cls}">{val}</b>{_e(lab)}</div>'
        for val, lab, cls in cards) + "</div>"
    note = (f'<p class="muted">taqs {_e(__version__)}. Jump test between consecutive '
            f"analysed flights of a vehicle: |p2 - p1| &gt; {k:g} sqrt(s1^2 + s2^2), with s "
            "the standard errors (k = 2: about 4.6 % false alarms per pair and parameter "
            "for independent Gaussian estimates). Drift test per vehicle: weighted (1/s^2) "
            f"straight line against flight time, |slope| &gt; {k:g} se(slope), se inflated by "
            "the Birge ratio when the scatter exceeds the standard errors.</p>")
    return head + cards_html + note


def build_fleet_report(table: pd.DataFrame, *, k: float = 2.0, title: str = "Fleet report",
                       predictions: Sequence[PairPrediction] | None = None) -> str:
    """The fleet report of a fleet table, as one self-contained HTML document.

    Parameters
    ----------
    table : DataFrame
        The fleet table (:func:`fleet.build_fleet_table`).
    k : float
        Jump threshold in standard errors of the difference (see :mod:`fleet.trends`).
    predictions : sequence of PairPrediction, optional
        Each flight predicted from the vehicle's previous one (:mod:`fleet.predict`): a card
        and a section.
    """
    jumps = parameter_jumps(table, k)
    drifts = parameter_drifts(table, k)
    fails = band_failures(table)
    params = parameter_names(table)
    units: dict[str, str] = table.attrs.get("units", {})
    table = plain(table)  # its attrs are read above; pandas would deep-copy them per operation
    n = len(table)
    status = table["status"] if "status" in table.columns else pd.Series(dtype=object)
    analysed = status.isin(("ok", "partial"))
    n_ok = int(analysed.sum())
    n_failed = n - n_ok
    n_partial = int((status == "partial").sum())
    vehicles = sorted(table["vehicle"].dropna().astype(str).unique()) if n else []
    failed_flights = sorted({f.result for f in fails})
    parts = [_head(title, k, [
        (n, "flights", ""), (len(vehicles), "vehicles", ""), (n_ok, "analysed", "ok"),
        (n_failed, "logs failed", "bad" if n_failed else "ok"),
        (n_partial, "partial (a stage failed)", "bad" if n_partial else "ok"),
        (len(failed_flights), "flights outside a band", "bad" if failed_flights else "ok"),
        (len(jumps), "parameter jumps", "bad" if jumps else "ok"),
        (len(drifts), "parameter drifts", "bad" if drifts else "ok"),
        *prediction_cards(predictions)])]

    parts.append("<h2>Logs that failed or are partial</h2>")
    bad = table[status != "ok"] if n else table
    if len(bad):
        parts.append(_table(["log", "vehicle", "status", "stage", "exit code", "kind", "error"], [
            [_e(r["log"]), _e(r["vehicle"]), _e(r["status"]), _e(r.get("error_stage")),
             _e(r.get("error_exit_code")), _e(r.get("error_kind")), _e(r.get("error"))]
            for _, r in bad.iterrows()], left=7))
    else:
        parts.append('<p class="ok">None.</p>')

    parts.append(_borrow_section(table) + "<h2>Flights outside the paper's bands</h2>")
    if fails:
        parts.append(_table(["vehicle", "log", "figure", "measured", "band", "unit"], [
            [_e(f.vehicle), _e(f.log), _e(f.check), _fmt(f.measured), _fmt(f.bound), _e(f.unit)]
            for f in fails], left=3))
    else:
        parts.append('<p class="ok">None.</p>')

    parts.append("<h2>Parameter jumps beyond their uncertainty</h2>")
    if jumps:
        parts.append(_table(["vehicle", "parameter", "from", "to", "before", "after", "delta",
                             "z", "k"], [
            [_e(j.vehicle), _e(j.parameter), _e(j.log_before), _e(j.log_after),
             f"{_fmt(j.value_before)} &plusmn; {_fmt(j.std_before, 2)}",
             f"{_fmt(j.value_after)} &plusmn; {_fmt(j.std_after, 2)}", _fmt(j.delta),
             _fmt(j.z, 3), _fmt(j.k, 3)] for j in jumps], left=4))
    else:
        parts.append('<p class="ok">None.</p>')

    parts.append("<h2>Parameter drifts over a vehicle's flights</h2>")
    if drifts:
        parts.append(_table(["vehicle", "parameter", "slope per day", "se", "z", "flights",
                             "span (days)", "fitted change"], [
            [_e(d.vehicle), _e(d.parameter), _fmt(d.slope_per_day), _fmt(d.se_per_day, 2),
             _fmt(d.z, 3), str(d.n), _fmt(d.span_days, 3), _fmt(d.change)] for d in drifts],
            left=2))
    else:
        parts.append('<p class="ok">None.</p>')

    # the consecutive-flight predictions ("" without them), then the trends
    parts.append(prediction_section(predictions) + "<h2>Parameter trends per vehicle</h2>")
    parts.append('<p class="muted">The headline parameters; every parameter is in the jump and '
                 "drift tests above and in the fleet table below.</p>")
    ok = table[analysed] if n else table
    parts.extend(_trend_plots(ok, vehicles, params, units, jumps, set(failed_flights)))

    parts.append("<h2>Fleet table</h2>")
    shown_cols = [c for c in table.columns if c not in ("log_sha256",)]
    parts.append('<div class="scroll">' + table[shown_cols].to_html(
        index=False, na_rep="-", escape=True, float_format=lambda v: f"{v:.4g}",
        border=0) + "</div>")
    parts.append("</body></html>\n")
    return "".join(parts)


"""Report section: identification (parameters with intervals, fit and residual plots, validation).

PARAMS.json (``docs/params-schema.md``) is rendered as given: every parameter with its standard
error and the 95 % interval ``value +/- 1.96 std``; the fit and validation figures as the
identification reported them. The fit and residual plots are the open-loop model check of
:mod:`replay.open_loop`: the recorded inputs through the identified model, against the
recorded body rates, window by window.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from taqs.report._html import Raw, Section, esc, figure, fmt, table
from taqs.report._inputs import ReportInputs
from taqs.report._plots import Series, scatter_plot, time_plot
from taqs.report._sec_ekf import display_dict, display_name

__all__ = ["flatten_numbers", "parameter_rows", "sysid_section"]

Z95 = 1.959963984540054
DASH = "\u2013"


def _num(x: Any) -> float | None:
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def parameter_rows(params: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each parameter with value, std, unit and its 95 % interval (summary form)."""
    out: dict[str, dict[str, Any]] = {}
    table_ = params.get("parameters", {})
    if not isinstance(table_, Mapping):
        return out
    for name, entry in table_.items():
        if isinstance(entry, Mapping):
            v, s, unit = _num(entry.get("value")), _num(entry.get("std")), entry.get("unit")
        else:
            v, s, unit = _num(entry), None, None
        row: dict[str, Any] = {"value": v, "std": s, "unit": unit}
        if v is not None and s is not None:
            row["ci95"] = [v - Z95 * s, v + Z95 * s]
            row["rel_std_percent"] = 100.0 * s / abs(v) if v != 0 else None
        else:
            row["ci95"] = None
            row["rel_std_percent"] = None
        out[str(name)] = row
    return out


def flatten_numbers(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted path, scalar) pairs of every number, string or bool in a nested structure."""
    rows: list[tuple[str, Any]] = []
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            rows += flatten_numbers(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, (list, tuple)):
        if all(isinstance(v, (int, float)) for v in obj) and len(obj) <= 6:
            rows.append((prefix, "[" + ", ".join(fmt(float(v)) for v in obj) + "]"))
        else:
            for i, v in enumerate(obj):
                rows += flatten_numbers(v, f"{prefix}[{i}]")
    elif obj is not None:
        rows.append((prefix, obj))
    return rows


def _fit_rows(fit: Any) -> list[tuple[object, ...]]:
    """One row per channel and fitted signal, from the schema's
    ``{channel: {"method", "train": {signal: metrics}, "validation": {signal: metrics}}}``."""
    rows: list[tuple[object, ...]] = []
    if not isinstance(fit, Mapping):
        return rows
    for ch, f in fit.items():
        if not isinstance(f, Mapping):
            continue
        tr_: Any = f.get("train")
        va_: Any = f.get("validation")
        tr: Mapping[str, Any] = tr_ if isinstance(tr_, Mapping) else {}
        va: Mapping[str, Any] = va_ if isinstance(va_, Mapping) else {}
        for signal in sorted(set(tr) | set(va), key=lambda k: (k != "output", k)):
            a_: Any = tr.get(signal)
            b_: Any = va.get(signal)
            a: Mapping[str, Any] = a_ if isinstance(a_, Mapping) else {}
            b: Mapping[str, Any] = b_ if isinstance(b_, Mapping) else {}
            if not a and not b:
                continue
            rows.append((ch, f.get("method", "\u2013"), signal, fmt(_num(a.get("vaf_pct"))),
                         fmt(_num(b.get("vaf_pct"))), fmt(_num(a.get("theil_u"))),
                         fmt(_num(b.get("theil_u"))), fmt(_num(b.get("nrmse"))),
                         f"{a.get('n_samples', DASH)} / {b.get('n_samples', DASH)}"))
    return rows


def sysid_section(inp: ReportInputs, summary: dict[str, Any]) -> Section:
    """Identified parameters, fit, validation and the open-loop model check."""
    sec = Section("identification", "Identification")
    out: dict[str, Any] = {"status": "ok"}
    summary["identification"] = out
    params = inp.params
    if params is None:
        reason = inp.stage_errors.get("identification", "no PARAMS.json given and "
                                      "identification did not run")
        sec.status, sec.message = "missing", reason
        out.update({"status": "missing", "reason": reason})
        return sec
    out["source"] = inp.params_source
    rows = parameter_rows(params)
    out["parameters"] = rows
    out["fit"] = params.get("fit")
    out["warnings"] = list(params.get("warnings", []) or [])
    segs = params.get("segments", []) or []
    out["segments_count"] = len(segs) if isinstance(segs, list) else None
    dur = 0.0
    for s in segs if isinstance(segs, list) else []:
        if isinstance(s, Mapping):
            a, b = _num(s.get("t_start_s")), _num(s.get("t_end_s"))
            if a is not None and b is not None:
                dur += b - a
    out["segments_duration_s"] = dur if segs else None
    src = {"file": "read from the given PARAMS.json",
           "identified": "identified from this log for this report"}.get(
        str(inp.params_source), str(inp.params_source))
    sec.add(Raw(f"<p>Parameters {esc(src)}.</p>"))
    sec.add(table(["parameter", "value", "std", "95 % interval", "rel. std (%)", "unit"],
                  [(k, fmt(r["value"], 4), fmt(r["std"], 3),
                    f"[{fmt(r['ci95'][0], 4)}, {fmt(r['ci95'][1], 4)}]" if r["ci95"] else "\u2013",
                    fmt(r["rel_std_percent"], 2), r["unit"] or "\u2013")
                   for k, r in rows.items()], numeric=(1, 2, 4)))
    if out["warnings"]:
        items = "".join(f"<li>{esc(w if isinstance(w, str) else w.get('message', w))}</li>"
                        for w in out["warnings"])
        sec.add(Raw(f'<h3>Warnings</h3><ul class="warn">{items}</ul>'))
    if segs:
        sec.add(Raw(f"<p>{len(segs)} segment(s) used"
                    + (f", {fmt(dur)} s in all" if dur else "") + ".</p>"))
    fit = params.get("fit")
    if fit:
        _add_fit(sec, fit)
    ol = getattr(inp.replay, "open_loop", None) if inp.replay is not None else None
    if ol is not None and ol.success:
        out["model_check"] = _add_model_check(sec, ol)
    elif inp.replay is not None:
        err = getattr(inp.replay, "errors", {}).get("open_loop")
        msg = err or (ol.message if ol is not None else "the open-loop check did not run")
        out["model_check"] = None
        sec.status = "partial"
        sec.message = f"no model check: {msg}"
        out["status"] = "partial"
    return sec


def _add_fit(sec: Section, fit: Any) -> None:
    """The fit and held-out validation table, and every fit figure of PARAMS.json."""
    rows_fit = _fit_rows(fit)
    if rows_fit:
        sec.add(Raw("<h3>Fit and held-out validation (as identified)</h3>"),
                table(["channel", "method", "signal", "VAF train (%)", "VAF validation (%)",
                       "Theil U train", "Theil U validation", "NRMSE validation",
                       "samples train / validation"], rows_fit,
                      numeric=(3, 4, 5, 6, 7)))
    flat = flatten_numbers(fit)
    sec.add(Raw("<details><summary>Every fit figure of PARAMS.json</summary>"),
            table(["figure", "value"], [(k, fmt(v) if isinstance(v, float) else v)
                                        for k, v in flat], numeric=(1,)),
            Raw("</details>"))


def _add_model_check(sec: Section, ol: Any) -> dict[str, Any]:
    """The open-loop model check (recorded inputs through the identified model): its table
    and plots; returns its summary.json block."""
    comp = display_dict(ol.comparison)
    vaf = {display_name(k): v for k, v in ol.vaf_percent.items()}
    check = {"horizon_s": ol.horizon_s, "windows": ol.n_windows, "vaf_percent": vaf,
             "comparison": comp}
    names = ("p", "q", "r")
    rows2 = []
    for j, (name, ch) in enumerate(comp["channels"].items()):
        rows2.append((names[j], fmt(ch["rms"]), fmt(ch["p95_abs"]), fmt(ch["max_abs"]),
                      fmt(vaf[name])))
    sec.add(Raw(f"<h3>Model check: recorded inputs through the identified model</h3>"
                f"<p>{ol.n_windows} airborne windows of {fmt(ol.horizon_s)} s, each started "
                "from the recorded state and run open loop.</p>"),
            table(["rate", "RMS (deg/s)", "95th pct (deg/s)", "max (deg/s)", "VAF (%)"],
                  rows2, numeric=(1, 2, 3, 4)))
    panels = []
    for j, n in enumerate(names):
        panels.append((f"{n} (deg/s)", [
            Series(ol.t_s, np.rad2deg(ol.recorded_rad_s[:, j]), "recorded"),
            Series(ol.t_s, np.rad2deg(ol.predicted_rad_s[:, j]), "model, open loop", "-",
                   alpha=0.85)]))
    sec.add(figure(time_plot(panels), "Body rates: recorded (EKF) against the identified "
                   "model driven by the recorded /control thrusts, re-started each window."))
    res = [(f"residual {n} (deg/s)", [Series(ol.t_s, np.rad2deg(
        ol.predicted_rad_s[:, j] - ol.recorded_rad_s[:, j]), "", ".")])
        for j, n in enumerate(names)]
    sec.add(figure(time_plot(res, height_in=1.3), "Residuals (model minus recorded)."))
    sec.add(figure(scatter_plot([(n, np.rad2deg(ol.recorded_rad_s[:, j]),
                                  np.rad2deg(ol.predicted_rad_s[:, j]))
                                 for j, n in enumerate(names)],
                                xlabel="recorded (deg/s)", ylabel="model (deg/s)"),
                   "Model against recording; the line is a perfect fit."))
    return check

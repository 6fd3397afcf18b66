"""The fleet table: one row per flight, built from the result folders' manifests alone.

Columns, in order:

- identity: ``log`` (file name), ``vehicle``, ``vehicle_source`` (``metadata`` when the log's
  ``taqs.vehicle`` record has ``vehicle_id``, else ``folder``: the log's parent folder name),
  ``date`` (UTC, from the log's t0), ``t0_utc``, ``case``, ``controller``;
- status: ``status`` (``ok`` | ``partial``: an optional stage such as identification failed,
  the rest ran | ``failed``: a required stage failed), ``error_stage``, ``error_exit_code``
  (the exit-code class of :mod:`taqs.errors`), ``error_kind``, ``error`` (one line);
- the stages' row fields (fit, EKF consistency, data quality, ...), in the order they appear;
- parameters: ``<name>`` and ``<name>_std`` (standard error) for each identified parameter;
- the paper's figures: ``<check>`` (measured) and ``<check>_pass``; ``passed`` is True when
  every check of the flight passes, False when one fails, missing when there is none (a failed
  log or a flight without figures);
- ``log_sha256``, ``result`` (the result folder's name under ``logs/``).

The table holds no timings or host names, so the same logs give the same table on any
backend; per-stage timings are in each ``result.json`` (:func:`stage_timings`). The Parquet
file's schema metadata ``taqs.fleet`` holds the parameters' units and the figures' bands.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from taqs.fleet._results import iter_manifests
from taqs.flightlog import write_bytes_atomic, write_text_atomic

__all__ = [
    "IDENTITY_COLUMNS",
    "TABLE_CSV",
    "TABLE_PARQUET",
    "build_fleet_table",
    "check_names",
    "parameter_names",
    "stage_timings",
    "write_fleet_table",
]

TABLE_PARQUET = "fleet.parquet"
TABLE_CSV = "fleet.csv"

IDENTITY_COLUMNS = ["log", "vehicle", "vehicle_source", "date", "t0_utc", "case", "controller",
                    "status", "error_stage", "error_exit_code", "error_kind", "error"]
_RESERVED = set(IDENTITY_COLUMNS) | {"passed", "log_sha256", "result", "t0_ns"}


def _row(folder: Path, m: dict[str, Any]) -> tuple[dict[str, Any], list[str], list[str]]:
    stage_row = dict(m.get("row") or {})
    err = m.get("error") or {}
    row: dict[str, Any] = {
        "log": m.get("log", {}).get("name"),
        "vehicle": stage_row.pop("vehicle", None),
        "vehicle_source": stage_row.pop("vehicle_source", None),
        "date": stage_row.pop("date", None),
        "t0_utc": stage_row.pop("t0_utc", None),
        "case": stage_row.pop("case", None),
        "controller": stage_row.pop("controller", None),
        "status": m.get("status"),
        "error_stage": err.get("stage"),
        "error_exit_code": err.get("exit_code"),
        "error_kind": err.get("kind"),
        "error": err.get("message"),
    }
    stage_row.pop("t0_ns", None)
    for k, v in stage_row.items():
        if k not in _RESERVED:
            row[k] = v
    params = []
    for name, p in (m.get("parameters") or {}).items():
        row[name] = p.get("value")
        row[f"{name}_std"] = p.get("std")
        params.append(name)
    checks = []
    for c in m.get("checks") or []:
        row[c["name"]] = c.get("measured")
        row[f"{c['name']}_pass"] = bool(c.get("passed"))
        checks.append(c["name"])
    row["passed"] = (all(row[f"{c}_pass"] for c in checks)
                     if checks and m.get("status") in ("ok", "partial") else None)
    row["log_sha256"] = m.get("log", {}).get("sha256")
    row["result"] = folder.name
    return row, params, checks


def build_fleet_table(results: str | os.PathLike[str]) -> pd.DataFrame:
    """The fleet table of every log landed in ``results`` (sorted by vehicle, t0, log).

    ``DataFrame.attrs`` holds ``"parameters"`` (names, with ``"units"``) and ``"checks"``
    (name -> bound, unit, claim), which the fleet report uses.
    """
    rows: list[dict[str, Any]] = []
    params: dict[str, str] = {}
    checks: dict[str, dict[str, Any]] = {}
    for folder, m in iter_manifests(results):
        row, pnames, _ = _row(folder, m)
        rows.append(row)
        for n in pnames:
            params.setdefault(n, (m["parameters"][n].get("unit") or ""))
        for c in m.get("checks") or []:
            checks.setdefault(c["name"], {"bound": c.get("bound"), "unit": c.get("unit", ""),
                                          "claim": c.get("claim", "")})
    table = pd.DataFrame(rows)
    if table.empty:
        table = pd.DataFrame(columns=[*IDENTITY_COLUMNS, "passed", "log_sha256", "result"])
    front = [c for c in IDENTITY_COLUMNS if c in table.columns]
    tail = [c for c in ("passed", "log_sha256", "result") if c in table.columns]
    pcols = [c for n in params for c in (n, f"{n}_std") if c in table.columns]
    ccols = [c for n in checks for c in (n, f"{n}_pass") if c in table.columns]
    grouped = set(front) | set(tail) | set(pcols) | set(ccols)
    fields = [c for c in table.columns if c not in grouped]
    table = table[front + fields + pcols + ccols + tail]
    table = table.sort_values(["vehicle", "t0_utc", "log", "result"], na_position="last",
                              kind="stable").reset_index(drop=True)
    columns: dict[str, pd.Series] = {}
    for col in table.columns:
        series = table[col]
        vals = series.dropna()
        if col == "passed" or col.endswith("_pass"):
            series = series.astype("boolean")
        elif col == "error_exit_code":
            series = series.astype("Int64")
        elif len(vals) and all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
                               for v in vals):
            series = pd.to_numeric(series, errors="coerce").astype("float64")
        columns[col] = series
    table = pd.DataFrame(columns, index=table.index)
    table.attrs["parameters"] = list(params)
    table.attrs["units"] = params
    table.attrs["checks"] = checks
    return table


def write_fleet_table(table: pd.DataFrame, results: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``fleet.parquet`` and ``fleet.csv`` into ``results`` atomically; returns both."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as papq

    out = Path(results)
    plain = table.copy()
    plain.attrs = {}
    arrow = pa.Table.from_pandas(plain, preserve_index=False)
    # units of the parameters and bands of the figures travel with the Parquet file
    meta = dict(arrow.schema.metadata or {})
    meta[b"taqs.fleet"] = json.dumps({"units": table.attrs.get("units", {}),
                                      "checks": table.attrs.get("checks", {})}).encode()
    buf = io.BytesIO()
    papq.write_table(arrow.replace_schema_metadata(meta), buf)
    pq, csv = out / TABLE_PARQUET, out / TABLE_CSV
    write_bytes_atomic(pq, buf.getvalue())
    write_text_atomic(csv, plain.to_csv(index=False, lineterminator="\n"))
    return pq, csv


def stage_timings(results: str | os.PathLike[str]) -> pd.DataFrame:
    """Per log and stage wall time (s) from the manifests: columns log, stage, status, seconds."""
    rows = []
    for folder, m in iter_manifests(results):
        for s in m.get("stages") or []:
            rows.append({"result": folder.name, "stage": s.get("name"),
                         "status": s.get("status"), "seconds": s.get("seconds")})
    return pd.DataFrame(rows, columns=["result", "stage", "status", "seconds"])


def parameter_names(table: pd.DataFrame) -> list[str]:
    """Parameters in the table: columns ``X`` with a ``X_std`` beside them."""
    named = table.attrs.get("parameters")
    if named:
        return [p for p in named if p in table.columns]
    return [c for c in table.columns if f"{c}_std" in table.columns]


def check_names(table: pd.DataFrame) -> list[str]:
    """The paper's figures in the table: columns ``X`` with a ``X_pass`` beside them."""
    return [c for c in table.columns if f"{c}_pass" in table.columns]

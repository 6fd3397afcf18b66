"""Within a vehicle, a flight that does not identify its b_i is replayed on the vehicle's
identification flight's parameters (docs/fleet.md, "Parameters from the vehicle's
identification flight"; docs/deviations.md).

A flight *identifies itself* when its own PARAMS.json has ``b_phi``, ``b_theta`` and ``b_psi``
all with status ``identified``. Any other flight of a vehicle (a hover: no external
excitation, nothing identifiable; a square: only ``b_theta``) borrows the whole PARAMS.json of
the nearest-in-time (|t0 difference|, the earlier on a tie, then the result name) flight of
the same vehicle that identifies itself, for its replay and the paper's figures predicted by
it. One source, not a pooling: the b_i of one flight were fitted together with its a, c, d
and delays, so a mixture of flights' parameters is no identified model. The flight's own
identification (PARAMS.json, the table's parameter columns, its ``sysid`` error) is reported
as it is; its manifest, table row (``params_from``) and summary.json name the source. A
vehicle with no flight that identifies itself borrows nothing (the replay is skipped, as
before).

The borrowing is decided after every log of the batch has landed (a flight's own
identification is not known before), and a borrowing flight is re-run with the source's
PARAMS.json when what it should borrow (source log and that PARAMS.json's SHA-256) differs
from what its manifest records; so a changed identification flight re-runs its borrowers, and
a source that is gone or no longer identifies itself re-runs them without.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pandas as pd

from taqs.fleet._results import logs_dir, read_manifest

__all__ = ["B_NAMES", "borrow_plan", "identifies_itself", "borrowed_document", "recorded_borrow"]

B_NAMES = ("b_phi", "b_theta", "b_psi")


def identifies_itself(doc: dict[str, Any] | None) -> bool:
    """True when a PARAMS.json document has every b_i with status ``identified``."""
    params = (doc or {}).get("parameters") or {}
    return all((params.get(n) or {}).get("status") == "identified"
               and (params.get(n) or {}).get("value") is not None for n in B_NAMES)


def _read_params(folder: Path) -> tuple[dict[str, Any] | None, str]:
    """(PARAMS.json document, its SHA-256), (None, "") without a readable one."""
    try:
        raw = (folder / "PARAMS.json").read_bytes()
        return json.loads(raw), hashlib.sha256(raw).hexdigest()
    except (OSError, ValueError):
        return None, ""


def borrow_plan(results: Path, table: pd.DataFrame) -> dict[str, dict[str, Any] | None]:
    """Per analysed result (ok/partial, with a vehicle): what it borrows, or None.

    A borrow is ``{"log": source log name, "result": source result folder,
    "params_sha256": SHA-256 of the source's PARAMS.json, "document": its content}``.
    """
    plan: dict[str, dict[str, Any] | None] = {}
    if table.empty or not {"vehicle", "result", "status"} <= set(table.columns):
        return plan
    ok = table[table["status"].isin(("ok", "partial")) & table["vehicle"].notna()]
    base = logs_dir(results)
    for _, group in ok.groupby(ok["vehicle"].astype(str), sort=True):
        t0 = group["t0_ns"] if "t0_ns" in group else pd.Series(0, index=group.index)
        flights = []
        for result, t in zip(group["result"].astype(str), t0):
            doc, sha = _read_params(base / result)
            m = read_manifest(base / result) or {}
            name = str(m.get("log", {}).get("name", result))
            flights.append((result, float(t) if pd.notna(t) else 0.0, name, doc, sha))
        sources = [f for f in flights if identifies_itself(f[3])]
        for result, t, _name, doc, _sha in flights:
            if identifies_itself(doc) or not sources:
                plan[result] = None
                continue
            src = min(sources, key=lambda s: (abs(s[1] - t), s[1], s[0]))
            plan[result] = {"log": src[2], "result": src[0], "params_sha256": src[4],
                            "document": src[3]}
    return plan


def recorded_borrow(manifest: dict[str, Any] | None) -> tuple[str, str] | None:
    """(source result, params SHA-256) a landed result was run with, None if it borrowed
    nothing."""
    pf = (manifest or {}).get("params_from")
    if not isinstance(pf, dict):
        return None
    return str(pf.get("result", "")), str(pf.get("params_sha256", ""))


def borrowed_document(borrowed: dict[str, Any]) -> dict[str, Any]:
    """The PARAMS.json a borrowing flight is replayed on: the source's, with
    ``source.params_from`` naming where it came from."""
    doc = json.loads(json.dumps(borrowed["document"]))
    doc.setdefault("source", {})["params_from"] = {"log": borrowed["log"],
                                                   "params_sha256": borrowed["params_sha256"]}
    return doc

"""``taqs inspect``: what is in a flight log, and what is wrong with it."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from typing import Any

from taqs.flightlog import PROFILE_TOPICS, read_log
from taqs.flightlog import LogRead
from taqs.cli._common import safe_text
from taqs.progress import terminal_progress

__all__ = ["add_parser", "run", "summarize"]

_EXAMPLE = """\
examples:
  taqs inspect data/peer/hover_robust_ros2.mcap
  taqs inspect flight.mcap --json | jq '.topics["/imu"].rate_hz'

Lists every channel (topic, schema, message encoding, count, rate, time span) and the
data-quality findings (codes: flightlog/_findings.py). Rates of the profile's topics come
from header.stamp; of other channels, from the MCAP log time.
Exit 0 when the log is readable (findings or not), 2 when it is not usable (empty, not MCAP,
nothing decodable), 3 when a schema lacks a field the profile needs, 5 with --strict and an
error finding, 1 for a bug."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "inspect", help="list a log's topics, rates, time span and data-quality findings",
        description="List a flight log's topics, types, encodings, message counts, rates, "
        "time span and data-quality findings.", epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="MCAP flight log, or a PX4 .ulg")
    p.add_argument("--json", action="store_true",
                   help='print JSON: {"topics": {"/imu": {"count", "type", "rate_hz", ...}}, '
                   '"findings": [...], ...}')
    p.add_argument("--strict", action="store_true",
                   help="exit 5 if a finding has severity error")
    p.set_defaults(func=run)


def _rate(n: int, span_s: float | None) -> float | None:
    if n < 2 or not span_s or span_s <= 0:
        return None
    return (n - 1) / span_s


def summarize(res: LogRead) -> dict[str, Any]:
    """The JSON document ``taqs inspect --json`` prints."""
    flight, scan = res.flight, res.scan
    topics: dict[str, dict[str, Any]] = {}
    order = {t: k for k, t in enumerate(PROFILE_TOPICS)}
    for cid, ch in sorted(scan.channels.items(),
                          key=lambda kv: (order.get(kv[1].topic, len(order)), kv[1].topic)):
        schema = scan.schemas.get(ch.schema_id)
        count = scan.message_counts.get(cid, 0)
        entry = topics.get(ch.topic)
        lt = scan.log_time_range.get(cid)
        if entry is None:
            entry = topics[ch.topic] = {
                "count": 0, "type": schema.name if schema else None,
                "encoding": ch.message_encoding,
                "schema_encoding": schema.encoding if schema else None,
                "decoded": ch.topic in flight.topics, "rows": None, "rate_hz": None,
                "t_start_s": None, "t_end_s": None, "profile": ch.topic in PROFILE_TOPICS,
                "_lt": lt,
            }
        else:
            if lt and entry["_lt"]:
                entry["_lt"] = (min(lt[0], entry["_lt"][0]), max(lt[1], entry["_lt"][1]))
        entry["count"] += count
    for topic, entry in topics.items():
        lt = entry.pop("_lt")
        df = flight.topics.get(topic)
        if df is not None and len(df):
            t = df.index.to_numpy()
            entry["rows"] = len(df)
            entry["t_start_s"], entry["t_end_s"] = float(t.min()), float(t.max())
            entry["rate_hz"] = _rate(len(df), float(t.max() - t.min()))
        elif df is not None:
            entry["rows"] = 0
        elif lt is not None:
            entry["rate_hz"] = _rate(entry["count"], (lt[1] - lt[0]) / 1e9)
    span = flight.duration_s
    return {
        "path": scan.path,
        "size_bytes": scan.size,
        "profile": scan.profile,
        "library": scan.library,
        "encoding": flight.encoding,
        "t0_ns": flight.t0_ns if flight.topics else None,
        "duration_s": span,
        "chunks": scan.chunk_count,
        "compression": sorted(scan.compressions),
        "summary": scan.has_summary,
        "attachments": scan.attachment_count,
        "topics": topics,
        "metadata": flight.metadata,
        "findings": [f.to_dict() for f in flight.findings],
    }


def summarize_ulog(path: str) -> dict[str, Any]:
    """The ``inspect`` document of a PX4 ULog: the profile topics its import makes (the ULog
    is imported as ``import-ulog`` would; the MCAP-only keys are None)."""
    import os

    from taqs.flightlog import import_ulog

    flight = import_ulog(path)
    topics: dict[str, dict[str, Any]] = {}
    for topic, df in flight.topics.items():
        t = df.index.to_numpy()
        topics[topic] = {"count": len(df), "type": flight.types.get(topic), "encoding": None,
                         "schema_encoding": None, "decoded": True, "rows": len(df),
                         "rate_hz": _rate(len(df), float(t.max() - t.min())) if len(df) else None,
                         "t_start_s": float(t.min()) if len(df) else None,
                         "t_end_s": float(t.max()) if len(df) else None,
                         "profile": topic in PROFILE_TOPICS}
    return {"path": path, "size_bytes": os.path.getsize(path), "profile": "px4 ulog",
            "library": None, "encoding": None, "t0_ns": flight.t0_ns if flight.topics else None,
            "duration_s": flight.duration_s, "chunks": None, "compression": [],
            "summary": None, "attachments": None, "topics": topics,
            "metadata": flight.metadata, "findings": [f.to_dict() for f in flight.findings]}


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _text(doc: dict[str, Any]) -> str:
    if doc["chunks"] is None:  # a PX4 ULog: no MCAP container facts
        lines = [f"{doc['path']}: {doc['size_bytes']} bytes, {doc['profile']}, imported"]
    else:
        lines = [(f"{doc['path']}: {doc['size_bytes']} bytes, profile {doc['profile']!r}, "
                  f"encoding {doc['encoding'] or 'mixed/none'}, {doc['chunks']} chunk(s) "
                  f"({', '.join(c or 'uncompressed' for c in doc['compression']) or '-'}), "
                  f"summary {'yes' if doc['summary'] else 'no'}")]
    boot = str(doc["metadata"].get("taqs.flight", {}).get("time_base", "")).startswith("boot")
    if doc["t0_ns"] is not None and boot:
        lines.append(f"time span: {doc['duration_s']:.3f} s from {doc['t0_ns'] / 1e9:.3f} s "
                     "after the flight computer's boot (the log has no UTC time)")
    elif doc["t0_ns"] is not None:
        start = _dt.datetime.fromtimestamp(doc["t0_ns"] / 1e9, tz=_dt.UTC)
        lines.append(f"time span: {doc['duration_s']:.3f} s from "
                     f"{start.isoformat(timespec='milliseconds')} (t0_ns {doc['t0_ns']})")
    rows = [("topic", "type", "enc", "count", "rate_hz", "t_start_s", "t_end_s")]
    for topic, e in doc["topics"].items():
        rows.append((topic, e["type"] or "-", e["encoding"] or "-", str(e["count"]),
                     _fmt(e["rate_hz"], ".2f"), _fmt(e["t_start_s"], ".3f"),
                     _fmt(e["t_end_s"], ".3f")))
    if len(rows) > 1:
        w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        for k, r in enumerate(rows):
            lines.append("  " + "  ".join(c.ljust(w[i]) if i < 3 else c.rjust(w[i])
                                          for i, c in enumerate(r)))
    else:
        lines.append("  (no channels)")
    for name, md in doc["metadata"].items():
        lines.append(f"metadata {name}: " + ", ".join(f"{k}={v}" for k, v in md.items()))
    fs = doc["findings"]
    lines.append(f"findings: {len(fs) or 'none'}")
    for f in fs:
        where = f" {f['topic']}:" if f["topic"] else ""
        lines.append(f"  {f['severity']:<7} {f['code']}:{where} {f['message']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if str(args.log).lower().endswith(".ulg"):  # a PX4 ULog, as ekf-replay and batch take it
        doc = summarize_ulog(args.log)
    else:
        with terminal_progress("reading", unit="B") as progress:
            res = read_log(args.log, strict=args.strict, progress=progress)
        doc = summarize(res)
    if args.json:
        json.dump(doc, sys.stdout, indent=2, allow_nan=False, default=str)
        sys.stdout.write("\n")
    else:
        print(safe_text(_text(doc)))  # metadata and names from the log: no escape sequences
    return 0

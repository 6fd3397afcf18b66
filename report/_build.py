"""Assemble the report: the sections in order, the summary beside them, atomic outputs."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from taqs.flightlog import flight_record
from taqs.flightlog import atomic_outputs
from taqs.report._html import Section, render_document
from taqs.report._inputs import ReportInputs
from taqs.report._sec_ekf import ekf_section
from taqs.report._sec_flight import flight_section, log_summary, quality_section
from taqs.report._sec_replay import claims_section, replay_section
from taqs.report._sec_step import step_section
from taqs.report._sec_sysid import sysid_section
from taqs.report._summary import SCHEMA_NAME, SCHEMA_VERSION, dumps, validate_summary
from taqs.progress import ProgressCallback

__all__ = ["Report", "build_report", "write_report"]


@dataclass(frozen=True)
class Report:
    """A rendered report: the HTML page and the summary (every number of the page)."""

    html: str
    summary: dict[str, Any]


_SECTIONS = (flight_section, quality_section, ekf_section, sysid_section, replay_section,
             claims_section, step_section)


def build_report(inp: ReportInputs, *, title: str | None = None,
                 progress: ProgressCallback | None = None) -> Report:
    """Render ``inp`` as a :class:`Report`.

    The sections are the flight, data quality, the EKF, identification, replay and the
    paper's claims; a section whose inputs are missing says why instead of failing the report.
    """
    from taqs import __version__

    summary: dict[str, Any] = {
        "schema": SCHEMA_NAME, "schema_version": SCHEMA_VERSION,
        "generated_by": {"tool": "taqs", "version": __version__,
                         "stages_s": dict(inp.timings_s),
                         "state_source": (inp.state_source.as_dict()
                                          if inp.state_source is not None else None)},
    }
    summary["log"] = log_summary(inp)
    sections: list[Section] = []
    for i, fn in enumerate(_SECTIONS):
        sections.append(fn(inp, summary))
        if progress is not None:
            progress(i + 1, len(_SECTIONS))
    # the claims table leads: it is the answer to the user's question
    order = ["claims", "flight", "quality", "ekf", "identification", "step_response", "replay"]
    sections.sort(key=lambda s: order.index(s.id) if s.id in order else len(order))
    summary["generated_by"]["status"] = {s.id: s.status for s in sections}
    validate_summary(summary)
    path = summary["log"]["path"]
    name = os.path.basename(path) if path else "flight"
    rec = flight_record(inp.flight)
    meta = [name]
    if rec.case:
        meta.append(f"case {rec.case}")
    if rec.controller:
        meta.append(f"controller {rec.controller}")
    if summary["log"].get("t0_utc"):
        meta.append(f"recorded {summary['log']['t0_utc']}")
    dur = summary.get("flight", {}).get("duration_s")
    if dur:
        meta.append(f"{dur:.1f} s")
    html = render_document(title or f"TAQS flight report: {name}", meta, sections,
                           footer=f"taqs {__version__}; every number of this page is in "
                                  "summary.json (docs/summary-schema.md).")
    return Report(html=html, summary=summary)


def write_report(report: Report, html_path: str | os.PathLike[str],
                 summary_path: str | os.PathLike[str] | None = None) -> None:
    """Write the HTML (and the summary JSON) atomically, both or neither (a full disk at the
    page leaves the old summary and the old page)."""
    with atomic_outputs([html_path, summary_path]) as (html_tmp, summary_tmp):
        if summary_tmp is not None:
            summary_tmp.write_text(dumps(report.summary), encoding="utf-8")
        assert html_tmp is not None
        html_tmp.write_text(report.html, encoding="utf-8")


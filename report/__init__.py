"""report: the validation report of a flight -- one self-contained HTML file and summary.json.

Running what is missing
    :func:`prepare_inputs` (EKF, identification, replay) -> :class:`ReportInputs`
    :func:`ekf_view` (an ``estimation.EstimationResult`` as the report's :class:`EkfView`)
    :func:`best_trajectory` (the states the report judges, by the pipeline's one rule)
Rendering and writing
    :func:`build_report` -> :class:`Report` (``html``, ``summary``); :func:`write_report` (atomic)
summary.json (schema ``docs/summary-schema.md``)
    :data:`SCHEMA_NAME`, :data:`SCHEMA_VERSION`, :func:`validate_summary`, :func:`dumps`
Inputs
    :class:`ReportInputs`, :class:`EkfView`, :class:`SensorConsistency`, :class:`LogInfo`

Sections (modules ``sec_*``): the paper's claims, the flight, data quality, the EKF,
identification, replay. Plots: :mod:`report.plots` (SVG written directly, inline; :func:`trend_plot` and
:class:`TrendPanel`: parameters against flight order, the fleet report's trends);
HTML: :mod:`report.html` (inline CSS, no script, nothing fetched).
"""

from taqs.report._build import Report, build_report, write_report
from taqs.report._inputs import EkfView, LogInfo, ReportInputs, SensorConsistency
from taqs.report._pipeline import ekf_view, prepare_inputs
from taqs.report._plots import TrendPanel, trend_plot
from taqs.report._sec_flight import best_trajectory
from taqs.report._summary import SCHEMA_NAME, SCHEMA_VERSION, dumps, json_safe, validate_summary

__all__ = [
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "EkfView",
    "LogInfo",
    "Report",
    "ReportInputs",
    "SensorConsistency",
    "TrendPanel",
    "build_report",
    "dumps",
    "ekf_view",
    "json_safe",
    "prepare_inputs",
    "trend_plot",
    "validate_summary",
    "write_report",
    "best_trajectory",
]

"""fleet: identification and reports over many flights and vehicles, locally or on Dask.

Batch
    :func:`run_batch` -- every log of folders/globs through the pipeline into a results
    folder; failed logs recorded, up-to-date logs skipped, results landed atomically per log.
    :class:`BatchResult`, :class:`LogStatus` -- what a batch did.
    :class:`BatchSettings` -- settings hashed into each log's up-to-date key.
    :func:`find_logs` -- the ``.mcap``/``.ulg`` logs named by folders, globs and files.
    :func:`plan_batch` -- what a batch would do (``taqs batch --plan``);
    :func:`check_settings` -- the stages' settings checked before any log runs.

Pipeline (the per-log work; :mod:`fleet.pipeline` wires the toolkit's stages)
    :class:`Stage`, :class:`StageContext`, :class:`Parameter`, :class:`Check` -- the stage
    interface; :func:`default_stages` -- import, read, EKF, identification, replay, report.
    :func:`process_log` -- one log through a stage list (what a worker runs).

Fleet table and report
    :func:`build_fleet_table`, :func:`write_fleet_table` -- one row per flight, Parquet + CSV.
    :func:`stage_timings` -- per log and stage wall time from the result manifests.
    :func:`parameter_jumps`, :func:`parameter_drifts`, :func:`band_failures` -- across the
    flights of a vehicle: steps beyond their uncertainty, slow trends, the paper's bands.
    :func:`build_fleet_report` -- the self-contained HTML fleet report.
    :func:`predict_consecutive`, :class:`PairPrediction` -- each flight of a vehicle predicted
    from its previous one (``taqs predict``'s code), in the table and the report.

Layout of a results folder and the up-to-date rule: :mod:`fleet.results`; the backends:
:mod:`fleet.executors`; the command: ``taqs batch`` (docs/fleet.md).
"""

from taqs.fleet._batch import BatchResult, LogStatus, plan_batch, run_batch
from taqs.fleet._discover import LogFile, find_logs
from taqs.fleet._html import build_fleet_report
from taqs.fleet._pipeline import check_settings, default_stages
from taqs.fleet._predict import PairPrediction, predict_consecutive
from taqs.fleet._runner import LogOutcome, LogTask, process_log
from taqs.fleet._settings import BatchSettings, settings_hash
from taqs.fleet._stage import Check, Parameter, Stage, StageContext
from taqs.fleet._table import build_fleet_table, stage_timings, write_fleet_table
from taqs.fleet._trends import (
    BandFailure, Drift, Jump, band_failures, parameter_drifts, parameter_jumps,
)

__all__ = [
    "BandFailure",
    "BatchResult",
    "BatchSettings",
    "Check",
    "Drift",
    "Jump",
    "LogFile",
    "LogOutcome",
    "LogStatus",
    "LogTask",
    "PairPrediction",
    "Parameter",
    "Stage",
    "StageContext",
    "band_failures",
    "build_fleet_report",
    "build_fleet_table",
    "default_stages",
    "find_logs",
    "parameter_drifts",
    "parameter_jumps",
    "predict_consecutive",
    "process_log",
    "run_batch",
    "settings_hash",
    "stage_timings",
    "write_fleet_table",
    "check_settings",
    "plan_batch",
]

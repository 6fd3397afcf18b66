"""A batch: find the logs, skip those up to date, run the rest, land results, build the table.

:func:`run_batch` is the library entry point of ``taqs batch``. Each log is independent: a log
that fails is recorded (stage, exit-code class, one-line message) and the batch goes on. A log
is up to date when its result folder records the same log content hash, settings hash and
toolkit version; those are skipped, so a batch stopped at any point (Ctrl-C, a killed job)
resumes where it was. Results land per log as they complete, atomically, so an interrupted
batch keeps every log that had finished.
"""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from taqs.fleet._borrow import borrow_plan, recorded_borrow
from taqs.fleet._discover import LogFile, find_logs
from taqs.fleet._executors import available_cores, failed_outcome, run_dask, run_processes
from taqs.fleet._handoff import PredictionKit
from taqs.fleet._html import REPORT_HTML, build_fleet_report
from taqs.fleet._predict import PairPrediction, predict_consecutive, prediction_columns
from taqs.fleet._results import batch_lock, is_up_to_date, land, read_manifest, recover, result_name
from taqs.fleet._runner import LogOutcome, LogTask, one_blas_thread
from taqs.fleet._settings import BatchSettings, file_sha256, settings_hash
from taqs.fleet._stage import Stage
from taqs.fleet._table import TABLE_CSV, TABLE_PARQUET, build_fleet_table, write_fleet_table
from taqs.flightlog import write_text_atomic
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback

__all__ = ["BatchResult", "LogStatus", "plan_batch", "run_batch"]


@dataclass(frozen=True)
class LogStatus:
    """What the batch did with one log: ``"ran"``, ``"partial"``, ``"failed"``, ``"up-to-date"``.

    ``error`` is the log's recorded error (for an up-to-date log, the one recorded earlier):
    the failure of a required stage, or for a partial log the first optional stage's.
    """

    log: str
    result: str
    action: str
    error: dict[str, Any] | None = None
    status: str = "ok"


@dataclass
class BatchResult:
    """The outcome of :func:`run_batch`.

    Attributes
    ----------
    logs : list of LogStatus
        One per input log, in input order.
    table : DataFrame
        The fleet table of every log in the results folder (this batch's and earlier ones').
    table_paths : tuple of Path
        ``fleet.parquet`` and ``fleet.csv``.
    report_path : Path or None
        ``fleet.html``.
    elapsed_s : float
        Wall time of the whole batch.
    predictions : list of PairPrediction
        Each analysed flight of a vehicle predicted from the one before it
        (:mod:`fleet.predict`; empty with ``predict=False``).
    """

    logs: list[LogStatus] = field(default_factory=list)
    table: pd.DataFrame = field(default_factory=pd.DataFrame)
    table_paths: tuple[Path, ...] = ()
    report_path: Path | None = None
    elapsed_s: float = 0.0
    backend: str = ""
    predictions: list[PairPrediction] = field(default_factory=list)

    @property
    def ran(self) -> list[LogStatus]:
        return [s for s in self.logs if s.action in ("ran", "partial", "failed")]

    @property
    def failed(self) -> list[LogStatus]:
        """Logs with an error: failed, or partial (an optional stage failed)."""
        return [s for s in self.logs if s.error is not None]

    @property
    def up_to_date(self) -> list[LogStatus]:
        return [s for s in self.logs if s.action == "up-to-date"]

    @property
    def success(self) -> bool:
        """True when no log of the batch is failed (run now or recorded earlier)."""
        return not self.failed


def _hash(log: LogFile) -> tuple[LogFile, str | None, int, str | None]:
    try:
        return log, file_sha256(str(log.path)), log.path.stat().st_size, None
    except OSError as exc:
        return log, None, 0, f"cannot read the log ({exc.strerror or exc})"


def plan_batch(logs: Sequence[LogFile], results: str | os.PathLike[str], settings: BatchSettings,
               stages: Sequence[Stage], *, force: bool = False, retry_failed: bool = False
               ) -> tuple[list[LogTask], list[LogStatus], list[LogOutcome]]:
    """Hash the logs and split them into tasks to run and logs already up to date.

    Returns the tasks, the statuses of the up-to-date logs, and outcomes for logs that cannot
    even be hashed (unreadable files: recorded as failed, exit class 2).
    """
    s_hash = settings_hash(settings, stages)
    base = Path(results) / "logs"
    tasks: list[LogTask] = []
    skipped: list[LogStatus] = []
    unreadable: list[LogOutcome] = []
    with ThreadPoolExecutor(max_workers=4) as pool:  # hashlib releases the GIL
        hashed = list(pool.map(_hash, logs))
    for log, sha, size, err in hashed:
        name = result_name(log.path)
        task = LogTask(log_path=str(log.path), log_format=log.format, name=name,
                       sha256=sha or "", size_bytes=size, settings=settings,
                       settings_sha256=s_hash, stages=tuple(stages))
        if err is not None:
            unreadable.append(failed_outcome(task, "hash", f"{log.path}: {err}",
                                             kind="LogUnusableError", exit_code=2))
            continue
        manifest = read_manifest(base / name)
        if not force and is_up_to_date(manifest, sha256=sha or "", settings_sha256=s_hash,
                                       retry_failed=retry_failed):
            assert manifest is not None
            skipped.append(LogStatus(str(log.path), name, "up-to-date", manifest.get("error"),
                                     str(manifest.get("status"))))
        else:
            tasks.append(task)
    return tasks, skipped, unreadable


def _outcomes(tasks: list[LogTask], jobs: int, dask: Any) -> Iterator[LogOutcome]:
    if dask is not None:
        yield from run_dask(tasks, dask, workers=jobs)
    else:
        yield from run_processes(tasks, jobs)


_OUTPUTS_KEY = ".fleet-outputs.sha256"


def _write_outputs(table: pd.DataFrame, out: Path, settings: BatchSettings, report: bool,
                   predictions: Sequence[PairPrediction] | None = None
                   ) -> tuple[tuple[Path, ...], Path | None]:
    """Write the fleet table and report, unless the ones on disk were made from this table.

    The key is the SHA-256 of the table's CSV, the report's threshold and the toolkit version,
    kept beside them; a rerun that changed nothing rewrites nothing.
    """
    from taqs import __version__

    csv = table.to_csv(index=False, lineterminator="\n")
    key = hashlib.sha256(f"{csv}\n{settings.jump_sigma!r}\n{report}\n{__version__}".encode()
                         ).hexdigest()
    key_path = out / _OUTPUTS_KEY
    pq, csv_path, html = out / TABLE_PARQUET, out / TABLE_CSV, out / REPORT_HTML
    have = [pq, csv_path] + ([html] if report else [])
    try:
        same = key_path.read_text(encoding="utf-8").strip() == key and all(p.is_file()
                                                                            for p in have)
    except OSError:
        same = False
    if not same:
        write_fleet_table(table, out)
        if report:
            write_text_atomic(html, build_fleet_report(table, k=settings.jump_sigma,
                                                       predictions=predictions))
        write_text_atomic(key_path, key + "\n")
    return (pq, csv_path), (html if report else None)


#: the most (bytes, about) the batch keeps of its logs' hand-offs to the predictions
#: (:mod:`fleet.handoff`); the predictions of the logs beyond it read their result folders
KIT_BUDGET_BYTES = 256 * 2**20


def _keep_kit(kits: dict[str, PredictionKit], outcome: LogOutcome) -> None:
    """Keep ``outcome``'s hand-off for the predictions, within :data:`KIT_BUDGET_BYTES`
    (a log run again replaces its earlier one)."""
    kits.pop(outcome.name, None)
    kit = outcome.handoff
    if kit is not None and sum(k.nbytes for k in kits.values()) + kit.nbytes \
            <= KIT_BUDGET_BYTES:
        kits[outcome.name] = kit


def _run_and_land(tasks: list[LogTask], out: Path, n_jobs: int, dask: Any,
                  statuses: dict[str, LogStatus], progress: ProgressCallback | None,
                  done: int, total: int, kits: dict[str, PredictionKit] | None = None) -> None:
    """Run ``tasks``, land each outcome as it completes and record its status (and keep
    its hand-off in ``kits``)."""
    if not tasks:
        return
    for outcome in _outcomes(tasks, n_jobs, dask):
        land(outcome, out)
        if kits is not None:
            _keep_kit(kits, outcome)
        path = outcome.manifest["log"]["path"]
        action = {"ok": "ran", "partial": "partial"}.get(outcome.manifest["status"], "failed")
        statuses[path] = LogStatus(path, outcome.name, action, outcome.manifest.get("error"),
                                   outcome.manifest["status"])
        done += 1
        if progress:
            progress(done, total)


def _borrow_tasks(logs: Sequence[LogFile], out: Path, table: pd.DataFrame,
                  settings: BatchSettings, stages: Sequence[Stage], handoff: bool = False
                  ) -> list[LogTask]:
    """The logs of this batch to re-run because what they borrow from their vehicle's
    identification flight (:func:`fleet.borrow.borrow_plan`) is not what they were run with.

    Only landed results made with these settings are considered (a failed log borrows
    nothing); the task carries the log's recorded content hash and stages of the landed run.
    """
    plan = borrow_plan(out, table)
    s_hash = settings_hash(settings, stages)
    tasks: list[LogTask] = []
    for lg in logs:
        name = result_name(lg.path)
        if name not in plan:
            continue
        m = read_manifest(out / "logs" / name)
        want = plan[name]
        if m is None or m.get("settings_sha256") != s_hash:
            continue
        have = recorded_borrow(m)
        if have == ((want["result"], want["params_sha256"]) if want else None):
            continue
        tasks.append(LogTask(log_path=str(lg.path), log_format=lg.format, name=name,
                             sha256=str(m["log"]["sha256"]),
                             size_bytes=int(m["log"].get("size_bytes", 0)),
                             settings=settings, settings_sha256=s_hash,
                             stages=tuple(stages), borrowed=want, handoff=handoff))
    return tasks


def _lend_and_predict(logs: Sequence[LogFile], out: Path, *, table_settings: BatchSettings,
                      stages: Sequence[Stage], n_jobs: int, dask: Any,
                      statuses: dict[str, LogStatus], predict: bool,
                      kits: dict[str, PredictionKit] | None = None
                      ) -> tuple[pd.DataFrame, list[PairPrediction]]:
    """After the logs landed: re-run the flights that borrow their vehicle's identification
    flight's parameters (:mod:`fleet.borrow`), then the consecutive-flight predictions (from
    the workers' hand-offs ``kits``; on the local worker count); returns the fleet table and
    the predictions."""
    table = build_fleet_table(out)
    lend = _borrow_tasks(logs, out, table, table_settings, stages, handoff=kits is not None)
    if lend:  # flights re-run on their vehicle's identification flight's parameters
        _run_and_land(lend, out, n_jobs, dask, statuses, None, 0, 0, kits)
        table = build_fleet_table(out)
    if not predict:
        return table, []
    # local processes only: a Dask batch's client need not have cores to spare
    return table, predict_consecutive(out, table, kits=kits,
                                      jobs=n_jobs if dask is None else 1)


def run_batch(inputs: Sequence[str | os.PathLike[str]], results: str | os.PathLike[str], *,
              settings: BatchSettings | None = None, stages: Sequence[Stage] | None = None,
              jobs: int | None = None, dask: Any = None, force: bool = False,
              retry_failed: bool = False, report: bool = True,
              progress: ProgressCallback | None = None, predict: bool = True) -> BatchResult:
    """Run the pipeline over every log of ``inputs`` into ``results``; returns what it did.

    Parameters
    ----------
    inputs : sequence of path-like or str
        Folders (recursive), glob patterns or log files (``.mcap``, ``.ulg``).
    results : path-like
        The results folder (created). Its fleet table covers every log landed in it.
    settings : BatchSettings, optional
        Hashed into every log's up-to-date key (default: ``BatchSettings()``).
    stages : sequence of Stage, optional
        The per-log pipeline (default: :func:`fleet.default_stages`).
    jobs : int, optional
        Local worker processes, or the LocalCluster size with ``dask="local"`` (default: the
        cores available). ``1`` runs in this process.
    dask : str or distributed.Client, optional
        ``None`` for local processes; ``"local"`` for a LocalCluster; a scheduler address; or
        a connected ``distributed.Client``.
    force : bool
        Re-run every log even when up to date.
    retry_failed : bool
        Re-run logs whose recorded result is a failure (otherwise a failure with the same
        content and settings is up to date: it would fail again).
    report : bool
        Write ``fleet.html``.
    progress : callable, optional
        ``progress(done, total)`` in logs, up-to-date ones counted at once.
    predict : bool
        Predict each analysed flight of a vehicle from the one before it
        (:func:`fleet.predict_consecutive`, ``taqs predict``'s code; cached in
        ``predictions.json``): columns in the table, a section in ``fleet.html``.
    """
    t_start = time.perf_counter()
    settings = settings or BatchSettings()
    if stages is None:
        from taqs.fleet._pipeline import check_settings, default_stages

        check_settings(settings)  # a bad EKF config fails the batch, not every log
        stages = default_stages(settings)
    if not stages:
        raise ConfigError("the stage list is empty")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"jobs must be at least 1, not {jobs}")
    out = Path(results)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: results must be a folder")
    logs = find_logs(inputs, exclude=out)
    if not logs:
        raise ConfigError(f"no .mcap or .ulg log in {', '.join(str(i) for i in inputs)}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file on the path, no permission: a bad --out, not a bug
        raise ConfigError(f"{out}: cannot create the results folder "
                          f"({exc.strerror or exc})") from None
    n_jobs = jobs or available_cores()
    backend = (f"dask {dask if isinstance(dask, str) else 'client'}" if dask is not None
               else ("serial" if n_jobs == 1 else f"{n_jobs} processes"))
    statuses: dict[str, LogStatus] = {}
    # one BLAS thread for the whole batch (fleet.runner.one_blas_thread): this process's
    # predictions, and forked workers start with it (each log also sets it, for Dask)
    with batch_lock(out), one_blas_thread():
        recover(out)
        tasks, skipped, unreadable = plan_batch(logs, out, settings, stages, force=force,
                                                retry_failed=retry_failed)
        total = len(logs)
        done = 0
        for s in skipped:
            statuses[s.log] = s
        done += len(skipped)
        if progress:
            progress(done, total)
        for o in unreadable:
            land(o, out)
            statuses[o.manifest["log"]["path"]] = LogStatus(o.manifest["log"]["path"], o.name,
                                                            "failed", o.manifest["error"],
                                                            "failed")
            done += 1
        if progress and unreadable:
            progress(done, total)
        if tasks and dask is None:
            # once here, inherited by every forked worker (and in a serial batch before its
            # first log: the same imports, SciPy's lighter: fleet._imports)
            for warm in dict.fromkeys(st.warm for st in stages if st.warm is not None):
                warm()
            # what the imports made is set aside for the batch: the workers' (and this
            # process's) full collections no longer walk it (0.1 s each), forked pages stay
            # shared; unfrozen when the batch ends
            gc.freeze()
        # the workers hand the predictions what they have of each log (fleet.handoff)
        kits: dict[str, PredictionKit] | None = {} if predict else None
        if predict:
            tasks = [dataclasses.replace(t, handoff=True) for t in tasks]
        try:
            _run_and_land(tasks, out, n_jobs, dask, statuses, progress, done, total, kits)
            table, preds = _lend_and_predict(logs, out, table_settings=settings, stages=stages,
                                             n_jobs=n_jobs, dask=dask, statuses=statuses,
                                             predict=predict, kits=kits)
            table = prediction_columns(table, preds)
            paths, report_path = _write_outputs(table, out, settings, report,
                                                preds if predict else None)
        finally:
            gc.unfreeze()
    ordered = [statuses[str(lg.path)] for lg in logs if str(lg.path) in statuses]
    return BatchResult(logs=ordered, table=table, table_paths=paths, report_path=report_path,
                       elapsed_s=time.perf_counter() - t_start, backend=backend,
                       predictions=preds)

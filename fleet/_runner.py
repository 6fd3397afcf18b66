"""One log through the pipeline, in a worker: run the stages, time them, catch their errors.

:func:`process_log` is what a worker process or a Dask worker executes. It never raises for a
bad log: a stage's exception ends that log's pipeline and becomes an error record (stage, exit
code class, one-line message; the traceback goes to ``traceback.txt``). The stages write into
a private temporary folder on the worker; :func:`process_log` returns the folder's files as
bytes with the manifest, and the batch client lands them atomically in the results folder, so
workers need no write access to it (they do need to read the logs at the same path).
"""

from __future__ import annotations

import os
import platform
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from taqs.fleet._handoff import prediction_kit
from taqs.fleet._settings import PIPELINE_VERSION, BatchSettings
from taqs.fleet._stage import Stage, StageContext
from taqs import __version__
from taqs.errors import TaqsError
from taqs.heap import bound_heap, heap_threshold_for

__all__ = [
    "MANIFEST_SCHEMA",
    "LogOutcome",
    "LogTask",
    "blas_controller",
    "error_record",
    "finish_identity",
    "one_blas_thread",
    "process_log",
]

MANIFEST_SCHEMA = "taqs.fleet.result/1"
_MAX_WARNINGS = 20
_MAX_MESSAGE = 400
_EPOCH_2000_NS = 946_684_800 * 10**9


@dataclass(frozen=True)
class LogTask:
    """Everything a worker needs to process one log (picklable).

    ``name`` is the log's result-folder name; ``sha256`` the log's content hash and
    ``settings_sha256`` the hash of settings and stages, both recorded in the manifest.
    """

    log_path: str
    log_format: str
    name: str
    sha256: str
    size_bytes: int
    settings: BatchSettings
    settings_sha256: str
    stages: tuple[Stage, ...]
    #: the vehicle's identification flight's PARAMS.json this log is replayed on
    #: (:mod:`fleet.borrow`: ``log``, ``result``, ``params_sha256``, ``document``), or None
    borrowed: dict[str, Any] | None = None
    #: hand the batch's predictions what the worker has of this log (:mod:`fleet.handoff`)
    handoff: bool = False


@dataclass
class LogOutcome:
    """What a worker sends back: the manifest and the result files (name -> bytes), and
    with ``LogTask.handoff`` the log's :class:`fleet.handoff.PredictionKit` (in memory for the
    batch's predictions, never landed; None when the log has none)."""

    name: str
    manifest: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    handoff: Any = None

    @property
    def ok(self) -> bool:
        """True unless a required stage failed (a ``partial`` log has results)."""
        return self.manifest.get("status") in ("ok", "partial")


def error_record(stage: str, exc: BaseException) -> dict[str, Any]:
    """The one-line record of a stage's error: stage, exit-code class, kind and message.

    A :class:`taqs.errors.TaqsError` carries its exit code (2 unusable log, 3 profile, 4
    config, 5 strict data quality, 6 not identifiable); anything else is a bug (1).
    """
    first = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, TaqsError):
        code = int(exc.exit_code)
        message = first or type(exc).__name__
    else:
        code = 1
        message = f"internal error ({type(exc).__name__}: {first})"
    if len(message) > _MAX_MESSAGE:
        message = message[: _MAX_MESSAGE - 3] + "..."
    return {"stage": stage, "exit_code": code, "kind": type(exc).__name__, "message": message}


def _jsonable(value: Any) -> Any:
    """Plain JSON scalars (numpy scalars to Python, non-finite floats kept as float)."""
    if hasattr(value, "item") and callable(value.item):
        try:
            value = value.item()
        except (TypeError, ValueError):
            pass
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def finish_identity(row: dict[str, Any], log_path: Path) -> None:
    """Vehicle (metadata ``vehicle_id``, else the log's folder name) and date (from t0).

    A t0 before 2000-01-01 is a boot-relative clock, not a date: ``date`` stays empty.
    """
    if row.get("vehicle") in (None, ""):
        row["vehicle"] = log_path.parent.name or "unknown"
        row["vehicle_source"] = "folder"
    else:
        row.setdefault("vehicle_source", "metadata")
    t0_ns = row.get("t0_ns")
    # a log without absolute time (a PX4 log with no GPS fix starts at boot: 1970) has no date
    if isinstance(t0_ns, int) and t0_ns >= _EPOCH_2000_NS and "date" not in row:
        t0 = datetime.fromtimestamp(t0_ns / 1e9, tz=UTC)
        row["t0_utc"] = t0.isoformat(timespec="milliseconds")
        row["date"] = t0.date().isoformat()


def one_blas_thread() -> Any:
    """A context in which BLAS (OpenBLAS, MKL) runs on one thread.

    A batch already keeps every core busy with one log per worker, and the pipeline's matrices
    are small (discretisations, fits): a second BLAS thread only waits, and on the loaded
    2-core machine its spinning cost CPU (a 4x4 ``expm``: 8 ms with two threads, 0.02 ms with
    one; a 3000x12 ``lstsq``: 30 ms, 1 ms). The numbers are the same (every summary.json and
    result.json leaf of the demo fleet compared, ``benchmarks/bench_fleet_reports.py``):
    identification already ran on one thread (``sysid.identify``).

    The libraries are searched for once per set of imported extension modules (threadpoolctl's
    search of the loaded shared objects took 4 ms per log, 26 ms on a process's first; a forked
    worker inherits what the batch process found after its warm-up): an extension imported
    since may have loaded another BLAS, so the search is then made again.
    """
    return blas_controller().limit(limits=1, user_api="blas")


def _extensions() -> int:
    """How many imported modules are extensions (a BLAS comes with one)."""
    return sum(1 for m in list(sys.modules.values())
               if str(getattr(m, "__file__", None) or "").endswith((".so", ".pyd")))


def blas_controller() -> Any:
    """The ``threadpoolctl.ThreadpoolController`` of the BLAS libraries loaded now, made
    again only when an extension module was imported since the last one."""
    from threadpoolctl import ThreadpoolController

    n = _extensions()
    if _BLAS_CONTROLLER.get("extensions") != n:
        _BLAS_CONTROLLER.update(extensions=n, controller=ThreadpoolController())
    return _BLAS_CONTROLLER["controller"]


#: the last controller of :func:`blas_controller` and the extension count it was made at
_BLAS_CONTROLLER: dict[str, Any] = {}


class LogTimeout(BaseException):
    """Raised by SIGALRM when a log exceeds its time limit.

    A BaseException, like KeyboardInterrupt, so that a stage's own ``except Exception`` cannot
    swallow it; :func:`process_log` catches it and records the log as timed out.
    """


def _on_alarm(signum: int, frame: Any) -> None:
    raise LogTimeout


@contextmanager
def _time_limit(seconds: float | None) -> Iterator[bool]:
    """SIGALRM after ``seconds`` in the main thread; yields whether the limit is armed."""
    usable = (seconds is not None and hasattr(signal, "SIGALRM")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield False
        return
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))  # type: ignore[arg-type]
    try:
        yield True
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def sweep_dead_work_dirs() -> list[Path]:
    """Remove the per-log work folders (``taqs-fleet-PID-*`` in the temporary folder) of
    worker processes that are gone; returns what was removed."""
    removed: list[Path] = []
    try:
        entries = list(os.scandir(tempfile.gettempdir()))
    except OSError:  # pragma: no cover
        return removed
    for e in entries:
        if not e.name.startswith("taqs-fleet-"):
            continue
        pid = e.name[len("taqs-fleet-"):].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
            continue  # alive (or not ours to judge)
        except ProcessLookupError:
            pass
        except (PermissionError, OverflowError):
            continue
        if e.is_dir(follow_symlinks=False):
            shutil.rmtree(e.path, ignore_errors=True)
            removed.append(Path(e.path))
    return removed


@dataclass
class _Run:
    """What the stages of one log left: per-stage records, the errors and the warnings."""

    records: list[dict[str, Any]] = field(default_factory=list)
    error: dict[str, Any] | None = None  # the failure that ended the pipeline
    stage_errors: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _timeout_record(stage: str, seconds: float | None) -> dict[str, Any]:
    return {"stage": stage, "exit_code": 1, "kind": "Timeout",
            "message": f"timed out in stage {stage} after {seconds:g} s (the batch's per-log "
                       "time limit)"}


def _run_stage(stage: Stage, ctx: StageContext, run: _Run, timeout_s: float | None) -> bool:
    """Run one stage, recording its outcome in ``run``; False when the pipeline must stop."""
    t = time.perf_counter()
    try:
        if not stage.applies(ctx):
            run.records.append({"name": stage.name, "status": "skipped", "seconds": 0.0})
            return True
        stage.run(ctx)
        missing = [o for o in stage.outputs if not ctx.output(o).is_file()]
        if missing:
            raise RuntimeError(f"stage {stage.name} did not write {', '.join(missing)}")
    except LogTimeout:
        run.error = _timeout_record(stage.name, timeout_s)
        run.stage_errors.append(run.error)
        run.records.append({"name": stage.name, "status": "failed",
                            "seconds": time.perf_counter() - t})
        return False
    except Exception as exc:  # noqa: BLE001 - a failure is data, not a crash
        rec = error_record(stage.name, exc)
        run.stage_errors.append(rec)
        ctx.errors[stage.name] = rec["message"]
        ctx.timings_s[stage.name] = time.perf_counter() - t
        with open(ctx.work_dir / "traceback.txt", "a", encoding="utf-8") as fh:
            fh.write(f"--- stage {stage.name}\n")
            fh.write("".join(traceback.format_exception(exc)))
        run.records.append({"name": stage.name, "status": "failed",
                            "seconds": time.perf_counter() - t})
        if stage.required:
            run.error = rec
            return False
        return True
    ctx.timings_s[stage.name] = time.perf_counter() - t
    run.records.append({"name": stage.name, "status": "ok", "seconds": ctx.timings_s[stage.name]})
    return True


def _run_stages(task: LogTask, ctx: StageContext) -> _Run:
    """Every stage of ``task`` in order under the per-log time limit, warnings collected."""
    run = _Run()
    timeout_s = task.settings.timeout_s
    try:
        with warnings.catch_warnings(record=True) as wlist, _time_limit(timeout_s):
            warnings.simplefilter("always")
            for stage in task.stages:
                if not _run_stage(stage, ctx, run, timeout_s):
                    break
            for w in wlist:
                first = (str(w.message).splitlines() or [""])[0]
                text = f"{w.category.__name__}: {first}"
                if text not in run.warnings and len(run.warnings) < _MAX_WARNINGS:
                    run.warnings.append(text)
    except LogTimeout:  # the limit struck between two stages
        if run.error is None:
            run.error = {"stage": "pipeline", "exit_code": 1, "kind": "Timeout",
                         "message": f"timed out after {timeout_s:g} s"}
            run.stage_errors.append(run.error)
    return run


def _manifest(task: LogTask, ctx: StageContext, run: _Run, files: dict[str, bytes],
              started: datetime, elapsed_s: float) -> dict[str, Any]:
    """The log's ``result.json``: identity, settings, status, stage records, numbers."""
    log_path = Path(task.log_path)
    row = {k: _jsonable(v) for k, v in ctx.row.items()}
    finish_identity(row, log_path)
    error, stage_errors = run.error, run.stage_errors
    return {
        "schema": MANIFEST_SCHEMA,
        "log": {"path": str(log_path), "name": log_path.name, "format": task.log_format,
                "sha256": task.sha256, "size_bytes": task.size_bytes},
        "settings_sha256": task.settings_sha256,
        "settings": task.settings.per_log(),
        "toolkit_version": __version__,
        "pipeline_version": PIPELINE_VERSION,
        "status": "failed" if error else ("partial" if stage_errors else "ok"),
        "error": error or (stage_errors[0] if stage_errors else None),
        "stage_errors": stage_errors,
        "stages": run.records,
        "elapsed_s": elapsed_s,
        "started_utc": started.isoformat(timespec="seconds"),
        "worker": f"{platform.node()}:{os.getpid()}",
        "row": row,
        "parameters": {k: {"value": float(p.value), "std": float(p.std), "unit": p.unit}
                       for k, p in ctx.parameters.items()},
        "checks": [{"name": c.name, "measured": float(c.measured), "bound": float(c.bound),
                    "unit": c.unit, "passed": bool(c.passed), "claim": c.claim}
                   for c in ctx.checks],
        "warnings": run.warnings,
        "files": sorted(files),
        **({"params_from": {k: task.borrowed[k] for k in ("log", "result", "params_sha256")}}
           if task.borrowed else {}),
    }


def process_log(task: LogTask) -> LogOutcome:
    """Run every stage of ``task`` on its log; never raises for a log's own failure.

    Returns
    -------
    LogOutcome
        ``manifest["status"]`` is ``"ok"``, ``"partial"`` (an optional stage failed) or
        ``"failed"`` (a required stage failed); ``manifest["error"]`` is the failure that ended
        the pipeline, else the first optional stage's, and ``manifest["stage_errors"]`` lists
        every stage error. The files are every file the stages wrote.
    """
    started = datetime.now(tz=UTC)
    t_start = time.perf_counter()
    sweep_dead_work_dirs()  # left by a batch that was killed (SIGKILL cannot clean up)
    try:  # glibc's mmap threshold by this log's size (taqs.heap: long logs stay bounded)
        bound_heap(heap_threshold_for(os.path.getsize(task.log_path)))
    except OSError:
        bound_heap(heap_threshold_for(None))
    work = Path(tempfile.mkdtemp(prefix=f"taqs-fleet-{os.getpid()}-"))
    ctx = StageContext(log_path=Path(task.log_path), log_format=task.log_format, work_dir=work,
                       settings=task.settings, log_sha256=task.sha256)
    if task.borrowed:
        ctx.artifacts["borrowed"] = task.borrowed
    if task.handoff:
        ctx.artifacts["handoff"] = True
    kit = None
    try:
        with one_blas_thread():
            run = _run_stages(task, ctx)
        files = {p.name: p.read_bytes() for p in sorted(work.iterdir()) if p.is_file()}
        if task.handoff and run.error is None:
            try:
                kit = prediction_kit(ctx, task.sha256, task.settings_sha256)
            except Exception:  # noqa: BLE001 - the predictions then read the result folder
                kit = None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    manifest = _manifest(task, ctx, run, files, started, time.perf_counter() - t_start)
    return LogOutcome(name=task.name, manifest=manifest, files=files, handoff=kit)

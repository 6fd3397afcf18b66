"""Where the per-log work runs: in this process, in local worker processes, or on Dask.

Each backend takes the :class:`fleet.LogTask` list and yields
:class:`fleet.LogOutcome` objects as they complete (in completion order). The work
function is the same everywhere (:func:`fleet.process_log`), so every backend gives the
same results; only the placement differs. A worker that dies (killed, out of memory) costs the
logs it was running: they are retried once on a fresh pool and then recorded as failed.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from taqs.fleet._runner import MANIFEST_SCHEMA, LogOutcome, LogTask, finish_identity, process_log
from taqs.fleet._settings import PIPELINE_VERSION
from taqs import __version__
from taqs.errors import ConfigError

__all__ = ["available_cores", "failed_outcome", "run_dask", "run_processes", "run_serial"]


def available_cores() -> int:
    """Cores this process may run on (affinity-aware)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def failed_outcome(task: LogTask, stage: str, message: str, kind: str = "WorkerError",
                   exit_code: int = 1) -> LogOutcome:
    """An outcome for a log whose worker never reported (it died, or the task was lost)."""
    row: dict[str, Any] = {}
    finish_identity(row, Path(task.log_path))
    manifest = {
        "schema": MANIFEST_SCHEMA,
        "log": {"path": task.log_path, "name": Path(task.log_path).name,
                "format": task.log_format, "sha256": task.sha256, "size_bytes": task.size_bytes},
        "settings_sha256": task.settings_sha256, "settings": task.settings.per_log(),
        "toolkit_version": __version__, "pipeline_version": PIPELINE_VERSION,
        "status": "failed",
        "error": {"stage": stage, "exit_code": exit_code, "kind": kind, "message": message},
        "stages": [], "elapsed_s": 0.0, "row": row, "parameters": {}, "checks": [],
        "warnings": [], "files": [],
    }
    return LogOutcome(name=task.name, manifest=manifest)


def run_serial(tasks: Sequence[LogTask]) -> Iterator[LogOutcome]:
    """Process the logs one after the other in this process (``--jobs 1``)."""
    for task in tasks:
        yield process_log(task)


def _context() -> multiprocessing.context.BaseContext:
    # fork starts a worker in milliseconds with the toolkit already imported; forkserver
    # where fork is unavailable or unsafe (macOS).
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and os.uname().sysname == "Linux":
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _die_with_parent() -> None:
    """Worker initializer: the kernel kills this worker when the batch process dies (Linux
    ``PR_SET_PDEATHSIG``), so a killed ``taqs batch`` leaves no worker running."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        return
    if os.getppid() == 1:  # the parent died before the signal was armed
        os._exit(1)


def _isolated(task: LogTask) -> LogOutcome:
    """Run one log alone in a fresh worker process: a crash then is this log's own."""
    with ProcessPoolExecutor(max_workers=1, mp_context=_context(), initializer=_die_with_parent) as pool:
        try:
            return pool.submit(process_log, task).result()
        except BrokenProcessPool:
            return failed_outcome(task, "worker", "worker process died on this log "
                                  "(killed, out of memory or a crash in native code)")


def run_processes(tasks: Sequence[LogTask], jobs: int) -> Iterator[LogOutcome]:
    """Process the logs in ``jobs`` local worker processes, yielding outcomes as they land.

    At most ``2 * jobs`` tasks are in flight, so a large batch holds little in memory. The
    largest logs start first (a log's work grows with its length): the batch then ends on
    its small ones, not on one long log while the other workers idle. When a worker dies the
    pool breaks and takes every log in flight with it; those logs are then run one at a time,
    each in a fresh process, so only the log that kills its worker is recorded as failed, and
    the rest of the batch goes on in a new pool.
    """
    if jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, not {jobs}")
    if jobs == 1 or len(tasks) <= 1:
        yield from run_serial(tasks)
        return
    # popped from the end: the largest first, logs of one size in their given order
    queue = sorted(reversed(tasks), key=lambda t: t.size_bytes)
    while queue:
        suspects: list[LogTask] = []
        broken = False
        with ProcessPoolExecutor(max_workers=min(jobs, len(queue)),
                                 mp_context=_context(), initializer=_die_with_parent) as pool:
            running: dict[Future[LogOutcome], LogTask] = {}
            while (queue or running) and not broken:
                while queue and len(running) < 2 * jobs:
                    task = queue.pop()
                    try:
                        running[pool.submit(process_log, task)] = task
                    except BrokenProcessPool:
                        queue.append(task)  # never started: not a suspect
                        broken = True
                        break
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    task = running.pop(fut)
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        suspects.append(task)
                        broken = True
                    else:
                        yield outcome
            if broken:
                suspects.extend(running.values())  # lost with the broken pool
        for task in suspects:
            yield _isolated(task)


def run_dask(tasks: Sequence[LogTask], dask: Any, *, workers: int | None = None
             ) -> Iterator[LogOutcome]:
    """Process the logs on Dask: a ``distributed.Client``, a scheduler address, or ``"local"``.

    ``"local"`` starts a ``LocalCluster`` of ``workers`` single-threaded worker processes for
    the duration of the batch. An address (``tcp://host:8786``) connects to a running
    scheduler; the workers must have the toolkit installed and see the logs at the same paths.
    A task whose worker dies too often (Dask's ``KilledWorker``) is recorded as failed.
    """
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - dask is an optional extra
        raise ConfigError("--dask needs the fleet extra: pip install 'taqs-toolkit[fleet]'") \
            from None
    with ExitStack() as stack:
        if isinstance(dask, Client):
            client = dask
        elif dask == "local":
            n = workers or available_cores()
            cluster = stack.enter_context(LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=50))
            client = stack.enter_context(Client(cluster))
        elif isinstance(dask, str) and dask:
            try:
                client = stack.enter_context(Client(dask, timeout="20s"))
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--dask {dask}: cannot reach the scheduler ({exc})") from None
        else:
            raise ConfigError(f"--dask must be a scheduler address or 'local', not {dask!r}")
        _check_workers(client)
        futures = []
        by_key: dict[Any, LogTask] = {}
        for task in tasks:
            fut = client.submit(process_log, task, pure=False, key=f"taqs-log-{task.name}-"
                                f"{task.sha256[:8]}{task.settings_sha256[:8]}")
            futures.append(fut)
            by_key[fut.key] = task
        try:
            for fut in as_completed(futures):
                task = by_key[fut.key]
                try:
                    yield fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, lost link: log fails
                    first = (str(exc).splitlines() or [""])[0][:300]
                    yield failed_outcome(task, "worker", f"dask task failed "
                                         f"({type(exc).__name__}: {first})")
                finally:
                    fut.release()
        except BaseException:
            client.cancel(futures)
            raise
        finally:
            del futures


def _toolkit_version() -> str:
    from taqs import __version__ as v

    return v


def _check_workers(client: Any) -> None:
    """Every worker runs this toolkit version (the up-to-date key records the worker's)."""
    try:
        versions = client.run(_toolkit_version)
    except Exception as exc:  # noqa: BLE001 - the workers cannot import the toolkit at all
        raise ConfigError(f"dask workers cannot run the toolkit ({type(exc).__name__}: "
                          f"{(str(exc).splitlines() or [''])[0][:200]}); install taqs-toolkit "
                          "on every worker") from None
    if not versions:  # an adaptive cluster scaled to zero: its workers start with the tasks
        return
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        w, v = next(iter(other.items()))
        raise ConfigError(f"dask worker {w} runs taqs {v}, this client {__version__}: "
                          "install the same version on every worker")

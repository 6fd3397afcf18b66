"""``taqs batch``: the whole pipeline over many logs, locally in parallel or on Dask."""

from __future__ import annotations

import argparse
import sys
from typing import Any
from pathlib import Path

from taqs.errors import ConfigError

__all__ = ["add_parser", "run"]

_EXAMPLE = """\
examples:
  taqs batch flights/ --out results/                 every .mcap/.ulg under flights/, all cores
  taqs batch 'fleet/*/2026-*.mcap' --out results/ --jobs 2
  taqs batch flights/ --out results/ --dask local     a LocalCluster on this machine
  taqs batch flights/ --out /shared/results --dask tcp://scheduler:8786

Each log runs import (ULogs), read, EKF replay, identification, replay and report; results
land per log in RESULTS/logs/<name>/ (result.json holds status, error and per-stage timings).
A log that fails is recorded with its stage, exit-code class and message; the batch goes on.
Logs whose results are up to date (same log content, settings and toolkit version) are
skipped, so a stopped batch resumes. RESULTS/fleet.parquet, fleet.csv (one row per flight)
and fleet.html (trends, band failures, parameter jumps) cover every log in RESULTS. Each
flight of a vehicle is predicted from its previous flight (taqs predict's code; skipped with
--no-predict) into RESULTS/predictions.json, the table and fleet.html.
Exit 0 when the batch ran (failed logs are data in the table); with --fail-on-error, the
highest exit-code class among failed logs."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "batch", help="run the pipeline over many logs (parallel or Dask) and build the fleet "
        "table and report", description=__doc__, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="DIR_OR_GLOB",
                   help="folders (searched recursively), glob patterns or .mcap/.ulg files")
    p.add_argument("--out", required=True, metavar="RESULTS", help="results folder (created)")
    p.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="worker processes (default: the cores available; 1 runs in this "
                   "process); with --dask local, the number of workers")
    p.add_argument("--dask", metavar="ADDRESS|local", default=None,
                   help="run on a dask.distributed scheduler at ADDRESS, or 'local' for a "
                   "LocalCluster; workers must see the logs at the same paths")
    p.add_argument("--force", action="store_true", help="re-run every log, even up-to-date ones")
    p.add_argument("--retry-failed", action="store_true",
                   help="re-run logs whose recorded result is a failure")
    p.add_argument("--strict", action="store_true",
                   help="a data-quality finding of severity error fails the log (exit class 5)")
    p.add_argument("--no-smooth", dest="smooth", action="store_false",
                   help="identify from the EKF's filtered states, without the RTS smoother")
    p.add_argument("--ekf-config", metavar="NOISE.toml", default=None,
                   help="EKF noise configuration (its content is part of the up-to-date key)")
    p.add_argument("--no-log-reports", dest="log_reports", action="store_false",
                   help="skip each log's report.html and summary.json (the slowest stage); "
                   "the fleet table and report do not need them")
    p.add_argument("--jump-sigma", type=float, default=2.0, metavar="K",
                   help="flag a parameter change between consecutive flights of a vehicle when "
                   "|p2 - p1| > K sqrt(s1^2 + s2^2) (default 2)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="per-log time limit in seconds: a log over it is recorded as failed "
                   "and the batch goes on (local processes and --jobs 1; not on Dask)")
    p.add_argument("--no-predict", dest="predict", action="store_false",
                   help="do not predict each flight of a vehicle from its previous flight "
                   "(taqs predict's Monte Carlo, 5 realisations per pair; RESULTS/predictions.json)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the logs that would run and those up to date, run nothing")
    p.add_argument("--fail-on-error", action="store_true",
                   help="exit with the highest exit-code class of the failed logs, if any")
    p.set_defaults(func=run)


def _short(path: str) -> str:
    """The log's path relative to the working folder when it is below it."""
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return path


def _dry_run(args: argparse.Namespace, settings) -> int:
    from taqs.fleet import plan_batch
    from taqs.fleet import find_logs
    from taqs.fleet import default_stages

    logs = find_logs(args.inputs, exclude=args.out)
    if not logs:
        raise ConfigError(f"no .mcap or .ulg log in {', '.join(args.inputs)}")
    tasks, skipped, unreadable = plan_batch(logs, args.out, settings, default_stages(settings),
                                            force=args.force, retry_failed=args.retry_failed)
    for t in tasks:
        print(f"run         {_short(t.log_path)}")
    for o in unreadable:
        print(f"unreadable  {_short(o.manifest['log']['path'])}: {o.manifest['error']['message']}")
    for s in skipped:
        print(f"up to date  {_short(s.log)}" + (f" (recorded: {s.error['stage']} failed, exit "
                                                f"{s.error['exit_code']})" if s.error else ""))
    print(f"{len(logs)} logs: {len(tasks)} to run, {len(skipped)} up to date, "
          f"{len(unreadable)} unreadable")
    return 0


def _print_params_from(table: Any) -> None:
    """The flights replayed on their vehicle's identification flight (``fleet.borrow``)."""
    if "params_from" not in table.columns:
        return
    lent = table[table["params_from"].notna()]
    if not len(lent):
        return
    pairs = [f"{r['log']} <- {r['params_from']}" for _, r in lent.head(5).iterrows()]
    more = f", and {len(lent) - 5} more" if len(lent) > 5 else ""
    print(f"params_from: {len(lent)} flights without their own b_i replayed on their "
          f"vehicle's identification flight ({', '.join(pairs)}{more})")


def run(args: argparse.Namespace) -> int:
    from taqs.fleet import BatchSettings, run_batch
    from taqs.progress import terminal_progress

    ekf_text = None
    if args.ekf_config is not None:
        try:
            ekf_text = Path(args.ekf_config).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{args.ekf_config}: cannot read ({exc.strerror or exc})") from None
    settings = BatchSettings(strict=args.strict, smooth=args.smooth, ekf_config_toml=ekf_text,
                             report=args.log_reports, jump_sigma=args.jump_sigma,
                             timeout_s=args.timeout)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs must be at least 1, not {args.jobs}")
    from taqs.fleet import check_settings

    try:
        check_settings(settings)
    except ConfigError as exc:  # name the file the bad settings came from
        if args.ekf_config is None:
            raise
        raise ConfigError(f"{args.ekf_config}: {exc}") from None
    if args.dry_run:
        return _dry_run(args, settings)
    with terminal_progress("batch", unit="log") as progress:
        res = run_batch(args.inputs, args.out, settings=settings, jobs=args.jobs,
                        dask=args.dask, force=args.force, retry_failed=args.retry_failed,
                        progress=progress, predict=args.predict)
    for s in res.failed:
        e = s.error or {}
        what = "failed" if s.status == "failed" else "failed (partial: the other stages ran)"
        print(f"taqs: batch: {_short(s.log)}: {e.get('stage')} {what} "
              f"(exit {e.get('exit_code')}): {e.get('message')}", file=sys.stderr)
    n_ok = sum(1 for s in res.ran if s.action == "ran")
    n_partial = sum(1 for s in res.ran if s.action == "partial")
    n_failed = sum(1 for s in res.ran if s.action == "failed")
    n_old_err = sum(1 for s in res.up_to_date if s.error is not None)
    print(f"{len(res.logs)} logs: {n_ok + n_partial} analysed ({n_partial} partial), "
          f"{n_failed} failed, {len(res.up_to_date)} up to date ({n_old_err} of them with a "
          f"recorded error); {res.backend}, {res.elapsed_s:.1f} s")
    print(f"fleet table: {res.table_paths[0]} ({len(res.table)} flights), {res.table_paths[1]}")
    _print_params_from(res.table)
    if res.predictions:
        ok = [p for p in res.predictions if p.status == "ok"]
        print(f"predictions: {len(ok)} of {len(res.predictions)} consecutive flight pairs "
              f"predicted, {sum(p.n_inside for p in ok)} of {sum(len(p.claims) for p in ok)} "
              "recorded figures inside their 90 % interval")
    if res.report_path is not None:
        print(f"fleet report: {res.report_path}")
    if args.fail_on_error and res.failed:
        return max(int((s.error or {}).get("exit_code") or 1) for s in res.failed)
    return 0

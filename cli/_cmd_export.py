"""``taqs export``: one table per topic, plus one merged table on the IMU time base."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pandas as pd

from taqs.flightlog import Flight, atomic_output, read_flight
from taqs.flightlog import MAX_GAP_PERIODS, align_flight
from taqs.cli._common import check_tables, say_read_losses
from taqs.errors import ConfigError
from taqs.progress import terminal_progress

__all__ = ["add_parser", "export_flight", "run", "table_name"]

_EXAMPLE = f"""\
examples:
  taqs export data/peer/hover_robust_ros2.mcap --out tables/
  taqs export flight.mcap --out csv/ --format csv --topics /imu /sonar /flow

Writes DIR/<topic>.<ext> per topic (slashes become '_': /imu -> imu.parquet,
/ekf/innovation -> ekf_innovation.parquet), column t_s first, and DIR/merged.<ext>: every
topic on the /imu time stamps, columns '<topic>.<column>' (sonar.range_m). Alignment, never
extrapolating past a topic's first or last message:
  linear interpolation  continuous signals: /mag, /sonar, /flow rates, /position,
                        /state_estimate, /ground_truth (and other float columns); empty
                        where the two neighbouring samples are more than {MAX_GAP_PERIODS:g} median
                        periods apart (dropouts are not bridged)
  previous-value hold   /setpoint, /control, flow quality, armed, every integer/bool
                        column; empty before the first sample and more than {MAX_GAP_PERIODS:g}
                        periods after the sample held
Exit 0 on success, 2 for an unusable log, 3 when /imu is missing (the merged table needs it;
use --no-merged), 5 with --strict and an error finding."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export", help="write one table per topic and a merged table on the IMU time base "
        "(Parquet or CSV)", description="Export a flight log as tables: one per topic and "
        "one merged on the IMU time base.", epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="MCAP flight log")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="table format (default parquet)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", default=None,
                   help="only these topics (default: all decoded topics)")
    p.add_argument("--no-merged", dest="merged", action="store_false",
                   help="skip the merged table (for logs without /imu)")
    p.add_argument("--strict", action="store_true",
                   help="exit 5 if a finding has severity error")
    p.set_defaults(func=run)


def table_name(topic: str) -> str:
    """File stem of a topic's table: ``/ekf/innovation`` -> ``ekf_innovation``."""
    name = topic.strip("/").replace("/", "_")
    return name or "root"


def _write(df: pd.DataFrame, path: Path, fmt: str) -> None:
    if fmt == "parquet":
        with atomic_output(path, "wb") as fh:
            df.to_parquet(fh, index=False, engine="pyarrow")
    else:
        with atomic_output(path, "w") as fh:
            df.to_csv(fh, index=False, lineterminator="\n")


def export_flight(flight: Flight, out: str | os.PathLike[str], fmt: str = "parquet",
                  merged: bool = True) -> list[Path]:
    """Write the tables of ``flight`` into ``out``; returns the paths written."""
    if fmt not in ("parquet", "csv"):
        raise ConfigError(f"export: format must be parquet or csv, not {fmt!r}")
    out_dir = Path(out)
    merged_df = align_flight(flight) if merged else None  # checks /imu before writing anything
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"export: cannot create {out_dir}: {exc.strerror or exc}") from None
    tables = [(out_dir / f"{table_name(topic)}.{fmt}", df) for topic, df in flight.topics.items()]
    if merged_df is not None:
        tables.append((out_dir / f"merged.{fmt}", merged_df))
    check_tables(flight, [p for p, _ in tables])  # two topics, one file; or an input's place
    for path, _ in tables:  # before writing anything: a folder in a table's place
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder; export cannot write this table")
    written: list[Path] = []
    try:
        for path, df in tables:
            _write(df.reset_index(), path, fmt)
            written.append(path)
    except BaseException:  # all tables or none: a failed export leaves no partial set
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return written


def run(args: argparse.Namespace) -> int:
    with terminal_progress("reading", unit="B") as progress:
        flight = read_flight(args.log, topics=args.topics, strict=args.strict,
                             progress=progress)
    for topic in args.topics or []:
        flight.require(topic, needed_by="export --topics")  # asked for by name: must be there
    say_read_losses(args.log, flight)  # what could not be read (a truncated or corrupt log)
    paths = export_flight(flight, args.out, args.format, merged=args.merged)
    for p in paths:
        print(p)
    return 0

"""``taqs crop``: a window and a topic subset of a log as a small profile MCAP (a test fixture)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taqs.cli._common import check_output_file
from taqs.errors import ConfigError

__all__ = ["add_parser", "run"]

_EXAMPLE = """\
examples:
  taqs crop flight.mcap --start 20 --end 30 --out fixture.mcap
  taqs crop x500.ulg --start 40 --end 50 --topics /imu /control --anonymise --out x500_10s.mcap

The window is in the log's time (s since its first stamp, what `taqs inspect` shows); the
output starts at its first kept stamp (t_s = 0 there). Values that are times since the start
(taqs.flight arm_time_s, excitation_start_s/end_s) move with it; a taqs.crop metadata record
says what was cut. --anonymise applies the rule of docs/crop.md: absolute time replaced by
2000-01-01T00:00:00Z, the GNSS track (/gnss latitude/longitude/altitude) moved rigidly to start
at 0 N 0 E 0 m, metadata reduced to an allow-list (vehicle constants, rotor layout, gains, what
was flown: no serial numbers, vehicle ids, file names or time bases). The output is written
atomically and reads back with `taqs inspect --strict`.

Exit codes: 0 written, 2 unreadable log, 3 a --topics topic missing or empty in the window,
4 bad arguments (empty window, --out is the input or cannot be written), 7 a ULog of a vehicle
that is not a multicopter (without --force)."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "crop", help="cut a time window and topics out of a log (MCAP or PX4 .ulg) into a "
        "small profile MCAP, optionally anonymised", description=__doc__, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="MCAP log of the profile or PX4 .ulg "
                   "(never modified)")
    p.add_argument("--out", required=True, metavar="SMALL.mcap",
                   help="the MCAP file to write (atomically; replaced if it exists)")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="window start (s in the log's time; default the first message)")
    p.add_argument("--end", type=float, default=None, metavar="S",
                   help="window end (s, inclusive; default the last message)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", default=None,
                   help="keep only these topics (default all)")
    p.add_argument("--anonymise", "--anonymize", action="store_true",
                   help="scrub absolute time, GNSS position and identifying metadata "
                   "(docs/crop.md)")
    p.add_argument("--encoding", choices=("ros2", "json"), default=None,
                   help="message encoding of the output (default the input's, else ros2)")
    p.add_argument("--force", action="store_true",
                   help="a .ulg of a vehicle that is not a multicopter: import it anyway")
    p.set_defaults(func=run)


def _read(path: Path, force: bool):  # type: ignore[no-untyped-def]
    from taqs.progress import terminal_progress

    if path.suffix.lower() == ".ulg":
        from taqs.flightlog import import_ulog
        with terminal_progress("import", unit="step") as progress:
            return import_ulog(path, force=force, progress=progress)
    from taqs.flightlog import read_flight
    with terminal_progress("reading", unit="B") as progress:
        return read_flight(path, progress=progress)


def run(args: argparse.Namespace) -> int:
    from taqs.flightlog import write_flight
    from taqs.flightlog import crop_flight
    from taqs.cli._common import say_read_losses

    src, out = Path(args.log), Path(args.out)
    check_output_file(out)  # before the work
    if args.start is not None and args.end is not None and not args.end > args.start:
        raise ConfigError(f"--end ({args.end:g}) must be after --start ({args.start:g})")
    flight = _read(src, args.force)
    say_read_losses(str(src), flight)
    small = crop_flight(flight, args.start, args.end, topics=args.topics,
                        anonymise=args.anonymise)
    write_flight(small, out, encoding=args.encoding or flight.encoding or "ros2")
    counts = ", ".join(f"{k} {len(v)}" for k, v in small.topics.items())
    print(f"{out}: {counts} messages; {small.duration_s:.3f} s"
          + (" (anonymised)" if args.anonymise else ""), file=sys.stderr)
    return 0

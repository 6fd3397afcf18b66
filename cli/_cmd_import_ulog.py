"""taqs import-ulog: convert a PX4 ULog into an MCAP log of the TAQS profile."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taqs.cli._common import check_output_file
from taqs.errors import ConfigError

__all__ = ["add_parser", "run"]

_EXAMPLE = """\
examples:
  taqs import-ulog flight.ulg --out flight.mcap
  taqs import-ulog flight.ulg --out flight.json.mcap --encoding json
  taqs import-ulog vtol.ulg --out vtol.mcap --force      import a non-multicopter anyway

Topics: /imu (sensor_combined), /mag (vehicle_magnetometer), /sonar (a downward
distance_sensor), /flow (optical flow), /control (torque/thrust setpoints and motor commands,
normalised units: taqs.vehicle control_units=normalised), /setpoint (trajectory_setpoint),
/state_estimate (vehicle_attitude + vehicle_local_position), in the profile's frames
(body FLU, world z up with x along the initial heading). The rotor layout (CA_ROTOR*
parameters) goes into the taqs.vehicle metadata. Findings (corruption, dropouts, appended
data, out-of-order stamps) are printed on stderr, one a line.

Exit codes: 0 imported, 2 not a readable ULog, 7 not a multicopter (without --force),
4 bad arguments (e.g. --out is the input)."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "import-ulog", help="convert a PX4 ULog (.ulg) to an MCAP log of the TAQS profile",
        description=__doc__, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG.ulg", help="the PX4 ULog to read (never modified)")
    p.add_argument("--out", required=True, metavar="LOG.mcap", help="the MCAP file to write "
                   "(atomically; replaced if it exists)")
    p.add_argument("--encoding", choices=("ros2", "json"), default="ros2",
                   help="message encoding of the output (default ros2)")
    p.add_argument("--force", action="store_true",
                   help="import a vehicle that is not a multicopter (fixed wing, VTOL)")
    p.add_argument("--quiet", "-q", action="store_true", help="do not print the findings")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taqs.flightlog import write_flight
    from taqs.flightlog import import_ulog
    from taqs.progress import terminal_progress

    src, out = Path(args.log), Path(args.out)
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise ConfigError(f"{out}: --out would overwrite the input log")
    check_output_file(out)  # before the work
    with terminal_progress("import", unit="step") as progress:
        flight = import_ulog(src, force=args.force, progress=progress)
    with terminal_progress("write", unit="msg") as progress:
        write_flight(flight, out, encoding=args.encoding, progress=progress)
    if not args.quiet:
        for f in flight.findings:
            print(f"{src}: {f}", file=sys.stderr)
    counts = ", ".join(f"{k} {len(v)}" for k, v in flight.topics.items())
    print(f"{out}: {counts} messages; {flight.duration_s:.1f} s", file=sys.stderr)
    return 0

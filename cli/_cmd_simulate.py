"""``taqs simulate``: fly one of the paper's cases on the TAQS simulator and write the log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taqs.sim import truth_path, write_simulation
from taqs.cli._common import check_output_file
from taqs.errors import ConfigError
from taqs.userfiles import load_json_file

__all__ = ["add_parser", "run", "truth_path", "write_simulation"]

_EXAMPLE = """\
examples:
  taqs simulate hover --seed 1 --out hover.mcap
  taqs simulate hover --controller pd --seed 2 --out hover_pd.mcap
  taqs simulate square --seed 3 --encoding json --out square.mcap
  taqs simulate excitation --seed 4 --out excitation.mcap --duration 30
  taqs simulate excitation --world hard --seed 5 --out hard.mcap
  taqs simulate takeoff_landing --gains gains.json --out tl.mcap
  taqs simulate hover --duration 3600 --imu-rate 1000 --out hour_1khz.mcap
                         (an hour's hover, the IMU written at 1 kHz: for scale tests)

Cases: hover (take-off, fixed-point hover at 0.5 m, landing; 65 s), square (the paper's Case 2,
Table 2 with z_d2 = -0.39; 90 s), takeoff_landing (Case 3; 92 s), excitation (hover with
doublets and multisines on u1..u3 for identification; 88 s).

Beside LOG it writes the true vehicle parameters as JSON: LOG's stem + ".truth.json"
(hover.mcap -> hover.truth.json). The log's taqs.vehicle metadata holds the NOMINAL values
the controller was given, not the truth. Same seed, same flight.

--gains takes a JSON file of controller gains, nested by loop or flat
({"position": {"kzd": 20}} or {"kzd": 20}); fields left out keep their defaults: the
simulator's sample gains (the paper's, but kzp = 6, kzd = 5 and kxp = kyp = 1.5; see
docs/reproduce-paper.md), or with --paper-gains the paper's own."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate", help="fly one of the paper's cases on the simulator and write the log",
        description=__doc__, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("case", choices=("hover", "square", "takeoff_landing", "excitation"),
                   help="what to fly")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--controller", choices=("robust", "pd"), default="robust",
                   help="PD plus robust compensator (default) or PD alone")
    p.add_argument("--encoding", choices=("ros2", "json"), default="ros2",
                   help="message encoding of the log (default ros2)")
    p.add_argument("--out", required=True, metavar="LOG.mcap", help="the log to write "
                   "(atomically); the truth goes beside it")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="fly only the first S seconds")
    p.add_argument("--imu-rate", type=float, default=None, metavar="HZ",
                   help="write the IMU at HZ (a multiple of the 100 Hz loop, at most 2000): "
                   "the recorded IMU interpolated with white noise added at the sensor's "
                   "density, for scale tests (docs/estimation.md); written in one-minute "
                   "parts, in bounded memory")
    p.add_argument("--world", choices=("kind", "hard"), default="kind",
                   help="the simulator's world: kind (the committed samples') or hard (the rate "
                   "loop on the logged gyro, turbulence torques correlated in time, prop-wash, "
                   "rotor scatter; drawn per seed: docs/deviations.md)")
    p.add_argument("--gains", metavar="GAINS.json", default=None,
                   help="controller gains (JSON) overriding the defaults")
    p.add_argument("--paper-gains", action="store_true",
                   help="start from the paper's gains (kzp 2.5, kzd 45) instead of the "
                        "simulator's sample gains")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taqs.controller import ControllerGains
    from taqs.sim import SAMPLE_GAINS, simulate
    from taqs.progress import terminal_progress

    out = Path(args.out)
    check_output_file(out)  # before the work
    if truth_path(out).is_dir():
        raise ConfigError(f"{truth_path(out)}: is a folder; the truth of {out} goes there")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, not {args.seed}")
    if args.imu_rate is not None:
        r = args.imu_rate / 100.0
        if not (1 <= r <= 20 and abs(r - round(r)) < 1e-9):
            raise ConfigError(f"--imu-rate must be a multiple of 100 Hz up to 2000, not "
                              f"{args.imu_rate:g}")
    base = ControllerGains() if args.paper_gains else SAMPLE_GAINS
    gains = base
    if args.gains:
        gp = Path(args.gains)
        data = load_json_file(gp, "gains")  # size, UTF-8, depth and integer limits
        merged = base.to_dict()
        flat = {k: v for grp in merged.values() for k, v in grp.items()}
        if isinstance(data, dict):
            for k, v in data.items():
                if isinstance(v, dict):
                    flat.update(v)
                else:
                    flat[k] = v
        gains = ControllerGains.from_dict(flat if isinstance(data, dict) else data,
                                          source=str(gp))
    with terminal_progress(f"simulate {args.case}", unit="step") as progress:
        result = simulate(args.case, args.seed, controller=args.controller, gains=gains,
                          duration_s=args.duration, progress=progress, world=args.world)
    with terminal_progress("write", unit="msg") as progress:
        tp = write_simulation(result, out, args.encoding, progress, imu_rate_hz=args.imu_rate)
    dur = result.spec.duration_s
    print(f"{out}: {args.case} ({args.controller}, seed {args.seed}, {args.world} world), "
          f"{dur:.0f} s simulated "
          f"in {result.wall_time_s:.1f} s; truth in {tp}", file=sys.stderr)
    return 0

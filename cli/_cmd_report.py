"""``taqs report``: one self-contained HTML validation report of a flight (and summary.json)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from taqs.cli._common import say_read_losses
from taqs.errors import ConfigError
from taqs.userfiles import load_json_file, load_toml_file

if TYPE_CHECKING:
    from taqs.sysid import IdentifiedParams

__all__ = ["add_parser", "load_gains_file", "load_params_file", "run"]

_EXAMPLE = """\
examples:
  taqs report data/samples/hover_robust.mcap --out report.html
  taqs report flight.mcap --params PARAMS.json --out report.html --summary summary.json
  taqs report flight.mcap --out report.html --what-if full --rho 0.4

The report (one HTML file, plots embedded, no network) shows the flight (path, height,
attitude against setpoints), the data-quality findings, the EKF (estimate against the onboard
estimate, innovations, NIS bands), the identification (parameters with 95 % intervals, fit,
model check), the paper's controller replayed on the identified model against the recording
(and the what-if sweep), and the paper's claims with the measured value and pass/fail.
Whatever is missing runs first: the EKF always (unless --no-ekf), identification unless
--params is given. summary.json holds every number of the report (docs/summary-schema.md).

A PX4 log (imported by taqs import-ulog: /control in normalised units) is replayed in
rotor-command units (one unit = one full motor command) through PX4's allocation of the log's
rotor geometry, with the paper's PD gains rescaled to the identified b (same poles); PX4, not
the paper's controller, flew it, so the open loop is the model check that compares with the
recording and the closed loop predicts the paper's controller on this vehicle
(docs/deviations.md, "Replay and report").

Exit codes: 0 written, 2 unusable log, 3 a topic the report cannot do without, 4 bad
arguments or PARAMS.json/gains file."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report", help="write the validation report of a flight (HTML + summary.json)",
        description="Write one self-contained HTML validation report of a flight, and "
                    "optionally summary.json with every number of it.", epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="the flight log (MCAP, TAQS profile); never modified")
    p.add_argument("--out", required=True, metavar="REPORT.html",
                   help="the HTML report to write (atomically)")
    p.add_argument("--summary", metavar="SUMMARY.json",
                   help="also write every number of the report as JSON")
    p.add_argument("--params", metavar="PARAMS.json",
                   help="identified parameters (identify-params output); default: identify "
                        "them from this log")
    p.add_argument("--gains", metavar="GAINS.toml|json",
                   help="controller gains for the replay (default: the log's metadata, else "
                        "the paper's; for a PX4 log in the replay's rotor-command units)")
    p.add_argument("--what-if", choices=("none", "basic", "full"), default="basic",
                   help="what-if replays: basic = PD against PD + compensator (default); "
                        "full adds each b_i +/- rho and pole-placement gains")
    p.add_argument("--rho", type=float, default=0.3,
                   help="relative move of each b_i in the full what-if sweep (default 0.3)")
    p.add_argument("--no-disturbance", action="store_true",
                   help="replay in still air (default: with the recorded equivalent disturbance, "
                        "what the identified model does not explain)")
    p.add_argument("--no-ekf", action="store_true",
                   help="skip the EKF (the onboard /state_estimate is used instead)")
    p.add_argument("--state-source", choices=("auto", "ekf", "onboard"), default="auto",
                   help="states for identification, replay and the claims: auto (default: "
                   "the EKF when the log has its position sensors, else /state_estimate), "
                   "ekf, or onboard")
    p.add_argument("--no-identify", action="store_true",
                   help="without --params: do not identify (replay flies the nominal vehicle)")
    p.add_argument("--no-replay", action="store_true", help="skip the controller replay")
    p.add_argument("--strict", action="store_true",
                   help="refuse a log with data-quality findings of severity error (exit 5)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)


def load_params_file(path: str) -> IdentifiedParams:
    """PARAMS.json as typed parameters (``sysid.load_params``: the schema is checked and a
    bad file is a ConfigError naming the file and the field)."""
    from taqs.sysid import load_params

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{path}: no such PARAMS.json")
    return load_params(p)


def load_gains_file(path: str) -> Any:
    """Controller gains from a TOML or JSON file (nested by loop or flat)."""
    from taqs.controller import ControllerGains

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{path}: no such gains file")
    data = (load_toml_file(p, "gains") if p.suffix.lower() == ".toml"
            else load_json_file(p, "gains"))  # size, UTF-8, depth and integer limits
    return ControllerGains.from_dict(data, source=str(p))


def run(args: argparse.Namespace) -> int:
    from taqs.flightlog import file_sha256
    from taqs.pipeline import compile_ahead_for, read_input
    from taqs.report import build_report, write_report
    from taqs.report import LogInfo
    from taqs.report import prepare_inputs
    from taqs.progress import terminal_progress

    src, out = Path(args.log), Path(args.out)
    outs = [out] + ([Path(args.summary)] if args.summary else [])
    for o in outs:
        if src.exists() and o.exists() and o.resolve() == src.resolve():
            raise ConfigError(f"{o}: the output would overwrite the input log")
        if str(o.parent) not in ("", ".") and not o.parent.is_dir():
            raise ConfigError(f"{o}: the output folder {o.parent} does not exist")
    if not (0.0 < args.rho < 1.0):
        raise ConfigError(f"--rho must lie in (0, 1), not {args.rho}")
    params = load_params_file(args.params) if args.params else None
    gains = load_gains_file(args.gains) if args.gains else None
    # a first run: the kernels needed after the EKF's forward pass compile on the other core
    compile_ahead_for(ekf=not args.no_ekf, replay=not args.no_replay)
    with terminal_progress("read", unit="msg") as cb:
        flight = read_input(src, strict=args.strict, progress=cb)
    if not args.quiet:
        say_read_losses(str(src), flight)  # what could not be read (a truncated or corrupt log)
    info = LogInfo(path=str(src), sha256=file_sha256(src), size_bytes=os.path.getsize(src))

    def stage(name: str) -> Any:
        return terminal_progress(name, unit="step")

    inp = prepare_inputs(flight, log=info, params=params, run_ekf=not args.no_ekf,
                         identify=not args.no_identify, replay=not args.no_replay,
                         what_if=args.what_if, rho=args.rho, gains=gains,
                         disturbance=not args.no_disturbance,
                         state_source=args.state_source, progress=stage)
    with terminal_progress("report", unit="section") as cb:
        rep = build_report(inp, progress=cb)
    write_report(rep, out, args.summary)
    if not args.quiet:
        c = rep.summary["claims"]
        missing = [k for k, v in rep.summary["generated_by"]["status"].items() if v != "ok"]
        line = f"{out}: claims {c.get('passed', 0)}/{c.get('judged', 0)} pass"
        if missing:
            line += f"; incomplete: {', '.join(missing)}"
        print(line)
        if inp.state_source is not None:
            print(f"{src}: states from {inp.state_source}", file=sys.stderr)
        for stage_name, msg in inp.stage_errors.items():
            print(f"{src}: {stage_name}: {msg}", file=sys.stderr)
    return 0


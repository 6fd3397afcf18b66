"""``taqs predict LOG_A --against LOG_B``: flight B's figures predicted from flight A."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from taqs.errors import ConfigError

__all__ = ["add_parser", "run"]

_EXAMPLE = """\
examples:
  taqs predict data/samples/hover_robust.mcap --against data/samples/hover_pd.mcap
  taqs predict a.mcap --params PARAMS.json --against b.mcap --out prediction.json -n 20

From flight A: the identified model (with its b_i std), the flight computer's estimate error
(onboard minus our smoothed EKF, as a per-channel spectrum) and the air (the residual torque
and force as Gauss-Markov processes). From flight B: its controller, gains, references,
arming and initial state. Monte Carlo replays give each of the paper's figures (p95 of the
error over the claim's window) as a median and a 90 % interval; B's recording is measured the
same way and each figure is said inside or outside the interval.

Exit codes: 0 predicted (whatever the verdicts), 2 unusable log, 3 a missing topic, 4 bad
arguments or PARAMS.json."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "predict", help="predict flight B's figures from flight A (cross-flight validation)",
        description="Predict the paper's figures of flight B (its controller and setpoints) "
                    "from flight A's identified model, estimate error and air, with 90 % "
                    "intervals, and say whether B's recording falls inside.",
        epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG_A", help="the flight to predict from; never modified")
    p.add_argument("--against", required=True, metavar="LOG_B",
                   help="the flight to predict (its controller, gains and references)")
    p.add_argument("--params", metavar="PARAMS.json",
                   help="parameters identified on A (default: identify them from LOG_A)")
    p.add_argument("--gains", metavar="GAINS.toml|json",
                   help="B's controller gains (default: B's log metadata, else the paper's)")
    p.add_argument("-n", "--realisations", type=int, default=None, metavar="N",
                   help="Monte Carlo realisations (default: what fits a few seconds)")
    p.add_argument("--seed", type=int, default=0, help="seed of the realisations (default 0)")
    p.add_argument("--out", metavar="PREDICTION.json",
                   help="also write the prediction as JSON (atomically)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)


def _fmt(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.3g}"


def run(args: argparse.Namespace) -> int:
    from taqs.flightlog import read_flight
    from taqs.replay import MonteCarloConfig
    from taqs.replay import predict_flight
    from taqs.report import best_trajectory
    from taqs.cli._cmd_report import load_gains_file, load_params_file

    if args.realisations is not None and args.realisations < 2:
        raise ConfigError(f"--realisations must be at least 2, not {args.realisations}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be non-negative, not {args.seed}")
    a, b = Path(args.log), Path(args.against)
    if args.out:
        o = Path(args.out)
        for i in (a, b):
            if i.exists() and o.exists() and o.resolve() == i.resolve():
                raise ConfigError(f"{o}: the output would overwrite the input log {i}")
        if str(o.parent) not in ("", ".") and not o.parent.is_dir():
            raise ConfigError(f"{o}: the output folder {o.parent} does not exist")
    params = load_params_file(args.params) if args.params else None
    gains = load_gains_file(args.gains) if args.gains else None
    from taqs.report import prepare_inputs

    fa, fb = read_flight(a), read_flight(b)
    inp_a = prepare_inputs(fa, params=params, replay=False)
    inp_b = prepare_inputs(fb, identify=False, replay=False)
    ra, rb = best_trajectory(inp_a), best_trajectory(inp_b)
    if ra is None or rb is None:
        raise ConfigError("predict: no trajectory in " + (str(a) if ra is None else str(b)))
    mc = MonteCarloConfig(n_realisations=args.realisations, seed=args.seed)
    pred = predict_flight(fa, inp_a.params, ra, fb, rb, gains_b=gains, mc=mc)
    doc = pred.as_dict()
    doc["from"], doc["against"] = str(a), str(b)
    if args.out:
        from taqs.flightlog import atomic_output

        with atomic_output(args.out, "w") as fh:
            fh.write(json.dumps(_clean(doc), indent=2, allow_nan=False) + "\n")
    if not args.quiet:
        print(f"{b} predicted from {a}: {pred.controller} controller, "
              f"{pred.case.n_ok}/{pred.case.n} realisations")
        print(f"{'claim':<48} {'band':>8} {'recorded':>9} {'predicted median [90 %]':>26}  inside")
        for c in pred.claims:
            iv = c.interval
            print(f"{c.text:<48} {_fmt(c.band) + ' ' + c.unit:>8} {_fmt(c.recorded):>9} "
                  f"{_fmt(iv.median) + ' [' + _fmt(iv.lo) + ', ' + _fmt(iv.hi) + ']':>26}  "
                  f"{'yes' if c.inside else 'NO'}")
        print(f"{pred.n_inside} of {len(pred.claims)} recorded figures inside the interval")
    return 0


def _clean(x: Any) -> Any:
    """JSON-ready: NaN and infinities become null."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x

"""``taqs identify-params``: identify b_i, a_i1, motor dynamics, height and drag from logs."""

from __future__ import annotations

import argparse
import gc
import json
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from taqs.flightlog import file_sha256
from taqs.cli._common import check_output_file, preload, say_read_losses
from taqs.errors import ConfigError, LogUnusableError, NotIdentifiableError

if TYPE_CHECKING:
    from taqs.progress import ProgressCallback
    from taqs.sysid import IdentificationResult

__all__ = ["add_parser", "run"]

#: forward-pass rows the EKF may keep for its smoother (bytes): a 10-minute 100 Hz flight's
#: all (116 MB), an eighth of the EKF's time; longer flights keep their last segments only
_RETAIN_BYTES = 128 << 20

_EXAMPLE = """\
examples:
  identify-params flight.mcap --out PARAMS.json
  taqs identify-params f1.mcap f2.mcap --out PARAMS.json --arm-length-m 0.325 --k-f-m 0.0165
  taqs identify-params x500.ulg --out x500.json         a PX4 ULog (normalised torque units)
  taqs identify-params flight.mcap --out P.json --state-source onboard   the log's estimate

States (velocity, attitude, height) by the rule every command uses (--state-source auto): the
EKF with RTS smoother when the log has the EKF's position sensors (sonar, and flow or camera),
else the log's /state_estimate (an imported PX4 log); the source used is printed and recorded
in PARAMS.json (source.logs[].state_source).

All logs must come from one vehicle; each gets its own trim. The output (written atomically)
follows docs/params-schema.md: parameters with value, std (Newey-West, corrected for
coloured residuals), unit and status; per-channel fit on the training part and on the
held-out last quarter (VAF, NRMSE, Theil's U); the segments used; warnings; the source logs'
sha256 and the toolkit version.

Exit codes: 0 written (read the warnings), 6 nothing identifiable (no file written; e.g. the
vehicle never left the ground), 2/3 unreadable log or missing /imu or /control, 4 bad
arguments."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "identify-params", help="identify b_i, a_i1, motor lag/delay, thrust/mass, ground "
        "effect and drag from flight logs", description=__doc__, epilog=_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP logs of the TAQS profile "
                   "(or PX4 .ulg files), one vehicle; never modified")
    p.add_argument("--out", required=True, metavar="PARAMS.json", help="output file "
                   "(atomically written; replaced if it exists)")
    p.add_argument("--arm-length-m", type=float, default=None,
                   help="arm length l for a_phi1 = b_phi/l (default: taqs.vehicle metadata)")
    p.add_argument("--k-f-m", type=float, default=None,
                   help="yaw torque per newton k_f for a_psi1 = b_psi/k_f (default: metadata)")
    p.add_argument("--state-source", choices=("auto", "ekf", "onboard"), default="auto",
                   help="states to identify from: auto (default: the EKF with RTS smoother "
                   "when the log has its position sensors, else the log's /state_estimate), "
                   "ekf, or onboard (/state_estimate)")
    p.add_argument("--ekf", dest="state_source", action="store_const", const="ekf",
                   help="same as --state-source ekf")
    p.add_argument("--rate-source", choices=("gyro", "state", "ground_truth"), default="gyro",
                   help="body rates from the IMU gyro (default), the state used, or the "
                   "simulator's truth")
    p.add_argument("--estimator", choices=("auto", "equation_error", "output_error"),
                   default="equation_error", help="which estimate is reported (default "
                   "equation_error; output error always runs as a check; docs/identification.md)")
    p.add_argument("--instruments", choices=("auto", "excitation", "setpoint", "lagged"),
                   default="auto", help="instruments of the attitude fit (default auto: the "
                   "logged excitation u - u_pd - u_sc, else the setpoints, lagged commands "
                   "only under a white disturbance; docs/identification.md)")
    p.add_argument("--plan", default=None, metavar="PLAN.csv",
                   help="also write an excitation to fly: orthogonal multisines on u1..u3 "
                   "(t_s,u1_n,u2_n,u3_n at 100 Hz, added to the commands) for b within "
                   "--plan-precision; written before the identification runs, then, when it "
                   "succeeds, designed on the identified model (closed-loop response, gains "
                   "retuned where the margin is short; PLAN.csv.json beside it says so)")
    p.add_argument("--plan-precision", type=float, default=0.02, metavar="REL",
                   help="target relative standard error of the b_i for --plan (default 0.02)")
    p.add_argument("--cutoff-hz", type=float, default=None,
                   help="low-pass the equation error at this corner (default: none, forward "
                   "difference: unbiased in closed loop)")
    p.add_argument("--validation-fraction", type=float, default=0.25,
                   help="share of each flight's usable samples held out (default 0.25)")
    p.add_argument("--gravity-m-s2", type=float, default=9.80665, metavar="G",
                   help="local gravity (m/s^2, default 9.80665); its error goes one for one "
                   "into thrust_to_mass")
    p.add_argument("--quiet", "-q", action="store_true", help="print only errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import taqs.pipeline  # noqa: F401  (the stages' modules, loaded before the freeze)

    from taqs.jit import light_cache_loads

    gc.freeze()  # the modules just imported: no full collection traverses them again
    try:
        with light_cache_loads():   # cached kernels without numba's compile-time registries
            return _run(args)
    finally:
        gc.unfreeze()


def _run(args: argparse.Namespace) -> int:
    from taqs.flightlog import write_text_atomic
    from taqs.pipeline import (
        LogRef, channel_data, choose_state_source, compile_ahead_for, identify_flights,
        read_input, run_estimation,
    )
    from taqs.sysid import IdentificationConfig, VehicleConstants
    from taqs.progress import terminal_progress

    out = Path(args.out)
    srcs = [Path(p) for p in args.logs]
    _check_paths(out, srcs)
    try:
        config = IdentificationConfig(cutoff_hz=args.cutoff_hz, estimator=args.estimator,
                                      validation_fraction=args.validation_fraction,
                                      gravity_m_s2=args.gravity_m_s2,
                                      instruments=args.instruments)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    if args.plan:
        _write_plan(Path(args.plan), args.plan_precision, srcs, args.quiet)

    if args.state_source != "onboard":  # a first run: the RTS backward pass (and the
        compile_ahead_for(replay=False)  # measurement model) compile on the other core
    sha256 = _hashes_meanwhile(srcs)
    datas, logs, vehicle, first_md = [], [], None, None
    for s in srcs:
        with terminal_progress(f"read {s.name}", unit="B") as progress:
            flight = read_input(s, progress=progress)
        if not args.quiet:  # say what could not be read (a truncated or corrupt log)
            say_read_losses(str(s), flight)
        estimate = None
        first_md = flight.metadata if first_md is None else first_md
        if choose_state_source(flight, args.state_source).kind == "ekf":
            with terminal_progress(f"EKF {s.name}", unit="sample") as progress:
                if s is srcs[0]:  # identification's scipy (a second) loads while the EKF runs
                    progress = _preload_once_running(progress, args.cutoff_hz)
                # the smoothed states only: no filtered copy, no NEES against a simulator's truth
                estimate = run_estimation(flight, smooth=True, progress=progress,
                                          keep_filtered=False, against_truth=False,
                                          retain_bytes=_RETAIN_BYTES)
        source = choose_state_source(flight, args.state_source, estimation=estimate,
                                     ekf_ran=estimate is not None)
        datas.append(channel_data(flight, source, estimate, rate_source=args.rate_source,
                                  name=str(s)))
        logs.append(LogRef(str(s), sha256(s), source))
        v = VehicleConstants.from_metadata(flight.metadata, arm_length_m=args.arm_length_m,
                                           k_f_m=args.k_f_m)
        if vehicle is None:
            vehicle = v
        elif v.control_units != vehicle.control_units:
            raise ConfigError(f"{s}: control_units {v.control_units!r} differ from the first "
                              f"log's {vehicle.control_units!r}: logs of one vehicle only")
    assert vehicle is not None
    with terminal_progress("identify", unit="stage") as progress:
        ident = identify_flights(datas, logs, vehicle, config, progress=progress)
    result = ident.result
    if not args.quiet:
        for ref in logs:  # which states each log was identified from (the pipeline's rule)
            print(f"identify-params: {ref.path}: states from {ref.state_source}",
                  file=sys.stderr)
    for w in result.warnings:
        if not args.quiet:
            print(f"identify-params: warning: {w.code}: {w.message}", file=sys.stderr)
    if not result.success:
        raise NotIdentifiableError(f"{', '.join(map(str, srcs))}: {result.message}")
    write_text_atomic(out, json.dumps(ident.document, indent=2, allow_nan=False) + "\n")
    if args.plan:   # now from the identified model (the generic plan above stays on exit 6)
        _write_model_plan(Path(args.plan), args.plan_precision, result, first_md, datas,
                          args.quiet)
    if not args.quiet:
        _print_summary(result, out)
    return 0


def _hashes_meanwhile(srcs: list[Path]) -> Callable[[Path], str]:
    """``file_sha256`` of each log, computed in a background thread while the command reads
    and filters: hashlib releases the GIL over each 1 MiB block, so on a second core the
    hash (about 0.05 s per 25 MB) costs no wall time. The returned function waits for it;
    a log the thread could not hash is hashed again where it raises."""
    out: dict[Path, str] = {}

    def run() -> None:
        for s in srcs:
            try:
                out[s] = file_sha256(s)
            except OSError:
                return

    thread = threading.Thread(target=run, name="taqs-sha256", daemon=True)
    thread.start()

    def get(s: Path) -> str:
        thread.join()
        return out[s] if s in out else file_sha256(s)

    return get


def _preload_once_running(progress: ProgressCallback, cutoff_hz: float | None
                          ) -> ProgressCallback:
    """``progress``, which also starts the preload of identification's scipy (``preload``)
    at the EKF's first report of samples done: its compiled passes (``nogil``) are running
    then. Started before, the import's Python competed for the GIL with the EKF's own set-up
    (events, kernels loaded from numba's cache), which then waited as long. ``scipy.signal``
    (0.5 s CPU more) only with ``--cutoff-hz`` (its Butterworth filter): the identification's
    other filters run without it (``sysid._signal``)."""
    started = False
    modules = ("scipy.optimize",) + (("scipy.signal",) if cutoff_hz is not None else ())

    def report(done: int, total: int) -> None:
        nonlocal started
        if done > 0 and not started:
            started = True
            preload(*modules)
        progress(done, total)

    return report


def _check_paths(out: Path, srcs: list[Path]) -> None:
    """The logs exist and ``out`` is a file we may write, before any work."""
    for s in srcs:
        if not s.exists():  # an unusable log (exit 2), as for every command reading a log
            raise LogUnusableError("cannot open: no such file", path=str(s))
        if out.exists() and out.resolve() == s.resolve():
            raise ConfigError(f"{out}: --out would overwrite an input log")
    check_output_file(out)  # before the work


def _print_summary(result: IdentificationResult, out: Path) -> None:
    """The identified parameters with their intervals, the held-out fits (stderr)."""
    for name in ("b_phi", "b_theta", "b_psi", "tau_m", "delay", "mass_eff"):
        p = result.parameters.get(name)
        if p is None:
            continue
        if p.value is None:
            val = "not identified"
        elif p.std is None:       # at_bound: a one-sided limit, no interval
            val = (f"{p.value:.5g}, below {p.upper_limit:.2g}" if p.upper_limit
                   is not None else f"{p.value:.5g}")
        else:
            val = f"{p.value:.5g} +/- {p.std:.2g}"
        print(f"  {name:8s} {val} {p.unit} ({p.status})", file=sys.stderr)
    for ch, f in result.fits.items():
        if f.validation is not None and f.validation.vaf_pct is not None:
            print(f"  fit {ch:5s} held-out VAF {f.validation.vaf_pct:6.1f} %  "
                  f"Theil U {f.validation.theil_u:.3f}", file=sys.stderr)
    print(f"{out}: written ({len(result.segments)} segments, "
          f"{len(result.warnings)} warnings)", file=sys.stderr)


def _write_model_plan(path: Path, precision: float, result: IdentificationResult,
                      metadata: object, datas: list, quiet: bool) -> None:
    """The plan designed on the identified model (sysid.design_plan), and its .json."""
    from taqs.sysid import design_plan, plan_noise, write_plan

    try:
        d = design_plan(result.parameters, plan_noise(result), metadata,  # type: ignore[arg-type]
                        max(precision, 0.0106), flights=datas, segments=result.segments)
    except (KeyError, ValueError, ConfigError) as exc:
        if not quiet:
            print(f"identify-params: plan: {path}: kept the generic plan (no model-based "
                  f"design: {exc})", file=sys.stderr)
        return
    side = write_plan(path, d)
    if not quiet:
        pred = ", ".join(f"b_{a} {v:.1%}" for a, v in d.predicted_rel_std.items())
        print(f"identify-params: plan: {path} (and {side.name}): {d.duration_s:.0f} s, peaks "
              + "/".join(f"{x:.2g}" for x in d.peaks_n) + f" N on u1/u2/u3, predicted {pred}",
              file=sys.stderr)
        for n in d.notes:
            print(f"identify-params: plan: {n}", file=sys.stderr)


def _write_plan(path: Path, precision: float, srcs: list[Path], quiet: bool) -> None:
    """The designed excitation (sysid.plan) as CSV, written atomically."""
    import sys

    from taqs.flightlog import write_text_atomic
    from taqs.sysid import plan_table

    if not (0.001 <= precision <= 0.5):
        raise ConfigError(f"--plan-precision must be in [0.001, 0.5], not {precision!r}")
    if any(path.exists() and path.resolve() == s.resolve() for s in srcs):
        raise ConfigError(f"{path}: --plan would overwrite an input log")
    if not path.parent.is_dir():
        raise ConfigError(f"{path}: the output folder {path.parent} does not exist")
    t, u, info = plan_table(precision)
    lines = ["t_s,u1_n,u2_n,u3_n"] + [f"{a:.2f},{b:.5f},{c:.5f},{d:.5f}"
                                      for a, (b, c, d) in zip(t, u)]
    write_text_atomic(path, "\n".join(lines) + "\n")
    if not quiet:
        print(f"identify-params: plan: {path}: {info['duration_s']:.0f} s of orthogonal "
              f"multisines, peaks u1 {info['u1_peak_n']:.2g} N, u2 {info['u2_peak_n']:.2g} N, "
              f"u3 {info['u3_peak_n']:.2g} N, for b within about {precision:.0%}",
              file=sys.stderr)

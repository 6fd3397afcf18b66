"""``taqs ekf-replay``: the navigation EKF (and RTS smoother) replayed on a flight log."""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from taqs.cli._common import say_read_losses
from taqs.errors import ConfigError, EstimationUnhealthyError
from taqs.heap import release_free_memory
from taqs.progress import terminal_progress
from taqs.userfiles import load_toml_file

__all__ = ["add_parser", "load_config", "run"]

_EXAMPLE = """\
examples:
  taqs ekf-replay data/peer/hover_robust_ros2.mcap --out est.mcap
  taqs ekf-replay flight.mcap --out est.mcap --no-smooth --config noise.toml --csv
  taqs ekf-replay flight.mcap --out est.mcap --set flow_sigma_rad_s=0.03 --set level_when_landed=false
  taqs ekf-replay x500.ulg --out est.mcap        (a PX4 ULog, imported on the fly, with
                                                 EkfConfig.for_imported_px4() defaults)

Writes EST.mcap with /state_estimate (taqs_msgs/msg/VehicleState; smoothed unless
--no-smooth), /ekf/status (biases, one-sigma) and /ekf/innovation/<sensor>
(taqs_msgs/msg/EkfInnovation: innovation, NIS, its 95 % bounds, gate, outcome) for sonar,
flow, mag, position and the landed pseudo-measurements zupt and level; the encoding of the
input unless --encoding. --csv / --parquet also write EST.csv / EST.parquet (states, biases,
sigmas on the IMU time base). --layout writes EST.layout.json, a Foxglove layout (open
EST.mcap in Foxglove, then import the layout: plots of the estimate against the recording,
the innovations and NIS, a 3D panel of /ekf/pose; docs/foxglove.md). Prints the NIS and rejection counts per sensor, and the RMS
errors against /ground_truth when the log has it.

NOISE.toml: any field of estimation.EkfConfig, at the top level or under [ekf], e.g.
  sonar_sigma_m = 0.01
  noise_adaptation_iterations = 0
Precedence: --set, then the file, then the defaults.
The health verdict of the run (ok / degraded: which states are unobservable, from when /
diverged) is printed and written to the metadata (taqs.ekf health, health.detail).
Exit 0 on success, 2 unusable log, 3 no /imu, 4 bad config, 8 with --strict when the run
is not ok (the output is still written), 64 usage."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "ekf-replay", help="replay the navigation EKF and RTS smoother on a log",
        description="Error-state EKF (IMU propagation; sonar, optical flow, magnetometer, "
        "camera position updates) and fixed-interval RTS smoother, replayed offline on a "
        "flight log.", epilog=_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="MCAP flight log of the profile, or a PX4 .ulg")
    p.add_argument("--out", required=True, metavar="EST.mcap", help="output MCAP")
    p.add_argument("--smooth", action=argparse.BooleanOptionalAction, default=True,
                   help="run the RTS smoother and write the smoothed states (default yes)")
    p.add_argument("--config", metavar="NOISE.toml", help="EKF parameters (TOML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one EKF parameter (TOML value syntax); repeatable")
    p.add_argument("--encoding", choices=("ros2", "json"), default=None,
                   help="output encoding (default: the input's; ros2 if mixed or ULog)")
    p.add_argument("--layout", action="store_true",
                   help="also write EST.layout.json, a Foxglove layout (estimate against the "
                   "recording, innovations, 3D pose); EST.mcap then also carries the recording "
                   "(its onboard estimate as /onboard/state_estimate) and /ekf/pose")
    p.add_argument("--strict", action="store_true",
                   help="exit 8 when the run's health verdict is not ok (degraded or "
                   "diverged); the output is written either way")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="also write EST.csv")
    fmt.add_argument("--parquet", action="store_true", help="also write EST.parquet")
    p.set_defaults(func=run)


def _parse_override(text: str) -> dict[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE")
    try:
        return tomllib.loads(f"{key.strip()} = {value.strip()}")
    except tomllib.TOMLDecodeError:
        try:  # a bare word: a string
            return tomllib.loads(f'{key.strip()} = "{value.strip()}"')
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--set {text!r}: {exc}") from None


def load_config(path: str | None, overrides: list[str], base=None):
    """The EKF config: the defaults ``base`` (``EkfConfig.default_for(flight)``: the PX4
    defaults for a ULog or an imported one), then the TOML file, then ``--set`` arguments."""
    from taqs.estimation import EkfConfig

    cfg = base if base is not None else EkfConfig()
    if path:
        data = load_toml_file(path, "config")  # size, UTF-8, depth and integer limits
        if "ekf" in data and isinstance(data["ekf"], dict):
            data = data["ekf"]
        cfg = EkfConfig.from_mapping(data, cfg, source=path)
    for text in overrides:
        cfg = EkfConfig.from_mapping(_parse_override(text), cfg, source=f"--set {text}")
    return cfg


def _read(path: str):  # type: ignore[no-untyped-def]
    from taqs.pipeline import read_input

    with terminal_progress("reading", unit="B") as progress:
        flight = read_input(path, progress=progress)
    release_free_memory()  # the read's decompressed chunks: before the trajectories
    return flight


def _fmt(x: float, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def run(args: argparse.Namespace) -> int:
    from taqs.estimation import result_topics
    from taqs.flightlog import Flight, write_flight
    from taqs.flightlog import atomic_outputs
    from taqs.pipeline import ekf_config_for, run_estimation

    cfg = load_config(args.config, args.overrides)  # bad config fails before the read
    out = Path(args.out)
    if not out.parent.exists():
        raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
    table_ext = "csv" if args.csv else "parquet" if args.parquet else None
    tpath = out.with_suffix(f".{table_ext}") if table_ext else None
    for o in (out, tpath):
        if o is not None and o.is_dir():
            raise ConfigError(f"{o}: cannot write the output (a folder is in its place)")
    flight = _read(args.log)
    say_read_losses(args.log, flight)  # what could not be read (a truncated or corrupt log)
    cfg = load_config(args.config, args.overrides, base=ekf_config_for(flight))
    with terminal_progress("ekf-replay", unit="samples") as progress:
        # only the smoothed states are written: the filtered rows go once judged
        res = run_estimation(flight, cfg, smooth=args.smooth, progress=progress, keep_filtered=False)
    release_free_memory()
    topics, types = result_topics(res)
    if args.layout:  # the layout's recording and 3D panels read these (estimation.foxglove)
        from taqs.estimation import pose_topic, recording_topics, register_pose_type
        register_pose_type()
        rec, rec_types = recording_topics(flight)
        topics = {**rec, **topics, "/ekf/pose": pose_topic(topics["/state_estimate"])}
        types = {**rec_types, **types, "/ekf/pose": "geometry_msgs/msg/PoseStamped"}
    encoding = args.encoding or (flight.encoding if flight.encoding in ("ros2", "json")
                                 else "ros2")
    md = {k: dict(v) for k, v in flight.metadata.items()}
    md["taqs.ekf"] = {
        "source": str(args.log), "smoothed": str(res.states.smoothed).lower(),
        "start": res.start, "success": str(res.success).lower(), "message": res.message,
        "mag_field_direction_W_rad": repr(res.declination_rad),
        **_declination(flight, res.declination_rad),
        "health": res.health.verdict, "health.detail": res.health.summary(),
        "health.json": json.dumps(res.health.to_dict(), sort_keys=True),
        **{f"noise.{k}": repr(v) for k, v in res.noise.items()},
        **{f"rejected.{k}": str(c.n_rejected) for k, c in res.consistency.items()},
    }
    est = Flight(topics=topics, t0_ns=flight.t0_ns, metadata=md, types=types,
                 encoding=encoding, source=None)
    lpath = out.with_suffix(".layout.json") if args.layout else None
    written = [str(x) for x in (out, lpath, tpath) if x is not None]
    with atomic_outputs([out, tpath, lpath]) as (out_tmp, t_tmp, l_tmp):  # all or none
        assert out_tmp is not None
        with terminal_progress("writing", unit="msg") as progress:
            write_flight(est, out_tmp, encoding=encoding, progress=progress)
        if l_tmp is not None:  # the Foxglove layout (estimation/data/foxglove_layout.json)
            from taqs.estimation import layout_json
            l_tmp.write_text(json.dumps(layout_json(), indent=2) + "\n", encoding="utf-8")
        if t_tmp is not None:
            table = res.states.to_frame().reset_index()
            if args.csv:
                table.to_csv(t_tmp, index=False, lineterminator="\n")
            else:
                table.to_parquet(t_tmp, index=False, engine="pyarrow")
    print(f"ekf-replay: {len(res.states.t_s)} IMU samples, "
          f"{'smoothed' if res.states.smoothed else 'filtered'}; {res.start}")
    if not res.success:
        print(f"ekf-replay: warning: {res.message}")
    print(f"ekf-replay: health {res.health.summary()}")
    print("sensor    used  rejected  out-of-range  skipped  NIS mean (dof)  in 95% bounds")
    for name, c in res.consistency.items():
        skipped = sum(c.skipped.values())
        print(f"{name:9s}{c.n_used:6d}{c.n_rejected:10d}{c.n_out_of_range:14d}{skipped:9d}"
              f"  {_fmt(c.nis_mean, 2):>8s} ({c.dof})  {_fmt(100 * c.within_bounds, 1):>9s} %"
              + ("  (pseudo-measurement: not judged)" if c.pseudo else ""))
    for which, a in res.accuracy.items():
        print(f"vs /ground_truth ({which}, airborne, {a.n} samples): RMS roll "
              f"{_fmt(a.roll_deg)} deg, pitch {_fmt(a.pitch_deg)} deg, yaw {_fmt(a.yaw_deg)} deg, "
              f"horizontal velocity {_fmt(a.velocity_h_m_s, 4)} m/s, height "
              f"{_fmt(a.height_m, 4)} m")
    for p in written:
        print(p)
    if args.strict and res.health.verdict != "ok":
        raise EstimationUnhealthyError(f"{args.log}: strict: the EKF run is "
                                       f"{res.health.summary()}")
    return 0


def _declination(flight: Any, direction_W_rad: float) -> dict[str, str]:
    """The magnetic declination (rad, east of true north) when W's heading is known (a PX4
    import's ``px4_yaw0_rad``): the learned field direction in W is CCW from W's x, so
    ``declination = yaw0 - direction``. Without it only the direction in W is known."""
    v = (getattr(flight, "metadata", None) or {}).get("taqs.flight", {}).get("px4_yaw0_rad")
    try:
        yaw0 = float(v) if v is not None else math.nan
    except ValueError:
        yaw0 = math.nan
    if not math.isfinite(yaw0):
        return {}
    d = (yaw0 - direction_W_rad + math.pi) % (2 * math.pi) - math.pi
    return {"mag_declination_rad": repr(d)}

"""The toolkit's stages for a batch: one function per stage, each calling that stage's library.

=========  ===================================  ===========================================
stage      library call                         output in the log's result folder
=========  ===================================  ===========================================
import     ``flightlog.import_ulog`` (ULogs)    ``flight.mcap`` (the imported flight)
read       ``flightlog.read_flight`` (MCAP)     ``findings.json`` (data-quality findings)
ekf        ``estimation.run_ekf``               ``estimate.parquet`` (states, NIS summary)
sysid      ``sysid`` identification             ``PARAMS.json`` (docs/params-schema.md)
replay     ``replay`` closed-loop replay        ``replay.json``
report     ``report`` build                     ``report.html``, ``summary.json``
=========  ===================================  ===========================================

Each stage hands its in-memory result to the next through ``ctx.artifacts`` and adds what the
fleet table needs to ``ctx.row`` / ``ctx.parameters`` / ``ctx.checks``.
"""

from __future__ import annotations

import json
import math
import tomllib
from typing import Any

from fleet.settings import BatchSettings
from fleet.stage import Stage, StageContext
from taqs.errors import ConfigError, NotIdentifiableError

__all__ = ["default_stages", "stage_import", "stage_read", "stage_ekf", "stage_sysid",
           "stage_replay", "stage_report"]


def _is_ulog(ctx: StageContext) -> bool:
    return ctx.log_format == "ulog"


def _json(ctx: StageContext, name: str, doc: Any) -> None:
    ctx.output(name).write_text(json.dumps(doc, indent=1, sort_keys=True, allow_nan=False,
                                           default=str) + "\n", encoding="utf-8")


def stage_import(ctx: StageContext) -> None:
    """ULog -> Flight (``flightlog.ulog.import_ulog``), written as ``flight.mcap``."""
    from flightlog import write_flight
    from flightlog.ulog import import_ulog

    flight = import_ulog(ctx.log_path)
    write_flight(flight, ctx.output("flight.mcap"))
    ctx.artifacts["flight"] = flight


#: the EKF's real sensors (the zero-velocity and level pseudo-measurements are not judged)
EKF_SENSORS = ("sonar", "flow", "mag", "position")
#: a sensor is consistent when this fraction of its NIS lies inside the 95 % bounds (issue 4)
EKF_NIS_FRACTION = 0.9


def _finite(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v if math.isfinite(v) else float("nan")


def stage_read(ctx: StageContext) -> None:
    """Read the MCAP log (or take the imported flight); identity and data quality to the row."""
    from flightlog import read_flight

    flight = ctx.artifacts.get("flight")
    if flight is None:
        flight = read_flight(ctx.log_path, strict=ctx.settings.strict)
        ctx.artifacts["flight"] = flight
    _json(ctx, "findings.json", [f.to_dict() for f in flight.findings])
    vehicle = flight.metadata.get("taqs.vehicle", {})
    record = flight.metadata.get("taqs.flight", {})
    if vehicle.get("vehicle_id", "").strip():
        ctx.row["vehicle"] = vehicle["vehicle_id"].strip()
    ctx.row["t0_ns"] = int(flight.t0_ns)
    ctx.row["case"] = record.get("case") or None
    ctx.row["controller"] = record.get("controller") or None
    ends = [float(df.index[-1]) for df in flight.topics.values() if len(df)]
    ctx.row["duration_s"] = max(ends) if ends else float("nan")
    for sev in ("error", "warning"):
        ctx.row[f"findings_{sev}"] = sum(1 for f in flight.findings if f.severity == sev)


def _ekf_config(ctx: StageContext) -> Any:
    from estimation.config import EkfConfig

    text = ctx.settings.ekf_config_toml
    if text is None:
        return None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"EKF config: not valid TOML ({exc})") from None
    values = doc.get("ekf", doc) if isinstance(doc.get("ekf"), dict) else doc
    return EkfConfig.from_mapping(values, source="EKF config")


def stage_ekf(ctx: StageContext) -> None:
    """EKF and RTS smoother (``estimation.run_ekf``); states and NIS consistency."""
    from estimation.api import run_ekf

    flight = ctx.artifacts["flight"]
    result = run_ekf(flight, _ekf_config(ctx), smooth=ctx.settings.smooth)
    if not result.success:
        raise NotIdentifiableError(f"EKF diverged: {result.message}")
    ctx.artifacts["estimate"] = result
    result.states.to_frame().to_parquet(ctx.output("estimate.parquet"))
    consistent = True
    for name in EKF_SENSORS:
        c = result.consistency.get(name)
        if c is None or c.n_used == 0:
            continue
        ctx.row[f"ekf_nis95_{name}"] = _finite(c.within_bounds)
        ctx.row[f"ekf_rejected_{name}"] = int(c.n_rejected)
        consistent = consistent and _finite(c.within_bounds) >= EKF_NIS_FRACTION
    ctx.row["ekf_consistent"] = bool(consistent)
    acc = result.accuracy.get("smoothed" if ctx.settings.smooth else "filtered")
    if acc is not None:  # only logs with /ground_truth (simulated)
        for key in ("roll_deg", "pitch_deg", "yaw_deg", "velocity_h_m_s", "height_m"):
            ctx.row[f"ekf_rms_{key}"] = _finite(getattr(acc, key))


def stage_sysid(ctx: StageContext) -> None:
    """Identification from the flight and the smoothed states; PARAMS.json."""
    raise NotImplementedError("sysid not wired yet")


def stage_replay(ctx: StageContext) -> None:
    """Closed-loop replay of the controller on the identified model."""
    raise NotImplementedError("replay not wired yet")


def stage_report(ctx: StageContext) -> None:
    """The log's report and summary; the paper's figures as checks."""
    raise NotImplementedError("report not wired yet")


def default_stages(settings: BatchSettings | None = None) -> tuple[Stage, ...]:
    """The toolkit's per-log pipeline for ``settings`` (the report stage is optional)."""
    settings = settings or BatchSettings()
    stages = [
        Stage("import", stage_import, ("flight.mcap",), applies=_is_ulog),
        Stage("read", stage_read, ("findings.json",)),
        Stage("ekf", stage_ekf, ("estimate.parquet",)),
        Stage("sysid", stage_sysid, ("PARAMS.json",)),
        Stage("replay", stage_replay, ("replay.json",)),
        Stage("report", stage_report, ("summary.json",)),
    ]
    return tuple(stages)

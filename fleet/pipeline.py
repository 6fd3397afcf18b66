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
from typing import Any

from fleet.settings import BatchSettings
from fleet.stage import Stage, StageContext

__all__ = ["default_stages", "stage_import", "stage_read", "stage_ekf", "stage_sysid",
           "stage_replay", "stage_report"]


def _is_ulog(ctx: StageContext) -> bool:
    return ctx.log_format == "ulog"


def _json(ctx: StageContext, name: str, doc: Any) -> None:
    ctx.output(name).write_text(json.dumps(doc, indent=1, sort_keys=True, allow_nan=False,
                                           default=str) + "\n", encoding="utf-8")


def stage_import(ctx: StageContext) -> None:
    """ULog -> Flight (``flightlog.import_ulog``), written as ``flight.mcap``."""
    raise NotImplementedError("ULog import not wired yet")


def stage_read(ctx: StageContext) -> None:
    """Read the MCAP log (or take the imported flight); findings and identity to the row."""
    raise NotImplementedError("read not wired yet")


def stage_ekf(ctx: StageContext) -> None:
    """EKF (and RTS smoother) over the flight."""
    raise NotImplementedError("ekf not wired yet")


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

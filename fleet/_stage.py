"""The stage interface the batch engine runs: a named function writing files into a folder.

A :class:`Stage` is a module-level function ``run(ctx)`` (so it pickles to worker processes and
Dask workers), the names of the files it writes into ``ctx.work_dir``, a predicate saying
whether it applies to a log (the ULog import applies only to ULogs) and a version that is
hashed into the up-to-date key. Stages of one log run in order, in one worker, and hand
in-memory results to later stages through ``ctx.artifacts`` (the Flight, the estimate, the
parameters), so nothing is read back from disk.

A stage adds the fleet-table fields it knows to ``ctx.row`` (flat scalars), its identified
parameters to ``ctx.parameters`` and its pass/fail checks against the paper's figures to
``ctx.checks``; the engine records them in the log's ``result.json``, and the fleet table is
built from those records alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from taqs.fleet._settings import BatchSettings
from taqs.errors import ConfigError

__all__ = ["Check", "Parameter", "Stage", "StageContext", "always"]


@dataclass(frozen=True)
class Parameter:
    """An identified parameter: value and standard error (NaN when unknown) in ``unit``."""

    value: float
    std: float
    unit: str = ""


@dataclass(frozen=True)
class Check:
    """One of the paper's figures measured on a flight against its band.

    ``measured`` and ``bound`` are in ``unit``; ``passed`` is ``measured <= bound`` unless the
    stage says otherwise (e.g. a check that does not apply to the case is not recorded).
    """

    name: str
    measured: float
    bound: float
    unit: str
    passed: bool
    claim: str = ""


@dataclass
class StageContext:
    """What a stage sees: its log, its private output folder, the settings, earlier results.

    Attributes
    ----------
    log_path : Path
        The input log (only ever read).
    log_format : {"mcap", "ulog"}
        From the file name's suffix.
    work_dir : Path
        Private folder for this log's outputs (becomes the result folder when every stage is
        done; never shared with another log).
    settings : BatchSettings
        The batch settings.
    artifacts : dict
        In-memory outputs of earlier stages by name (``"flight"``, ``"estimate"``, ...).
    row : dict
        Flat fleet-table fields (str, float, int, bool); the engine adds identity and status.
    parameters : dict of str to Parameter
        Identified parameters (become columns ``<name>`` and ``<name>_std``).
    checks : list of Check
        The paper's figures with pass/fail (columns ``<name>`` and ``<name>_pass``).
    log_sha256 : str
        Content hash of the log (hex).
    errors : dict of str to str
        One-line errors of the optional stages that failed so far, by stage name.
    timings_s : dict of str to float
        Wall time of the stages run so far, by stage name (s).
    """

    log_path: Path
    log_format: str
    work_dir: Path
    settings: BatchSettings
    log_sha256: str = ""
    artifacts: dict[str, Any] = field(default_factory=dict)
    row: dict[str, Any] = field(default_factory=dict)
    parameters: dict[str, Parameter] = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    errors: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def output(self, name: str) -> Path:
        """Path of an output file ``name`` in this log's work folder."""
        return self.work_dir / name


def always(ctx: StageContext) -> bool:
    """A stage that applies to every log."""
    return True


@dataclass(frozen=True)
class Stage:
    """One step of the per-log pipeline.

    Parameters
    ----------
    name : str
        Short identifier (``"ekf"``), used in timings, errors and the up-to-date key.
    run : callable
        ``run(ctx: StageContext) -> None``; a module-level function (it is pickled).
    outputs : tuple of str
        Files the stage writes into ``ctx.work_dir``; the engine checks they exist.
    applies : callable
        ``applies(ctx) -> bool``; a stage that does not apply is recorded as skipped.
    version : str
        Bump to invalidate results made by an older version of the stage.
    required : bool
        A required stage that fails ends the log's pipeline (status ``failed``). An optional
        one (identification: a flight without excitation still has its EKF consistency and
        the paper's figures) records its error, the log becomes ``partial``, and the later
        stages run without its result.
    warm : callable, optional
        ``warm() -> None``, called once in the batch process before local worker processes are
        forked (imports, caches), so each worker does not pay it again.
    """

    name: str
    run: Callable[[StageContext], None]
    outputs: tuple[str, ...] = ()
    applies: Callable[[StageContext], bool] = always
    version: str = "1"
    required: bool = True
    warm: Callable[[], None] | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"stage name must be a short identifier, not {self.name!r}")
        for out in self.outputs:
            if Path(out).name != out or out.startswith("."):
                raise ConfigError(f"stage {self.name}: output {out!r} must be a plain file name")

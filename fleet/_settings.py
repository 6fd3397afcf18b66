"""Batch settings: what a batch run depends on besides the logs, and its content hash.

A log's results are up to date when the log's content hash, the settings hash and the toolkit
version all match those recorded in its result folder. The settings hash covers every field
of :class:`BatchSettings` (config files by *content*, not by path), the stage list (names and
stage versions) and :data:`PIPELINE_VERSION`, so changing any of them re-runs the logs.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from taqs.flightlog import file_sha256
from taqs import __version__
from taqs.errors import ConfigError

if TYPE_CHECKING:
    from taqs.fleet._pipeline import Stage

__all__ = ["PIPELINE_VERSION", "BatchSettings", "file_sha256", "settings_hash"]

#: bump when the engine's own outputs (manifest layout, table row fields) change meaning
PIPELINE_VERSION = "1"


@dataclass(frozen=True)
class BatchSettings:
    """Settings of a batch that change its results (hashed into every log's up-to-date key).

    Attributes
    ----------
    strict : bool
        Read logs strictly: a data-quality finding of severity error fails the log (exit class
        5) instead of being reported. Default False (tolerant reading, findings recorded).
    smooth : bool
        Run the RTS smoother after the EKF (identification then uses the smoothed states).
    ekf_config_toml : str or None
        Text of an EKF noise configuration (TOML); None for the estimator's defaults. The
        text, not its path, is hashed, so editing the file re-runs the batch.
    report : bool
        Run the per-log report (``report.html`` and ``summary.json``; the slowest stage, a
        few seconds per log). The fleet table does not need it: the paper's figures come from
        the claims stage. Default True.
    jump_sigma : float
        Threshold k of the parameter-jump test between consecutive flights of a vehicle:
        ``|p2 - p1| > k sqrt(s1^2 + s2^2)`` (dimensionless, > 0). Default 2 (about 95 %
        two-sided for independent Gaussian estimates). Only the fleet report uses it, so it is
        *not* part of a log's up-to-date key.
    """

    strict: bool = False
    smooth: bool = True
    ekf_config_toml: str | None = None
    report: bool = True
    jump_sigma: float = 2.0
    timeout_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.jump_sigma > 0.0):
            raise ConfigError(f"jump_sigma must be > 0, not {self.jump_sigma!r}")
        if self.timeout_s is not None and not (self.timeout_s > 0.0):
            raise ConfigError(f"timeout_s must be > 0 s, not {self.timeout_s!r}")
        if self.ekf_config_toml is not None and not isinstance(self.ekf_config_toml, str):
            raise ConfigError("ekf_config_toml must be the text of a TOML file or None")

    def per_log(self) -> dict[str, object]:
        """The fields that change a log's results (everything but the fleet-report ones)."""
        d = asdict(self)
        d.pop("jump_sigma")
        d.pop("timeout_s")
        return d


def settings_hash(settings: BatchSettings, stages: Sequence[Stage]) -> str:
    """SHA-256 (hex) of the settings that change a log's results, the stages and the versions."""
    payload = {
        "settings": settings.per_log(),
        "stages": [[s.name, s.version] for s in stages],
        "pipeline": PIPELINE_VERSION,
        "toolkit": __version__,
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()

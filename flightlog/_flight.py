"""The :class:`Flight` (one DataFrame per topic) and the data-quality :class:`Finding`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

from taqs.errors import MissingTopicError

__all__ = ["Finding", "Flight", "Severity"]

Severity = Literal["info", "warning", "error"]


@dataclass(frozen=True)
class Finding:
    """A data-quality finding. Codes are listed in :mod:`flightlog.findings`.

    ``t_start_s``/``t_end_s`` are seconds since the flight's ``t0_ns`` (None when the finding
    has no time range).
    """

    severity: Severity
    code: str
    topic: str | None
    message: str
    t_start_s: float | None = None
    t_end_s: float | None = None

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict (non-finite times become None)."""
        def num(x: float | None) -> float | None:
            return None if x is None or not np.isfinite(x) else float(x)
        return {"severity": self.severity, "code": self.code, "topic": self.topic,
                "message": self.message, "t_start_s": num(self.t_start_s),
                "t_end_s": num(self.t_end_s)}

    def __str__(self) -> str:
        where = f"{self.topic}: " if self.topic else ""
        return f"{self.severity}: {self.code}: {where}{self.message}"


@dataclass
class Flight:
    """A recorded flight: one DataFrame per topic, indexed by ``t_s``.

    Attributes
    ----------
    topics : dict of str to DataFrame
        Topic name -> table; index ``t_s`` (float64 s since ``t0_ns``, from ``header.stamp``),
        one row per message in file order; columns as in ``docs/architecture.md``.
    t0_ns : int
        Absolute epoch (ns) of ``t_s = 0``: the first ``header.stamp`` among the topics read.
    metadata : dict of str to dict
        MCAP metadata records by name (``taqs.vehicle``, ``taqs.flight``).
    findings : list of Finding
        Data-quality findings.
    types : dict of str to str
        Topic -> schema name.
    encoding : {"ros2", "json"} or None
        The log's encoding; None when mixed or unknown.
    source : str or None
        Path it was read from.
    """

    topics: dict[str, pd.DataFrame] = field(default_factory=dict)
    t0_ns: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)
    types: dict[str, str] = field(default_factory=dict)
    encoding: str | None = None
    source: str | None = None

    def require(self, topic: str, needed_by: str = "this command") -> pd.DataFrame:
        """The table of ``topic``; raises :class:`MissingTopicError` (exit 3) if absent or empty.

        Parameters
        ----------
        topic : str
            Topic name (``/imu``).
        needed_by : str
            What needs it, named in the error (``"ekf-replay"``).
        """
        df = self.topics.get(topic)
        if df is None:
            raise MissingTopicError(f"topic required by {needed_by} is not in the log",
                                    path=self.source, topic=topic)
        if len(df) == 0:
            raise MissingTopicError(f"topic required by {needed_by} has no messages",
                                    path=self.source, topic=topic)
        return df

    def findings_for(self, topic: str | None = None, code: str | None = None) -> list[Finding]:
        """The findings about ``topic`` and/or with ``code``."""
        return [f for f in self.findings
                if (topic is None or f.topic == topic) and (code is None or f.code == code)]

    @property
    def duration_s(self) -> float:
        """Last stamp minus first stamp over all topics (0 for an empty flight)."""
        ends = [float(df.index.max()) for df in self.topics.values() if len(df)]
        starts = [float(df.index.min()) for df in self.topics.values() if len(df)]
        return max(ends) - min(starts) if ends else 0.0

    def equals(self, other: Flight) -> bool:
        """Same topics (values, index, dtypes, NaN where NaN), t0, metadata and types."""
        if self.t0_ns != other.t0_ns or self.metadata != other.metadata \
                or self.types != other.types or set(self.topics) != set(other.topics):
            return False
        for k, df in self.topics.items():
            try:
                pd.testing.assert_frame_equal(df, other.topics[k], check_exact=True)
            except AssertionError:
                return False
        return True

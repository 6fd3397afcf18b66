"""The read stage: a log file -> :class:`flightlog.Flight`, one rule for every command."""

from __future__ import annotations

import os
from pathlib import Path

from taqs.flightlog import Flight
from taqs.progress import ProgressCallback

__all__ = ["read_input"]


def read_input(path: str | os.PathLike[str], *, strict: bool = False,
               progress: ProgressCallback | None = None) -> Flight:
    """A PX4 ``.ulg`` imported (``flightlog.import_ulog``), anything else read as MCAP
    (``flightlog.read_flight``, with the toolkit's own message types).

    >>> read_input("data/samples/hover_robust.mcap").metadata["taqs.flight"]["case"]
    'hover'
    """
    if Path(path).suffix.lower() == ".ulg":
        from taqs.flightlog import import_ulog

        return import_ulog(path, progress=progress)
    from taqs.flightlog import read_flight

    return read_flight(path, strict=strict, progress=progress)

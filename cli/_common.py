"""Small pieces every command shares: what a read lost, said on stderr."""

from __future__ import annotations

import sys
from typing import Any, TextIO

__all__ = ["say_read_losses"]


def say_read_losses(label: str, flight: Any, file: TextIO | None = None) -> int:
    """Print the read's findings of severity ``error`` (a truncated file, a corrupt chunk,
    messages that do not decode: data that was skipped) on stderr, one line each, prefixed by
    ``label`` (the log's path). Returns how many were printed."""
    out = file or sys.stderr
    n = 0
    for f in getattr(flight, "findings", ()):
        if f.severity == "error":
            print(f"{label}: {f}", file=out)
            n += 1
    return n

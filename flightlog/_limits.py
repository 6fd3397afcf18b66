"""Resource limits of the readers: how much a hostile file may make them decompress or hold.

A flight log is data from outside: a 36 KB MCAP can hold a zstd chunk that expands to 1 GiB of
zeros, a ULog can declare formats that nest to gigabytes per message. The readers check every
size a file declares (and every size it actually produces, decompressing as a stream) against
:class:`ReadLimits` before allocating, so a hostile file becomes a finding or a one-line
:class:`taqs.errors.LogUnusableError` (exit 2), never a memory blow-up.

===========================  ===================================================================
limit                        meaning
===========================  ===================================================================
``max_memory_bytes``         decompressed data the reader may hold at once (``--max-memory``,
                             environment ``TAQS_MAX_MEMORY``; default half the physical memory)
``max_expansion``            decompressed bytes per byte of file, over the whole file (real
                             logs: 2-5x; zstd on zeros reaches 30,000x)
``min_budget_bytes``         the expansion budget of a small file is at least this much
``max_ulog_message_bytes``   a ULog format's flattened size (a ULog message holds <= 65535 bytes)
``max_ulog_nesting``         depth of nested ULog formats
===========================  ===================================================================
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from taqs.errors import ConfigError

__all__ = ["ENV_MAX_MEMORY", "ReadLimits", "parse_size", "read_limits"]

#: environment variable holding ``--max-memory`` (inherited by batch worker processes)
ENV_MAX_MEMORY = "TAQS_MAX_MEMORY"

_UNITS = {"": 1, "b": 1, "k": 1 << 10, "kb": 1 << 10, "kib": 1 << 10, "m": 1 << 20, "mb": 1 << 20,
          "mib": 1 << 20, "g": 1 << 30, "gb": 1 << 30, "gib": 1 << 30, "t": 1 << 40,
          "tb": 1 << 40, "tib": 1 << 40}


def parse_size(text: str) -> int:
    """``"512M"``, ``"2G"``, ``"1.5GiB"``, ``"1000000"`` -> bytes (binary units).

    Raises
    ------
    ConfigError
        Not a size, or below 16 MiB (nothing can be read in less).
    """
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([a-zA-Z]*)\s*", str(text))
    if m is None or m.group(2).lower() not in _UNITS or len(m.group(1)) > 20:
        raise ConfigError(f"--max-memory: {text!r} is not a size (e.g. 512M, 2G)")
    n = int(float(m.group(1)) * _UNITS[m.group(2).lower()])
    if n < 16 << 20:
        raise ConfigError(f"--max-memory: {text!r} is below the 16M minimum")
    return n


def _physical_memory() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 << 30


@dataclass(frozen=True)
class ReadLimits:
    """Bounds on what a file may make a reader allocate (bytes unless named otherwise)."""

    max_memory_bytes: int
    max_expansion: float = 100.0
    min_budget_bytes: int = 64 << 20
    max_ulog_message_bytes: int = 65535
    max_ulog_nesting: int = 8

    def __post_init__(self) -> None:
        if self.max_memory_bytes <= 0 or self.max_expansion <= 0:
            raise ValueError("ReadLimits: max_memory_bytes and max_expansion must be > 0")

    def decompress_budget(self, file_size: int) -> int:
        """Decompressed bytes allowed for a file of ``file_size`` bytes, over all its chunks."""
        return int(min(self.max_memory_bytes,
                       max(self.min_budget_bytes, self.max_expansion * file_size)))


def read_limits() -> ReadLimits:
    """The limits in force: ``TAQS_MAX_MEMORY`` if set (as ``--max-memory`` sets it), else
    half the physical memory."""
    env = os.environ.get(ENV_MAX_MEMORY)
    mem = parse_size(env) if env else _physical_memory() // 2
    return ReadLimits(max_memory_bytes=mem)

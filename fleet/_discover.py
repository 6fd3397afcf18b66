"""Finding the logs of a batch: folders (recursive), glob patterns and plain files.

A log is a file ending in ``.mcap`` (the TAQS profile) or ``.ulg`` (PX4 ULog, imported
first), case-insensitive. Folders are searched recursively; hidden folders and the batch's
own results folder are skipped (its imported ``flight.mcap`` files are outputs, not inputs).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from taqs.errors import ConfigError

__all__ = ["LOG_SUFFIXES", "LogFile", "find_logs"]

#: file suffix -> log format
LOG_SUFFIXES: dict[str, str] = {".mcap": "mcap", ".ulg": "ulog"}


@dataclass(frozen=True)
class LogFile:
    """A log found for a batch: its resolved path and format (``"mcap"`` or ``"ulog"``)."""

    path: Path
    format: str


def _format_of(path: Path) -> str | None:
    return LOG_SUFFIXES.get(path.suffix.lower())


def _inside(path: Path, folder: Path | None) -> bool:
    if folder is None:
        return False
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def _walk(folder: Path) -> Iterable[Path]:
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for f in sorted(files):
            yield Path(root) / f


def find_logs(inputs: Sequence[str | os.PathLike[str]], *,
              exclude: str | os.PathLike[str] | None = None) -> list[LogFile]:
    """The logs named by ``inputs``, each once, sorted by path.

    Parameters
    ----------
    inputs : sequence of path-like or str
        Folders (searched recursively), glob patterns (``**`` allowed) or log files.
    exclude : path-like, optional
        A folder whose contents are never inputs (the batch's results folder).

    Raises
    ------
    ConfigError
        An input that is neither a folder, a file nor a pattern matching anything, or a file
        named explicitly that is not ``.mcap``/``.ulg``.
    """
    if not inputs:
        raise ConfigError("no input logs given")
    skip = Path(exclude).resolve() if exclude is not None else None
    found: dict[Path, LogFile] = {}
    for item in inputs:
        text = os.fspath(item)
        p = Path(text)
        if p.is_dir():
            candidates = [c for c in _walk(p) if _format_of(c)]
        elif p.is_file():
            if _format_of(p) is None:
                raise ConfigError(f"{text}: not a log (expected .mcap or .ulg)")
            candidates = [p]
        elif glob.has_magic(text):
            matches = [Path(m) for m in sorted(glob.glob(text, recursive=True))]
            candidates = []
            for m in matches:
                if m.is_dir():
                    candidates.extend(c for c in _walk(m) if _format_of(c))
                elif _format_of(m):
                    candidates.append(m)
            if not matches:
                raise ConfigError(f"{text}: pattern matches no file")
        else:
            raise ConfigError(f"{text}: no such file or folder")
        for c in candidates:
            real = c.resolve()
            if _inside(real, skip) or not real.is_file():
                continue
            fmt = _format_of(real) or _format_of(c)
            assert fmt is not None  # candidates were filtered on their suffix
            found.setdefault(real, LogFile(path=real, format=fmt))
    return [found[k] for k in sorted(found)]

"""Finding the logs of a batch: folders (recursive), glob patterns and plain files.

A log is a file ending in ``.mcap`` (the TAQS profile) or ``.ulg`` (PX4 ULog, imported
first), case-insensitive. Folders are searched recursively; hidden folders and the batch's
own results folder are skipped (its imported ``flight.mcap`` files are outputs, not inputs).
"""

from __future__ import annotations

import glob
import os
import re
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


def _glob(pattern: str) -> list[Path]:
    """``glob.glob(pattern, recursive=True)`` without following symlinks to folders (a link
    ``a -> .`` made glob's ``**`` recurse without end): the folder before the first wildcard
    is walked with ``os.walk`` (links not followed) and every path matched against the
    pattern (``**`` any folders, ``*``/``?``/``[..]`` within one name)."""
    parts = Path(pattern).parts
    k = next(i for i, part in enumerate(parts) if glob.has_magic(part))
    base = Path(*parts[:k]) if k else Path(".")
    rest = "/".join(parts[k:])
    rx = re.compile(_translate(rest))
    hidden = rest.startswith(".") or "/." in rest
    out: list[Path] = []
    if not base.is_dir():
        return out
    for root, dirs, files in os.walk(base):  # followlinks=False: no loops
        dirs.sort()
        rel_root = Path(root).relative_to(base)
        for name in [*dirs, *sorted(files)]:
            rel = (rel_root / name).as_posix()
            if not hidden and any(c.startswith(".") for c in rel.split("/")):
                continue  # as glob: wildcards do not match hidden names
            if rx.fullmatch(rel):
                out.append(base / rel if k else Path(rel))
    return sorted(out)


def _translate(pat: str) -> str:
    """A glob pattern (``/``-separated) as a regular expression."""
    i, n, out = 0, len(pat), []
    while i < n:
        if pat.startswith("**/", i):
            out.append("(?:[^/]*/)*")
            i += 3
        elif pat.startswith("**", i):
            out.append(".*")
            i += 2
        elif pat[i] == "*":
            out.append("[^/]*")
            i += 1
        elif pat[i] == "?":
            out.append("[^/]")
            i += 1
        elif pat[i] == "[" and "]" in pat[i + 2:]:
            j = pat.index("]", i + 2)
            body = pat[i + 1:j].replace("\\", "\\\\")
            out.append("[^" + body[1:] + "]" if body.startswith("!") else "[" + body + "]")
            i = j + 1
        else:
            out.append(re.escape(pat[i]))
            i += 1
    return "".join(out)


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
            matches = _glob(text)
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

"""Atomic output files: write to a temporary file beside the target, then rename.

A crash (or an exception) while writing leaves the target untouched and removes the
temporary file, so no reader ever sees a half-written output. An output that cannot be written
(its folder is missing or is a file, no permission, the target is a folder, disk full) raises
:class:`OutputError`: a :class:`taqs.errors.ConfigError` (exit 4, one line naming the path) that
is also an :class:`OSError`.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from taqs.errors import ConfigError

__all__ = ["OutputError", "atomic_output", "write_bytes_atomic", "write_text_atomic"]


class OutputError(ConfigError, OSError):
    """An output file cannot be written; the message names the path and the reason."""


def _output_error(target: Path, exc: OSError) -> OutputError:
    return OutputError(f"{target}: cannot write the output ({exc.strerror or exc})")


def _default_mode() -> int:
    """The permission bits a plain ``open(path, "w")`` would give: 0o666 less the umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextmanager
def atomic_output(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success fsync it and rename it to ``path``.

    Parameters
    ----------
    path : path-like
        The final output path. Its folder must exist.
    mode : {"wb", "w"}
        Binary or text (UTF-8).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', not {mode!r}")
    target = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                   dir=target.parent or ".")
    except OSError as exc:
        raise _output_error(target, exc) from exc
    try:
        encoding = "utf-8" if mode == "w" else None
        with os.fdopen(fd, mode, encoding=encoding) as fh:
            yield fh
            try:
                fh.flush()
                os.fsync(fh.fileno())
            except OSError as exc:
                raise _output_error(target, exc) from exc
        try:
            os.chmod(tmp, _default_mode())  # mkstemp makes 0600; outputs are ordinary files
            os.replace(tmp, target)
        except OSError as exc:
            raise _output_error(target, exc) from exc
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path, "wb") as fh:
        fh.write(data)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_output(path, "w") as fh:
        fh.write(text)

"""Atomic output files: write to a temporary file beside the target, then rename.

A crash (or an exception) while writing leaves the target untouched and removes the
temporary file, so no reader ever sees a half-written output. A process killed outright
(SIGKILL, power loss) cannot remove its temporary: the temporary's name carries the writer's
process id (``.NAME.PID.XXXX.tmp``), and the next write of the same target removes those whose
writer is gone. :func:`atomic_outputs` writes several outputs all or none: every one is
written to its temporary first, then all are renamed into place. An output that cannot be written
(its folder is missing or is a file, no permission, the target is a folder, disk full) raises
:class:`OutputError`: a :class:`taqs.errors.ConfigError` (exit 4, one line naming the path) that
is also an :class:`OSError`.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from taqs.errors import ConfigError

__all__ = ["OutputError", "atomic_output", "atomic_outputs", "sweep_stale_temporaries",
           "write_bytes_atomic", "write_text_atomic"]


class OutputError(ConfigError, OSError):
    """An output file cannot be written; the message names the path and the reason."""


#: errors of a write that mean "this output cannot be written" (exit 4)
_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                 errno.EIO}


def _output_error(target: Path, exc: OSError) -> OutputError:
    return OutputError(f"{target}: cannot write the output ({exc.strerror or exc})")


def _default_mode() -> int:
    """The permission bits a plain ``open(path, "w")`` would give: 0o666 less the umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _temporary_beside(target: Path) -> tuple[int, str]:
    """A new temporary file in ``target``'s folder, after sweeping the stale ones a killed
    writer left: (open descriptor, path). OutputError (exit 4) when it cannot be made."""
    sweep_stale_temporaries(target)
    try:
        return tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp",
                                dir=target.parent or ".")
    except OSError as exc:
        raise _output_error(target, exc) from exc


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
    fd, tmp = _temporary_beside(target)
    try:
        encoding = "utf-8" if mode == "w" else None
        with os.fdopen(fd, mode, encoding=encoding) as fh:
            try:
                yield fh
            except OSError as exc:  # a write into the temporary: disk full, size limit
                if isinstance(exc, OutputError) or exc.errno not in _WRITE_ERRNOS:
                    raise
                raise _output_error(target, exc) from exc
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # someone else's process (or not a pid): leave its file alone
    return True


def sweep_stale_temporaries(target: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries of ``target`` left by writers that were killed (their process
    is gone); returns what was removed. Temporaries of a live writer are left alone."""
    t = Path(target)
    removed: list[Path] = []
    prefix = f".{t.name}."
    try:
        entries = list(os.scandir(t.parent or "."))
    except OSError:
        return removed
    for e in entries:
        if not e.name.endswith(".tmp"):
            continue
        # ".name.PID.x.tmp", or a temporary of that temporary (an atomic writer writing into a
        # staged output of atomic_outputs): "..name.PID.x.tmp.PID.y.tmp"
        if e.name.startswith(prefix):
            rest = e.name[len(prefix):]
        elif e.name.startswith("." + prefix):
            rest = e.name[len(prefix) + 1:]
        else:
            continue
        pid_text = rest.split(".", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        try:
            if e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:  # pragma: no cover - raced with another sweeper
            pass
    return removed


@contextmanager
def atomic_outputs(paths: list[str | os.PathLike[str] | None]) -> Iterator[list[Path | None]]:
    """Several outputs, all or none: yields a temporary path beside each target (None stays
    None) to write to; on success every temporary is renamed onto its target, on an error
    (disk full, a kill with an exception) every temporary is removed and no target changed."""
    targets = [None if p is None else Path(p) for p in paths]
    for t in targets:  # a rename onto a folder fails: find out before anything is written
        if t is not None and t.is_dir():
            raise OutputError(f"{t}: cannot write the output (a folder is in its place)")
    staged: list[Path | None] = []
    try:
        for t in targets:
            if t is None:
                staged.append(None)
                continue
            fd, tmp_name = _temporary_beside(t)
            os.close(fd)
            staged.append(Path(tmp_name))
        yield staged
        mode = _default_mode()
        for t, st in zip(targets, staged):
            if t is None or st is None:
                continue
            try:
                with open(st, "rb+") as fh:
                    os.fsync(fh.fileno())
                os.chmod(st, mode)
            except OSError as exc:
                raise _output_error(t, exc) from exc
        for t, st in zip(targets, staged):  # the only window: renames, microseconds
            if t is not None and st is not None:
                try:
                    os.replace(st, t)
                except OSError as exc:
                    raise _output_error(t, exc) from exc
    finally:
        for st in staged:
            if st is not None:
                try:
                    os.unlink(st)
                except FileNotFoundError:
                    pass

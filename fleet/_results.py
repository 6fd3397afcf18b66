"""The results folder: one folder per log, landed atomically, and the up-to-date test.

Layout::

    RESULTS/
      fleet.parquet  fleet.csv  fleet.html       the fleet table and report (atomic files)
      logs/<stem>-<8 hex>/                        one log's results
          result.json                             manifest: hashes, status, error, timings, row
          <stage outputs>                         PARAMS.json, summary.json, report.html, ...
      .lock                                       held (flock) while a batch runs

A log's folder name is its file stem plus 8 hex digits of the SHA-1 of its resolved path, so
two logs with the same name in different folders do not collide and a rerun finds the folder
again. A folder is first written as ``logs/.tmp-<12 hex>-<name>`` (``result.json`` last, every
file fsynced), then renamed into place; a previous version is renamed aside to
``.old-<12 hex>-<name>`` and removed after. A crash between the two renames is repaired at the
next start (:func:`recover`).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import re
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from taqs.fleet._runner import MANIFEST_SCHEMA, LogOutcome
from taqs import __version__
from taqs.errors import ConfigError

__all__ = [
    "MANIFEST",
    "batch_lock",
    "is_up_to_date",
    "iter_manifests",
    "land",
    "logs_dir",
    "read_manifest",
    "recover",
    "result_name",
]

MANIFEST = "result.json"
_TMP = ".tmp-"
_OLD = ".old-"
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def result_name(log_path: str | os.PathLike[str]) -> str:
    """Result-folder name of a log: sanitised stem plus 8 hex of the SHA-1 of its real path."""
    p = Path(log_path).resolve()
    stem = _SAFE.sub("_", p.stem).strip("._") or "log"
    return f"{stem[:80]}-{hashlib.sha1(str(p).encode('utf-8')).hexdigest()[:8]}"


def logs_dir(results: str | os.PathLike[str]) -> Path:
    return Path(results) / "logs"


def _clean_json(value: Any) -> Any:
    """JSON without NaN/inf (they become null), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean_json(v) for v in value]
    return value


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of a result folder, or None when absent or unreadable."""
    path = Path(folder) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA:
        return None
    return data


def is_up_to_date(manifest: dict[str, Any] | None, *, sha256: str, settings_sha256: str,
                  retry_failed: bool = False) -> bool:
    """True when a result was made from this log content, these settings and this version."""
    if manifest is None:
        return False
    same = (manifest.get("log", {}).get("sha256") == sha256
            and manifest.get("settings_sha256") == settings_sha256
            and manifest.get("toolkit_version") == __version__)
    if not same:
        return False
    return not (retry_failed and manifest.get("status") != "ok")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def land(outcome: LogOutcome, results: str | os.PathLike[str]) -> Path:
    """Write a log's outcome into ``results/logs/<name>`` atomically; returns the folder."""
    base = logs_dir(results)
    base.mkdir(parents=True, exist_ok=True)
    if outcome.name != Path(outcome.name).name or outcome.name.startswith("."):
        raise ConfigError(f"bad result name {outcome.name!r}")
    tag = uuid.uuid4().hex[:12]
    tmp = base / f"{_TMP}{tag}-{outcome.name}"
    tmp.mkdir()
    try:
        for fname, data in outcome.files.items():
            if fname == MANIFEST or Path(fname).name != fname:
                raise ConfigError(f"{outcome.name}: a stage wrote a reserved or nested file "
                                  f"{fname!r}")
            _write_file(tmp / fname, data)
        text = json.dumps(_clean_json(outcome.manifest), indent=1)  # order kept: stage order
        _write_file(tmp / MANIFEST, text.encode("utf-8"))
        _fsync_dir(tmp)
        final = base / outcome.name
        old = base / f"{_OLD}{tag}-{outcome.name}"
        if final.exists():
            os.rename(final, old)
        os.rename(tmp, final)
        _fsync_dir(base)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return final


def recover(results: str | os.PathLike[str]) -> None:
    """Repair what an interrupted landing left: finish or undo it, remove partial folders."""
    base = logs_dir(results)
    if not base.is_dir():
        return
    # complete new versions first, then old versions with nothing newer, then the rest
    pending = sorted((p for p in base.iterdir() if p.name.startswith((_TMP, _OLD))),
                     key=lambda p: (not p.name.startswith(_TMP), p.name))
    for p in pending:
        if not p.exists():
            continue
        name = p.name[len(_TMP) + 13:]  # ".tmp-" / ".old-" + 12 hex + "-"
        final = base / name
        if not name or final.exists():
            shutil.rmtree(p, ignore_errors=True)
        elif p.name.startswith(_TMP) and (p / MANIFEST).is_file():
            os.rename(p, final)  # complete new version, crash before its rename
        elif p.name.startswith(_OLD):
            os.rename(p, final)  # the new version never landed: restore the old one
        else:
            shutil.rmtree(p, ignore_errors=True)


@contextmanager
def batch_lock(results: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive lock on ``results`` so two batches never write the same folder."""
    path = Path(results) / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise ConfigError(f"{results}: another batch is writing these results") from None
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # closing releases the lock


def iter_manifests(results: str | os.PathLike[str]) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every landed result folder with its manifest, by folder name."""
    base = logs_dir(results)
    if not base.is_dir():
        return
    for folder in sorted(base.iterdir()):
        if folder.name.startswith(".") or not folder.is_dir():
            continue
        manifest = read_manifest(folder)
        if manifest is not None:
            yield folder, manifest

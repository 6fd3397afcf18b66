"""Reading a ULog with pyulog: opening, parser warnings, topic instances and field variants.

pyulog prints its warnings (corruption, unknown message ids) to stdout; :func:`open_ulog`
captures them (and any Python warnings) and returns them as :class:`Finding` so the library
never prints. Field names differ between PX4 releases (2016 logs to v1.17): :class:`Topic`
looks a field up by a list of candidate names, and :func:`vector` builds an (n, 3) array from
the first family of names that is present (``xyz[0..2]``, ``x/y/z`` ...).
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pyulog import ULog

from taqs.flightlog._flight import Finding
from taqs.flightlog._ulog_limits import check_ulog_formats
from taqs.errors import LogUnusableError

__all__ = ["RELATIVE_INVALID", "ULOG_MAGIC", "Topic", "open_ulog", "topic_instances", "vector"]

#: the first bytes of every ULog file: "ULog" then 0x01 0x12 0x35
ULOG_MAGIC = b"ULog\x01\x12\x35"

#: PX4's marker for an invalid relative timestamp (sensor_combined)
RELATIVE_INVALID = 2147483647


@dataclass
class Topic:
    """One instance of a ULog topic: ``name``, ``multi_id`` and its field arrays."""

    name: str
    multi_id: int
    data: dict[str, NDArray]

    def __len__(self) -> int:
        return int(self.data["timestamp"].size)

    def has(self, *names: str) -> bool:
        """Whether every one of ``names`` is a field."""
        return all(n in self.data for n in names)

    def get(self, *candidates: str) -> NDArray[np.float64] | None:
        """The first of ``candidates`` that is a field, as float64; None when none is."""
        for c in candidates:
            if c in self.data:
                return np.asarray(self.data[c], dtype=np.float64)
        return None

    def col(self, name: str) -> NDArray[np.float64]:
        """Field ``name`` as float64; KeyError naming the topic when it is absent."""
        if name not in self.data:
            raise KeyError(f"{self.name}: no field {name!r}")
        return np.asarray(self.data[name], dtype=np.float64)

    def stamps_us(self) -> NDArray[np.int64]:
        """Measurement times (us since boot): ``timestamp_sample`` where set, else ``timestamp``."""
        ts = np.asarray(self.data["timestamp"], dtype=np.int64)
        if "timestamp_sample" in self.data:
            tss = np.asarray(self.data["timestamp_sample"], dtype=np.int64)
            return np.where(tss > 0, tss, ts)
        return ts


def vector(topic: Topic, *families: tuple[str, str, str]) -> NDArray[np.float64] | None:
    """(n, 3) array from the first family of three field names present in ``topic``."""
    for fam in families:
        if topic.has(*fam):
            return np.column_stack([topic.col(f) for f in fam])
    return None


def vector_of(topic: Topic, *families: tuple[str, str, str]) -> NDArray[np.float64]:
    """:func:`vector` for a topic known to have one of ``families``; KeyError otherwise."""
    v = vector(topic, *families)
    if v is None:
        raise KeyError(f"{topic.name}: none of the fields {families}")
    return v


def _check_file(path: Path) -> None:
    if not path.exists():
        raise LogUnusableError("no such file", path=str(path))
    if not path.is_file():
        raise LogUnusableError("not a regular file", path=str(path))
    if path.stat().st_size == 0:
        raise LogUnusableError("empty file", path=str(path))
    with open(path, "rb") as fh:
        head = fh.read(len(ULOG_MAGIC))
    if head[:4] != ULOG_MAGIC[:4]:
        raise LogUnusableError("not a ULog file (bad magic bytes)", path=str(path))


def open_ulog(path: str | os.PathLike[str]) -> tuple[ULog, list[Finding]]:
    """Parse a ULog with pyulog; parser complaints become findings, failures one-line errors.

    Parameters
    ----------
    path : path-like
        The ``.ulg`` file (opened read-only).

    Returns
    -------
    (ulog, findings)
        The parsed log and what pyulog warned about (corruption, appended data).

    Raises
    ------
    LogUnusableError
        The file is missing, empty, not a ULog, or pyulog cannot parse it.
    """
    p = Path(path)
    _check_file(p)
    check_ulog_formats(p)  # nested formats bounded before pyulog expands them
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ulog = ULog(str(p))
    except Exception as exc:  # pyulog raises many kinds on a bad file
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogUnusableError(f"pyulog cannot parse it ({type(exc).__name__}: {reason})",
                               path=str(p)) from exc
    findings: list[Finding] = []
    lines = [ln.strip() for ln in out.getvalue().splitlines() if ln.strip()]
    for ln in dict.fromkeys(lines):  # unique, in order
        n = lines.count(ln)
        more = f" ({n} times)" if n > 1 else ""
        findings.append(Finding("warning", "ulog_parser_warning", None, f"pyulog: {ln}{more}"))
    for w in caught:
        findings.append(Finding("warning", "ulog_parser_warning", None,
                                f"pyulog: {w.category.__name__}: {w.message}"))
    if ulog.file_corruption:
        findings.append(Finding("warning", "ulog_corrupt", None,
                                "the file is corrupt in places; pyulog skipped what it could not "
                                "parse and the rest was imported"))
    if ulog.has_data_appended:
        findings.append(Finding("info", "ulog_appended_data", None,
                                "the log has data appended after the end of the normal log "
                                "(e.g. a crash dump); pyulog read the appended offsets"))
    if not ulog.data_list:
        raise LogUnusableError("the ULog holds no data messages", path=str(p))
    return ulog, findings


def topic_instances(ulog: ULog, name: str) -> list[Topic]:
    """All instances of topic ``name`` with at least one message, by ``multi_id``."""
    out = [Topic(d.name, int(d.multi_id), d.data) for d in ulog.data_list
           if d.name == name and d.data["timestamp"].size > 0]
    return sorted(out, key=lambda t: t.multi_id)

"""Parser-level limits of the ULog import: format definitions checked before pyulog sees them.

A ULog declares its message formats in its definitions section; a format can nest others
(``n2:n1[255] b;``), so a 2 KB file can declare a format of 255^4 uint64 values (33 GB per
message), which pyulog would expand field by field for hours. A data message holds at most
65535 bytes (its size is a uint16), so no real format is larger: :func:`check_ulog_formats`
computes every format's flattened size (memoised, with a nesting-depth bound and a cycle
check) and refuses the file, one line, exit 2, before parsing it.
"""

from __future__ import annotations

import os
import re
import struct

from taqs.flightlog._limits import ReadLimits, read_limits
from taqs.errors import LogUnusableError

__all__ = ["check_ulog_formats"]

_HEADER = 16  # magic (7), version (1), timestamp (8)
_BASE = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2,
         "int32_t": 4, "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}
_FIELD = re.compile(r"\s*([A-Za-z0-9_]+)\s*(?:\[\s*([0-9]+)\s*\])?\s+\S+\s*")
_END_OF_DEFINITIONS = (ord("A"), ord("L"), ord("C"))  # add-logged, logging, tagged logging


def _formats(path: str) -> dict[str, str]:
    """``name -> field list`` of the definitions section's format ('F') messages."""
    out: dict[str, str] = {}
    with open(path, "rb") as fh:
        fh.seek(_HEADER)
        while True:
            head = fh.read(3)
            if len(head) < 3:
                break
            size, kind = struct.unpack("<HB", head)
            if kind in _END_OF_DEFINITIONS:
                break
            body = fh.read(size)
            if kind == ord("F"):
                text = body.decode("utf-8", errors="replace")
                name, _, fields = text.partition(":")
                out[name.strip()] = fields
    return out


def check_ulog_formats(path: str | os.PathLike[str], limits: ReadLimits | None = None) -> None:
    """Refuse a ULog whose formats nest too deep, in a cycle, or beyond a message's size.

    Raises
    ------
    LogUnusableError
        Naming the format and its flattened size (exit 2).
    """
    p = os.fspath(path)
    lim = limits or read_limits()
    formats = _formats(p)
    known: dict[str, tuple[int, int]] = {}  # name -> (flattened bytes, nesting depth)

    def measure(name: str, stack: tuple[str, ...]) -> tuple[int, int]:
        if name in _BASE:
            return _BASE[name], 0
        if name in known:
            return known[name]
        if name in stack:
            raise LogUnusableError(f"ULog format {name!r} contains itself "
                                   f"({' -> '.join((*stack, name))})", path=p)
        if len(stack) > lim.max_ulog_nesting:
            raise LogUnusableError(f"ULog format {stack[0]!r} nests formats more than "
                                   f"{lim.max_ulog_nesting} deep", path=p)
        fields = formats.get(name)
        if fields is None:
            return 0, 0  # an unknown type: pyulog reports it
        total, depth = 0, 0
        for f in fields.split(";"):
            m = _FIELD.fullmatch(f)
            if m is None:
                continue
            n = int(m.group(2)) if m.group(2) else 1
            size, d = measure(m.group(1), (*stack, name))
            total += n * size
            depth = max(depth, d + 1 if m.group(1) not in _BASE else 0)
            if depth > lim.max_ulog_nesting:
                raise LogUnusableError(f"ULog format {name!r} nests formats more than "
                                       f"{lim.max_ulog_nesting} deep", path=p)
            if total > lim.max_ulog_message_bytes:
                raise LogUnusableError(
                    f"ULog format {name!r} flattens to more than "
                    f"{lim.max_ulog_message_bytes} bytes per message (a ULog message holds "
                    "at most 65535): a crafted file", path=p)
        known[name] = (total, depth)
        return total, depth

    for name in formats:
        measure(name, ())

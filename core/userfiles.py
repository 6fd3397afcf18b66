"""Reading the user's own files (``--params``, ``--config``, ``--gains``, batch configs) safely.

Every loader of a user file goes through these: the file is bounded in size, decoded as strict
UTF-8, parsed (JSON or TOML) and walked once to bound its nesting depth and the size of its
integers, so that a non-UTF-8 byte, 100,000 nested arrays or a 400-digit number is one line,
:class:`taqs.errors.ConfigError` (exit 4), not a ``UnicodeDecodeError``, ``RecursionError`` or
``OverflowError`` somewhere later. The schema of each file (which keys, which types) is
checked by its own loader on the tree returned here.
"""

from __future__ import annotations

import json
import os
import tomllib
from typing import Any

from taqs.errors import ConfigError

__all__ = ["MAX_DEPTH", "MAX_FILE_BYTES", "MAX_INT_DIGITS", "check_tree", "load_json_file",
           "load_toml_file", "parse_json", "parse_toml", "read_text"]

#: the largest user file read (a PARAMS.json is a few KB)
MAX_FILE_BYTES = 16 << 20
#: nesting of objects/arrays/tables
MAX_DEPTH = 32
#: an integer with more digits is no parameter (int64 has 19)
MAX_INT_DIGITS = 20


def read_text(path: str | os.PathLike[str], what: str) -> str:
    """The file as text: ConfigError if missing, not a regular file, too big or not UTF-8."""
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not (st.st_mode & 0o170000 == 0o100000):
                raise ConfigError(f"{p}: {what}: not a regular file")
            if st.st_size > MAX_FILE_BYTES:
                raise ConfigError(f"{p}: {what}: {st.st_size} bytes, more than the "
                                  f"{MAX_FILE_BYTES >> 20} MiB a {what} file may have")
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such {what} file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: {what}: is a folder, not a file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: {what}: cannot read ({exc.strerror or exc})") from None
    except ValueError:  # a NUL byte in the name: no file can be named so
        raise ConfigError(f"{p!r}: {what}: not a file name (it holds a NUL byte)") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: {what}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at "
                          f"offset {exc.start})") from None


def _int(text: str) -> int:
    digits = len(text.lstrip("+-"))
    if digits > MAX_INT_DIGITS:
        raise ValueError(f"an integer of {digits} digits")
    return int(text)


def parse_json(text: str, where: str) -> Any:
    """JSON text -> tree; ConfigError (naming ``where``) if invalid, too deep or a huge int."""
    try:
        doc = json.loads(text, parse_int=_int)
    except RecursionError:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not JSON: {exc.msg} at line {exc.lineno}") from None
    except ValueError as exc:  # from _int, or Python's own int-digits limit
        raise ConfigError(f"{where}: not a usable JSON file ({exc})") from None
    check_tree(doc, where)
    return doc


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML text -> tree; ConfigError (naming ``where``) if invalid, too deep or a huge int."""
    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc})") from None
    except ValueError as exc:  # Python's int-digits limit
        raise ConfigError(f"{where}: not usable TOML ({exc})") from None
    check_tree(doc, where)
    return doc


def check_tree(doc: Any, where: str) -> None:
    """Bound a parsed tree: depth <= MAX_DEPTH, integers within MAX_INT_DIGITS digits.

    Iterative (a hostile tree cannot exhaust the stack); the path of the first offence is named.
    """
    stack: list[tuple[Any, str, int]] = [(doc, "", 0)]
    limit = 10**MAX_INT_DIGITS
    while stack:
        node, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ConfigError(f"{where}: {path or 'document'}: nested deeper than {MAX_DEPTH} "
                              "levels")
        if isinstance(node, dict):
            stack.extend((v, f"{path}.{k}" if path else str(k), depth + 1)
                         for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{path}[{i}]", depth + 1) for i, v in enumerate(node))
        elif isinstance(node, int) and not isinstance(node, bool) and abs(node) >= limit:
            raise ConfigError(f"{where}: {path}: an integer of more than {MAX_INT_DIGITS} "
                              "digits")


def load_json_file(path: str | os.PathLike[str], what: str) -> Any:
    """:func:`read_text` then :func:`parse_json`."""
    return parse_json(read_text(path, what), f"{os.fspath(path)}")


def load_toml_file(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """:func:`read_text` then :func:`parse_toml`."""
    return parse_toml(read_text(path, what), f"{os.fspath(path)}")

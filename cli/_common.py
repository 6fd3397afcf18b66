"""Small pieces every command shares: what a read lost said on stderr, outputs that never
overwrite inputs, text from logs made safe for a terminal."""

from __future__ import annotations

import argparse
import os
import re
import sys
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from taqs.errors import ConfigError

__all__ = ["check_tables", "command_paths", "preload", "refuse_overlap", "safe_text", "same_file",
           "say_read_losses"]

#: argparse attributes naming files a command reads
_INPUT_ATTRS = ("log", "params", "config", "gains", "ekf_config")
_INPUT_LIST_ATTRS = ("logs",)
#: attributes naming files (or folders) a command writes
_OUTPUT_ATTRS = ("out", "summary")

# C0 (but tab and newline), DEL and C1 controls: ESC starts ANSI/OSC sequences, BEL rings
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def safe_text(text: object, *, newlines: bool = True) -> str:
    """``text`` with every control character escaped (``\\x1b``, ``\\x07``), so that text from
    a log (metadata, topic and schema names, file names) cannot drive the terminal: no ANSI
    colour or OSC title sequence, no bell, no carriage return overwriting a line. Tabs and (if
    ``newlines``) newlines are kept; with ``newlines=False`` they are escaped too."""
    s = str(text)
    pat = _CONTROL if newlines else re.compile(r"[\x00-\x1f\x7f-\x9f]")
    if not pat.search(s):
        return s
    return pat.sub(lambda m: f"\\x{ord(m.group()):02x}", s)


def say_read_losses(label: str, flight: Any, file: TextIO | None = None) -> int:
    """Print the read's findings of severity ``error`` (a truncated file, a corrupt chunk,
    messages that do not decode: data that was skipped) on stderr, one line each, prefixed by
    ``label`` (the log's path). Returns how many were printed."""
    out = file or sys.stderr
    n = 0
    for f in getattr(flight, "findings", ()):
        if f.severity == "error":
            print(safe_text(f"{label}: {f}", newlines=False), file=out)
            n += 1
    return n


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether writing ``b`` would replace ``a``: the same inode (symlinks followed, hard
    links caught) when both exist, else the same resolved path (a dangling symlink or a
    ``..`` spelling of the same place)."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):  # pragma: no cover - an unreadable path: not the same
        return False


def check_output_file(out: Path) -> None:
    """ConfigError (exit 4), before any work, unless ``out`` is a file we may write: its
    folder exists (not missing, not a file on the path) and ``out`` is not a folder."""
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: the output folder {out.parent} "
                          + ("is a file" if out.parent.exists() else "does not exist"))
    if out.is_dir():
        raise ConfigError(f"{out}: is a folder; --out names the file to write")


def refuse_overlap(inputs: Iterable[str | os.PathLike[str] | None],
                   outputs: Iterable[str | os.PathLike[str] | None]) -> None:
    """ConfigError (exit 4) if an output would overwrite an input, before any work.

    Every pair is compared (:func:`same_file`): the log, ``--params``, ``--config``,
    ``--gains`` against ``--out``, ``--summary`` and the files derived from them (``--csv``
    tables, a simulation's truth, export's tables).
    """
    ins = [os.fspath(i) for i in inputs if i is not None and os.fspath(i) != ""]
    for o in outputs:
        if o is None:
            continue
        for i in ins:
            if os.path.isfile(i) and same_file(i, o):
                raise ConfigError(f"{os.fspath(o)}: the output would overwrite the input {i}")


def command_paths(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """(inputs, outputs) of a parsed command line, outputs including the derived files a
    command writes beside ``--out`` (known before reading; export's tables are checked by
    :func:`refuse_overlap` in the command, once it knows the topics)."""
    inputs = [v for a in _INPUT_ATTRS if isinstance(v := getattr(args, a, None), str)]
    for a in _INPUT_LIST_ATTRS:
        inputs += [v for v in (getattr(args, a, None) or []) if isinstance(v, str)]
    outputs = [v for a in _OUTPUT_ATTRS if isinstance(v := getattr(args, a, None), str)]
    out = getattr(args, "out", None)
    if isinstance(out, str):
        for flag in ("csv", "parquet"):  # ekf-replay --csv / --parquet: EST.<ext> beside EST
            if getattr(args, flag, False) is True:
                outputs.append(str(Path(out).with_suffix(f".{flag}")))
        if getattr(args, "layout", False) is True:  # ekf-replay --layout: EST.layout.json
            outputs.append(str(Path(out).with_suffix(".layout.json")))
        if getattr(args, "command", None) == "simulate":
            p = Path(out)
            outputs.append(str(p.with_name(p.stem + ".truth.json")))
    return inputs, outputs


def check_tables(flight: Any, paths: list[Path]) -> None:
    """export's tables (one per topic, then ``merged``): no two the same file (topics ``/imu``
    and ``imu``, or a topic ``/merged``), none an input (the log). ConfigError (exit 4)."""
    names = [*getattr(flight, "topics", {}), "merged table"]
    seen: dict[str, str] = {}
    for name, p in zip(names, paths):
        key = os.path.normcase(os.path.abspath(p))
        if key in seen:
            raise ConfigError(safe_text(f"{p}: topics {seen[key]!r} and {name!r} would both be "
                                        "written there; export them separately (--topics, "
                                        "--no-merged)", newlines=False))
        seen[key] = name
    refuse_overlap([getattr(flight, "source", None)], paths)


def preload(*modules: str) -> threading.Thread:
    """Import ``modules`` in a background (daemon) thread, so that their import overlaps the
    work that releases the GIL meanwhile (the compiled EKF passes, ``nogil``). Started
    before the read instead, it slowed the read (Python that needs the GIL) by as much.

    Only for modules a command will import later anyway (``scipy.optimize`` and
    ``scipy.signal``: about a second of identification's first call): the later ``import``
    waits on the module's import lock if the thread is still at it, and finds it loaded
    otherwise. A failed import here is ignored: the later ``import`` raises it where it is
    needed. Nothing is computed in the thread, so no result depends on its timing. Returns
    the (started) thread.
    """
    import importlib

    def run() -> None:
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # pragma: no cover - raised again at the real import
                return

    thread = threading.Thread(target=run, name="taqs-preload", daemon=True)
    thread.start()
    return thread

"""Entry point of the ``taqs`` command and of ``identify-params``.

Each subcommand is a module ``taqs.cli.cmd_<name>`` with ``add_parser(subparsers)`` that
registers its parser and sets ``func=run``; ``run(args) -> int`` returns the exit code.
Errors derived from :class:`taqs.errors.TaqsError` become one line on stderr,
``taqs: error: <message>``, and the error's exit code; anything else is a bug (exit 1) and
shows its traceback only with ``--debug``.
"""

from __future__ import annotations

import argparse
import atexit
import errno
import gc
import importlib
import os
import sys
from collections.abc import Sequence

from taqs import __version__
from taqs.cli._common import command_paths, refuse_overlap, safe_text
from taqs.errors import ConfigError, TaqsError
from taqs.heap import bound_heap, heap_threshold_for

__all__ = ["main", "identify_params_main", "build_parser", "COMMANDS", "EXIT_USAGE"]

#: subcommand modules, in the order ``taqs --help`` lists them
COMMANDS: list[str] = [
    "inspect",
    "export",
    "batch",
    "import_ulog",
    "report",
    "identify_params",
    "simulate",
    "ekf_replay",
    "crop",
    "predict",
]

EXIT_USAGE = 64


class _Parser(argparse.ArgumentParser):
    """argparse with a usage-error exit code distinct from the input-error codes."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``taqs`` parser; with ``command`` (``"identify-params"``) only that subcommand is
    registered, so a command imports only its own module (``taqs --help``, an unknown or no
    command: all of them)."""
    parser = _Parser(
        prog="taqs",
        description="Flight-log analysis, EKF replay, identification and controller replay "
        "for quadrotors (TAQS log profile, MCAP).",
    )
    parser.add_argument("--version", action="version", version=f"taqs {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks of errors (accepted anywhere on the line)")
    parser.add_argument("--max-memory", metavar="SIZE",
                        help="bound on the decompressed data a log may make the reader hold "
                        "(e.g. 2G; default half the physical memory; accepted anywhere on the "
                        "line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    names = [command.replace("-", "_")] if command else COMMANDS
    for name in names:
        module = importlib.import_module(f"taqs.cli._cmd_{name}")
        module.add_parser(sub)
    return parser


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse an output (``--out``, ``--summary``, a ``--csv`` table, a truth file) that is
    one of the inputs (the logs, ``--params``, ``--config``, ``--gains``).

    Inputs are never modified: a command that would replace one of its inputs with an output
    fails (ConfigError, exit 4) before it reads anything, whatever the command.
    """
    refuse_overlap(*command_paths(args))


def _take_max_memory(argv: list[str]) -> list[str]:
    """Remove ``--max-memory SIZE`` (anywhere on the line) and put it in the environment, where
    the readers (and batch worker processes) find it (:mod:`flightlog.limits`)."""
    from taqs.flightlog import ENV_MAX_MEMORY, parse_size

    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--":
            out.append(a)
            out.extend(it)
            break
        if a == "--max-memory" or a.startswith("--max-memory="):
            value = a.partition("=")[2] if "=" in a else next(it, "")
            os.environ[ENV_MAX_MEMORY] = str(parse_size(value))
            continue
        out.append(a)
    return out


def _heap_threshold(args: argparse.Namespace) -> int:
    """glibc's mmap threshold for this command (``heap.heap_threshold_for`` its input files'
    size; unknown for ``simulate``, which writes long logs, and ``batch``, whose inputs are
    folders: its workers set it per log)."""
    inputs, _ = command_paths(args)
    size: int | None = None
    if getattr(args, "command", None) not in ("simulate", "batch") and inputs:
        try:
            if all(os.path.isfile(p) for p in inputs):
                size = sum(os.path.getsize(p) for p in inputs)
        except OSError:
            size = None
    return heap_threshold_for(size)


def _freeze_at_exit() -> None:
    """At exit, ``gc.freeze()`` (once per process): the interpreter's finalisation then does
    not traverse the ~180,000 objects numba, scipy and pandas left in memory, which took
    0.5-0.7 s CPU after the last output of ``identify-params`` on a 10-minute flight (three
    full collections while modules are torn down; measured with an atexit timestamp and
    ``strace``). Memory goes back with the process; the atexit handlers (numba's, the
    compile-ahead child's, ``weakref.finalize``'s) still run; only cyclic garbage is left
    uncollected, as the process ends."""
    global _freeze_registered
    if not _freeze_registered:
        _freeze_registered = True
        atexit.register(gc.freeze)


_freeze_registered = False


def _run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _freeze_at_exit()
    debug = "--debug" in argv  # accepted anywhere on the line, before or after the command
    try:
        argv = _take_max_memory(argv)
    except TaqsError as exc:
        _say(parser, f"error: {exc}")
        return exc.exit_code
    args = parser.parse_args([a for a in argv if a != "--debug"])
    bound_heap(_heap_threshold(args))  # freed buffers go back to the system: bounded memory
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        _check_outputs(args)
        return int(args.func(args) or 0)
    except TaqsError as exc:
        if debug:
            raise
        _say(parser, f"error: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _say(parser, "interrupted")
        return 130
    except BrokenPipeError:  # `taqs inspect | head`: the reader went away; end quietly
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        if debug:
            raise
        if exc.errno in _OUTPUT_ERRNOS:  # a full disk, a file size limit, a read-only folder
            where = f"{exc.filename}: " if exc.filename else ""
            _say(parser, f"error: {where}cannot write the output "
                 f"({exc.strerror or errno.errorcode.get(exc.errno or 0, exc)})")
            return ConfigError.exit_code
        _say(parser, f"internal error ({type(exc).__name__}: {exc}); "
             "rerun with --debug for the traceback")
        return 1
    except Exception as exc:  # a bug: say so in one line unless --debug
        if debug:
            raise
        _say(parser, f"internal error ({type(exc).__name__}: {exc}); "
             "rerun with --debug for the traceback")
        return 1


#: exit status when stdout's reader closed the pipe (as a program killed by SIGPIPE)
EXIT_BROKEN_PIPE = 128 + 13

#: OSError numbers that mean "the output cannot be written": exit 4 like OutputError
_OUTPUT_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES,
                  errno.EPERM}


def _say(parser: argparse.ArgumentParser, message: str) -> None:
    """One line on stderr, control characters escaped (text from a log cannot drive the
    terminal); quiet if stderr itself is gone."""
    try:
        print(safe_text(f"{parser.prog}: {message}", newlines=False), file=sys.stderr)
    except (BrokenPipeError, OSError):  # pragma: no cover - stderr closed
        pass


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # pragma: no cover - no stdout at all
        pass


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word not an option or a ``--max-memory``
    value), if it is one of :data:`COMMANDS`; else None (``--help``, a typo: the full parser
    says what exists)."""
    words = iter(argv)
    for a in words:
        if a == "--max-memory":
            next(words, None)
        elif not a.startswith("-"):
            return a if a.replace("-", "_") in COMMANDS and "_" not in a else None
        elif a in ("-h", "--help", "--version", "--"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``taqs``; returns the exit code (the console script exits with it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return _run(build_parser(_command_of(argv)), argv)


def identify_params_main(argv: Sequence[str] | None = None) -> int:
    """Run ``identify-params`` (the same as ``taqs identify-params``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser("identify-params")
    parser.prog = "identify-params"  # errors name the command the user typed
    return _run(parser, ["identify-params", *argv])


if __name__ == "__main__":
    sys.exit(main())

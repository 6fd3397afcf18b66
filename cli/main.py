"""Entry point of the ``taqs`` command and of ``identify-params``.

Each subcommand is a module ``taqs.cli.cmd_<name>`` with ``add_parser(subparsers)`` that
registers its parser and sets ``func=run``; ``run(args) -> int`` returns the exit code.
Errors derived from :class:`taqs.errors.TaqsError` become one line on stderr,
``taqs: error: <message>``, and the error's exit code; anything else is a bug (exit 1) and
shows its traceback only with ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from taqs import __version__
from taqs.errors import ConfigError, TaqsError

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
    "predict",
]

EXIT_USAGE = 64


class _Parser(argparse.ArgumentParser):
    """argparse with a usage-error exit code distinct from the input-error codes."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="taqs",
        description="Flight-log analysis, EKF replay, identification and controller replay "
        "for quadrotors (TAQS log profile, MCAP).",
    )
    parser.add_argument("--version", action="version", version=f"taqs {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks of errors (accepted anywhere on the line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"taqs.cli._cmd_{name}")
        module.add_parser(sub)
    return parser


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse an output (``--out``, ``--summary``) that is one of the input logs.

    Inputs are never modified: a command that would replace its own input with its output
    fails (ConfigError, exit 4) before it reads anything, whatever the command.
    """
    inputs = [getattr(args, "log", None), *(getattr(args, "logs", None) or [])]
    outputs = [getattr(args, "out", None), getattr(args, "summary", None)]
    for o in outputs:
        if not isinstance(o, str):
            continue
        for i in inputs:
            if isinstance(i, str) and os.path.isfile(i) and os.path.exists(o) \
                    and os.path.samefile(i, o):
                raise ConfigError(f"{o}: the output would overwrite the input log {i}")


def _run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line, before or after the command
    args = parser.parse_args([a for a in argv if a != "--debug"])
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        _check_outputs(args)
        return int(args.func(args) or 0)
    except TaqsError as exc:
        if debug:
            raise
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: say so in one line unless --debug
        if debug:
            raise
        print(f"{parser.prog}: internal error ({type(exc).__name__}: {exc}); "
              "rerun with --debug for the traceback", file=sys.stderr)
        return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``taqs``; returns the exit code (the console script exits with it)."""
    return _run(build_parser(), argv)


def identify_params_main(argv: Sequence[str] | None = None) -> int:
    """Run ``identify-params`` (the same as ``taqs identify-params``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    parser.prog = "identify-params"  # errors name the command the user typed
    return _run(parser, ["identify-params", *argv])


if __name__ == "__main__":
    sys.exit(main())

"""The `aligner` command line: a thin layer over the Python API.

Each subcommand lives in aligner/cli/commands/<name>.py and defines
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..io.output import OutputError, terminate_as_interrupt
from . import failures

#: subcommand modules under aligner.cli.commands, in the order `aligner --help` lists them.
COMMANDS = ("demo", "simulate", "estimate", "observability", "qdr", "batch", "report")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of the one named `only` (main's, for a command
    line that names one first: the others' parsers are then not built, a few ms each)."""
    parser = argparse.ArgumentParser(
        prog="aligner",
        description="In-motion transfer alignment: slave IMU biases from a master INS.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"aligner {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"aligner.cli.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; the exit code.

    0 done; 2 bad input, a setting or an output that cannot be written (one message on
    stderr naming the file, column and line, or the setting); 1 an internal error (a
    one-line summary on stderr, the traceback in a log file whose path it gives);
    130 interrupted (Ctrl-C or SIGTERM: no output of the run is left, finished or not). Output cut short by a closed pipe (`aligner ... | head`) is no error.
    """
    words = sys.argv[1:] if argv is None else argv
    parser = build_parser(words[0] if words and words[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    name = f"aligner {args.command}"
    failures.show_warnings_as(name)
    terminate_as_interrupt()     # a killed run (SIGTERM) cleans its temporary files as Ctrl-C does
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        return _broken_pipe()
    except (ValueError, OutputError, OSError) as exc:  # bad input: say what, where; no traceback
        print(f"{name}: error: {failures.message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line here, the traceback in a log file
        log = failures.write_log(exc, argv if argv is not None else sys.argv[1:])
        print(f"{name}: internal error: {failures.summary(exc)} (traceback in {log}; please report it)",
              file=sys.stderr)
        return 1


def _broken_pipe() -> int:
    # the reader went away: stop quietly, and keep Python from complaining when it
    # flushes stdout at exit
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())

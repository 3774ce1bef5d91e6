"""The `aligner` command line: a thin layer over the Python API.

Each subcommand lives in aligner/commands/<name>.py and defines
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand modules under aligner.commands, in the order `aligner --help` lists them.
COMMANDS = ("demo", "simulate", "estimate", "observability", "qdr")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aligner",
        description="In-motion transfer alignment: slave IMU biases from a master INS.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"aligner {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"aligner.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # bad input: say what, where; no traceback
        print(f"aligner {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

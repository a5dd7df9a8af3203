"""The ``mkrobot`` command line. Bad input: one line on stderr, exit 2.

One module per command; each has ``add_parser(subparsers)`` and ``run(args) -> exit code``.
"""
from __future__ import annotations

import argparse
import sys

from mkrobot.cli import all as all_command
from mkrobot.cli import animate, bench, check, compare, derive, figures, generate, simulate, study
from mkrobot.cli.common import Parser, UsageError
from mkrobot.files import OutputError
from mkrobot.params import ParamsError
from mkrobot.progress import quiet

COMMANDS = (check, compare, derive, generate, simulate, animate, study, figures, bench,
            all_command)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = Parser(prog="mkrobot", description=__doc__.splitlines()[0])
    parser.add_argument("--quiet", action="store_true", help="no progress bars on stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    for choice in sub.choices.values():
        choice.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                            help="no progress bars on stderr")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
        with quiet(args.quiet):
            return args.run(args)
    except (UsageError, ParamsError, OutputError) as exc:
        print(f"mkrobot: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 1

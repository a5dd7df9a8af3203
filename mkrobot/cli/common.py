"""What every command shares: the one-line error, the parser class, argument types."""
from __future__ import annotations

import argparse
import sys

from tqdm import tqdm

from mkrobot.params import RobotParams, load_params


class UsageError(Exception):
    """Bad input from the command line; reported in one line with exit code 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2 (no usage dump)."""

    def error(self, message: str) -> None:
        raise UsageError(message)


def params_of(args) -> RobotParams:
    """The robot parameters named by ``--params`` (the paper's when absent)."""
    return load_params(args.params) if getattr(args, "params", None) else RobotParams()


def progress(message: str) -> None:
    """One progress line on stderr (above any progress bar that is showing)."""
    tqdm.write(message, file=sys.stderr)


def finite(text: str) -> float:
    """argparse type: a finite real number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def add_params_option(parser: argparse.ArgumentParser, extra: str = "") -> None:
    """``--params F.toml``."""
    parser.add_argument("--params", metavar="F.toml",
                        help=f"robot parameters (default: paper{extra})")

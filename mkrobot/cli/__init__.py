"""The ``mkrobot`` command line. Bad input: one line on stderr, exit 2.

One module per command; each has ``add_parser(subparsers)`` and ``run(args) -> exit code``.
The description each command's ``--help`` shows is :data:`DESCRIPTIONS`' (unless its module
gives its own).
"""
from __future__ import annotations

import argparse
import sys

from mkrobot import __version__
from mkrobot.cli import all as all_command
from mkrobot.cli import (animate, bench, check, compare, derive, estimator, figures, generate,
                         identify, path, simulate, study)
from mkrobot.cli.common import Parser, UsageError, progress
from mkrobot.files import OutputError
from mkrobot.params import ParamsError
from mkrobot.progress import quiet, reporting

COMMANDS = (check, compare, derive, generate, estimator, path, simulate, identify, animate,
            study, figures, bench, all_command)

DESCRIPTION = ("Dynamic linearization of the MK robot (a two-wheeled cart whose body is a "
               "pendulum on the axle): the derivation checked, float-clean C generated, "
               "closed loops simulated through it. Bad input exits with code 2 and one line on "
               "stderr. Run 'mkrobot COMMAND --help' for a command's options.")
QUIET = "print only results and errors: no progress lines or bars on stderr"
#: What each command's ``--help`` says before its options.
DESCRIPTIONS = {
    "check": "The four checks of the derivation of g and D: the Lie derivative identity, the "
             "hand-derived closed forms, det D = eta123, the energy balance (with --robot also "
             "the four checks of the derived equations of motion). Exit 1 when one fails.",
    "compare": "Hand-derived terms (inertia, coriolis, input_map, h, output_velocity, "
               "output_acceleration, decoupling_matrix, drift) against the symbolic ones at "
               "random states; a mismatch names the entry and the state, exit 1. The file "
               "format: docs/guide/hand-derived.md.",
    "derive": "M, N and B derived from a robot's physical description (bodies, wheels, "
              "motors; default examples/robots/paper.toml), printed readably, checked, "
              "compared entry by entry with the paper's printed model, and with --closed-loop "
              "the paper's controller run on it (docs/mechanics.md).",
    "generate": "Write the C API (header, float and double controllers, the extended law, "
                "CMake and Make fragments, the host's fused step) into a folder kept by its "
                "manifest DIR/.mkrobot-generated: only files it wrote are replaced, nothing "
                "else in the folder is touched.",
    "estimator": "The state estimator designed for a sensor description (encoders and a body "
                 "IMU) at a sample time: its gain and what it promises, each state's standard "
                 "deviation, offset (the accelerometer's bias), rounding (the encoders') and "
                 "bound (docs/estimation.md).",
    "simulate": "One closed-loop run: the plant integrated by RK4 with the controller's "
                "generated C in every stage (or once per sample with --sample-time), under the "
                "conditions of a real robot on request. The first run of new parameters "
                "generates and compiles their C (once; cached). Exit 1 when the run fails.",
    "study": "Many closed-loop runs from a spec (scenario, cases, grid, random draws, survival "
             "criterion) on all local cores or a Dask cluster, the same results either way; "
             "resumes an interrupted study in the same folder (docs/robustness.md).",
    "figures": "The paper's Figs. 3-7 as PNGs, results.md (numbers per scenario) and "
               "conditions.md (when the original law fails) into a folder kept by a manifest.",
    "bench": "Instruction counts and times of the generated C against its peers (CasADi, "
             "wrenfold, SymForce, a hand-written step), the closed loop against an expert's "
             "CasADi loop, MISRA findings, the Cortex-M4F counts (needs a clone).",
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = Parser(prog="mkrobot", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"mkrobot {__version__}")
    parser.add_argument("--quiet", action="store_true", help=QUIET)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    for name, choice in sub.choices.items():
        choice.description = choice.description or DESCRIPTIONS[name]
        choice.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help=QUIET)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (bare ``mkrobot``: the commands, 0)."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        with quiet(args.quiet), reporting(progress):
            return args.run(args)
    except (UsageError, ParamsError, OutputError) as exc:
        print(f"mkrobot: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 1

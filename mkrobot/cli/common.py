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


def input_path(text: str | None) -> str | None:
    """A file named on the command line; ``examples/...`` that the current folder lacks is
    the clone's or the installed package's copy (which carries examples/robots, studies and
    hand_derived), with a progress line saying so."""
    from pathlib import Path

    if text is None or Path(text).exists() or Path(text).parts[:1] != ("examples",):
        return text
    from mkrobot.runtime.compiled import examples_dir

    shipped = examples_dir().joinpath(*Path(text).parts[1:])
    if not shipped.exists():
        return text
    progress(f"{text}: not in this folder, using mkrobot's copy {shipped}")
    return str(shipped)


def _shipped(text: str) -> str:
    """:func:`input_path` without its progress line (the model's loading said it)."""
    from mkrobot.progress import quiet

    with quiet(True):
        return input_path(text)


def params_of(args) -> RobotParams:
    """The robot parameters named by ``--params`` (the paper's when absent)."""
    return load_params(args.params) if getattr(args, "params", None) else RobotParams()


def progress(message: str) -> None:
    """One progress line on stderr (above any progress bar that is showing); none with
    ``--quiet``."""
    from mkrobot.progress import silenced

    if not silenced():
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


def add_model_options(parser: argparse.ArgumentParser, extra: str = "") -> None:
    """``--params F.toml`` or ``--robot F.toml`` (mutually exclusive)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--params", metavar="F.toml",
                       help=f"parameters of the paper's printed model (default: paper{extra})")
    group.add_argument("--robot", metavar="F.toml",
                       help="a robot's physical description: M, N, B derived from it "
                            "(docs/mechanics.md)")


def model_of(args):
    """The model named by ``--robot`` (derived from the description) or ``--params`` (the
    paper's printed model; the paper's parameters when both are absent).

    Raises
    ------
    mkrobot.params.ParamsError
        For a parameter or description file that breaks a rule (one line, exit 2).
    """
    robot = getattr(args, "robot", None)
    if robot:
        from mkrobot.model.mechanics import DerivedModel, load_robot

        return DerivedModel(load_robot(input_path(robot)))
    from mkrobot.model import MKModel

    return MKModel(params_of(args))


def add_output_option(parser: argparse.ArgumentParser) -> None:
    """``--output {axle,body_point}``."""
    from mkrobot.outputs.tracked import OUTPUT_NAMES

    parser.add_argument("--output", choices=OUTPUT_NAMES,
                        help="the tracked output (docs/outputs.md): axle, the paper's (the "
                             "default with --params), or body_point, whose internal dynamics "
                             "are stable on a rigid robot (the default with --robot); its "
                             "parameters and gains from the file's [controller] table, else "
                             "computed for the robot")


def design_of(args, model):
    """The controller's design (``mkrobot.outputs.design.ControllerDesign``): the
    ``[controller]`` table of the ``--robot`` or ``--params`` file and ``--output``, over the
    model's defaults.

    Raises
    ------
    UsageError
        For a table or value that breaks a rule (one line naming the file and the key).
    """
    from mkrobot.outputs.design import (controller_table, design_from_mapping,
                                        require_stable_point)
    from mkrobot.outputs.tracked import OutputError

    source = getattr(args, "robot", None) or getattr(args, "params", None)
    where = f"{'--robot' if getattr(args, 'robot', None) else '--params'} {source}"
    try:
        table = controller_table(_shipped(source)) if source else {}
        design = design_from_mapping(model, table, getattr(args, "output", None))
        require_stable_point(model, design.output)
    except OutputError as exc:
        prefix = f"{where}: [controller] " if source and not str(exc).startswith(str(source)) else ""
        raise UsageError(f"{prefix}{exc}") from None
    return design


def model_label(args) -> str:
    """How a command names its model in progress lines."""
    if getattr(args, "robot", None):
        return f"robot {args.robot}"
    return f"parameters {args.params}" if getattr(args, "params", None) else "paper parameters"


def require_emittable(model, label: str) -> None:
    """UsageError unless the emission accepts ``model``: every model whose M is proven
    symmetric, whose B is constant of full rank and whose input map is not singular at every
    swing angle (``mkrobot.emission.general.check_emittable``)."""
    from mkrobot.emission.general import check_emittable

    try:
        check_emittable(model)
    except ValueError as exc:
        raise UsageError(f"{label}: this robot cannot be emitted as C ({exc}); "
                         "check and derive accept it") from None

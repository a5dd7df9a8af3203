"""``mkrobot all``: the main job (check, generate, figures)."""
from __future__ import annotations

import argparse

from mkrobot.cli import check, figures, generate
from mkrobot.cli.common import add_params_option


def add_parser(sub) -> None:
    p = sub.add_parser("all", help="the main job: check, generate, build, simulate, figures")
    p.add_argument("--out", metavar="DIR", default="figures", help="figures folder")
    add_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Check the derivation, regenerate generated/, simulate, write figures."""
    from mkrobot.files import output_dir

    output_dir(args.out, "--out")
    output_dir("generated", "generated")
    if check.run(argparse.Namespace(params=args.params, json=None)) != 0:
        return 1
    if generate.run(argparse.Namespace(params=args.params, out="generated")) != 0:
        return 1
    return figures.run(argparse.Namespace(out=args.out))

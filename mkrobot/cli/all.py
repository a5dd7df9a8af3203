"""``mkrobot all``: the main job (check, generate, figures)."""
from __future__ import annotations

import argparse

from mkrobot.cli import check, figures, generate
from mkrobot.cli.common import add_params_option, params_of


DESCRIPTION = """\
The main job, in three steps:
  1. check     the four checks of the derivation (stops here, exit 1, if one fails);
  2. generate  the C API for the robot into the --generated folder (default ./generated/,
               written as by mkrobot generate; run from the top of a clone, that is the
               checked-in generated/);
  3. figures   the paper's Figs. 3-7 as PNGs, results.md and conditions.md into the --out
               folder (default ./figures/).
Relative paths start from the current folder; both folders are checked before any work starts."""


def add_parser(sub) -> None:
    p = sub.add_parser("all", help="the main job: check, generate, figures",
                       description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", metavar="DIR", default="figures",
                   help="folder of the figures and tables (default figures/)")
    p.add_argument("--generated", metavar="DIR", default="generated",
                   help="folder of the generated C (default generated/)")
    add_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Check the derivation, regenerate generated/, simulate, write figures.

    Every output (the figures folder, generated/ and its manifest's files, the cache) is
    validated before the first step starts.
    """
    from mkrobot.emission.generate import GenerateError, generate as generate_c
    from mkrobot.files import output_dir
    from mkrobot.reports.figures import check_figures_folder
    from mkrobot.model import MKModel
    from mkrobot.runtime.compiled import require_cache

    output_dir(args.out, "--out")
    output_dir(args.generated, "--generated", own_folder=True)
    require_cache()
    try:
        generate_c(MKModel(params_of(args)), args.generated, dry_run=True)
    except GenerateError as exc:
        raise GenerateError(str(exc).replace("--force", "mkrobot generate --force")) from None
    try:
        check_figures_folder(args.out)
    except GenerateError as exc:
        raise GenerateError(str(exc).replace("--force", "mkrobot figures --force")) from None
    if check.run(argparse.Namespace(params=args.params, robot=None, json=None, output=None,
                                    screen_box=0.1)) != 0:
        return 1
    if generate.run(argparse.Namespace(params=args.params, robot=None, out=args.generated,
                                       force=False, output=None,
                                       allow_unstable_internal_dynamics=False)) != 0:
        return 1
    return figures.run(argparse.Namespace(out=args.out, force=False))

"""``mkrobot all``: the main job (check, generate, figures)."""
from __future__ import annotations

import argparse

from mkrobot.cli import check, figures, generate
from mkrobot.cli.common import add_params_option, params_of

#: Where ``all`` writes the C API (relative to the current folder, as ``generate``'s default).
GENERATED = "generated"


def add_parser(sub) -> None:
    p = sub.add_parser("all", help="the main job: check, generate, build, simulate, figures")
    p.add_argument("--out", metavar="DIR", default="figures", help="figures folder")
    add_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Check the derivation, regenerate generated/, simulate, write figures.

    Every output (the figures folder, generated/ and its manifest's files, the cache) is
    validated before the first step starts.
    """
    from mkrobot.emission.generate import GenerateError, generate as generate_c
    from mkrobot.files import output_dir
    from mkrobot.model import MKModel
    from mkrobot.runtime.compiled import require_cache

    output_dir(args.out, "--out")
    output_dir(GENERATED, "generated folder", own_folder=True)
    require_cache()
    try:
        generate_c(MKModel(params_of(args)), GENERATED, dry_run=True)
    except GenerateError as exc:
        raise GenerateError(str(exc).replace("--force", "mkrobot generate --force")) from None
    if check.run(argparse.Namespace(params=args.params, json=None)) != 0:
        return 1
    if generate.run(argparse.Namespace(params=args.params, out=GENERATED, force=False)) != 0:
        return 1
    return figures.run(argparse.Namespace(out=args.out))

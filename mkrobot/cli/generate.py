"""``mkrobot generate``: write the C API into a folder."""
from __future__ import annotations

import sys

from mkrobot.cli.common import add_params_option, params_of, progress


def add_parser(sub) -> None:
    p = sub.add_parser("generate", help="write the C API into a folder")
    add_params_option(p)
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="folder (default generated/)")
    p.set_defaults(run=run)


def run(args) -> int:
    from codegen.build import BuildError
    from mkrobot.emission.generate import generate
    from mkrobot.model import MKModel

    model = MKModel(params_of(args))
    progress(f"generating C for {'paper parameters' if not args.params else args.params} "
             f"into {args.out}/")
    try:
        paths = generate(model, args.out)
    except (BuildError, OSError) as exc:
        print(f"mkrobot: generate failed, {args.out}/ left as it was: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0

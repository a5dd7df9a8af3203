"""``mkrobot generate``: write the C API into a folder."""
from __future__ import annotations

import sys

from mkrobot.cli.common import (add_model_options, model_label, model_of, progress,
                                require_emittable)


def add_parser(sub) -> None:
    p = sub.add_parser("generate", help="write the C API into a folder")
    add_model_options(p)
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="folder (default generated/)")
    p.set_defaults(run=run)


def run(args) -> int:
    from codegen.build import BuildError
    from mkrobot.emission.generate import generate

    model = model_of(args)
    require_emittable(model, f"--robot {args.robot}")
    progress(f"generating C for {model_label(args)} into {args.out}/")
    try:
        paths = generate(model, args.out)
    except (BuildError, OSError) as exc:
        print(f"mkrobot: generate failed, {args.out}/ left as it was: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0

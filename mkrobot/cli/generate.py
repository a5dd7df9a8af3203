"""``mkrobot generate``: write the C API into a folder kept by a manifest."""
from __future__ import annotations

import sys

from mkrobot.cli.common import (add_model_options, model_label, model_of, progress,
                                require_emittable)


def add_parser(sub) -> None:
    p = sub.add_parser("generate", help="write the C API into a folder")
    add_model_options(p)
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="folder (default generated/); only the files listed in its manifest "
                        "DIR/.mkrobot-generated are replaced, nothing else is touched")
    p.add_argument("--force", action="store_true",
                   help="replace generated files edited since, and same-named files that "
                        "the manifest does not list")
    p.set_defaults(run=run)


def run(args) -> int:
    from codegen.build import BuildError
    from mkrobot.emission.generate import generate
    from mkrobot.files import output_dir

    output_dir(args.out, "--out", own_folder=True)
    model = model_of(args)
    require_emittable(model, f"--robot {args.robot}")
    force = getattr(args, "force", False)
    generate(model, args.out, force=force, dry_run=True)
    progress(f"generating C for {model_label(args)} into {args.out}/")
    try:
        report = generate(model, args.out, force=force)
    except BuildError as exc:
        print(f"mkrobot: generate failed, {args.out}/ left as it was: {exc}", file=sys.stderr)
        return 1
    parts = [f"{len(report.written)} written", f"{len(report.unchanged)} unchanged"]
    if report.removed:
        parts.append(f"{len(report.removed)} obsolete removed ({', '.join(report.removed)})")
    if report.kept:
        parts.append(f"{len(report.kept)} obsolete but edited, left in place "
                     f"({', '.join(report.kept)})")
    if report.recovered:
        parts.append("an interrupted earlier update completed")
    if report.cleaned:
        parts.append(f"{len(report.cleaned)} stale staging folder(s) removed")
    progress(f"{args.out}/: {'; '.join(parts)}")
    for path in report.paths:
        print(path)
    return 0

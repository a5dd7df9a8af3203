"""``mkrobot bench``: the generated C measured against its peers."""
from __future__ import annotations

import sys

from mkrobot.cli.common import UsageError, progress


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="time and count the generated C against its peers "
                                     "(CasADi, wrenfold, SymForce)")
    p.add_argument("--json", metavar="F", help="write every measurement as JSON (- for standard output)")
    p.add_argument("--symforce-sympy", action="store_true",
                   help="also SymForce on its sympy backend (about 35 s more)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import json_text, output_file
    from mkrobot.runtime.compiled import repository_root

    if repository_root() is None:
        raise UsageError("bench: needs a clone of the mkrobot repository (it builds "
                         "examples/firmware); this mkrobot is an installed package, run "
                         "bench from a clone")
    from mkrobot.emission.manifest import require_settled
    from mkrobot.reports.bench import format_table, run_bench
    from mkrobot.runtime.compiled import DEFAULT_GENERATED, require_cache

    target = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    require_settled(DEFAULT_GENERATED)   # it builds generated/ directly
    require_cache()
    result = run_bench(progress, symforce_sympy=args.symforce_sympy)
    print(format_table(result), file=sys.stderr if target and target.is_stdout else sys.stdout)
    if target:
        target.write(json_text(result))
    return 0

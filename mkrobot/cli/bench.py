"""``mkrobot bench``: the generated C measured against its peers."""
from __future__ import annotations

from mkrobot.cli.common import progress


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="time and count the generated C against CasADi's own")
    p.add_argument("--json", metavar="F", help="write every measurement as JSON")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import write_json
    from mkrobot.reports.bench import format_table, run_bench

    result = run_bench(progress)
    print(format_table(result))
    if args.json:
        write_json(args.json, result)
    return 0

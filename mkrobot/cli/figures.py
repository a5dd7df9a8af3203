"""``mkrobot figures``: the paper's Figs. 3-7, their numbers, the conditions study."""
from __future__ import annotations

from mkrobot.cli.common import progress


def add_parser(sub) -> None:
    p = sub.add_parser("figures", help="the paper's Figs. 3-7, their numbers, the study")
    p.add_argument("--out", metavar="DIR", default="figures", help="folder (default figures/)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import output_dir
    from mkrobot.reports.figures import write_figures

    output_dir(args.out, "--out")
    progress(f"writing figures and tables into {args.out}/")
    for path in write_figures(args.out, progress):
        print(path)
    return 0

"""``mkrobot figures``: the paper's Figs. 3-7, their numbers, the conditions study."""
from __future__ import annotations

from mkrobot.cli.common import progress


def add_parser(sub) -> None:
    p = sub.add_parser("figures", help="the paper's Figs. 3-7, their numbers, the study")
    p.add_argument("--out", metavar="DIR", default="figures", help="folder (default figures/)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import OutputError, output_dir
    from mkrobot.reports.figures import write_figures
    from mkrobot.runtime.compiled import require_cache

    output_dir(args.out, "--out")
    require_cache()
    progress(f"writing figures and tables into {args.out}/")
    try:
        paths = write_figures(args.out, progress)
    except OSError as exc:  # e.g. the disk filled up during the run
        raise OutputError(f"--out {args.out}: cannot write ({exc.strerror}); files written "
                          "before stay, each whole") from None
    for path in paths:
        print(path)
    return 0

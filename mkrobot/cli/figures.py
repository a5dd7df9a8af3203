"""``mkrobot figures``: the paper's Figs. 3-7, their numbers, the conditions study."""
from __future__ import annotations

from mkrobot.cli.common import progress


def add_parser(sub) -> None:
    p = sub.add_parser("figures", help="the paper's Figs. 3-7, their numbers, the study")
    p.add_argument("--out", metavar="DIR", default="figures",
                   help="folder (default figures/); only files this command wrote are replaced")
    p.add_argument("--force", action="store_true",
                   help="replace same-named files it did not write, or edited since")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import OutputError, output_dir
    from mkrobot.reports.figures import check_figures_folder, write_figures
    from mkrobot.runtime.compiled import require_cache

    output_dir(args.out, "--out")
    require_cache()
    check_figures_folder(args.out, args.force)
    progress(f"writing figures and tables into {args.out}/")
    try:
        paths = write_figures(args.out, progress, force=args.force)
    except OSError as exc:  # e.g. the disk filled up during the run
        raise OutputError(f"--out {args.out}: cannot write ({exc.strerror}); files written "
                          "before stay, each whole") from None
    for path in paths:
        print(path)
    return 0

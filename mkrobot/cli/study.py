"""``mkrobot study``: many closed-loop runs from a spec, on all cores or a Dask cluster."""
from __future__ import annotations

import argparse
import re

from mkrobot.cli.common import UsageError, input_path, progress

#: ``tcp://HOST:PORT`` (HOST a name, an IPv4 address or a bracketed IPv6 address).
_SCHEDULER = re.compile(r"tcp://(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})\Z")


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _scheduler(text: str) -> str:
    """argparse type: a Dask scheduler's ``tcp://HOST:PORT``, port 1..65535."""
    match = _SCHEDULER.match(text)
    if not match or not 1 <= int(match.group(1)) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a scheduler address "
                                         "(tcp://HOST:PORT, PORT 1..65535)")
    return text


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="Monte Carlo runs and sweeps from a spec (TOML); resumes "
                                     "an interrupted study in the same folder")
    p.add_argument("spec", metavar="SPEC.toml", help="the study spec (see docs/robustness.md)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="results folder: runs.parquet, summary.json, summary.md, plots/, "
                        "chunks/ and study.json; nothing else in DIR is touched")
    p.add_argument("--workers", type=_workers, metavar="N",
                   help="local worker processes (default: all cores; 1: in this process)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", type=_scheduler,
                   help="run on this Dask distributed scheduler instead (needs the cluster "
                        "extra: pip install 'mkrobot[cluster]')")
    p.add_argument("--robot", metavar="F.toml",
                   help="run the spec on this robot's description instead of its params or "
                        "robot: the controller of its default output and [controller] table, "
                        "the plant derived from its bodies; plant names are its quantities or "
                        "their [aliases] (docs/robustness.md)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(run=run)


def run(args) -> int:
    try:
        import pyarrow  # noqa: F401  (the results are parquet tables)
    except ImportError:
        raise UsageError("study needs pyarrow: pip install 'mkrobot[studies]'") from None
    from mkrobot.files import output_dir
    from mkrobot.studies.execute import ClusterUnavailable, chunk_size_of, default_workers
    from mkrobot.studies.results import StudyFolder
    from mkrobot.studies.run import run_study
    from mkrobot.studies.spec import SpecError, load_spec

    try:
        robot = getattr(args, "robot", None)
        spec = load_spec(input_path(args.spec), input_path(robot) if robot else None)
    except SpecError as exc:
        raise UsageError(str(exc)) from None
    out = output_dir(args.out, "--out")
    if args.scheduler and args.workers:
        raise UsageError("--workers and --scheduler: the cluster's workers run the study")
    if args.scheduler:
        try:
            import distributed  # noqa: F401  (the extra is installed)
        except ImportError:
            raise UsageError("--scheduler needs dask distributed: pip install "
                             "'mkrobot[cluster]'") from None
    workers = args.workers or default_workers()
    StudyFolder(out, spec, chunk_size_of(spec, workers)).check()   # before any line or work
    where = args.scheduler or f"{workers} local worker{'s' if workers > 1 else ''}"
    progress(f"study {args.spec}: {spec.total_runs} runs over {len(spec.points)} grid points "
             f"on {where}")
    try:
        report = run_study(spec, out, workers, args.scheduler, source=str(args.spec),
                           plots=not args.no_plots, progress=progress)
    except ClusterUnavailable as exc:
        raise UsageError(str(exc)) from None
    s = report.summary
    rate = f", {s['runs_per_s']:.1f} runs/s" if s["runs_per_s"] else ""
    print(f"study: {report.runs} runs ({report.computed} computed in {report.wall_s:.1f} s"
          f"{rate}; {report.resumed} resumed) -> {out}")
    for g in s["groups"]:
        lo, hi = g["survival_interval"]
        label = ", ".join(f"{k} {v}" for k, v in g["point"].items()) or "all runs"
        print(f"  {label}: survival {g['survival']:.3f} [{lo:.3f}, {hi:.3f}] of {g['runs']}")
    return 0

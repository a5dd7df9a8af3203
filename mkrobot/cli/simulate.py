"""``mkrobot simulate``: one closed-loop run."""
from __future__ import annotations

import sys

from mkrobot.cli.common import (UsageError, add_model_options, finite, model_of, progress,
                                require_emittable)

#: Formats of --plot, by extension.
PLOT_FORMATS = ("png", "svg", "pdf")


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="one closed-loop run; exit 1 when it fails")
    add_run_options(p)
    p.add_argument("--json", metavar="F", help="write the summary as JSON (- for standard output)")
    p.add_argument("--csv", metavar="F", help="write every row as CSV (- for standard output)")
    p.add_argument("--plot", metavar="F.png", help="write a figure (.png, .svg or .pdf)")
    p.set_defaults(run=run)


def add_run_options(p) -> None:
    """The options that define one closed-loop run (shared by simulate and animate)."""
    p.add_argument("--trajectory", required=True,
                   choices=["wide_ellipse", "narrow_ellipse", "line"])
    p.add_argument("--law", required=True, choices=["original", "robust"])
    p.add_argument("--eps", nargs=2, type=finite, metavar=("E1", "E2"),
                   help="robust-law damping (default 0.01 0.01)")
    p.add_argument("--initial-state", nargs=8, type=finite, metavar="S",
                   help="x y phi1 phi2 alpha eta1 eta2 eta3 (default: the paper's)")
    p.add_argument("--backend", choices=["c", "casadi"], default="c")
    p.add_argument("--precision", choices=["f64", "f32"], default="f64")
    p.add_argument("--sample-time", type=finite, metavar="TS",
                   help="controller period [s]: zero-order hold on u (default: in every "
                        "RK4 stage)")
    p.add_argument("--step", type=finite, default=1e-3, help="RK4 step [s] (default 0.001)")
    p.add_argument("--t-end", type=finite, default=25.0, help="duration [s] (default 25)")
    add_model_options(p, "; other values generate and build their own C in the cache")


def options_from_args(args):
    """The :class:`SimulationOptions` of the run options; UsageError when they break a rule."""
    from mkrobot.params import Damping
    from mkrobot.simulation.simulate import SimulationOptions

    if args.law == "original" and args.eps is not None:
        raise UsageError("--eps applies to the robust law only (the original law is eps = 0)")
    try:
        eps = Damping(*args.eps) if args.eps is not None else Damping()
        return SimulationOptions(
            trajectory=args.trajectory, law=args.law, eps=eps,
            initial_state=tuple(args.initial_state) if args.initial_state else None,
            t_end=args.t_end, step=args.step, sample_time=args.sample_time,
            backend=args.backend, precision=args.precision)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args) -> int:
    from mkrobot.files import json_text, output_file
    from mkrobot.simulation.simulate import simulate

    options = options_from_args(args)
    json_out = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    csv_out = output_file(args.csv, "--csv", allow_stdout=True) if args.csv else None
    if json_out and csv_out and json_out.is_stdout and csv_out.is_stdout:
        raise UsageError("--json - and --csv -: only one output can go to standard output")
    plot_out = (output_file(args.plot, "--plot", suffixes=PLOT_FORMATS) if args.plot else None)
    model = model_of(args)
    if args.backend == "c":
        require_emittable(model, f"--robot {args.robot}")
    progress(f"simulating {args.trajectory} / {args.law} for {args.t_end:g} s "
             f"(backend {args.backend}, {args.precision})")
    result = simulate(options, model=model)
    summary = result.summary()
    stdout_taken = (json_out and json_out.is_stdout) or (csv_out and csv_out.is_stdout)
    print(" ".join(f"{k}={v}" for k, v in summary.items()
                   if k in ("completed", "t_end", "final_error", "max_error", "sim_wall_s")),
          file=sys.stderr if stdout_taken else sys.stdout)
    if result.failure:
        print(f"failure: {result.failure}", file=sys.stderr if stdout_taken else sys.stdout)
    if json_out:
        json_out.write(json_text(summary))
    if csv_out:
        csv_out.write(result.csv())
    if plot_out:
        from mkrobot.reports.metrics import scenario_label
        from mkrobot.reports.plots import figure_bytes, scenario_figure

        plot_out.write(figure_bytes(scenario_figure(result, scenario_label(result)),
                                    plot_out.suffix))
    return 0 if result.completed else 1

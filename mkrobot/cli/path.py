"""``mkrobot path plan``: a smooth, feasible reference from waypoints (docs/paths.md)."""
from __future__ import annotations

from mkrobot.cli.common import (UsageError, add_model_options, finite, input_path, model_of,
                                progress)

#: Formats of --plot, by extension.
PLOT_FORMATS = ("png", "svg", "pdf")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "path", help="plan a reference from waypoints (PATH.toml)",
        description="Paths of your own (docs/paths.md). 'mkrobot path plan WAYPOINTS --out "
                    "PATH.toml': the minimum-snap spline of degree 7 through the waypoints "
                    "(three continuous derivatives, at rest at each stop), its times scaled "
                    "so that speed, acceleration and, through the model's own controller, "
                    "torque and swing stay within the limits; an infeasible request is "
                    "refused naming the first segment and the limit (exit 2).")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True,
                               parser_class=type(p))
    plan = actions.add_parser("plan", help="plan PATH.toml from waypoints",
                              description=p.description)
    plan.add_argument("waypoints", metavar="WAYPOINTS",
                      help="a .csv (x, y and optionally t, stop; a units row may follow the "
                           "header) or a .toml ([[waypoints]] x, y, t, stop; closed, period)")
    plan.add_argument("--out", required=True, metavar="PATH.toml", help="the planned path")
    plan.add_argument("--speed", type=finite, default=0.3, metavar="V",
                      help="|reference speed| <= V [m/s] (default 0.3)")
    plan.add_argument("--acceleration", type=finite, default=0.5, metavar="A",
                      help="|reference acceleration| <= A [m/s^2] (default 0.5)")
    plan.add_argument("--torque-limit", type=finite, metavar="U",
                      help="|u_i| <= U [N m], predicted by the model's own controller (needs "
                           "--robot or --params)")
    plan.add_argument("--swing-limit", type=finite, default=0.4, metavar="RAD",
                      help="|alpha| <= RAD, predicted the same way, with a model (default 0.4)")
    add_model_options(plan, "'s printed model")
    plan.add_argument("--plot", metavar="F.png", help="draw the path and its limits")
    for parser in (p, plan):
        parser.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.files import output_file
    from mkrobot.paths import PathError, path_toml
    from mkrobot.paths.limits import Limits
    from mkrobot.paths.planner import plan
    from mkrobot.paths.waypoints import load_waypoints

    target = output_file(args.out, "--out", suffixes=("toml",))
    plot_out = output_file(args.plot, "--plot", suffixes=PLOT_FORMATS) if args.plot else None
    try:
        waypoints = load_waypoints(input_path(args.waypoints))
    except PathError as exc:
        raise UsageError(str(exc)) from None
    model = None
    if args.robot or args.params:
        model = model_of(args)
    elif args.torque_limit is not None:
        raise UsageError("--torque-limit: needs --robot F.toml or --params F.toml (the model "
                         "whose controller predicts the torque)")
    try:
        limits = Limits(args.speed, args.acceleration, args.torque_limit, args.swing_limit)
    except ValueError as exc:
        name = str(exc).split(":")[0]
        flag = {"torque": "--torque-limit", "swing": "--swing-limit"}.get(name, f"--{name}")
        raise UsageError(f"{flag}: {str(exc).split(': ', 1)[1]}") from None
    what = ("speed and acceleration" if model is None else
            "speed, acceleration, torque and swing (predicted by the model's own controller)")
    progress(f"planning {waypoints.name}: {waypoints.count} waypoints, limits on {what}")
    try:
        result = plan(waypoints, limits, model, on_round=lambda k, d: progress(
            f"  round {k}: {d:.4g} s"))
    except PathError as exc:
        raise UsageError(str(exc)) from None
    comment = (f"Planned by mkrobot path plan from {args.waypoints}: minimum-snap spline of "
               f"degree 7,\nlimits speed {limits.speed:g} m/s, acceleration "
               f"{limits.acceleration:g} m/s^2" +
               (f", torque {limits.torque:g} N m" if limits.torque and model else "") +
               (f", swing {limits.swing:g} rad" if model else "") + ".")
    target.write(path_toml(result.path, comment))
    peaks = " ".join(f"{name}={result.peak(name):.4g}" for name in result.peaks)
    print(f"{target.path}: {result.path.segments} segments, {result.path.duration:.4g} s; "
          f"peaks {peaks}")
    if plot_out:
        from mkrobot.paths.figure import path_figure
        from mkrobot.reports.plots import figure_bytes

        plot_out.write(figure_bytes(path_figure(result, limits, waypoints), plot_out.suffix))
    return 0

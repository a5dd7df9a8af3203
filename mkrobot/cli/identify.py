"""``mkrobot identify``: a robot's parameters from its own log, and ``mkrobot identify
design``: an experiment worth logging (docs/identification.md)."""
from __future__ import annotations

import argparse
from pathlib import Path

from mkrobot.cli.common import (UsageError, add_model_options, finite, input_path, model_of,
                                progress)

#: Formats of --plot, by extension.
PLOT_FORMATS = ("png", "svg", "pdf")
#: The options of each form (the other form refuses them).
_DESIGN_ONLY = ("duration", "torque_limit", "swing_limit", "evaluations")
_IDENTIFY_ONLY = ("json", "plot", "study_out", "window", "holdout", "max_condition",
                  "study_runs")
DESCRIPTION = (
    "Know your robot (docs/identification.md). 'mkrobot identify LOG.csv --robot F.toml --out "
    "G.toml': the base parameters of the equations of motion (combinations such as m_body "
    "z_body, the wheels' inertia, k1, k2) estimated from a log (mkrobot simulate --log, or "
    "your robot's, in the same CSV format) by weighted least squares on its windowed "
    "equations, with standard errors, 95 %% intervals, the regressor's condition number and "
    "a validation on the log's last part; the physical values by a constrained fit (IPOPT), "
    "written as a description (or with --params a parameter file) that check, generate, "
    "simulate and study take. 'mkrobot identify design --out PATH.toml': an exciting path "
    "for the experiment (its regressor's condition number minimized within the torque and "
    "swing limits, along the closed loop of the model's own controller), for simulate "
    "--path. A log too short or not exciting enough is refused with its condition number "
    "(exit 2).")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="identify a robot's parameters from its log; "
                                        "'identify design': an experiment to log",
                       description=DESCRIPTION)
    p.add_argument("log", metavar="LOG.csv|design",
                   help="the log to identify (docs/identification.md), or 'design'")
    add_model_options(p, "'s printed model")
    p.add_argument("--out", required=True, metavar="F.toml",
                   help="the identified robot: a description with --robot, a parameter file "
                        "with --params (or none); with design: the path file PATH.toml")
    i = p.add_argument_group("identify LOG.csv")
    i.add_argument("--json", metavar="F", help="the numbers as JSON (- for standard output): "
                                               "base_parameters, condition_number, "
                                               "quantities, validation")
    i.add_argument("--plot", metavar="F.png", help="the validation and the base parameters "
                                                   "(.png, .svg or .pdf)")
    i.add_argument("--study-out", metavar="F.toml",
                   help="a study spec: the identified robot, each determined quantity drawn "
                        "within its 95 %% interval (mkrobot study F.toml --out DIR)")
    i.add_argument("--study-runs", type=_positive_int, default=1000, metavar="N",
                   help="the study's runs (default 1000)")
    i.add_argument("--window", type=finite, default=1.0, metavar="T",
                   help="the windows of the equations [s] (default 1)")
    i.add_argument("--holdout", type=finite, default=0.25, metavar="H",
                   help="the fraction of the log, at its end, kept for validation "
                        "(default 0.25)")
    i.add_argument("--max-condition", type=finite, default=1000.0, metavar="C",
                   help="refuse a log whose base regressor's condition number is above C "
                        "(default 1000)")
    d = p.add_argument_group("identify design")
    d.add_argument("--duration", type=finite, default=60.0, metavar="T",
                   help="the experiment's length [s] (default 60)")
    d.add_argument("--torque-limit", type=finite, default=10.0, metavar="U",
                   help="|u_i| <= U [N m] along the closed loop (default 10)")
    d.add_argument("--swing-limit", type=finite, default=0.5, metavar="RAD",
                   help="|alpha| <= RAD along the closed loop (default 0.5)")
    d.add_argument("--evaluations", type=_positive_int, default=60, metavar="N",
                   help="closed-loop runs the search may spend (default 60, about 1 s each)")
    p.set_defaults(run=run)


def _refuse_others(args, names: tuple[str, ...], form: str) -> None:
    defaults = {"json": None, "plot": None, "study_out": None, "study_runs": 1000,
                "window": 1.0, "holdout": 0.25, "max_condition": 1000.0, "duration": 60.0,
                "torque_limit": 10.0, "swing_limit": 0.5, "evaluations": 60}
    for name in names:
        if getattr(args, name) != defaults[name]:
            raise UsageError(f"--{name.replace('_', '-')}: not an option of {form}")


def run(args) -> int:
    if args.log == "design":
        _refuse_others(args, _IDENTIFY_ONLY, "identify design")
        return run_design(args)
    _refuse_others(args, _DESIGN_ONLY, "identify LOG.csv (only of identify design)")
    return run_identify(args)


def run_design(args) -> int:
    from mkrobot.files import output_file
    from mkrobot.identification.design import DesignOptions, ExperimentDesign, design_toml

    target = output_file(args.out, "--out", suffixes=("toml",))
    try:
        options = DesignOptions(duration=args.duration, torque_limit=args.torque_limit,
                                swing_limit=args.swing_limit, evaluations=args.evaluations)
    except ValueError as exc:
        name, _, rule = str(exc).partition(": ")
        raise UsageError(f"--{name.replace('_', '-')}: {rule}") from None
    model = model_of(args)
    progress(f"designing a {options.duration:g} s experiment: {options.evaluations} closed-loop "
             "runs at most")
    search = ExperimentDesign(model, options)
    first, best = search.search(
        on_evaluation=lambda n: n % 10 == 0 and progress(f"  {n} runs"))
    broken = [f"{label} {value:.3g} above {limit:g}" for label, value, limit in (
        ("peak torque", best.peak_torque, options.torque_limit),
        ("swing", best.max_swing, options.swing_limit),
        ("tracking error", best.max_error, options.error_limit),
        ("extent", best.extent, options.workspace)) if value > limit]
    if not best.completed or broken:
        why = "the run failed" if not best.completed else "; ".join(broken)
        raise UsageError(f"no experiment within the limits was found ({why}); raise "
                         "--torque-limit, --swing-limit or --evaluations")
    target.write(design_toml(best, options))
    print(f"{target.path}: {best.path.segments} segments, {best.path.duration:g} s; "
          f"condition number {best.condition:.4g} (the first tried {first.condition:.4g}); "
          f"peak torque {best.peak_torque:.3g} N m, swing {best.max_swing:.3g} rad, "
          f"tracking error {best.max_error:.3g} m")
    return 0


def _controller_lines(table: dict, prefix: str = "controller") -> list[str]:
    """The ``[controller]`` table again as TOML (strings, numbers, booleans, lists, tables)."""
    import json

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = ["", f"[{prefix}]"]
    lines += [f"{k} = {value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for k, v in table.items():
        if isinstance(v, dict):
            lines += _controller_lines(v, f"{prefix}.{k}")
    return lines


def run_identify(args) -> int:
    from mkrobot.files import json_text, output_file
    from mkrobot.identification.estimate import ExcitationError
    from mkrobot.identification.identify import IdentifyOptions, identify
    from mkrobot.identification.log import read_log
    from mkrobot.identification.physical import FitError
    from mkrobot.identification.regressor import RegressorError
    from mkrobot.identification.writing import (description_toml, description_with,
                                                params_toml, relative_path, report,
                                                study_toml)

    target = output_file(args.out, "--out", suffixes=("toml",))
    json_out = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    plot_out = output_file(args.plot, "--plot", suffixes=PLOT_FORMATS) if args.plot else None
    study_out = (output_file(args.study_out, "--study-out", suffixes=("toml",))
                 if args.study_out else None)
    outputs = [o.path for o in (target, plot_out, study_out) if o is not None]
    if json_out is not None and not json_out.is_stdout:
        outputs.append(json_out.path)
    resolved = [Path(o).resolve() for o in outputs]
    if len(set(resolved)) != len(resolved):
        raise UsageError("--out, --json, --plot and --study-out: name a different file each")
    try:
        options = IdentifyOptions(window=args.window, holdout=args.holdout,
                                  max_condition=args.max_condition)
    except ValueError as exc:
        name, _, rule = str(exc).partition(": ")
        raise UsageError(f"--{name.replace('_', '-')}: {rule}") from None
    log = read_log(input_path(args.log))
    model = model_of(args)
    progress(f"identifying {args.log}: {len(log.t)} samples, {log.duration:.4g} s")
    try:
        ident = identify(log, model, options)
    except (ExcitationError, RegressorError, FitError) as exc:
        raise UsageError(f"{args.log}: {exc}") from None
    data = report(ident)
    source = args.robot or args.params
    comment = (f"Identified by mkrobot identify from {args.log} ({log.duration:.4g} s; "
               f"estimated on the first {ident.split - log.t[0]:.4g} s), the model "
               f"{source or 'the paper parameters'};\n"
               f"base regressor condition number {ident.estimate.condition:.4g}; the "
               "quantities the log does not determine kept as described.")
    from mkrobot.outputs.design import controller_table

    if args.robot:
        from mkrobot.model.mechanics.description import load_aliases

        robot_file = input_path(args.robot)
        try:
            robot = description_with(model.robot, ident.fit.value_map)
        except ValueError as exc:
            raise UsageError(f"{args.log}: the identified values are not a robot of "
                             f"{args.robot}'s form ({exc})") from None
        text = description_toml(robot, comment, load_aliases(robot_file))
    else:
        params = {**model.params.as_dict(), **ident.fit.value_map}
        text = params_toml(params, comment)
    table = controller_table(input_path(source)) if source else {}
    if table:       # the controller's configuration, as the source file gave it
        text += "\n".join(_controller_lines(table)) + "\n"
    study_text = None
    if study_out is not None:
        controller = relative_path(target.path, Path(study_out.path).parent)
        study_text = study_toml(ident, controller, bool(args.robot), args.study_runs,
                                f"The identified robot of {args.out} and its 95 % intervals "
                                f"as the plants' ranges.\nRun: mkrobot study "
                                f"{args.study_out} --out DIR")
    figure = None
    if plot_out is not None:
        from mkrobot.identification.figure import identification_figure
        from mkrobot.reports.plots import figure_bytes

        figure = figure_bytes(identification_figure(ident), plot_out.suffix)
    target.write(text)
    if study_out is not None:
        study_out.write(study_text)
    if plot_out is not None:
        plot_out.write(figure)
    if json_out is not None:
        json_out.write(json_text(data))
    stdout_taken = json_out is not None and json_out.is_stdout
    if not stdout_taken:
        _print_summary(ident, data, target.path)
    return 0


def _print_summary(ident, data: dict, out) -> None:
    """The base parameters, the condition number and the validation on standard output."""
    print(f"{ident.base.rank} base parameters, condition number "
          f"{data['condition_number']:.4g}, {data['windows']} windows:")
    for entry in data["base_parameters"]:
        lo, hi = entry["interval"]
        print(f"  {entry['expression']} = {entry['value']:.6g} +- {entry['stderr']:.2g} "
              f"[{entry['unit']}] (95 %: {lo:.6g} .. {hi:.6g}; described "
              f"{entry['nominal']:.6g})")
    v = data["validation"]
    print(f"validation on {v['start']:.4g}..{v['end']:.4g} s: equation error "
          f"{v['identified']['prediction_error']:.3g} identified, "
          f"{v['nominal']['prediction_error']:.3g} described; swing RMS "
          f"{v['identified']['alpha_rms']:.3g} rad identified, "
          f"{v['nominal']['alpha_rms']:.3g} rad described")
    print(f"{out}: the identified robot")


__all__ = ["add_parser", "run"]

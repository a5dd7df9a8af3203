"""``mkrobot simulate``: one closed-loop run."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mkrobot.cli.common import (UsageError, add_model_options, add_output_option, design_of,
                                finite, input_path, model_of, progress, require_emittable)

#: Formats of --plot, by extension.
PLOT_FORMATS = ("png", "svg", "pdf")
#: The summary line's fields.
SUMMARY_LINE = ("completed", "t_end", "final_error", "max_error", "max_error_after",
                "peak_torque", "sim_wall_s")


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="one closed-loop run; exit 1 when it fails")
    add_run_options(p)
    p.add_argument("--json", metavar="F", help="write the summary and the run's record as JSON "
                                               "(- for standard output)")
    p.add_argument("--csv", metavar="F", help="write the rows as CSV, a header and a units row "
                                              "first (- for standard output)")
    p.add_argument("--plot", metavar="F.png", help="write a figure (.png, .svg or .pdf)")
    p.add_argument("--log", metavar="F.csv",
                   help="write the run's experiment log for mkrobot identify: per sample the "
                        "time, the applied torques, the measured state (with the run's noise "
                        "and encoder counts) and the true state; a header and a units row "
                        "first (docs/identification.md; needs --sample-time)")
    p.set_defaults(run=run)


def _integer(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


class Given(argparse.Action):
    """Store the value and remember that the option was given on the command line (with
    ``--from-json``, only given options override the recorded run)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.given = set(getattr(namespace, "given", ())) | {self.dest}


class GivenSwitch(argparse.BooleanOptionalAction):
    """``--NAME`` / ``--no-NAME``, remembered as given like :class:`Given`."""

    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        namespace.given = set(getattr(namespace, "given", ())) | {self.dest}


def add_run_options(p) -> None:
    """The options that define one closed-loop run (shared by simulate and animate)."""
    which = p.add_mutually_exclusive_group()
    which.add_argument("--trajectory", action=Given,
                       choices=["wide_ellipse", "narrow_ellipse", "line"],
                       help="reference path (this, or --path, required unless --from-json)")
    which.add_argument("--path", metavar="PATH.toml",
                       help="a piecewise-polynomial reference of your own (mkrobot path plan; "
                            "docs/paths.md); the start state defaults to rest on its first "
                            "point, heading along it")
    p.add_argument("--law", action=Given, choices=["original", "robust"],
                   help="control law (required unless --from-json)")
    p.add_argument("--eps", action=Given, nargs=2, type=finite, metavar=("E1", "E2"),
                   help="robust-law damping (default 0.01 0.01)")
    p.add_argument("--initial-state", action=Given, nargs=8, type=finite, metavar="S",
                   help="x y phi1 phi2 alpha eta1 eta2 eta3 (default: the paper's)")
    p.add_argument("--gains", action=Given, nargs=6, type=finite, metavar="K",
                   help="k10 k11 k12 k20 k21 k22 (default: the output's design; the paper's "
                        "7 20 20 7 20 20 for the axle)")
    p.add_argument("--backend", action=Given, choices=["c", "casadi"], default="c",
                   help="c (default) or casadi")
    p.add_argument("--precision", action=Given, choices=["f64", "f32"], default="f64",
                   help="controller precision "
                                                                "(default f64)")
    p.add_argument("--sample-time", action=Given, type=finite, metavar="TS",
                   help="controller period [s]: zero-order hold on u (default: in every "
                        "RK4 stage); t-end must be a whole number of samples")
    p.add_argument("--step", action=Given, type=finite, default=1e-3,
                   help="RK4 step [s] (default 0.001)")
    p.add_argument("--t-end", action=Given, type=finite, default=25.0,
                   help="duration [s] (default 25)")
    add_model_options(p, "; other values generate and build their own C in the cache")
    add_output_option(p)
    e = p.add_argument_group("the extended law (docs/extended-law.md): either or both augment "
                             "--law original or robust")
    e.add_argument("--integral", action=GivenSwitch, default=None,
                   help="integral action on the tracking error, with anti-windup")
    e.add_argument("--integral-pole", action=Given, type=finite, metavar="P",
                   help="its pole [1/s]: the error polynomial is the --gains cubic times (s + P) "
                        "(default: the cubic's slowest decay rate, 0.5176 for the paper's)")
    e.add_argument("--antiwindup-residual", action=Given, type=finite, metavar="R",
                   help="freeze the integral while |D v - (w - g)| > R |w - g| (default 0.5)")
    e.add_argument("--observer", action=GivenSwitch, default=None,
                   help="disturbance observer on y''' = g + D v + delta, driven by the measured y'")
    e.add_argument("--observer-bandwidth", action=Given, type=finite, metavar="W",
                   help="its triple pole [rad/s] (default: 4 x the fastest error pole, 75.86 "
                        "for the paper's gains)")
    g = p.add_argument_group("the plant and the conditions of a real robot")
    g.add_argument("--plant-params", metavar="F.toml",
                   help="parameters of the plant (keys as --params, or with --robot the "
                        "description's quantities as mkrobot derive prints them: m_body, "
                        "z_body ...; missing keys are the controller's); default: the "
                        "controller's model is the plant")
    g.add_argument("--plant-robot", metavar="F.toml",
                   help="another robot's description as the plant (derived from it, "
                        "docs/mechanics.md), e.g. the printed controller on the robot of the "
                        "paper's text; needs --backend casadi")
    g.add_argument("--torque-limit", action=Given, type=finite, metavar="U", help="|u_i| <= U [N m]")
    g.add_argument("--torque-rate-limit", action=Given, type=finite, metavar="R",
                   help="|u_i(t_k) - u_i(t_k-1)| <= R TS [N m/s] (needs --sample-time)")
    g.add_argument("--noise-std", action=Given, nargs=3, type=finite, metavar=("POS", "ANGLE", "SPEED"),
                   help="Gaussian measurement noise on x, y [m]; phi1, phi2, alpha [rad]; "
                        "eta [m/s] (needs --sample-time)")
    g.add_argument("--noise-seed", action=Given, type=_integer, metavar="S",
                   help="seed of the noise, 0 <= S < 2**64 (default 0)")
    g.add_argument("--encoder-counts", action=Given, type=_integer, metavar="N",
                   help="phi1, phi2 measured in counts of 2 pi / N (needs --sample-time); "
                        "with --sensors, the encoders' counts per turn")
    g.add_argument("--delay-samples", action=Given, type=_integer, metavar="K",
                   help="torque applied K samples after its measurement (needs --sample-time)")
    g.add_argument("--predict-delay", action=GivenSwitch, default=None,
                   help="compute each command at the state predicted through the K commands "
                        "in flight (the model; needs --sample-time)")
    g.add_argument("--sensors", metavar="F.toml",
                   help="what the controller reads: encoders and a body IMU through the state "
                        "estimator (docs/sensors.md; examples/sensors/typical.toml), with the "
                        "sample time and delay the file may give; default: the true state")
    g.add_argument("--sensor-noise-scale", action=Given, type=finite, metavar="F",
                   help="the sensors' noise densities and bias random walk times F (default 1)")
    g.add_argument("--disturbance", action=Given, nargs=3, type=finite, metavar=("BODY", "WHEEL1", "WHEEL2"),
                   help="disturbance torques on the body and on each wheel against the "
                        "ground [N m]")
    g.add_argument("--disturbance-start", action=Given, type=finite, metavar="T",
                   help="the disturbance acts from T [s] on (default 0: constant)")
    r = p.add_argument_group("failure, metrics and rows")
    r.add_argument("--error-limit", action=Given, type=finite, metavar="E",
                   help="a run fails when its tracking error passes E [m] (default 10)")
    r.add_argument("--divergence-limit", action=Given, type=finite, metavar="L",
                   help="a run fails when any |s_i| or |q| passes L (default 1e6)")
    r.add_argument("--metrics-after", action=Given, type=finite, metavar="T",
                   help="the *_after metrics use t > T [s] (default 10)")
    r.add_argument("--record-every", action=Given, type=_integer, metavar="K",
                   help="keep every K-th row (default 1); metrics use every step")
    r.add_argument("--from-json", metavar="F",
                   help="repeat the run recorded in F (the --json of an earlier run); other "
                        "run options given here override it")


#: Run options whose attribute names are keys of :data:`mkrobot.simulation.options.RUN_KEYS`.
_KEYS = ("trajectory", "law", "eps", "initial_state", "gains", "backend", "precision",
         "sample_time", "step", "t_end", "torque_limit", "torque_rate_limit", "noise_std",
         "noise_seed", "encoder_counts", "delay_samples", "disturbance", "disturbance_start",
         "error_limit", "divergence_limit", "metrics_after", "record_every", "integral",
         "integral_pole", "observer", "observer_bandwidth", "antiwindup_residual",
         "sensor_noise_scale", "predict_delay")


def _flag(key: str) -> str:
    return "--" + key.replace("_", "-")


def _recorded(path: str) -> tuple[dict, dict]:
    """The run and controller parameters recorded in a ``--json`` file."""
    label = f"--from-json {path}"
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"{label}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{label}: not JSON ({exc})") from None
    except RecursionError:
        raise UsageError(f"{label}: not JSON of simulate --json (nested too deeply)") from None
    run = data.get("run") if isinstance(data, dict) else None
    if not isinstance(run, dict):
        raise UsageError(f"{label}: no 'run' record (write one with simulate --json)")
    run = dict(run)
    params = run.pop("params", {})
    if "robot" in run:
        run.pop("robot")
        params = None
    version = data.get("mkrobot_version")
    import mkrobot

    if version != mkrobot.__version__:
        progress(f"note: {path} was written by mkrobot {version}, this is "
                 f"{mkrobot.__version__}; results may differ")
    return run, params


def run_from_args(args):
    """``(SimulationOptions, controller model)`` of the run options (the model an
    :class:`~mkrobot.model.MKModel`, or a model derived from ``--robot``); UsageError (or
    ParamsError) when they break a rule."""
    from mkrobot.model import MKModel
    from mkrobot.params import ParamsError, params_from_mapping
    from mkrobot.simulation.options import RUN_KEYS, OptionError, options_from_mapping

    values, source = {}, getattr(args, "from_json", None)
    robot = getattr(args, "robot", None)
    if source:
        values, recorded_params = _recorded(source)
        if args.params:
            raise UsageError("--params and --from-json: the controller's parameters are "
                             "recorded in the JSON")
        if recorded_params is None and not robot:
            raise UsageError(f"--from-json {source}: the run used a robot description; "
                             "repeat it with --robot F.toml")
        if robot:
            model = model_of(args)
        else:
            try:
                model = MKModel(params_from_mapping(recorded_params))
            except ParamsError as exc:
                raise UsageError(f"--from-json {source}: params: {exc}") from None
    else:
        model = model_of(args)
        missing = [_flag(k) if k != "trajectory" else "--trajectory or --path"
                   for k in ("trajectory", "law") if getattr(args, k) is None
                   and not (k == "trajectory" and getattr(args, "path", None))]
        if missing:
            raise UsageError(f"the following arguments are required: {', '.join(missing)}")
    if not source or getattr(args, "output", None):
        from mkrobot.simulation.options import output_value

        design = design_of(args, model)
        values["output"] = output_value(design.output)
        values["gains"] = list(design.gains.as_tuple())
    given = {k: getattr(args, k) for k in _KEYS if k in getattr(args, "given", ())}
    if given.get("law", values.get("law")) == "original" and args.eps is not None:
        raise UsageError("--eps applies to the robust law only (the original law is eps = 0)")
    values.update(given)
    if getattr(args, "path", None):
        values["trajectory"] = given["trajectory"] = _path_value(args.path)
    if getattr(args, "plant_params", None):
        values["plant_params"] = given["plant_params"] = _plant_table(input_path(args.plant_params),
                                                                    model)
    if getattr(args, "sensors", None):
        from mkrobot.sensors.description import SensorError, load_sensors

        try:
            values["sensors"] = given["sensors"] = load_sensors(input_path(args.sensors))
        except SensorError as exc:
            raise UsageError(f"--sensors {exc}") from None
    if getattr(args, "plant_robot", None):
        if args.plant_params:
            raise UsageError("--plant-params and --plant-robot: one plant")
        from mkrobot.model.mechanics import load_robot

        values.pop("plant_params", None)
        values["plant_robot"] = given["plant_robot"] = load_robot(input_path(args.plant_robot))
    try:
        options = options_from_mapping(
            values, model.params if isinstance(model, MKModel) else model)
        options.check_memory()
    except OptionError as exc:
        where = (_flag(exc.key) if exc.key in given or not source
                 else f"--from-json {source}: {exc.key}")
        # option keys named in the rule read as flags; values (wide_ellipse) stay values
        raise UsageError(exc.message(where, rename=lambda key: _flag(key) if key in RUN_KEYS
                                     else key)) from None
    if options.backend == "c":
        require_emittable(model, f"--robot {robot}")
    return options, model


def _path_value(source: str) -> dict:
    """``{"path": content}`` of a ``--path`` file (UsageError naming it when it breaks a
    rule of docs/paths.md)."""
    from mkrobot.paths import PathError, load_path, path_to_dict

    try:
        return {"path": path_to_dict(load_path(input_path(source)))}
    except PathError as exc:
        raise UsageError(f"--path {exc}") from None


def _plant_table(path: str, model) -> dict:
    """The keys of a ``--plant-params`` file (validated against the controller's later): the
    paper's parameters, or the quantities of the controller's description."""
    import tomllib

    from mkrobot.params import PARAM_KEYS

    if hasattr(model, "quantity_values"):
        PARAM_KEYS = tuple(model.quantity_values())  # noqa: N806
    label = f"--plant-params {path}"
    try:
        values = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise UsageError(f"{label}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{label}: malformed TOML ({exc})") from None
    except RecursionError:
        raise UsageError(f"{label}: malformed TOML (nested too deeply)") from None
    unknown = sorted(set(values) - set(PARAM_KEYS))
    if unknown:
        raise UsageError(f"{label}: {unknown[0]}: unknown key (known keys: {' '.join(PARAM_KEYS)})")
    return values


def options_from_args(args):
    """The :class:`SimulationOptions` of the run options; UsageError when they break a rule."""
    return run_from_args(args)[0]


def _rounded(value) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def run(args) -> int:
    from mkrobot.files import json_text, output_file
    from mkrobot.progress import bar
    from mkrobot.simulation.simulate import simulate

    options, model = run_from_args(args)
    json_out = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    csv_out = output_file(args.csv, "--csv", allow_stdout=True) if args.csv else None
    if json_out and csv_out and json_out.is_stdout and csv_out.is_stdout:
        raise UsageError("--json - and --csv -: only one output can go to standard output")
    plot_out = (output_file(args.plot, "--plot", suffixes=PLOT_FORMATS) if args.plot else None)
    log_out = output_file(args.log, "--log", suffixes=("csv",)) if args.log else None
    if log_out is not None and options.sample_time is None:
        raise UsageError("--log: needs --sample-time (a log holds what a sampled controller "
                         "measured and applied)")
    if log_out is not None and options.record_every != 1:
        raise UsageError("--log: needs every sample (--record-every 1)")
    if options.backend == "c":
        from mkrobot.runtime.compiled import require_cache

        require_cache()
    progress(f"simulating {options.trajectory.name} / {options.law} for {options.t_end:g} s "
             f"(backend {options.backend}, {options.precision})")
    n = options.grid()[0]
    with bar(total=n, desc="simulate", unit="step") as steps:
        result = simulate(options, model=model, on_chunk=lambda done: steps.update(done - steps.n))
    summary = result.summary()
    stdout_taken = (json_out and json_out.is_stdout) or (csv_out and csv_out.is_stdout)
    out = sys.stderr if stdout_taken else sys.stdout
    print(" ".join(f"{k}={_rounded(summary[k])}" for k in SUMMARY_LINE), file=out)
    if result.failure:
        print(f"failure: {result.failure}", file=out)
    if json_out:
        json_out.write(json_text(summary))
    if csv_out:
        csv_out.write(result.csv())
    if plot_out:
        from mkrobot.reports.metrics import scenario_label
        from mkrobot.reports.plots import figure_bytes, scenario_figure

        plot_out.write(figure_bytes(scenario_figure(result, scenario_label(result)),
                                    plot_out.suffix))
    if log_out:
        from mkrobot.identification.record import log_of_run

        log_out.write(log_of_run(result, "mkrobot simulate").csv())
    return 0 if result.completed else 1

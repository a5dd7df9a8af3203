"""The ``mkrobot`` command line (DESIGN.md section 5). Bad input: one line on stderr, exit 2."""
from __future__ import annotations

import argparse
import sys
import time

from mkrobot.params import ParamsError, RobotParams, load_params


class UsageError(Exception):
    """Bad input from the command line; reported in one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise UsageError(message)


def _params(args) -> RobotParams:
    return load_params(args.params) if getattr(args, "params", None) else RobotParams()


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def cmd_check(args) -> int:
    from mkrobot.checks import run_checks
    from mkrobot.files import write_json
    from mkrobot.model import MKModel

    start = time.perf_counter()

    def report(result):
        state = "ok  " if result.passed else "FAIL"
        _progress(f"[{state}] {result.name}: max_error {result.max_error:.3g} "
                  f"(tolerance {result.tolerance:g}; {result.detail}) "
                  f"{time.perf_counter() - start:.1f} s")

    results = run_checks(MKModel(_params(args)), progress=report)
    if args.json:
        write_json(args.json, {"checks": [
            {"name": r.name, "passed": r.passed, "max_error": r.max_error,
             "tolerance": r.tolerance, "detail": r.detail} for r in results]})
    return 0 if all(r.passed for r in results) else 1


def cmd_compare(args) -> int:
    from mkrobot import hand_derived
    from mkrobot.compare import CompareError, compare_terms, load_hand_module
    from mkrobot.model import MKModel

    try:
        hand = load_hand_module(args.hand) if args.hand else hand_derived
        results = compare_terms(MKModel(_params(args)), hand, samples=args.samples)
    except CompareError as exc:
        raise UsageError(str(exc)) from None
    print(f"{'term':<22}{'max abs error':>15}{'max rel error':>15}  result")
    for r in results:
        print(f"{r.name:<22}{r.max_abs_error:>15.3e}{r.max_rel_error:>15.3e}  "
              f"{'ok' if r.passed else 'MISMATCH'}")
        if not r.passed:
            state = ", ".join(f"{x:.6g}" for x in r.worst_state)
            print(f"    worst at s = ({state}), q = {r.worst_q:.6g}")
    return 0 if all(r.passed for r in results) else 1


def cmd_generate(args) -> int:
    from codegen.build import BuildError
    from mkrobot.generate import generate
    from mkrobot.model import MKModel

    model = MKModel(_params(args))
    _progress(f"generating C for {'paper parameters' if not args.params else args.params} "
              f"into {args.out}/")
    try:
        paths = generate(model, args.out)
    except (BuildError, OSError) as exc:
        print(f"mkrobot: generate failed, {args.out}/ left as it was: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def cmd_simulate(args) -> int:
    from mkrobot.files import write_atomic, write_json
    from mkrobot.params import Damping
    from mkrobot.simulate import SimulationOptions, simulate

    if args.law == "original" and args.eps is not None:
        raise UsageError("--eps applies to the robust law only (the original law is eps = 0)")
    try:
        eps = Damping(*args.eps) if args.eps is not None else Damping()
        options = SimulationOptions(
            trajectory=args.trajectory, law=args.law, eps=eps,
            initial_state=tuple(args.initial_state) if args.initial_state else None,
            t_end=args.t_end, step=args.step, sample_time=args.sample_time,
            backend=args.backend, precision=args.precision)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _progress(f"simulating {args.trajectory} / {args.law} for {args.t_end:g} s "
              f"(backend {args.backend}, {args.precision})")
    result = simulate(options, _params(args))
    summary = result.summary()
    print(" ".join(f"{k}={v}" for k, v in summary.items()
                   if k in ("completed", "t_end", "final_error", "max_error", "sim_wall_s")))
    if result.failure:
        print(f"failure: {result.failure}")
    if args.json:
        write_json(args.json, summary)
    if args.csv:
        write_atomic(args.csv, result.csv())
    if args.plot:
        from mkrobot.plots import save_figure, scenario_figure
        from mkrobot.report import scenario_label

        save_figure(scenario_figure(result, scenario_label(result)), args.plot)
    return 0 if result.completed else 1


def cmd_figures(args) -> int:
    from mkrobot.figures import write_figures

    _progress(f"writing figures and tables into {args.out}/")
    for path in write_figures(args.out, _progress):
        print(path)
    return 0


def cmd_bench(args) -> int:
    from mkrobot.bench import format_table, run_bench
    from mkrobot.files import write_json

    result = run_bench(_progress)
    print(format_table(result))
    if args.json:
        write_json(args.json, result)
    return 0


def cmd_all(args) -> int:
    """The main job: check the derivation, regenerate generated/, simulate, write figures."""
    args.json = None
    if cmd_check(args) != 0:
        return 1
    if cmd_generate(argparse.Namespace(params=args.params, out="generated")) != 0:
        return 1
    return cmd_figures(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="mkrobot", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    check = sub.add_parser("check", help="prove the decoupling terms (4 checks)")
    check.add_argument("--json", metavar="F", help="write the results as JSON")
    check.add_argument("--params", metavar="F.toml", help="robot parameters (default: paper)")
    check.set_defaults(run=cmd_check)

    compare = sub.add_parser("compare", help="compare hand-derived terms with the symbolic ones")
    compare.add_argument("--hand", metavar="FILE.py", help="module of hand-derived terms "
                         "(default: the built-in one)")
    compare.add_argument("--params", metavar="F.toml", help="robot parameters (default: paper)")
    compare.add_argument("--samples", type=int, default=1000, help="random states (default 1000)")
    compare.set_defaults(run=cmd_compare)
    gen = sub.add_parser("generate", help="write the C API into a folder")
    gen.add_argument("--params", metavar="F.toml", help="robot parameters (default: paper)")
    gen.add_argument("--out", metavar="DIR", default="generated", help="folder (default generated/)")
    gen.set_defaults(run=cmd_generate)

    sim = sub.add_parser("simulate", help="one closed-loop run; exit 1 when it fails")
    sim.add_argument("--trajectory", required=True,
                     choices=["wide_ellipse", "narrow_ellipse", "line"])
    sim.add_argument("--law", required=True, choices=["original", "robust"])
    sim.add_argument("--eps", nargs=2, type=_finite, metavar=("E1", "E2"),
                     help="robust-law damping (default 0.01 0.01)")
    sim.add_argument("--initial-state", nargs=8, type=_finite, metavar="S",
                     help="x y phi1 phi2 alpha eta1 eta2 eta3 (default: the paper's)")
    sim.add_argument("--backend", choices=["c", "casadi"], default="c")
    sim.add_argument("--precision", choices=["f64", "f32"], default="f64")
    sim.add_argument("--sample-time", type=_finite, metavar="TS",
                     help="controller period [s]: zero-order hold on u (default: in every "
                          "RK4 stage)")
    sim.add_argument("--step", type=_finite, default=1e-3, help="RK4 step [s] (default 0.001)")
    sim.add_argument("--t-end", type=_finite, default=25.0, help="duration [s] (default 25)")
    sim.add_argument("--params", metavar="F.toml", help="robot parameters (default: paper; "
                     "other values generate and build their own C in the cache)")
    sim.add_argument("--json", metavar="F", help="write the summary as JSON")
    sim.add_argument("--csv", metavar="F", help="write every row as CSV")
    sim.add_argument("--plot", metavar="F.png", help="write a figure")
    sim.set_defaults(run=cmd_simulate)

    figs = sub.add_parser("figures", help="the paper's Figs. 3-7, their numbers, the study")
    figs.add_argument("--out", metavar="DIR", default="figures", help="folder (default figures/)")
    figs.set_defaults(run=cmd_figures)

    bench = sub.add_parser("bench", help="time and count the generated C against CasADi's own")
    bench.add_argument("--json", metavar="F", help="write every measurement as JSON")
    bench.set_defaults(run=cmd_bench)

    everything = sub.add_parser("all", help="the main job: check, generate, build, simulate, "
                                "figures")
    everything.add_argument("--out", metavar="DIR", default="figures", help="figures folder")
    everything.add_argument("--params", metavar="F.toml", help="robot parameters (default: paper)")
    everything.set_defaults(run=cmd_all)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except (UsageError, ParamsError) as exc:
        print(f"mkrobot: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 1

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


def cmd_all(args) -> int:
    """The main job: check the derivation, regenerate generated/ (later stages follow)."""
    args.json = None
    if cmd_check(args) != 0:
        return 1
    return cmd_generate(argparse.Namespace(params=args.params, out="generated"))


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

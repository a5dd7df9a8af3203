"""``mkrobot check``: the four checks of the derivation."""
from __future__ import annotations

import time

from mkrobot.cli.common import add_params_option, params_of, progress


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="prove the decoupling terms (4 checks)")
    p.add_argument("--json", metavar="F", help="write the results as JSON (- for standard output)")
    add_params_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.derivation.checks import run_checks
    from mkrobot.files import json_text, output_file
    from mkrobot.model import MKModel

    target = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    model = MKModel(params_of(args))
    start = time.perf_counter()

    def report(result):
        state = "ok  " if result.passed else "FAIL"
        progress(f"[{state}] {result.name}: max_error {result.max_error:.3g} "
                 f"(tolerance {result.tolerance:g}; {result.detail}) "
                 f"{time.perf_counter() - start:.1f} s")

    results = run_checks(model, progress=report)
    if target:
        target.write(json_text({"checks": [
            {"name": r.name, "passed": r.passed, "max_error": r.max_error,
             "tolerance": r.tolerance, "detail": r.detail} for r in results]}))
    return 0 if all(r.passed for r in results) else 1

"""``mkrobot check``: the four checks of the derivation."""
from __future__ import annotations

import time

from mkrobot.cli.common import add_model_options, model_of, progress


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="prove the decoupling terms (4 checks; with --robot also "
                       "the 4 checks of the derived equations of motion)")
    p.add_argument("--json", metavar="F", help="write the results as JSON (- for standard output)")
    add_model_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.derivation.checks import run_checks
    from mkrobot.files import json_text, output_file

    target = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    model = model_of(args)
    start = time.perf_counter()

    def report(result):
        state = "ok  " if result.passed else "FAIL"
        progress(f"[{state}] {result.name}: max_error {result.max_error:.3g} "
                 f"(tolerance {result.tolerance:g}; {result.detail}) "
                 f"{time.perf_counter() - start:.1f} s")

    results = run_checks(model, progress=report)
    if getattr(args, "robot", None):
        from mkrobot.model.mechanics.checks import derived_model_checks

        for result in derived_model_checks(model):
            report(result)
            results.append(result)
    if target:
        target.write(json_text({"checks": [
            {"name": r.name, "passed": r.passed, "max_error": r.max_error,
             "tolerance": r.tolerance, "detail": r.detail} for r in results]}))
    return 0 if all(r.passed for r in results) else 1

"""``mkrobot check``: the checks of the derivation and of the tracked output's internal
dynamics."""
from __future__ import annotations

import time

from mkrobot.cli.common import (add_model_options, add_output_option, design_of, model_of,
                                progress)


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="prove the decoupling terms (4 checks; with --robot also "
                       "the 4 checks of the derived equations of motion) and the tracked "
                       "output's internal dynamics and relative degree; screen its robustness")
    p.add_argument("--json", metavar="F", help="write the results as JSON (- for standard output)")
    add_model_options(p)
    add_output_option(p)
    p.add_argument("--screen-box", metavar="A", type=float, default=0.1,
                   help="half width of the robustness screen's box, relative (default 0.1: "
                        "each parameter x 0.9 and x 1.1)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.cli.common import UsageError
    from mkrobot.derivation.checks import energy_balance, run_checks
    from mkrobot.derivation.decoupling import derive
    from mkrobot.files import json_text, output_file
    from mkrobot.outputs.checks import internal_dynamics_report, output_checks
    from mkrobot.outputs.tracked import AXLE

    box = getattr(args, "screen_box", 0.1)
    if not 0 < box < 1:
        raise UsageError(f"--screen-box: must be in (0, 1), got {box!r}")
    target = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    model = model_of(args)
    design = design_of(args, model)
    output = design.output
    start = time.perf_counter()

    def report(result):
        state = "ok  " if result.passed else "FAIL"
        progress(f"[{state}] {result.name}: max_error {result.max_error:.3g} "
                 f"(tolerance {result.tolerance:g}; {result.detail}) "
                 f"{time.perf_counter() - start:.1f} s")

    if output == AXLE:
        results = run_checks(model, progress=report)
    else:
        results = output_checks(model, output, derive(model, output))
        results.append(energy_balance(model))
        for result in results:
            report(result)
    if getattr(args, "robot", None):
        from mkrobot.model.mechanics.checks import derived_model_checks

        for result in derived_model_checks(model):
            report(result)
            results.append(result)
    table, dynamics = internal_dynamics_report(model, output, design.gains, relative=box)
    for result in dynamics:
        report(result)
        results.append(result)
    screen = table["screen"]
    progress(f"[{'ok  ' if screen['passed'] else 'note'}] robustness_screen: {output.name}, "
             f"{screen['corners']} of {screen['of']} corners of +-{100 * box:g} % "
             f"on {' '.join(screen['parameters'])}: "
             + ("every closed loop stable at straight motion, slowest decay "
                f"{-screen['worst_real_part']:.3g} 1/s" if screen["passed"] else
                f"{screen['unstable_corners']} unstable, the worst (Re {screen['worst_real_part']:.3g} "
                f"1/s) at {screen['worst_corner']}"))
    if target:
        target.write(json_text({"checks": [
            {"name": r.name, "passed": r.passed, "max_error": r.max_error,
             "tolerance": r.tolerance, "detail": r.detail} for r in results],
            "internal_dynamics": table}))
    return 0 if all(r.passed for r in results) else 1

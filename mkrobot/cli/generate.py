"""``mkrobot generate``: write the C API into a folder kept by a manifest."""
from __future__ import annotations

import sys

from mkrobot.cli.common import (UsageError, add_model_options, add_output_option, design_of,
                                model_label, model_of, progress, require_emittable)


def add_parser(sub) -> None:
    p = sub.add_parser("generate", help="write the C API into a folder")
    add_model_options(p)
    add_output_option(p)
    p.add_argument("--allow-unstable-internal-dynamics", action="store_true",
                   help="emit an output whose internal dynamics are unstable, or a body point "
                        "whose robustness screen fails (refused otherwise: a robot tracking it "
                        "exactly falls, or falls with a 10 %% error in a parameter; mkrobot "
                        "check shows the zeros and the screen)")
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="folder (default generated/); only the files listed in its manifest "
                        "DIR/.mkrobot-generated are replaced, nothing else is touched")
    p.add_argument("--sensors", metavar="F.toml",
                   help="write the estimator designed for these sensors into the header "
                        "(MK_EST_CONFIG_*, docs/estimation.md); its sample time from "
                        "--sample-time or the file")
    p.add_argument("--sample-time", type=float, metavar="TS",
                   help="the controller's sample time [s] the estimator is designed for")
    p.add_argument("--path", metavar="PATH.toml",
                   help="also write the path's reference, mk_reference_f32/_f64 and its table "
                        "(mk_reference.h, mk_reference_f32.c, mk_reference_f64.c; "
                        "docs/paths.md)")
    p.add_argument("--force", action="store_true",
                   help="replace generated files edited since, and same-named files that "
                        "the manifest does not list")
    p.set_defaults(run=run)


def require_stable_internal_dynamics(model, output, label: str) -> None:
    """UsageError (one line with the rate) when ``output``'s internal dynamics on ``model``
    are unstable (``mkrobot.outputs.checks``)."""
    from mkrobot.outputs.checks import internal_dynamics_report

    table, _ = internal_dynamics_report(model, output, screen=False)
    if not table["stable"]:
        raise UsageError(
            f"{label}: the output {output.name} has unstable internal dynamics (rate "
            f"{table['unstable_rate']:.3g} 1/s: tracking it makes the body an "
            f"{table['rest']['kind']}); choose --output body_point, or pass "
            "--allow-unstable-internal-dynamics")


def require_screen(model, design, label: str) -> None:
    """UsageError (one line with the worst corner) when a body point's controller is
    unstable at a corner of the +-10 % box (``mkrobot.outputs.screen``)."""
    from mkrobot.outputs.screen import screen
    from mkrobot.outputs.tracked import BodyPointOutput

    if not isinstance(design.output, BodyPointOutput):
        return
    result = screen(model, design.output, design.gains)
    if not result.passed:
        raise UsageError(
            f"{label}: the body point's controller fails the robustness screen: "
            f"{result.unstable} of {result.corners} corners of +-10 % unstable at straight "
            f"motion, the worst (Re {result.worst:.3g} 1/s) at {result.corner_text()}; choose "
            "other [controller] values (mkrobot check screens them), or pass "
            "--allow-unstable-internal-dynamics")


def estimator_design(args, model):
    """The estimator of ``--sensors`` at ``--sample-time`` (or the file's), or None."""
    if getattr(args, "sensors", None) is None:
        if getattr(args, "sample_time", None) is not None:
            raise UsageError("--sample-time: only with --sensors (the estimator's design)")
        return None
    from mkrobot.cli.common import input_path
    from mkrobot.estimation.design import design_estimator
    from mkrobot.sensors.description import SensorError, load_sensors

    try:
        sensors = load_sensors(input_path(args.sensors))
    except SensorError as exc:
        raise UsageError(f"--sensors {exc}") from None
    if sensors.ideal:
        raise UsageError(f"--sensors {args.sensors}: names no sensor (the ideal robot): "
                         "there is no estimator to design")
    ts = args.sample_time if args.sample_time is not None else sensors.sample_time
    if ts is None:
        raise UsageError("--sensors: needs --sample-time TS (or sample_time in the file)")
    if not (ts > 0) or ts != ts or ts == float("inf"):
        raise UsageError(f"--sample-time {ts}: must be a positive number of seconds")
    if sensors.sample_time is not None and ts != sensors.sample_time:
        raise UsageError(f"--sample-time {ts:g}: the sensor description says "
                         f"{sensors.sample_time:g} s")
    return design_estimator(model, sensors, ts)


def run(args) -> int:
    from codegen.build import BuildError
    from mkrobot.emission.generate import generate
    from mkrobot.files import output_dir

    output_dir(args.out, "--out", own_folder=True)
    model = model_of(args)
    design = design_of(args, model)
    label = f"--robot {args.robot}" if args.robot else (f"--params {args.params}" if args.params
                                                        else "the paper's parameters")
    require_emittable(model, label)
    if not args.allow_unstable_internal_dynamics:
        require_stable_internal_dynamics(model, design.output, label)
        require_screen(model, design, label)
    force = getattr(args, "force", False)
    output = design.output
    estimation = estimator_design(args, model)
    path = None
    if getattr(args, "path", None):
        from mkrobot.cli.common import input_path
        from mkrobot.paths import PathError, load_path

        try:
            path = load_path(input_path(args.path))
        except PathError as exc:
            raise UsageError(f"--path {exc}") from None
    generate(model, args.out, force=force, dry_run=True, output=output, gains=design.gains,
             path=path, estimation=estimation)
    progress(f"generating C for {model_label(args)} (output {output.name}) into {args.out}/")
    try:
        report = generate(model, args.out, force=force, output=output, gains=design.gains,
                          path=path, estimation=estimation)
    except BuildError as exc:
        print(f"mkrobot: generate failed, {args.out}/ left as it was: {exc}", file=sys.stderr)
        return 1
    parts = [f"{len(report.written)} written", f"{len(report.unchanged)} unchanged"]
    if report.removed:
        parts.append(f"{len(report.removed)} obsolete removed ({', '.join(report.removed)})")
    if report.kept:
        parts.append(f"{len(report.kept)} obsolete but edited, left in place "
                     f"({', '.join(report.kept)})")
    if report.recovered:
        parts.append("an interrupted earlier update completed")
    if report.cleaned:
        parts.append(f"{len(report.cleaned)} stale staging folder(s) removed")
    progress(f"{args.out}/: {'; '.join(parts)}")
    for path in report.paths:
        print(path)
    return 0

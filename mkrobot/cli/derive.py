"""``mkrobot derive``: M, N, B from a robot's physical description, checked, and compared
with the paper's printed model."""
from __future__ import annotations

import sys

from mkrobot.cli.common import UsageError, input_path


def add_parser(sub) -> None:
    p = sub.add_parser("derive", help="equations of motion from a robot description")
    p.add_argument("--robot", metavar="F.toml",
                   help="robot description (default: the paper's, examples/robots/paper.toml)")
    p.add_argument("--compare", choices=["paper"],
                   help="compare every entry of M, N, B with the paper's printed model")
    p.add_argument("--closed-loop", action="store_true",
                   help="also run the paper's controller on the derived plant (CVODES, the "
                        "paper's five scenarios)")
    p.add_argument("--plot", metavar="F.png",
                   help="with --closed-loop: error and swing vs time (.png, .svg or .pdf)")
    p.add_argument("--json", metavar="F", help="write the results as JSON (- for standard output)")
    p.add_argument("--latex", metavar="F.tex", help="write M, N, B as LaTeX (- for standard output)")
    p.set_defaults(run=run)


def _entry_name(term: str, index) -> str:
    return term + "".join(str(i + 1) for i in index)


def _equations(eq) -> dict[str, list]:
    """Text of every entry: ``{"M": 3x3, "N": 3, "B": 3x2}``."""
    from mkrobot.model.mechanics.printing import text

    return {"M": [[text(p) for p in row] for row in eq.inertia],
            "N": [text(v + g + f, by_state=False)
                  for v, g, f in zip(eq.velocity, eq.gravity, eq.friction)],
            "B": [[text(p) for p in row] for row in eq.input_matrix]}


def _latex(eq, label: str) -> str:
    from mkrobot.model.mechanics.printing import latex

    lines = []
    for i, row in enumerate(eq.inertia):
        for j, p in enumerate(row):
            if j >= i:
                lines.append(f"M_{{{i + 1}{j + 1}}} &= {latex(p)}")
    for i, (v, g, f) in enumerate(zip(eq.velocity, eq.gravity, eq.friction)):
        lines.append(f"N_{{{i + 1}}} &= {latex(v + g + f, by_state=False)}")
    for i, row in enumerate(eq.input_matrix):
        for j, p in enumerate(row):
            lines.append(f"B_{{{i + 1}{j + 1}}} &= {latex(p)}")
    body = " \\\\\n".join(lines)
    return (f"% M (symmetric: upper triangle), N and B of {label}, derived by mkrobot derive\n"
            f"% in the paper's scaling (kappa = d^2); quantities as in docs/mechanics.md\n"
            f"\\begin{{align*}}\n{body}\n\\end{{align*}}\n")


def run(args) -> int:
    from mkrobot.files import json_text, output_file
    from mkrobot.model.mechanics import DerivedModel, load_robot
    from mkrobot.model.mechanics.checks import derived_model_checks
    from mkrobot.model.mechanics.examples import paper_robot

    json_out = output_file(args.json, "--json", allow_stdout=True) if args.json else None
    latex_out = output_file(args.latex, "--latex", allow_stdout=True) if args.latex else None
    if json_out and latex_out and json_out.is_stdout and latex_out.is_stdout:
        raise UsageError("--json - and --latex -: only one output can go to standard output")
    if args.plot and not args.closed_loop:
        raise UsageError("--plot draws the closed loops: add --closed-loop")
    plot_out = (output_file(args.plot, "--plot", suffixes=("png", "svg", "pdf"))
                if args.plot else None)
    robot = load_robot(input_path(args.robot)) if args.robot else paper_robot()
    label = args.robot or "paper"
    model = DerivedModel(robot)
    eq = model.equations
    stdout_taken = any(t and t.is_stdout for t in (json_out, latex_out))
    out = sys.stderr if stdout_taken else sys.stdout

    print(f"robot: {robot.name} ({label})", file=out)
    print("quantities [SI]: " + ", ".join(f"{n} = {v:g}" for n, v in zip(eq.names, eq.values)),
          file=out)
    print("M(alpha) eta' + N(alpha, eta) = B u, scaled by d^2 as the paper's print:", file=out)
    equations = _equations(eq)
    for term in ("M", "N", "B"):
        rows = equations[term]
        for i, row in enumerate(rows):
            for j, entry in enumerate(row if isinstance(row, list) else [row]):
                index = (i, j) if isinstance(row, list) else (i,)
                print(f"  {_entry_name(term, index)} = {entry}", file=out)

    checks = derived_model_checks(model)
    for r in checks:
        print(f"[{'ok  ' if r.passed else 'FAIL'}] {r.name}: max_error {r.max_error:.3g} "
              f"(tolerance {r.tolerance:g}; {r.detail})", file=out)

    differences = []
    if args.compare == "paper":
        from mkrobot.model import MKModel
        from mkrobot.model.mechanics.compare import compare_models

        differences = compare_models(model, MKModel())
        print("against the paper's printed model (paper's parameters); alpha in [-pi, pi], "
              "eta in [-5, 5]^3 m/s:", file=out)
        print(f"  {'entry':<6}{'max abs diff':>14}{'max rel diff':>14}  {'derived':>12}"
              f"{'paper':>12}  worst at", file=out)
        for d in differences:
            where = ", ".join(f"{k} {v:.4g}" for k, v in d.worst_at.items())
            print(f"  {_entry_name(d.term, d.index):<6}{d.max_abs_difference:>14.3e}"
                  f"{d.max_rel_difference:>14.3e}  {d.model_value:>12.6g}{d.reference_value:>12.6g}"
                  f"  {where}{'' if d.agrees else '  DIFFERS'}", file=out)

    loops, own = [], []
    if args.closed_loop:
        from mkrobot.model.mechanics.closed_loop import controller_on_plant

        print("the paper's controller on this plant (CVODES, reltol 1e-10):", file=out)

        def report(o):
            state = "completes" if o.completed else f"fails at t = {o.t_end:.2f} s"
            print(f"  {o.trajectory} / {o.law}: {state}; final error {o.final_error:.3g} m, "
                  f"max error {o.max_error:.3g} m, max |alpha| {o.max_abs_alpha:.3g} rad",
                  file=out, flush=True)

        loops = controller_on_plant(model, progress=report)
        from mkrobot.outputs.design import default_design

        own_output = default_design(model).output
        print(f"this robot's own controller (output {own_output.name}, its default; docs/"
              "outputs.md) on this plant (CVODES, reltol 1e-10):", file=out)
        own = controller_on_plant(model, progress=report, model=model)
        if plot_out:
            from mkrobot.model import MKModel
            from mkrobot.model.mechanics.closed_loop import closed_loop_figure
            from mkrobot.reports.plots import figure_bytes

            printed = controller_on_plant(MKModel())
            plot_out.write(figure_bytes(closed_loop_figure(
                loops, printed, robot.name, own), plot_out.suffix))

    if json_out:
        json_out.write(json_text({
            "robot": label, "name": robot.name,
            "quantities": dict(zip(eq.names, eq.values)), "equations": equations,
            "checks": [{"name": r.name, "passed": r.passed, "max_error": r.max_error,
                        "tolerance": r.tolerance, "detail": r.detail} for r in checks],
            "differences": [d.as_json() for d in differences],
            "closed_loop": [o.as_json() for o in loops],
            "closed_loop_own": ([{**o.as_json(), "output": own_output.description()}
                                 for o in own] if args.closed_loop else [])}))
    if latex_out:
        latex_out.write(_latex(eq, robot.name))
    return 0 if all(r.passed for r in checks) else 1

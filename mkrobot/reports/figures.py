"""The paper's Figs. 3-7 reproduced, their numbers, and the study of when the original law fails."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.simulation.adaptive import integrate_cvodes
from mkrobot.emission.generate import GENERATOR
from mkrobot.emission.manifest import install
from mkrobot.params import Damping
from mkrobot.progress import bar
from mkrobot.reports.plots import figure_bytes, scenario_figure
from mkrobot.reports.metrics import RunMetrics, metrics_table, scenario_label
from mkrobot.simulation.simulate import SimulationOptions, simulate
from mkrobot.control.trajectories import COMMON_INITIAL_STATE, OMEGA, Trajectory


@dataclass(frozen=True)
class Scenario:
    """A figure of the paper: file stem, figure number, run, and what the paper reports.

    ``paper_completes`` is True where the paper's run tracks the path, False where it fails,
    None for runs the paper does not show.
    """

    stem: str
    paper: str
    options: SimulationOptions
    paper_completes: bool | None = True


PAPER_SCENARIOS = (
    Scenario("fig3_wide_ellipse_original", "Fig. 3", SimulationOptions("wide_ellipse", "original")),
    Scenario("fig4_narrow_ellipse_original", "Fig. 4",
             SimulationOptions("narrow_ellipse", "original"), paper_completes=False),
    Scenario("fig5_wide_ellipse_robust", "Fig. 5", SimulationOptions("wide_ellipse", "robust")),
    Scenario("fig6_narrow_ellipse_robust", "Fig. 6", SimulationOptions("narrow_ellipse", "robust")),
    Scenario("fig7_line_robust", "Fig. 7", SimulationOptions("line", "robust")),
    Scenario("extra_line_original", "(not in the paper)", SimulationOptions("line", "original"),
             paper_completes=None),
)

#: Where the figures' notes send a reader who wants the why.
STUDY = "conditions.md (the study) and docs/results.md"


def comparison_note(scenario: Scenario, completed: bool, failure: str | None) -> str:
    """One line: this run against the paper's (from the run's outcome, never assumed)."""
    if scenario.paper_completes is None:
        if not completed and failure and "SINGULAR" in failure:
            return ("Not in the paper: the original law cannot start from rest, where "
                    "det D = eta123 = 0.")
        return "Not in the paper."
    if scenario.paper_completes == completed:
        return f"As in the paper: the run {'completes' if completed else 'fails'}."
    if completed:
        return f"The paper's run fails here; this one completes. Why: see {STUDY}."
    return f"The paper's run completes here; this one fails. See {STUDY}."


def paper_figures(progress: Callable[[str], None] = lambda _: None
                  ) -> tuple[list[RunMetrics], dict[str, bytes]]:
    """Run every scenario; return their metrics and the PNG of each (``<stem>.png``)."""
    rows, images = [], {}
    for scenario in bar(PAPER_SCENARIOS, desc="paper figures", unit="run"):
        result = simulate(scenario.options)
        label = f"{scenario.paper}: {scenario_label(result)}"
        note = comparison_note(scenario, result.completed, result.failure)
        images[f"{scenario.stem}.png"] = figure_bytes(scenario_figure(result, label, note=note))
        rows.append(RunMetrics.of(label, result))
        progress(f"{scenario.stem}.png: {'completed' if result.completed else result.failure}, "
                 f"final error {result.error[-1]:.3g} m")
    return rows, images


def narrower_ellipse(divisor: float) -> Trajectory:
    """``(cos(w t) / divisor, sin(w t))``: the paper's ellipses have divisors 20 and 60."""
    return Trajectory.from_expression(f"ellipse_1_{divisor:g}",
                                      lambda t: (ca.cos(OMEGA * t) / divisor, ca.sin(OMEGA * t)))


def _cvodes_row(label: str, options: SimulationOptions, reltol: float) -> str:
    r = integrate_cvodes(options, reltol=reltol, abstol=1e-6 if reltol >= 1e-6 else 1e-12)
    status = "yes" if r.completed else f"no: CVODES failed ({r.message})"
    return (f"| {label} | {status} | {r.t[-1]:.3f} | {r.error[-1]:.3g} | {r.error.max():.3g} | - | "
            f"{np.abs(r.states[:, 5:8].sum(axis=1)).min():.3g} |")


def _sim_row(label: str, options: SimulationOptions) -> str:
    r = simulate(options)
    status = "yes" if r.completed else f"no: {r.failure}"
    return (f"| {label} | {status} | {r.t[-1]:.3f} | {r.error[-1]:.3g} | {r.error.max():.3g} | "
            f"{np.abs(r.u).max():.3g} | {np.abs(r.states[:, 5:8].sum(axis=1)).min():.3g} |")


def conditions_study(progress: Callable[[str], None] = lambda _: None) -> str:
    """Markdown: the original law on the narrow ellipse under each precision, integrator,
    sample time; narrower ellipses; and the robust law's eps."""
    header = ("| run | completed | t_end [s] | final error [m] | max error [m] | max abs u [N m] "
              "| min abs eta123 [m/s] |\n|---|---|---|---|---|---|---|")
    narrow = SimulationOptions("narrow_ellipse", "original")
    lines = ["### Original law, narrow ellipse (Fig. 4), by precision, integrator and sample time",
             "", header]
    fixed = []
    for precision in ("f64", "f32"):
        fixed += [(f"RK4 h = {step * 1e3:g} ms, controller {precision}",
                   dataclasses.replace(narrow, precision=precision, step=step))
                  for step in (1e-3, 1e-2, 5e-2)]
        fixed += [(f"ZOH Ts = {ts * 1e3:g} ms (RK4 1 ms plant), controller {precision}",
                   dataclasses.replace(narrow, precision=precision, sample_time=ts))
                  for ts in (1e-3, 1e-2, 2e-2)]
    lines += [_sim_row(label, options)
              for label, options in bar(fixed, desc="conditions: fixed-step runs", unit="run")]
    progress("conditions: fixed-step runs done")
    lines += [_cvodes_row(f"CVODES reltol {reltol:g}", narrow, reltol)
              for reltol in bar((1e-10, 1e-3, 1e-2, 3e-2), desc="conditions: CVODES runs",
                                unit="run")]
    progress("conditions: CVODES runs done")
    lines += ["", "### Narrower ellipses (x = cos(w t) / N), both laws, RK4 1 ms, f64", "", header]
    narrower = [(divisor, law) for divisor in (60, 90, 120, 240, 1000)
                for law in ("original", "robust")]
    for divisor, law in bar(narrower, desc="conditions: narrower ellipses", unit="run"):
        options = SimulationOptions(narrower_ellipse(divisor), law,
                                    initial_state=COMMON_INITIAL_STATE)
        lines.append(_sim_row(f"N = {divisor:g}, {law}", options))
    lines += ["", "### Robust law on the narrow ellipse, by eps (eps1 = eps2), RK4 1 ms, f64", "",
              header]
    for eps in (1e-4, 1e-3, 1e-2, 1e-1):
        lines.append(_sim_row(f"eps = {eps:g}", SimulationOptions(
            "narrow_ellipse", "robust", eps=Damping(eps, eps))))
    progress("conditions: study done")
    return "\n".join(lines) + "\n"


#: The files ``write_figures`` writes, besides the figures' PNGs.
TABLES = ("results.md", "conditions.md")


def figure_names() -> list[str]:
    """Every file name that :func:`write_figures` writes."""
    return [f"{s.stem}.png" for s in PAPER_SCENARIOS] + list(TABLES)


def check_figures_folder(out: str | Path, force: bool = False) -> None:
    """Raise :class:`~mkrobot.emission.manifest.GenerateError` now if :func:`write_figures`
    would have to replace a file of ``out`` that it did not write (or that was edited since)."""
    install(out, {name: b"" for name in figure_names()}, generator=f"{GENERATOR} figures",
            force=force, dry_run=True)


def write_figures(out: str | Path, progress: Callable[[str], None] = lambda _: None,
                  force: bool = False) -> list[Path]:
    """Figures, ``results.md`` (scenario table) and ``conditions.md`` (study) into ``out``.

    ``out`` is kept by a manifest as ``generate`` keeps its folder: only files this command
    wrote are replaced (others of the same name only with ``force``), nothing else is touched.
    """
    rows, files = paper_figures(progress)
    files["results.md"] = ("# Paper scenarios (mkrobot figures)\n\nBackend c, RK4 1 ms, 25 s, "
                           "paper parameters and gains; eps = 0.01 for the robust law.\n\n"
                           + metrics_table(rows))
    files["conditions.md"] = ("# When does the original law fail? (mkrobot figures)\n\n"
                              + conditions_study(progress))
    report = install(out, files, generator=f"{GENERATOR} figures", force=force)
    return [Path(out) / name for name in figure_names()] + [report.paths[-1]]


__all__ = ["PAPER_SCENARIOS", "write_figures", "conditions_study", "narrower_ellipse"]

"""Controllers on a derived plant: the closed loop when the robot's equations of motion are
not the ones the controller was built from, and with the controller built from them.

The controller is the printed model's (``MKModel``, the paper's parameters, the axle output),
or the model derived from the robot's description with its default output (the body point,
``mkrobot.outputs``); the plant is any model of the interface. CVODES integrates the
continuous loop (``integrate_cvodes`` with ``plant_model``) on the paper's five scenarios
(Figs. 3-7).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mkrobot.params import ORIGINAL, Damping, RobotParams

#: (trajectory, law) of the paper's Figs. 3-7.
PAPER_SCENARIOS = (("wide_ellipse", "original"), ("narrow_ellipse", "original"),
                   ("wide_ellipse", "robust"), ("narrow_ellipse", "robust"), ("line", "robust"))


@dataclass(frozen=True)
class LoopOutcome:
    """One closed-loop run: outcome and errors [m], swing [rad], up to where it stopped."""

    trajectory: str
    law: str
    completed: bool
    t_end: float
    final_error: float
    max_error: float
    max_abs_alpha: float
    message: str
    t: np.ndarray = field(default=None, repr=False, compare=False)       #: [s]
    alpha: np.ndarray = field(default=None, repr=False, compare=False)   #: [rad]
    error: np.ndarray = field(default=None, repr=False, compare=False)   #: [m]

    def as_json(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("t", "alpha", "error")}


def controller_on_plant(plant, scenarios=PAPER_SCENARIOS, controller: RobotParams | None = None,
                        reltol: float = 1e-10, abstol: float = 1e-12, progress=None,
                        model=None) -> list[LoopOutcome]:
    """The printed model's controller (for ``controller``, default the paper's parameters),
    or the controller of ``model`` with its default output, on ``plant``, per scenario;
    ``progress(outcome)`` after each run."""
    from mkrobot.progress import bar
    from mkrobot.simulation.adaptive import integrate_cvodes
    from mkrobot.simulation.simulate import SimulationOptions

    out = []
    for trajectory, law in bar(scenarios, desc="closed loops (CVODES)", unit="run"):
        options = SimulationOptions(trajectory=trajectory, law=law,
                                    eps=ORIGINAL if law == "original" else Damping())
        run = integrate_cvodes(options, reltol=reltol, abstol=abstol, params=controller,
                               plant_model=plant, model=model)
        error = run.error
        outcome = LoopOutcome(trajectory, law, run.completed, float(run.t[-1]),
                              float(error[-1]), float(error.max()),
                              float(np.abs(run.states[:, 4]).max()), run.message,
                              run.t, run.states[:, 4], error)
        out.append(outcome)
        if progress is not None:
            progress(outcome)
    return out


def closed_loop_figure(outcomes: list[LoopOutcome], references: list[LoopOutcome], title: str,
                       own: list[LoopOutcome] | None = None):
    """Tracking error and swing vs time per scenario: the paper's controller on the plant
    (solid) and on the printed model (dashed, the paper's closed loop); with ``own``, the
    robot's own controller on the plant in a column of its own."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = 2 if own is not None else 1
    fig, axes = plt.subplots(2, columns, figsize=(10 if columns == 1 else 14, 7), sharex=True,
                             sharey="row", constrained_layout=True, squeeze=False)
    for i, (mine, paper) in enumerate(zip(outcomes, references)):
        label = f"{mine.trajectory} / {mine.law}"
        if not mine.completed:
            label += f" (stops at {mine.t_end:.2f} s)"
        axes[0, 0].semilogy(mine.t, mine.error + 1e-12, color=f"C{i}", lw=1.2, label=label)
        axes[0, 0].semilogy(paper.t, paper.error + 1e-12, color=f"C{i}", lw=0.8, ls="--")
        axes[1, 0].plot(mine.t, mine.alpha, color=f"C{i}", lw=1.2)
        axes[1, 0].plot(paper.t, paper.alpha, color=f"C{i}", lw=0.8, ls="--")
        if own is not None:
            o = own[i]
            label = f"{o.trajectory} / {o.law}" + ("" if o.completed
                                                    else f" (stops at {o.t_end:.2f} s)")
            axes[0, 1].semilogy(o.t, o.error + 1e-12, color=f"C{i}", lw=1.2, label=label)
            axes[1, 1].plot(o.t, o.alpha, color=f"C{i}", lw=1.2)
    axes[0, 0].set(ylabel="tracking error [m]",
                   title=f"the paper's controller on {title}" + "\n(solid; dashed: on the "
                         "printed model, the paper's closed loop)")
    if own is not None:
        axes[0, 1].set(title=f"its own controller on {title}\n(the default output, "
                             "docs/outputs.md)")
        axes[0, 1].legend(fontsize=8, loc="lower left")
    axes[0, 0].set_ylim(bottom=1e-7)
    for ax in axes[1]:
        ax.set(xlabel="t [s]")
    axes[1, 0].set(ylabel="alpha [rad]")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    return fig

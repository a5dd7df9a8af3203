"""The paper's controller on a derived plant: the closed loop when the robot's equations of
motion are not the ones the controller was built from.

The controller is the printed model's (``MKModel``, the paper's parameters); the plant is any
model of the interface. CVODES integrates the continuous loop (``integrate_cvodes`` with
``plant_model``) on the paper's five scenarios (Figs. 3-7).
"""
from __future__ import annotations

from dataclasses import dataclass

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

    def as_json(self) -> dict:
        return dict(self.__dict__)


def controller_on_plant(plant, scenarios=PAPER_SCENARIOS, controller: RobotParams | None = None,
                        reltol: float = 1e-10, abstol: float = 1e-12, progress=None
                        ) -> list[LoopOutcome]:
    """The printed model's controller (for ``controller``, default the paper's parameters) on
    ``plant``, per scenario; ``progress(outcome)`` after each run."""
    from mkrobot.simulation.adaptive import integrate_cvodes
    from mkrobot.simulation.simulate import SimulationOptions

    out = []
    for trajectory, law in scenarios:
        options = SimulationOptions(trajectory=trajectory, law=law,
                                    eps=ORIGINAL if law == "original" else Damping())
        run = integrate_cvodes(options, reltol=reltol, abstol=abstol, params=controller,
                               plant_model=plant)
        error = run.error
        outcome = LoopOutcome(trajectory, law, run.completed, float(run.t[-1]),
                              float(error[-1]), float(error.max()),
                              float(np.abs(run.states[:, 4]).max()), run.message)
        out.append(outcome)
        if progress is not None:
            progress(outcome)
    return out

"""Numbers that describe a run (the paper's claims), and Markdown tables of them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mkrobot.params import RobotParams
from mkrobot.simulation.simulate import SimulationResult
from mkrobot.control.trajectories import get_trajectory


def heading(states: np.ndarray, params: RobotParams = RobotParams()) -> np.ndarray:
    """theta [rad] per row."""
    return params.R / (2 * params.d) * (states[:, 3] - states[:, 2])


def wheel_rates(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel rotation against the ground, ``R (phi_i' + alpha') = 2 eta_i + eta3`` [m/s].

    phi is measured against the swinging body, so its own sign changes include the swing.
    """
    return 2 * states[:, 5] + states[:, 7], 2 * states[:, 6] + states[:, 7]


def sign_changes(values: np.ndarray, floor: float = 1e-6) -> int:
    """How often ``values`` changes sign, ignoring magnitudes below ``floor``."""
    signs = np.sign(values[np.abs(values) > floor])
    return int(np.count_nonzero(np.diff(signs)))


@dataclass(frozen=True)
class RunMetrics:
    """Scenario figures: errors [m], torques [N m], swing [rad], speed [m/s], heading [rad]."""

    label: str
    completed: bool
    t_end: float
    final_error: float
    max_error: float
    max_abs_u: float
    max_abs_alpha: float
    min_abs_eta123: float
    wheel_reversals: tuple[int, int]
    direction_reversals: int
    theta_change: float
    theta_travel: float
    failure: str | None

    @classmethod
    def of(cls, label: str, result: SimulationResult) -> "RunMetrics":
        th = result.theta
        return cls(label, result.completed, float(result.t[-1]), float(result.error[-1]),
                   float(result.error.max()), float(np.abs(result.u).max()),
                   float(np.abs(result.states[:, 4]).max()),
                   float(np.abs(result.states[:, 5:8].sum(axis=1)).min()),
                   tuple(sign_changes(wheel_rate) for wheel_rate in wheel_rates(result.states)),
                   sign_changes(result.states[:, 5:8].sum(axis=1)),
                   float(th[-1] - th[0]), float(np.abs(np.diff(th)).sum()), result.failure)


COLUMNS = ("scenario", "completed", "t_end [s]", "final error [m]", "max error [m]",
           "max abs u [N m]", "max abs alpha [rad]", "min abs eta123 [m/s]",
           "wheel reversals (ground rotation, wheel 1, 2)",
           "direction reversals (sign changes of eta123)", "theta change [rad]", "theta travel [rad]")


def metrics_table(rows: list[RunMetrics]) -> str:
    """A Markdown table of the metrics, one row per run."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for m in rows:
        cells = [m.label, "yes" if m.completed else f"no: {m.failure}", f"{m.t_end:.3f}",
                 f"{m.final_error:.3g}", f"{m.max_error:.3g}", f"{m.max_abs_u:.3g}",
                 f"{m.max_abs_alpha:.3g}", f"{m.min_abs_eta123:.3g}",
                 f"{m.wheel_reversals[0]}, {m.wheel_reversals[1]}", f"{m.direction_reversals}",
                 f"{m.theta_change:.3f}",
                 f"{m.theta_travel:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def scenario_label(result: SimulationResult) -> str:
    """``trajectory / law (precision, integrator)``."""
    o = result.options
    mode = "RK4" if o.sample_time is None else f"ZOH {o.sample_time * 1e3:g} ms"
    eps = "" if o.law == "original" else f", eps {o.damping[0]:g}"
    return f"{get_trajectory(o.trajectory).name} / {o.law} ({o.precision}, {mode}{eps})"

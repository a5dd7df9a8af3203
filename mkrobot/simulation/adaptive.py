"""The closed loop integrated by CasADi's CVODES (adaptive, variable order): the accurate
reference for the fixed-step RK4 loop, and a way to study loose-tolerance integration."""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.model import MKModel
from mkrobot.params import RobotParams
from mkrobot.simulation.options import resolved
from mkrobot.simulation.simulate import SimulationOptions, closed_loop_function
from mkrobot.control.trajectories import get_trajectory


@dataclass(frozen=True)
class AdaptiveResult:
    """CVODES output on the requested grid (up to where it stopped)."""

    t: np.ndarray
    states: np.ndarray
    q: np.ndarray
    ref: np.ndarray
    completed: bool
    message: str
    wall_s: float

    @property
    def error(self) -> np.ndarray:
        """Tracking error [m] per row."""
        return np.hypot(self.states[:, 0] - self.ref[:, 0], self.states[:, 1] - self.ref[:, 1])


def integrate_cvodes(options: SimulationOptions, reltol: float = 1e-10, abstol: float = 1e-12,
                     output_step: float = 0.01, params: RobotParams | None = None,
                     plant_model=None, model=None) -> AdaptiveResult:
    """Integrate the continuous closed loop (controller as an expression of t) with CVODES.

    The controller is ``model``, or the printed model of ``params``, with the options'
    output (its default when None); the plant is the same model, or ``plant_model`` when
    given (any model of the interface, e.g. one derived from a description). Output every
    ``output_step``. When CVODES fails over the horizon, ``completed`` is False with its
    message, and the rows are those of a restart per output interval (kept up to where that
    fails too).
    """
    if options.sample_time is not None:
        raise ValueError("CVODES integrates the continuous loop: no sample time")
    model = model if model is not None else MKModel(params or RobotParams())
    options = resolved(options, model)
    output = options.tracked
    loop = closed_loop_function(model, options.law, output=output)
    n = 9 + len(output.state_names)
    t, z = ca.SX.sym("t"), ca.SX.sym("z", n)
    ref = get_trajectory(options.trajectory).reference_expression(t)
    sdot, cdot, u = loop(z[:8], z[8:], ref, ca.DM(options.gains.as_tuple()),
                         ca.DM(options.damping))
    if plant_model is not None:
        sdot = plant_model.dynamics(z[:8], u)
    ode = ca.vertcat(sdot, cdot)
    grid = np.arange(0.0, options.t_end + output_step / 2, output_step)
    integ = ca.integrator("closed_loop", "cvodes", {"t": t, "x": z, "ode": ode}, 0.0, grid[1:],
                          {"reltol": reltol, "abstol": abstol, "max_num_steps": 100000,
                           "disable_internal_warnings": True})
    z0 = np.r_[options.start, options.q0]
    if output.state_names:
        start = ca.Function("start", [s := ca.SX.sym("s", 8)], [output.initial_state(s, model)])
        z0 = np.r_[z0, np.array(start(options.start)).ravel()]
    start = time.perf_counter()
    try:
        out = np.array(integ(x0=z0)["xf"]).T
        completed, message, rows = True, "", np.vstack([z0, out])
    except RuntimeError as exc:
        text = str(exc).strip().splitlines()[-1]
        completed = False
        message = text[text.find("CVode returned"):][:120] if "CVode returned" in text else text[:120]
        rows = _stepwise(integ, z0, grid, reltol, abstol, t, z, ode)
    wall = time.perf_counter() - start
    finite = np.all(np.isfinite(rows), axis=1)
    rows = rows[: int(np.argmin(finite)) if not finite.all() else len(rows)]
    times = grid[: len(rows)]
    ref_rows = get_trajectory(options.trajectory).sample(times)
    return AdaptiveResult(times, rows[:, :8], rows[:, 8], ref_rows,
                          completed and len(rows) == len(grid), message, wall)


def _stepwise(integ, z0, grid, reltol, abstol, t, z, ode) -> np.ndarray:
    """Integrate interval by interval, to keep the part before a failure."""
    rows = [z0]
    for a, b in zip(grid[:-1], grid[1:]):
        step = ca.integrator("interval", "cvodes", {"t": t, "x": z, "ode": ode}, a, [b],
                             {"reltol": reltol, "abstol": abstol, "max_num_steps": 100000,
                              "disable_internal_warnings": True})
        try:
            rows.append(np.array(step(x0=rows[-1])["xf"]).ravel())
        except RuntimeError:
            break
    return np.array(rows)

"""An experiment worth logging: a path whose log determines the base parameters best, that
the current controller tracks within the torque and swing limits.

The path is a sum of sinusoids per axis, faded in and out by a septic smoothstep (so it
starts and ends at rest at the origin, with three continuous derivatives),

    x(t) = w(t) sum_k a_k sin(2 pi f_k t + phi_k),    y(t) = w(t) sum_k b_k sin(...),

with fixed, incommensurate frequencies (:data:`FREQUENCIES`) and phases, and the amplitudes
``(a, b)`` the design's variables. It is written as degree-7 polynomial segments of
:data:`SEGMENT` seconds that interpolate the curve's value and first three derivatives at
their ends (Hermite), so the path file is C^3 by construction.

The objective is the condition number of the windowed base regressor (columns scaled to
unit length, every equation weighted alike) along the closed loop that the model's own
controller (its default design, the robust law, sampled) runs on the model itself:
``log10(cond)`` plus penalties for a run that fails, a torque above the limit, a swing
above the limit or a path leaving the workspace. SciPy's Nelder-Mead minimizes it from
equal amplitudes, for a given number of evaluations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from mkrobot.identification.base import base_parameters
from mkrobot.identification.estimate import condition_number
from mkrobot.identification.regressor import regressor_of
from mkrobot.identification.windows import WindowedEquations
from mkrobot.paths import PolynomialPath, make_path, path_toml, start_state

#: The sinusoids' frequencies of x and of y [Hz].
FREQUENCIES = ((0.035, 0.061, 0.097, 0.157), (0.043, 0.073, 0.119, 0.181))
#: Length of one polynomial segment [s].
SEGMENT = 0.5
#: The fades at both ends [s].
FADE = 3.0
#: Rows kept from the design's simulations (the regressor needs no more) [samples].
RECORD_EVERY = 10


@dataclass(frozen=True)
class DesignOptions:
    """What the experiment must respect.

    Attributes
    ----------
    duration : the path's length [s], at least ``2 FADE + 4`` (window and fades).
    torque_limit : the largest wheel torque the run may need [N m].
    swing_limit : the largest swing |alpha| [rad].
    workspace : the path stays within ``|x|, |y| <= workspace`` [m].
    error_limit : the largest tracking error of the run [m].
    sample_time : the controller's period [s].
    window : the identification's windows [s].
    evaluations : closed-loop runs the search may spend.
    """

    duration: float = 60.0
    torque_limit: float = 10.0
    swing_limit: float = 0.5
    workspace: float = 1.5
    error_limit: float = 0.1
    sample_time: float = 1e-3
    window: float = 1.0
    evaluations: int = 150

    def __post_init__(self) -> None:
        for name in ("duration", "torque_limit", "swing_limit", "workspace", "error_limit",
                     "sample_time", "window"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 \
                    or not math.isfinite(value):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")
        if self.duration < 2 * FADE + 4 * self.window:
            raise ValueError(f"duration: at least {2 * FADE + 4 * self.window:g} s (the fades "
                             f"and a few windows), got {self.duration:g}")
        if isinstance(self.evaluations, bool) or not isinstance(self.evaluations, int) \
                or self.evaluations < 1:
            raise ValueError(f"evaluations: must be a positive integer, got "
                             f"{self.evaluations!r}")


def _fade(t, T: float):
    """The septic smoothstep in and out over :data:`FADE` seconds (SX)."""
    def step(s):
        s = ca.fmin(ca.fmax(s, 0), 1)
        return s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)

    return step(t / FADE) * step((T - t) / FADE)


def _phases(count: int, axis: int) -> tuple[float, ...]:
    """Schroeder's phases (a flat sum without a large peak), shifted per axis."""
    return tuple(math.pi * k * (k + 1) / count + axis * math.pi / 2 for k in range(count))


def curve(amplitudes, duration: float):
    """``t -> (x, y)`` SX of the design's family at ``amplitudes`` (x's then y's) [m]."""
    amplitudes = [float(a) for a in amplitudes]
    half = len(amplitudes) // 2

    def xy(t):
        out = []
        for axis, values in enumerate((amplitudes[:half], amplitudes[half:])):
            phases = _phases(len(values), axis)
            total = sum(a * ca.sin(2 * math.pi * f * t + p)
                        for a, f, p in zip(values, FREQUENCIES[axis], phases))
            out.append(_fade(t, duration) * total)
        return tuple(out)

    return xy


def hermite(duration: float, left, right) -> np.ndarray:
    """The degree-7 coefficients on ``[0, duration]`` with value and first three
    derivatives ``left`` at 0 and ``right`` at ``duration`` (4 each)."""
    A = np.zeros((8, 8))
    rhs = np.concatenate([left, right])
    for order in range(4):
        for k in range(order, 8):
            falling = math.factorial(k) / math.factorial(k - order)
            A[order, k] = falling if k == order else 0.0
            A[4 + order, k] = falling * duration ** (k - order)
    return np.linalg.solve(A, rhs)


def path_of_curve(xy, duration: float, name: str = "excitation") -> PolynomialPath:
    """The Hermite segments of :data:`SEGMENT` seconds of ``xy`` (a curve at rest at both
    ends)."""
    t = ca.SX.sym("t")
    x, y = xy(t)
    rows = [ca.vertcat(x, y)]
    for _ in range(3):
        rows.append(ca.jacobian(rows[-1], t))
    fn = ca.Function("curve", [t], [ca.vertcat(*rows)])
    count = max(1, int(round(duration / SEGMENT)))
    knots = np.linspace(0.0, duration, count + 1)
    values = np.asarray(fn.map(len(knots))(knots.reshape(1, -1))).T    # (knots, 8)
    values[[0, -1], 2:] = 0.0          # at rest: the fades' derivatives vanish there
    starts, durations, xs, ys = [], [], [], []
    for i in range(count):
        h = knots[i + 1] - knots[i]
        xs.append(hermite(h, values[i, 0::2], values[i + 1, 0::2]).tolist())
        ys.append(hermite(h, values[i, 1::2], values[i + 1, 1::2]).tolist())
        starts.append(float(knots[i]))
        durations.append(float(h))
    return make_path(name, starts, durations, xs, ys, 7)


def design_toml(candidate: Candidate, options: DesignOptions) -> str:
    """The path file (``mkrobot-path/1``, docs/paths.md) of a designed experiment, with a
    comment naming what the design found."""
    comment = (f"An identification experiment designed by mkrobot identify design: "
               f"{options.duration:g} s,\n"
               f"regressor condition number {candidate.condition:.4g} along the closed loop, "
               f"peak torque {candidate.peak_torque:.3g} N m,\n"
               f"largest swing {candidate.max_swing:.3g} rad, largest tracking error "
               f"{candidate.max_error:.3g} m.")
    return path_toml(candidate.path, comment)


@dataclass(frozen=True)
class Candidate:
    """One path and what its closed loop did.

    Attributes
    ----------
    amplitudes : the design's variables [m].
    path : the path.
    condition : the scaled base regressor's condition number along the run (inf: failed).
    peak_torque, max_swing, max_error, extent : of the run [N m, rad, m] and the path [m].
    completed : whether the run completed.
    objective : what the search minimizes.
    """

    amplitudes: tuple[float, ...]
    path: PolynomialPath
    condition: float
    peak_torque: float
    max_swing: float
    max_error: float
    extent: float
    completed: bool
    objective: float

    @property
    def feasible(self) -> bool:
        return self.completed and math.isfinite(self.condition) and self.objective < 1e3


class ExperimentDesign:
    """The search of the module docstring for one model."""

    def __init__(self, model, options: DesignOptions = DesignOptions()):
        from mkrobot.outputs.design import default_design

        self.model, self.options = model, options
        self.regressor = regressor_of(model)
        self.base = base_parameters(self.regressor)
        self.design = default_design(model)

    def evaluate(self, amplitudes) -> Candidate:
        """Build, run and score one path."""
        from mkrobot.simulation.options import SimulationOptions
        from mkrobot.simulation.simulate import simulate

        o = self.options
        path = path_of_curve(curve(amplitudes, o.duration), o.duration)
        extent = float(np.max(np.abs(path.sample(np.linspace(0, o.duration, 2001))[:, :2])))
        run = SimulationOptions(
            trajectory=path, law="robust", t_end=o.duration,
            sample_time=o.sample_time, initial_state=start_state(path, self.model),
            output=self.design.output, gains=self.design.gains,
            error_limit=10 * o.error_limit, record_every=RECORD_EVERY, metrics_after=0.0)
        result = simulate(run, model=self.model)
        outcome = result.outcome
        condition = float("inf")
        if outcome.completed and len(result.t) > 2:
            s = result.states
            rows = WindowedEquations(self.regressor, result.t, s[:, 4], s[:, 5:8], result.u,
                                     o.window).rows(None)
            condition = condition_number(self.base.columns(rows.regressor))
        penalty = 0.0
        for value, limit in ((outcome.peak_torque, o.torque_limit),
                             (outcome.max_abs_alpha, o.swing_limit),
                             (outcome.max_error, o.error_limit), (extent, o.workspace)):
            penalty += 20.0 * max(0.0, value / limit - 1.0)
        objective = (math.log10(condition) if math.isfinite(condition) else 1e3) + penalty
        if not outcome.completed:
            objective = 1e3 + (o.duration - outcome.t_end)
        return Candidate(tuple(float(a) for a in amplitudes), path, condition,
                         outcome.peak_torque, outcome.max_abs_alpha, outcome.max_error, extent,
                         outcome.completed, objective)

    def start(self) -> np.ndarray:
        """Equal amplitudes that keep the path within half the workspace."""
        count = sum(len(f) for f in FREQUENCIES)
        return np.full(count, self.options.workspace / 2 / len(FREQUENCIES[0]))

    def search(self, on_evaluation=None) -> tuple[Candidate, Candidate]:
        """``(start, best)``: the search's first and best candidates (``on_evaluation(n)``
        after each run)."""
        seen: list[Candidate] = []

        def objective(a):
            candidate = self.evaluate(a)
            seen.append(candidate)
            if on_evaluation is not None:
                on_evaluation(len(seen))
            return candidate.objective

        x0 = self.start()
        minimize(objective, x0, method="Nelder-Mead",
                 options={"maxfev": self.options.evaluations, "xatol": 1e-4, "fatol": 1e-5,
                          "initial_simplex": _simplex(x0)})
        first = seen[0]
        best = min(seen, key=lambda c: c.objective)
        return first, best


def _simplex(x0: np.ndarray) -> np.ndarray:
    """Nelder-Mead's first simplex: each amplitude in turn 50 % larger."""
    rows = [x0]
    for i in range(len(x0)):
        x = x0.copy()
        x[i] *= 1.5
        rows.append(x)
    return np.array(rows)


__all__ = [
    "FREQUENCIES",
    "Candidate",
    "DesignOptions",
    "ExperimentDesign",
    "curve",
    "design_toml",
    "hermite",
    "path_of_curve",
]

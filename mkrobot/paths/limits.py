"""What a path asks of the robot, segment by segment.

Speed and acceleration are the reference's own, exact: the peak of ``|r^(n)(tau)|`` over a
segment is at an end or at a real root of the derivative of the polynomial
``|r^(n)|^2`` (numpy's ``polyroots``). Torque and swing are *predicted* by the inverse of the
decoupled dynamics along the reference: the robot's own controller (the model's default
output and gains, the robust law, sampled at 1 kHz with the torque held) run on its own model
in the C loop from the path's start state (:func:`mkrobot.paths.start.start_state`), with no initial error; the torque it applies
and the swing it shows are what exact tracking of the reference needs (up to the robust law's
damping where ``det D`` passes near 0, at the stops).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from mkrobot.paths.polynomial import PolynomialPath, derivative_coefficients

#: The names of the limits, in the order of :meth:`Limits.as_tuple`.
LIMIT_NAMES = ("speed", "acceleration", "torque", "swing")
#: Units of each limit.
LIMIT_UNITS = {"speed": "m/s", "acceleration": "m/s^2", "torque": "N m", "swing": "rad"}
#: Seconds the prediction runs beyond the end of an open path (the robot settling at rest).
SETTLE = 1.0
#: The prediction's sample time and RK4 step [s]: the controller at 1 kHz with the torque
#: held, as on the MCU (examples/firmware).
STEP = 1e-3
#: The most rows a prediction keeps (every k-th beyond; the C loop's peak torque and swing
#: cover every step, the per-segment peaks the rows kept).
MAX_ROWS = 200_000


@dataclass(frozen=True)
class Limits:
    """What a path must stay within (None: not limited).

    Attributes
    ----------
    speed : |r'| [m/s] of the reference (the tracked point).
    acceleration : |r''| [m/s^2] of the reference.
    torque : |u_i| [N m] of each wheel, predicted; needs a model.
    swing : |alpha| [rad] of the body, predicted; needs a model.
    """

    speed: float | None = 0.3
    acceleration: float | None = 0.5
    torque: float | None = None
    swing: float | None = 0.4

    def __post_init__(self):
        for name in LIMIT_NAMES:
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float))
                                          and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")

    def as_tuple(self) -> tuple:
        return tuple(getattr(self, name) for name in LIMIT_NAMES)

    def kinematic(self) -> "Limits":
        """These limits without the predicted ones (for planning without a model)."""
        return dataclasses.replace(self, torque=None, swing=None)


def _peak(coefficients: np.ndarray, duration: float) -> float:
    """max over [0, duration] of ``|(px, py)(tau)|`` for ascending ``coefficients`` (2, k)."""
    square = P.polyadd(P.polymul(coefficients[0], coefficients[0]),
                       P.polymul(coefficients[1], coefficients[1]))
    candidates = [0.0, duration]
    slope = P.polyder(square)
    if np.any(slope != 0):
        roots = P.polyroots(P.polytrim(slope, 0.0)) if np.count_nonzero(slope) > 1 else []
        candidates += [r.real for r in np.atleast_1d(roots)
                       if abs(r.imag) <= 1e-9 * max(1.0, abs(r)) and 0 < r.real < duration]
    return float(math.sqrt(max(0.0, max(P.polyval(candidates, square)))))


def kinematic_peaks(path: PolynomialPath, order: int) -> np.ndarray:
    """The peak of ``|r^(order)|`` over each segment (exact to rounding), shape
    ``(segments,)``."""
    both = np.stack([np.asarray(path.x), np.asarray(path.y)])
    table = derivative_coefficients(both, order)
    return np.array([_peak(table[:, i], path.durations[i]) for i in range(path.segments)])


@dataclass(frozen=True)
class Prediction:
    """The robot's own controller along a path: per segment the peak torque [N m] and
    swing [rad], and whether (and where) the run failed."""

    torque: np.ndarray
    swing: np.ndarray
    completed: bool
    failure: str | None = None
    failed_segment: int | None = None


def predict(path: PolynomialPath, model) -> Prediction:
    """Torque and swing per segment, predicted by the robot's own controller on its own model
    (see the module's docstring). A periodic path runs two laps and keeps the second."""
    from mkrobot.simulation.options import SimulationOptions
    from mkrobot.simulation.simulate import simulate

    laps = 2 if path.periodic else 1
    t_end = math.ceil((laps * path.duration + (0 if path.periodic else SETTLE)) / STEP) * STEP
    steps = round(t_end / STEP)
    options = SimulationOptions(trajectory=path, law="robust", t_end=t_end, step=STEP,
                                sample_time=STEP, metrics_after=0.0, error_limit=1e3,
                                record_every=max(1, steps // MAX_ROWS))
    result = simulate(options, model=model)
    t = result.t
    keep = t >= path.duration if path.periodic else np.ones(t.size, dtype=bool)
    segment = path.locate(t)[0]
    torque = np.zeros(path.segments)
    swing = np.zeros(path.segments)
    u = np.max(np.abs(result.u), axis=1)
    alpha = np.abs(result.states[:, 4])
    np.maximum.at(torque, segment[keep], u[keep])
    np.maximum.at(swing, segment[keep], alpha[keep])
    failed = None
    if not result.completed:
        failed = int(path.locate(np.array([result.outcome.t_end]))[0][0])
    return Prediction(torque, swing, result.completed, result.failure, failed)


__all__ = ["Limits", "LIMIT_NAMES", "LIMIT_UNITS", "Prediction", "kinematic_peaks", "predict"]

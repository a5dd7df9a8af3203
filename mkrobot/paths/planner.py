"""Plan a path: the spline through waypoints, its times scaled into the limits.

Without times, the first guess moves through each section (the stretch between two stops) as
one rest-to-rest move of degree 7 along its chords, as fast as the speed and acceleration
limits allow it; then, repeatedly, the spline is fitted (:mod:`mkrobot.paths.spline`),
each segment's demands measured against the limits (:mod:`mkrobot.paths.limits`: speed and
acceleration exact, torque and swing predicted by the robot's own controller), and every
stretch between two stops (a *section*, or the whole loop) that breaks one is slowed down
uniformly by the factor that brings its worst segment within: a uniform time scaling by
``s`` divides the speed by ``s`` and the acceleration by ``s^2`` exactly (the spline's
conditions scale with it), and the torque and swing, which follow the acceleration, about
as ``s^2``; 2 % more, and again until none breaks one. Given times are kept: a path that
breaks a limit with them is refused, naming the first segment and the limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.polynomial import Polynomial

from mkrobot.paths.limits import LIMIT_NAMES, LIMIT_UNITS, Limits, kinematic_peaks, predict
from mkrobot.paths.polynomial import PathError, PolynomialPath
from mkrobot.paths.spline import PEAK_ACCELERATION, PEAK_SPEED, SIGMA, fit, sections
from mkrobot.paths.waypoints import Waypoints

#: Rounds of fitting and stretching before a request is refused.
MAX_ROUNDS = 40
#: How much more than the factor a breaking segment is stretched.
MARGIN = 1.02
#: How far the scaled times may stretch the first guess before a request is refused.
MAX_STRETCH = 1000.0
#: The scaling exponent of each limit: a segment stretched by s divides it by s^power.
POWER = {"speed": 1, "acceleration": 2, "torque": 2, "swing": 2}


class InfeasibleError(PathError):
    """A path that cannot be planned within the limits; one line naming the first segment
    and the limit it breaks."""


@dataclass(frozen=True)
class Plan:
    """A planned path and what it asks of the robot.

    Attributes
    ----------
    path : the reference.
    peaks : per limit name, the peak of each segment (torque and swing only with a model).
    rounds : fitting rounds it took.
    """

    path: PolynomialPath
    peaks: dict
    rounds: int

    def peak(self, name: str) -> float:
        """The largest value of ``name`` over the path."""
        return float(np.max(self.peaks[name]))

    def binding(self, limits: Limits) -> str:
        """The limit the path comes closest to (its value over the limit is largest)."""
        ratios = {n: self.peak(n) / getattr(limits, n) for n in self.peaks
                  if getattr(limits, n) is not None}
        return max(ratios, key=ratios.get)


def measure(path: PolynomialPath, limits: Limits, model=None) -> tuple[dict, object]:
    """Per limit, each segment's peak; and the prediction (None without a model or without
    a torque or swing limit)."""
    peaks = {"speed": kinematic_peaks(path, 1), "acceleration": kinematic_peaks(path, 2)}
    prediction = None
    if model is not None and (limits.torque is not None or limits.swing is not None):
        prediction = predict(path, model)
        peaks["torque"], peaks["swing"] = prediction.torque, prediction.swing
    return peaks, prediction


def _violations(peaks: dict, limits: Limits) -> np.ndarray:
    """Per segment, the stretch factor that each limit asks for (1 where none is broken)."""
    factors = np.ones(len(peaks["speed"]))
    for name in LIMIT_NAMES:
        limit = getattr(limits, name)
        if limit is None or name not in peaks:
            continue
        ratio = np.asarray(peaks[name]) / limit
        factors = np.maximum(factors, np.where(ratio > 1, ratio ** (1 / POWER[name]), 1.0))
    return factors


def _first_broken(peaks: dict, limits: Limits, path: PolynomialPath, waypoints: Waypoints,
                  prediction) -> str:
    """The refusal's line: the first segment that breaks a limit, and which."""
    if prediction is not None and not prediction.completed:
        i = prediction.failed_segment
        return (f"segment {_segment(i, path, waypoints)}: the robot's own controller cannot "
                f"follow it ({prediction.failure})")
    for i in range(path.segments):
        for name in LIMIT_NAMES:
            limit = getattr(limits, name)
            if limit is not None and name in peaks and peaks[name][i] > limit:
                return (f"segment {_segment(i, path, waypoints)}: {name} "
                        f"{peaks[name][i]:.4g} {LIMIT_UNITS[name]} above the limit "
                        f"{limit:g} {LIMIT_UNITS[name]}")
    raise AssertionError("no segment breaks a limit")


def _segment(i: int, path: PolynomialPath, waypoints: Waypoints) -> str:
    end = (i + 1) % waypoints.count if waypoints.closed else i + 1
    return (f"{i} (waypoint {i} to {end}, t {path.starts[i]:.4g} to "
            f"{path.starts[i] + path.durations[i]:.4g} s)")


def _move_times(along: np.ndarray, speed: float, acceleration: float) -> np.ndarray:
    """Times [s] at the distances ``along`` [m] (the last the length) of the rest-to-rest
    move ``L sigma(t / T)`` (:data:`mkrobot.paths.spline.SIGMA`), its duration the least that
    keeps its peak speed and acceleration within ``speed`` and ``acceleration``."""
    length = float(along[-1])
    duration = max(PEAK_SPEED * length / speed, math.sqrt(PEAK_ACCELERATION * length
                                                           / acceleration))
    sigma = Polynomial(SIGMA)
    fractions = []
    for share in along / length:
        roots = (sigma - min(share, 1.0)).roots()
        real = [r.real for r in roots if abs(r.imag) < 1e-9 and -1e-9 <= r.real <= 1 + 1e-9]
        fractions.append(min(max(min(real), 0.0), 1.0))
    return duration * np.array(fractions)


def first_times(waypoints: Waypoints, speed: float, acceleration: float | None = None
                ) -> np.ndarray:
    """The first guess of the times [s]: along each section's chords, the rest-to-rest move
    of degree 7 that keeps within ``speed`` [m/s] and ``acceleration`` [m/s^2] (default: no
    acceleration limit of its own, ``speed`` per second); around a closed loop, ``speed``
    throughout."""
    x, y = np.asarray(waypoints.x), np.asarray(waypoints.y)
    if waypoints.closed:
        x, y = np.append(x, x[0]), np.append(y, y[0])
        return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)) / speed)])
    acceleration = acceleration if acceleration is not None else speed
    times = [0.0]
    for first, last in sections(waypoints):
        along = np.cumsum(np.hypot(np.diff(x[first:last + 1]), np.diff(y[first:last + 1])))
        times.extend(times[-1] + _move_times(along, speed, acceleration))
    return np.array(times)


def plan(waypoints: Waypoints, limits: Limits = Limits(), model=None,
         on_round: Callable[[int, float], None] | None = None) -> Plan:
    """The path through ``waypoints`` within ``limits`` (torque and swing predicted on
    ``model``'s own controller; without a model they are not checked).

    Raises
    ------
    InfeasibleError
        Given times that break a limit, or scaled times that still break one after
        :data:`MAX_ROUNDS` rounds or a stretch of :data:`MAX_STRETCH`: one line naming the
        first segment and the limit.
    """
    if model is None:
        limits = limits.kinematic()
    if waypoints.times is not None:
        path = fit(waypoints, np.asarray(waypoints.times))
        peaks, prediction = measure(path, limits, model)
        if np.any(_violations(peaks, limits) > 1) or (prediction and not prediction.completed):
            raise InfeasibleError(f"{waypoints.name}: the given times break a limit: "
                                  + _first_broken(peaks, limits, path, waypoints, prediction))
        return Plan(path, peaks, 1)
    speed = limits.speed if limits.speed is not None else 1.0
    durations = np.diff(first_times(waypoints, speed, limits.acceleration))
    first = durations.copy()
    section = np.concatenate([np.full(last - start, k)
                              for k, (start, last) in enumerate(sections(waypoints))])
    for rounds in range(1, MAX_ROUNDS + 1):
        path = fit(waypoints, np.concatenate([[0.0], np.cumsum(durations)]))
        peaks, prediction = measure(path, limits, model)
        factors = _violations(peaks, limits)
        if prediction is not None and not prediction.completed:
            factors[prediction.failed_segment] = max(factors[prediction.failed_segment], 2.0)
        if on_round:
            on_round(rounds, float(path.duration))
        if np.all(factors <= 1):
            return Plan(path, peaks, rounds)
        worst = np.ones(section.max() + 1)
        np.maximum.at(worst, section, factors)
        stretch = np.where(worst > 1, worst * MARGIN, 1.0)[section]
        if np.any(durations * stretch > MAX_STRETCH * first):
            break
        durations = durations * stretch
    raise InfeasibleError(f"{waypoints.name}: no time scaling within {MAX_ROUNDS} rounds "
                          f"meets the limits: "
                          + _first_broken(peaks, limits, path, waypoints, prediction))


__all__ = ["InfeasibleError", "Plan", "plan", "measure", "first_times", "MAX_ROUNDS"]

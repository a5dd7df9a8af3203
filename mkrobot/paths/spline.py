"""The spline through waypoints at given times (SciPy's ``make_interp_spline``, degree 9).

Between two stops (or over a closed loop) the reference is SciPy's interpolating spline of
degree 9 (``k = 9``), with eight derivatives continuous at every interior waypoint. At a stop
it takes four conditions a side (``bc_type``): velocity, acceleration and jerk 0, and the
fourth derivative along the stop's direction of travel, ``840 L / T^4`` times its unit
vector (``L``, ``T``: the section's length along its chords and its duration): the fourth
derivative at the ends of ``L sigma(t / T)``, the rest-to-rest move of degree 7 with the
least snap, so that a section whose times follow that move (the planner's first guess) is
that move where its points lie on a line. Near a
stop the velocity is ``r4 tau^3 / 6`` (``r4`` the fourth derivative there), so the robot
arrives and leaves along that direction: its heading is continuous through the stop (a
differential drive cannot turn on the spot under dynamic linearization, whose ``det D``
vanishes at rest). The direction is the bisector of the chords into and out of the stop when
they are less than 90 degrees apart, else the chord in, reversed on the way out (the robot
backs out along the line it came in on). A closed loop is periodic (``bc_type="periodic"``).

Of all interpolants with the same end conditions, the spline of degree ``2 m - 1 = 9`` has the
least ``integral |r5(t)|^2 dt`` (the extremal property of odd-degree interpolating splines,
m = 5), so the result is the smoothest curve in that sense that gives the controller its
three continuous derivatives and the stops their rest and heading. Each piece's Taylor
coefficients at its start are the power-basis coefficients a PATH.toml stores.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import make_interp_spline

from mkrobot.paths.polynomial import PolynomialPath, make_path
from mkrobot.paths.waypoints import Waypoints

#: The degree of a planned path's segments.
DEGREE = 9
#: The rest-to-rest move of degree 7 over a length L in a time T (the least snap):
#: ``L sigma(t / T)``, ascending coefficients of sigma; its fourth derivative at the start,
#: ``SNAP L / T^4``; its peak speed and acceleration, ``PEAK_SPEED L / T`` and
#: ``PEAK_ACCELERATION L / T^2``.
SIGMA = (0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0)
SNAP = 840.0
PEAK_SPEED = 35.0 / 16.0
PEAK_ACCELERATION = 84.0 * 5.0**0.5 / 25.0


def sections(waypoints: Waypoints) -> list[tuple[int, int]]:
    """``(first, last)`` waypoint index of each stretch between two stops (an open path),
    or the one loop ``(0, count)`` of a closed path (index ``count`` is the first again)."""
    if waypoints.closed:
        return [(0, waypoints.count)]
    stops = [i for i, s in enumerate(waypoints.stops) if s]
    return list(zip(stops[:-1], stops[1:]))


def _unit(dx: float, dy: float) -> np.ndarray:
    return np.array([dx, dy]) / float(np.hypot(dx, dy))


def stop_directions(x: np.ndarray, y: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
    """The unit directions of travel arriving at and leaving stop ``i`` (see the module)."""
    into = _unit(x[i] - x[i - 1], y[i] - y[i - 1]) if i > 0 else None
    out = _unit(x[i + 1] - x[i], y[i + 1] - y[i]) if i + 1 < len(x) else None
    if into is None:
        return out, out
    if out is None:
        return into, into
    if float(into @ out) > 0:
        both = _unit(*(into + out))
        return both, both
    return into, -into


def _rest(snap: float = 0.0) -> list:
    return [(1, 0.0), (2, 0.0), (3, 0.0), (4, snap)]


def _section(times, x, y, first: int, last: int):
    """The x and y splines of the section from stop ``first`` to ``last`` (see the module)."""
    span = slice(first, last + 1)
    length = float(np.sum(np.hypot(np.diff(x[span]), np.diff(y[span]))))
    snap = SNAP * length / (times[last] - times[first])**4
    start, end = stop_directions(x, y, first)[1], stop_directions(x, y, last)[0]
    return [make_interp_spline(times[span], v[span], k=DEGREE,
                               bc_type=(_rest(snap * start[axis]), _rest(-snap * end[axis])))
            for axis, v in enumerate((x, y))]


def _pieces(times: np.ndarray, combination) -> np.ndarray:
    """Ascending coefficients ``(len(times) - 1, DEGREE + 1)`` of a spline's pieces: the
    Taylor coefficients ``s^(k)(t_i) / k!`` at each piece's left end, where ``BSpline``
    evaluates the piece to its right (``PPoly.from_spline`` goes through FITPACK, which
    stops at degree 5)."""
    left = times[:-1]
    return np.column_stack([combination(left, k) / math.factorial(k)
                            for k in range(DEGREE + 1)])


def fit(waypoints: Waypoints, times: np.ndarray, name: str | None = None) -> PolynomialPath:
    """The reference through ``waypoints`` at ``times`` [s] (one per point, and the lap's
    end for a closed path), as a :class:`PolynomialPath` of degree 9."""
    times = np.asarray(times, dtype=float)
    x, y = np.asarray(waypoints.x), np.asarray(waypoints.y)
    if waypoints.closed:
        x, y = np.append(x, x[0]), np.append(y, y[0])
    cx, cy = [], []
    for first, last in sections(waypoints):
        t = times[first:last + 1]
        if waypoints.closed:
            splines = [make_interp_spline(t, v, k=DEGREE, bc_type="periodic") for v in (x, y)]
        else:
            splines = _section(times, x, y, first, last)
        parts = [lambda at, k, s=s: s(at, nu=k) for s in splines]
        cx.append(_pieces(t, parts[0]))
        cy.append(_pieces(t, parts[1]))
    return make_path(name or waypoints.name, times[:-1], np.diff(times), np.concatenate(cx),
                     np.concatenate(cy), DEGREE, periodic=waypoints.closed)


__all__ = ["DEGREE", "fit", "sections", "stop_directions"]

"""A piecewise-polynomial reference: the content of a PATH.toml, as a :class:`Trajectory`.

Segment ``i`` covers ``[start_i, start_i + duration_i)`` [s] and gives
``x(t) = sum_k x_k tau^k``, ``y(t) = sum_k y_k tau^k`` with ``tau = t - start_i`` [s] and
``x_k, y_k`` in m/s^k. Before the first segment the reference holds the first point at rest
(every derivative 0), beyond the last the last point; a *periodic* path instead repeats
from 0 on, ``t`` taken modulo its duration. :meth:`PolynomialPath.sample` evaluates the polynomials in
numpy (exact to rounding); :meth:`PolynomialPath.reference_expression` is the same in CasADi.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable  # noqa: F401  (Trajectory's field annotations, read by pdoc here)

import casadi as ca
import numpy as np

from mkrobot.control.trajectories import Trajectory

#: The derivatives a reference carries: the value and three.
DERIVATIVES = 4


class PathError(ValueError):
    """A path (or its file) that breaks a rule; the message names the key or segment."""


def derivative_coefficients(coefficients: np.ndarray, order: int) -> np.ndarray:
    """Ascending coefficients of the ``order``-th derivative of each row's polynomial.

    Parameters
    ----------
    coefficients : array ``(..., degree + 1)``, ascending powers of tau.
    order : derivatives taken.

    Returns
    -------
    numpy.ndarray
        Same shape; the top ``order`` entries are 0.
    """
    c = np.array(coefficients, dtype=float)
    for _ in range(order):
        k = np.arange(1, c.shape[-1])
        c = np.concatenate([c[..., 1:] * k, np.zeros(c.shape[:-1] + (1,))], axis=-1)
    return c


def horner(coefficients: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``sum_k c[..., k] tau^k`` row by row (``coefficients`` ``(n, degree + 1)``, ``tau``
    ``(n,)``)."""
    out = np.zeros_like(tau, dtype=float)
    for k in range(coefficients.shape[-1] - 1, -1, -1):
        out = out * tau + coefficients[..., k]
    return out


@dataclass(frozen=True, eq=False)
class PolynomialPath(Trajectory):
    """A reference made of polynomial segments (see the module's docstring).

    Attributes
    ----------
    starts : each segment's start [s]; the first 0, each the previous start + duration.
    durations : each segment's duration [s], > 0.
    x, y : each segment's ascending coefficients, ``degree + 1`` of them [m/s^k].
    degree : the degree of every segment's polynomials.
    periodic : the path repeats (t modulo :attr:`duration`) instead of holding its last point.
    """

    starts: tuple[float, ...] = ()
    durations: tuple[float, ...] = ()
    x: tuple[tuple[float, ...], ...] = ()
    y: tuple[tuple[float, ...], ...] = ()
    degree: int = 0
    periodic: bool = False

    def _key(self):
        return (self.name, self.starts, self.durations, self.x, self.y, self.degree,
                self.periodic)

    def __eq__(self, other):
        return isinstance(other, PolynomialPath) and self._key() == other._key()

    def __hash__(self):
        return hash(("path",) + self._key())

    @property
    def segments(self) -> int:
        """The number of segments."""
        return len(self.starts)

    @property
    def duration(self) -> float:
        """The end of the last segment [s]."""
        return self.starts[-1] + self.durations[-1]

    @cached_property
    def _tables(self) -> np.ndarray:
        """``(DERIVATIVES, 2, segments, degree + 1)``: each derivative's coefficients."""
        both = np.stack([np.array(self.x, dtype=float), np.array(self.y, dtype=float)])
        return np.stack([derivative_coefficients(both, n) for n in range(DERIVATIVES)])

    def point(self, segment: int, tau: float) -> tuple[float, float]:
        """``(x, y)`` [m] of ``segment`` at local time ``tau`` [s]."""
        c = self._tables[0, :, segment]
        return (float(horner(c[0:1], np.array([tau]))[0]),
                float(horner(c[1:2], np.array([tau]))[0]))

    def locate(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(segment, tau, moving)`` at each time: the segment that gives it, the local
        time [s], and False where the reference holds a point at rest."""
        t = np.asarray(times, dtype=float)
        if self.periodic:
            t = np.where(t >= 0, np.mod(t, self.duration), t)
        starts = np.asarray(self.starts)
        seg = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, self.segments - 1)
        tau = t - starts[seg]
        before, after = t < 0, t >= self.duration
        tau = np.where(before, 0.0, np.where(after, np.asarray(self.durations)[seg], tau))
        return seg, tau, ~(before | after)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """``ref`` at each time, shape ``(len(times), 8)`` (numpy, exact to rounding)."""
        seg, tau, moving = self.locate(np.ravel(times))
        out = np.empty((tau.size, 2 * DERIVATIVES))
        for n in range(DERIVATIVES):
            for axis in range(2):
                value = horner(self._tables[n, axis][seg], tau)
                out[:, 2 * n + axis] = value if n == 0 else np.where(moving, value, 0.0)
        return out

    def _piecewise(self, t: ca.SX, n: int, axis: int) -> ca.SX:
        table = self._tables[n, axis]
        end = self.segments - 1
        hold = 0.0 if n else float(horner(table[end:end + 1], np.array([self.durations[end]]))[0])
        expr = ca.SX(hold)
        for i in range(end, -1, -1):
            tau = t - self.starts[i]
            poly = ca.SX(0.0)
            for c in table[i][::-1]:
                poly = poly * tau + float(c)
            upper = self.starts[i + 1] if i < end else self.duration
            expr = ca.if_else(t < upper, poly, expr)
        first = 0.0 if n else float(table[0][0])
        return ca.if_else(t < 0, first, expr)

    def reference_expression(self, t: ca.SX) -> ca.SX:
        """``ref`` as SX in ``t``: the same polynomials, chosen by ``if_else``."""
        if self.periodic:
            t = ca.if_else(t >= 0, t - self.duration * ca.floor(t / self.duration), t)
        return ca.vertcat(*(self._piecewise(t, n, axis) for n in range(DERIVATIVES)
                            for axis in range(2)))

    def knots(self) -> np.ndarray:
        """Every segment boundary [s], the first 0 and the last :attr:`duration`."""
        return np.append(np.asarray(self.starts), self.duration)

    def heading_at_start(self) -> float:
        """The direction of motion leaving the first point [rad]: of the lowest derivative
        of the first segment that does not vanish (at a start from rest, the first that
        moves it)."""
        for k in range(1, self.degree + 1):
            dx, dy = self.x[0][k], self.y[0][k]
            if math.hypot(dx, dy) > 1e-12 * (1 + math.hypot(self.x[0][0], self.y[0][0])):
                return math.atan2(dy, dx)
        return 0.0


def _expression_of(path_holder: list):
    def expression(t):
        ref = path_holder[0].reference_expression(t)
        return ref[0], ref[1]
    return expression


def make_path(name: str, starts, durations, x, y, degree: int, periodic: bool = False
              ) -> PolynomialPath:
    """A :class:`PolynomialPath` (its ``expression``, the value pair, from the same
    polynomials); PathError for inconsistent shapes."""
    starts = tuple(float(s) for s in starts)
    durations = tuple(float(d) for d in durations)
    x = tuple(tuple(float(c) for c in row) for row in x)
    y = tuple(tuple(float(c) for c in row) for row in y)
    if not starts or not (len(starts) == len(durations) == len(x) == len(y)):
        raise PathError("segments: starts, durations, x and y must be as many, at least one")
    if any(len(row) != degree + 1 for row in x + y):
        raise PathError(f"segments: each x and y must have degree + 1 = {degree + 1} "
                        "coefficients")
    holder: list = []
    path = PolynomialPath(name, _expression_of(holder), starts, durations, x, y, int(degree),
                          bool(periodic))
    holder.append(path)
    return path


__all__ = ["PolynomialPath", "PathError", "make_path", "derivative_coefficients", "horner",
           "DERIVATIVES"]

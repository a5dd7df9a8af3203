"""Reference trajectories ``(x_d(t), y_d(t))`` as CasADi expressions of t [s] -> [m].

Their first three derivatives come by differentiation. A new one is a single expression:
``Trajectory.from_expression("circle", lambda t: (0.5 * ca.cos(t), 0.5 * ca.sin(t)))``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable

import casadi as ca
import numpy as np

OMEGA = math.pi / 12  # [rad/s], the paper's trajectories


@dataclass(frozen=True)
class Trajectory:
    """A named reference path; ``expression(t)`` returns the SX pair ``(x_d, y_d)``."""

    name: str
    expression: Callable[[ca.SX], tuple]

    @classmethod
    def from_expression(cls, name: str, expression: Callable[[ca.SX], tuple]) -> "Trajectory":
        """A trajectory from one callable of the SX time symbol."""
        return cls(name, expression)

    def reference_expression(self, t: ca.SX) -> ca.SX:
        """``ref = (x_d, y_d, x_d', y_d', x_d'', y_d'', x_d''', y_d''')`` as SX in ``t``."""
        x, y = self.expression(t)
        rows = [ca.vertcat(x, y)]
        for _ in range(3):
            rows.append(ca.jacobian(rows[-1], t))
        return ca.vertcat(*rows)

    def reference_function(self) -> ca.Function:
        """``t -> ref[8]`` as a CasADi Function."""
        t = ca.SX.sym("t")
        return ca.Function("reference", [t], [self.reference_expression(t)], ["t"], ["ref"])

    def sample(self, times: np.ndarray) -> np.ndarray:
        """``ref`` at each time, shape ``(len(times), 8)``."""
        times = np.asarray(times, dtype=float)
        fn = self.reference_function().map(times.size)
        return np.array(fn(times.reshape(1, -1))).T


TRAJECTORIES = MappingProxyType({
    "wide_ellipse": Trajectory("wide_ellipse", lambda t: (ca.cos(OMEGA * t) / 20, ca.sin(OMEGA * t))),
    "narrow_ellipse": Trajectory("narrow_ellipse",
                                 lambda t: (ca.cos(OMEGA * t) / 60, ca.sin(OMEGA * t))),
    "line": Trajectory("line", lambda t: (0 * t, ca.sin(OMEGA * t))),
})

#: The paper's common initial state (x, y, phi1, phi2, alpha, eta1, eta2, eta3), q = 0.
COMMON_INITIAL_STATE = (0.0, 0.0, -1.0, 1.0, 0.0, 0.05, 0.05, 0.0)
#: The line (Fig. 7) starts from rest.
RESTING_INITIAL_STATE = (0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0)


def initial_state(trajectory: "str | Trajectory") -> tuple[float, ...]:
    """The paper's initial state for ``trajectory`` (at rest for the line, else moving)."""
    name = trajectory.name if isinstance(trajectory, Trajectory) else trajectory
    return RESTING_INITIAL_STATE if name == "line" else COMMON_INITIAL_STATE


def get_trajectory(name: "str | Trajectory") -> Trajectory:
    """A built-in trajectory by name (a Trajectory passes through); ValueError naming the
    valid ones otherwise."""
    if isinstance(name, Trajectory):
        return name
    try:
        return TRAJECTORIES[name]
    except KeyError:
        raise ValueError(f"unknown trajectory {name!r} (valid: {', '.join(TRAJECTORIES)})") from None

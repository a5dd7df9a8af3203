"""Closed forms of the decoupling terms for any model, in numpy.

The functions have the signatures of ``hand_derived`` (``name(s, [q,] p)``), with ``p`` a
:class:`ModelNumbers`: the model's M, N, B and dN/deta evaluated numerically. They assume
no structure of M (``hand_derived`` uses M11 = M22, M13 = M23), only the paper's kinematics:

* ``input_map = [P M^-1 B; Q M^-1 B]^-1``;
* ``y'' = (q - P M^-1 N)(cos, sin) + eta123 theta' (-sin, cos)``, ``theta' = Q eta``;
* ``h = P M^-1 (dN/deta) M^-1 B input_map e2``: the coefficient of v2 in ``d/dt (P M^-1 N)``;
* ``D = [(cos, sin), eta123 (-sin, cos) - h (cos, sin)]``.

This is the independent side of the ``closed_form_decoupling`` check for a model other than
the paper's printed one: the check's other side differentiates y three times.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import casadi as ca
import numpy as np

from mkrobot.model import MKModel

P = np.array([1.0, 1.0, 1.0])


@dataclass(frozen=True)
class ModelNumbers:
    """A model's terms as numeric functions of one state ``s`` (8,)."""

    R: float
    d: float
    inertia_fn: ca.Function
    coriolis_fn: ca.Function
    coriolis_jacobian_fn: ca.Function
    input_matrix: np.ndarray

    @classmethod
    def of(cls, model) -> "ModelNumbers":
        alpha, eta = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
        n = model.coriolis(alpha, eta)
        return cls(model.wheel_radius, model.half_track,
                   ca.Function("M", [alpha], [model.inertia(alpha)]),
                   ca.Function("N", [alpha, eta], [n]),
                   ca.Function("dN", [alpha, eta], [ca.jacobian(n, eta)]),
                   np.array(ca.DM(model.input_matrix())))

    def inertia(self, s) -> np.ndarray:
        return np.array(self.inertia_fn(s[4]))

    def coriolis(self, s) -> np.ndarray:
        return np.array(self.coriolis_fn(s[4], s[5:8])).ravel()

    def coriolis_jacobian(self, s) -> np.ndarray:
        return np.array(self.coriolis_jacobian_fn(s[4], s[5:8]))

    def q_row(self) -> np.ndarray:
        return np.array([-1.0, 1.0, 0.0]) / self.d


def closed_form_side(model) -> tuple[ModuleType, object]:
    """``(module, p)`` for the closed-form check: ``hand_derived`` with the parameters for
    the paper's printed model (and its subclasses), else this module with the model's
    numbers."""
    if isinstance(model, MKModel):
        from mkrobot.derivation import hand_derived

        return hand_derived, model.params
    import sys

    return sys.modules[__name__], ModelNumbers.of(model)


def _theta(s, p):
    return p.R / (2 * p.d) * (s[3] - s[2])


def input_map(s, p):
    """``[P M^-1 B; Q M^-1 B]^-1``, 2x2."""
    inv_b = np.linalg.solve(p.inertia(s), p.input_matrix)
    return np.linalg.inv(np.vstack([P @ inv_b, p.q_row() @ inv_b]))


def h(s, p):
    """``P M^-1 (dN/deta) M^-1 B input_map e2``."""
    M = p.inertia(s)
    omega_v2 = np.linalg.solve(M, p.input_matrix @ input_map(s, p)[:, 1])
    return float(P @ np.linalg.solve(M, p.coriolis_jacobian(s) @ omega_v2))


def output_velocity(s, p):
    """``y' = eta123 (cos theta, sin theta)`` [m/s]."""
    th = _theta(s, p)
    return np.sum(s[5:8]) * np.array([np.cos(th), np.sin(th)])


def output_acceleration(s, q, p):
    """``y'' = (q - P M^-1 N)(cos, sin) + eta123 theta' (-sin, cos)`` [m/s^2]."""
    th = _theta(s, p)
    along = q - P @ np.linalg.solve(p.inertia(s), p.coriolis(s))
    theta_rate = p.q_row() @ s[5:8]
    return (along * np.array([np.cos(th), np.sin(th)])
            + np.sum(s[5:8]) * theta_rate * np.array([-np.sin(th), np.cos(th)]))


def decoupling_matrix(s, q, p):
    """``D = [[cos, -y2' - h cos], [sin, y1' - h sin]]``, 2x2 (q unused)."""
    del q
    th = _theta(s, p)
    yd = output_velocity(s, p)
    hh = h(s, p)
    return np.array([[np.cos(th), -yd[1] - hh * np.cos(th)],
                     [np.sin(th), yd[0] - hh * np.sin(th)]])

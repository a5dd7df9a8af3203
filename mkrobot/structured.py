"""The decoupling terms and dynamics written for emission: the same mathematics as
``decoupling``, computed with the structure of the MK robot's model.

* ``M`` has ``M11 = M22`` and ``M13 = M23``: in the basis ``(e1 + e2, e1 - e2, e3)`` it splits
  into a 2x2 block and a scalar, so ``M^-1`` costs two reciprocals, not a 3x3 solve.
* ``P M^-1 B input_map = [1, 0]`` and ``Q M^-1 B input_map = [0, 1]`` fix the columns
  ``M^-1 B input_map = [omega_q, omega_v2]``: ``omega_q = (e, e, -2c) / (2 (e - c))`` and
  ``omega_v2 = d/2 (-1, 1, 0)``.
* ``y''``, ``g`` and ``D`` still come by differentiation (``jtimes``) of the model's own
  kinematics along these fields; ``det D = eta123`` is used in the original law.

Three reciprocals share one division. ``tests/test_emission.py`` compares the result with the
plain derivation of ``decoupling``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.model import MKModel


@dataclass(frozen=True)
class _Blocks:
    """Entries of ``M = [[a, b, c], [b, a, c], [c, c, e]]`` and reciprocals of its blocks."""

    a: ca.SX
    b: ca.SX
    c: ca.SX
    e: ca.SX
    sym_det: ca.SX       #: (a + b) e - 2 c^2
    inv_anti: ca.SX      #: 1 / (a - b)
    inv_sym_det: ca.SX   #: 1 / ((a + b) e - 2 c^2)
    inv_e_minus_c: ca.SX  #: 1 / (e - c)

    def solve(self, n):
        """``M^-1 n`` for a 3-vector ``n``."""
        xa = 0.5 * (n[0] - n[1]) * self.inv_anti
        mean = 0.5 * (n[0] + n[1])
        xs = (self.e * mean - self.c * n[2]) * self.inv_sym_det
        x3 = ((self.a + self.b) * n[2] - 2 * self.c * mean) * self.inv_sym_det
        return ca.vertcat(xs + xa, xs - xa, x3)


def require_structure(model: MKModel) -> float:
    """Check that ``model`` has the structure used here; return ``beta`` of ``B = beta [e1 e2]``.

    Raises
    ------
    ValueError
        When ``M`` lacks ``M11 = M22, M13 = M23`` or symmetry, or ``B`` is not ``beta [e1 e2]``.
    """
    alpha = ca.SX.sym("alpha")
    inertia = ca.Function("M", [alpha], [model.inertia(alpha)])
    for a in (-2.0, 0.3, 1.7):
        m = np.array(inertia(a))
        if not (np.allclose(m, m.T, rtol=1e-14, atol=0) and np.isclose(m[0, 0], m[1, 1], 1e-14, 0)
                and np.isclose(m[0, 2], m[1, 2], 1e-14, 0)):
            raise ValueError("inertia: structured emission needs M symmetric, M11 = M22, M13 = M23")
    B = np.array(model.input_matrix())
    beta = float(B[0, 0])
    if not np.array_equal(B, beta * np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])):
        raise ValueError("input_matrix: structured emission needs B = beta [e1 e2]")
    return beta


def _blocks(model: MKModel, alpha) -> _Blocks:
    M = model.inertia(alpha)
    a, b, c, e = M[0, 0], M[0, 1], M[0, 2], M[2, 2]
    anti, sym_det, e_minus_c = a - b, (a + b) * e - 2 * c * c, e - c
    r = 1 / (anti * sym_det * e_minus_c)
    return _Blocks(a, b, c, e, sym_det, sym_det * e_minus_c * r, anti * e_minus_c * r, anti * sym_det * r)


def dynamics(model: MKModel, s, u):
    """``sdot = f(s, u)``, as ``MKModel.dynamics`` with the structured solve."""
    blocks = _blocks(model, s[4])
    rhs = ca.mtimes(model.input_matrix(), u) - model.coriolis(s[4], s[5:8])
    return ca.vertcat(model.kinematics(s), blocks.solve(rhs))


@dataclass(frozen=True)
class StructuredTerms:
    """Expressions in ``s`` and ``q``: y', y'', g, D (2x2), eta123, and u as ``torque(v2)``."""

    output_velocity: ca.SX
    output_acceleration: ca.SX
    drift: ca.SX
    decoupling_matrix: ca.SX
    eta123: ca.SX
    torque_gain_q: ca.SX    #: u = torque_gain_q * q * (1, 1) + torque_gain_v2 * v2 * (-1, 1)
    torque_gain_v2: ca.SX

    def torque(self, q, v2):
        """``u = input_map (q, v2)`` [N m]."""
        common = self.torque_gain_q * q
        diff = self.torque_gain_v2 * v2
        return ca.vertcat(common - diff, common + diff)


def structured_terms(model: MKModel, s, q) -> StructuredTerms:
    """The decoupling terms of ``model`` at symbols ``s`` (8) and ``q``."""
    beta = require_structure(model)
    d = model.params.d
    alpha, eta = s[4], s[5:8]
    blocks = _blocks(model, alpha)
    omega_q = ca.vertcat(0.5 * blocks.e, 0.5 * blocks.e, -blocks.c) * blocks.inv_e_minus_c
    omega_v2 = ca.DM([-0.5 * d, 0.5 * d, 0.0])
    eta_rate = q * omega_q - blocks.solve(model.coriolis(alpha, eta))
    state_rate = ca.vertcat(model.kinematics(s), eta_rate)          # at v = 0
    velocity_field = ca.vertcat(ca.DM.zeros(5), omega_v2)          # d sdot / d v2

    output_velocity = model.kinematics(s)[0:2]
    output_acceleration = ca.jtimes(output_velocity, s, state_rate)
    drift = ca.jtimes(output_acceleration, s, state_rate)
    column_q = ca.jacobian(output_acceleration, q)
    column_v2 = ca.jtimes(output_acceleration, s, velocity_field)
    # q = beta (u1 + u2)/2 * P M^-1 (e1 + e2) and v2 = beta (u1 - u2)/2 * Q M^-1 (e1 - e2)
    torque_gain_q = (0.5 / beta) * blocks.sym_det * blocks.inv_e_minus_c
    torque_gain_v2 = 0.5 * d * (blocks.a - blocks.b) / beta
    return StructuredTerms(output_velocity, output_acceleration, drift,
                           ca.horzcat(column_q, column_v2), ca.sum1(eta),
                           torque_gain_q, torque_gain_v2)

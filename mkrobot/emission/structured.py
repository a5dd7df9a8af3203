"""The decoupling terms and dynamics written for emission: the same mathematics as
``decoupling``, computed with the structure of the MK robot's model.

* ``M`` has ``M11 = M22`` and ``M13 = M23``: in the basis ``(e1 + e2, e1 - e2, e3)`` it splits
  into a 2x2 block and a scalar, so ``M^-1`` costs two reciprocals, not a 3x3 solve.
* ``P M^-1 B input_map = [1, 0]`` and ``Q M^-1 B input_map = [0, 1]`` fix the columns
  ``M^-1 B input_map = [omega_q, omega_v2]``: ``omega_q = (e, e, -2c) / (2 (e - c))`` and
  ``omega_v2 = d/2 (-1, 1, 0)``. ``e - c = M33 - M13`` is the input map's denominator: it
  vanishes where a common torque no longer moves eta123 (the input map is singular there), so
  it appears only in ``q / (e - c)``, which is written as exactly 0 for ``q = 0``; the
  dynamics never divide by it.
* ``y'' = a (cos, sin) + eta123 theta' (-sin, cos)`` is differentiated
  once more by hand through its kinematic structure; only ``pi = P M^-1 N`` is differentiated
  through N and M (``jtimes``). ``det D = eta123`` is used in the original law.

``tests/test_generated.py`` compares the result with the plain derivation of ``decoupling``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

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

    def solve_split(self, total, difference, third):
        """``M^-1 n`` from ``n1 + n2``, ``n1 - n2`` and ``n3``."""
        xa = 0.5 * difference * self.inv_anti
        mean = 0.5 * total
        xs = (self.e * mean - self.c * third) * self.inv_sym_det
        x3 = ((self.a + self.b) * third - 2 * self.c * mean) * self.inv_sym_det
        return ca.vertcat(xs + xa, xs - xa, x3)


@lru_cache(maxsize=None)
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
    """The blocks of ``M(alpha)``; ``a - b`` and ``sym_det`` are positive for a positive
    definite M, so their reciprocals are never a removable 0/0."""
    M = model.inertia(alpha)
    a, b, c, e = M[0, 0], M[0, 1], M[0, 2], M[2, 2]
    sym_det = (a + b) * e - 2 * c * c
    return _Blocks(a, b, c, e, sym_det, 1 / (a - b), 1 / sym_det)


def input_map_denominator(model: MKModel, alpha):
    """``M33 - M13``: ``u1 + u2 = q sym_det / (beta (M33 - M13))``, so the input map is singular
    where it vanishes (``P M^-1 (e1 + e2) = 2 (M33 - M13) / sym_det``)."""
    M = model.inertia(alpha)
    return M[2, 2] - M[0, 2]


def _paper_coriolis_split(model: MKModel, alpha, eta):
    """``(N1 + N2, N1 - N2, N3)`` of the paper's N, collected by hand."""
    p = model.params
    e1, e2, e3 = eta[0], eta[1], eta[2]
    w = e2 - e1
    sa, cs = ca.sin(alpha), ca.cos(alpha)
    a0, b0 = p.mc * p.l, 2 * p.mc * p.l**2 / p.R
    c0, g0 = p.mc * p.d**2 * p.l / p.R**2, p.mc * p.gravity * p.l * p.d**2 / p.R
    k1, k2 = 4 * p.d**2 * p.k1 / p.R**2, 4 * p.d**2 * p.k2 / p.R**2
    e3_sq = e3 * e3
    total = -2 * sa * (a0 * w * w + c0 * e3_sq) + k1 * e1 + k2 * e2
    difference = -2 * sa * w * (a0 * (e1 + e2 + e3) + b0 * cs * e3) + k1 * e1 - k2 * e2
    third = sa * (g0 - c0 * e3_sq - a0 * w * w * (1 + p.l / p.R * cs))
    return total, difference, third


@lru_cache(maxsize=None)
def _paper_form_matches(model: MKModel) -> bool:
    """Whether the collected paper form equals ``model.coriolis`` at sample points (1e-12 rel.)."""
    a, e = ca.SX.sym("a"), ca.SX.sym("e", 3)
    n = model.coriolis(a, e)
    split = ca.Function("split", [a, e], [ca.vertcat(*_paper_coriolis_split(model, a, e)),
                                          ca.vertcat(n[0] + n[1], n[0] - n[1], n[2])])
    rng = np.random.default_rng(0)
    same = True
    for _ in range(20):
        mine, theirs = (np.array(x).ravel() for x in split(rng.uniform(-4, 4),
                                                            rng.uniform(-3, 3, 3)))
        same &= bool(np.all(np.abs(mine - theirs) <= 1e-12 * (1 + np.abs(theirs))))
    return same


def coriolis_split(model: MKModel, alpha, eta):
    """``(N1 + N2, N1 - N2, N3)``: the collected paper form when it equals ``model.coriolis``
    at sample points, else the model's own N combined."""
    if isinstance(model, MKModel) and _paper_form_matches(model):
        return _paper_coriolis_split(model, alpha, eta)
    n = model.coriolis(alpha, eta)
    return n[0] + n[1], n[0] - n[1], n[2]


def dynamics(model: MKModel, s, u):
    """``sdot = f(s, u)``, as ``MKModel.dynamics`` with the structured solve."""
    beta = require_structure(model)
    blocks = _blocks(model, s[4])
    total, difference, third = coriolis_split(model, s[4], s[5:8])
    rate = blocks.solve_split(beta * (u[0] + u[1]) - total, beta * (u[0] - u[1]) - difference,
                              -third)
    return ca.vertcat(model.kinematics(s), rate)


@dataclass(frozen=True)
class StructuredTerms:
    """Expressions in ``s`` and ``q``: y', y'', g, D (2x2), eta123, u as ``torque(v2)``, and
    the input map's denominator ``M33 - M13`` (for the wrappers' singularity guard)."""

    output_velocity: ca.SX
    output_acceleration: ca.SX
    drift: ca.SX
    decoupling_matrix: ca.SX
    eta123: ca.SX
    torque_common: ca.SX    #: u = torque_common (1, 1) + torque_gain_v2 v2 (-1, 1)
    torque_gain_v2: ca.SX
    input_map_denominator: ca.SX

    def torque(self, v2):
        """``u = input_map (q, v2)`` [N m]."""
        diff = self.torque_gain_v2 * v2
        return ca.vertcat(self.torque_common - diff, self.torque_common + diff)


def structured_terms(model: MKModel, s, q) -> StructuredTerms:
    """The decoupling terms of ``model`` at symbols ``s`` (8) and ``q``.

    With ``pi = P M^-1 N``, ``a = q - pi`` (= eta123' at v = 0) and ``theta'``, ``theta''`` from
    the model's kinematics: ``y'' = a (c, s) + eta123 theta' (-s, c)`` and, differentiating once
    more, ``g = (-pi' - eta123 theta'^2) (c, s) + (2 a theta' + eta123 theta'') (-s, c)``,
    ``D = [(c, s), eta123 (-s, c) - h (c, s)]``, with ``pi' = P M^-1 (N' - M' M^-1 N)`` and
    ``h = P M^-1 dN/deta omega_v2``: CasADi differentiates only N and M. ``q`` enters the
    acceleration through ``q omega_q`` and the torque through ``q / (M33 - M13)``, which is
    0 for ``q = 0`` even where the denominator vanishes.
    """
    beta = require_structure(model)
    d = model.half_track
    alpha, eta = s[4], s[5:8]
    blocks = _blocks(model, alpha)
    split = ca.vertcat(*coriolis_split(model, alpha, eta))     # (N1 + N2, N1 - N2, N3)
    inertia_inv_n = blocks.solve_split(split[0], split[1], split[2])
    # P M^-1 n = t (n1 + n2) + r n3, with M (t, t, r)^T = (1, 1, 1)^T by symmetry
    p_split = ca.vertcat(blocks.e - blocks.c, 0,
                         blocks.a + blocks.b - 2 * blocks.c) * blocks.inv_sym_det
    pi = ca.dot(p_split, split)
    den = input_map_denominator(model, alpha)
    q_per_den = ca.if_else(q != 0, q / den, 0)
    q_omega_q = ca.vertcat(0.5 * blocks.e, 0.5 * blocks.e, -blocks.c) * q_per_den
    eta_rate = q_omega_q - inertia_inv_n                        # at v = 0
    state_rate = ca.vertcat(model.kinematics(s), eta_rate)
    omega_v2 = ca.DM([-0.5 * d, 0.5 * d, 0.0])
    # d/dt (P M^-1 N) = P M^-1 (N' - M' M^-1 N): only N and M are differentiated
    inertia = model.inertia(alpha)
    inertia_rate = ca.jacobian(ca.vec(inertia), alpha).reshape((3, 3)) * state_rate[4]
    m_rate_x = ca.mtimes(inertia_rate, inertia_inv_n)
    m_rate_split = ca.vertcat(m_rate_x[0] + m_rate_x[1], 0, m_rate_x[2])
    pi_rate = ca.dot(p_split, ca.jtimes(split, s, state_rate) - m_rate_split)
    h = ca.dot(p_split, ca.jtimes(split, eta, omega_v2))

    theta = model.heading(s)
    cos_t, sin_t = ca.cos(theta), ca.sin(theta)
    eta123 = ca.sum1(eta)
    theta_rate = ca.jtimes(theta, s, state_rate)
    theta_accel = ca.jtimes(theta_rate, s, state_rate)
    along = q - pi                                              # eta123' at v = 0

    along_axis, across_axis = ca.vertcat(cos_t, sin_t), ca.vertcat(-sin_t, cos_t)
    output_velocity = model.kinematics(s)[0:2]
    output_acceleration = along * along_axis + eta123 * theta_rate * across_axis
    drift = ((-pi_rate - eta123 * theta_rate**2) * along_axis
             + (2 * along * theta_rate + eta123 * theta_accel) * across_axis)
    decoupling_matrix = ca.horzcat(along_axis, eta123 * across_axis - h * along_axis)
    # q = beta (u1 + u2)/2 * P M^-1 (e1 + e2) and v2 = beta (u1 - u2)/2 * Q M^-1 (e1 - e2)
    torque_common = (0.5 / beta) * blocks.sym_det * q_per_den
    torque_gain_v2 = 0.5 * d * (blocks.a - blocks.b) / beta
    return StructuredTerms(output_velocity, output_acceleration, drift, decoupling_matrix,
                           eta123, torque_common, torque_gain_v2, den)

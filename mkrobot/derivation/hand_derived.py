"""Decoupling terms written from closed forms derived by hand, in numpy.

Shares no code with ``model`` or ``decoupling``: it is the independent side of the
``closed_form_decoupling`` check and the default of ``mkrobot compare``. Each function
takes one state ``s`` (8,), optionally ``q``, and a :class:`~mkrobot.params.RobotParams`.

The hand derivation uses the structure of ``M``: ``M11 = M22`` and ``M13 = M23``, so
``M (e1 - e2) = (M11 - M12) (e1 - e2)``. Hence ``M^-1 B input_map e2 = d/2 (-1, 1, 0)``
and ``h = d/2 P M^-1 dN``, with ``dN`` the derivative of ``N`` along ``(-1, 1, 0)`` in eta.
"""
from __future__ import annotations

import numpy as np


def _theta(s, p):
    return p.R / (2 * p.d) * (s[3] - s[2])


def inertia(s, p):
    """``M(alpha)`` [kg m^2], 3x3."""
    a = s[4]
    J = p.mc * (p.l**2 * np.sin(a) ** 2 + p.lc**2 / 3 + p.rc**2 / 2)
    m11 = (p.mc + 4 / 3 * p.mo + 8 * p.mk) * p.d**2 + p.mk * p.R**2 + J
    m12 = (p.mc + 2 / 3 * p.mo) * p.d**2 - p.mk * p.R**2 - J
    m13 = (p.mc + p.mo + 4 * p.mk + p.mc * p.l / p.R * np.cos(a)) * p.d**2
    m33 = (p.mc + p.mo + 4 * p.mk + 2 * p.mc * p.l / p.R * np.cos(a)
           + p.mc / p.R**2 * (p.l**2 + p.rc**2 / 2)) * p.d**2
    return np.array([[m11, m12, m13], [m12, m11, m13], [m13, m13, m33]])


def coriolis(s, p):
    """``N(alpha, eta)`` [N m], 3."""
    a, e1, e2, e3 = s[4], s[5], s[6], s[7]
    sa, cs, w = np.sin(a), np.cos(a), e2 - e1
    c = p.mc * p.l
    n1 = (-c * sa * (2 * e2 + e3) * w - 2 * c * p.l / p.R * sa * cs * e3 * w
          - c * p.d**2 * sa / p.R**2 * e3**2 + 4 * p.d**2 * p.k1 / p.R**2 * e1)
    n2 = (c * sa * (2 * e1 + e3) * w + 2 * c * p.l / p.R * sa * cs * e3 * w
          - c * p.d**2 * sa / p.R**2 * e3**2 + 4 * p.d**2 * p.k2 / p.R**2 * e2)
    n3 = (-c * sa / p.R * w**2 * (p.R + p.l * cs) - c * p.d**2 / p.R**2 * sa * e3**2
          + c * p.gravity * p.d**2 / p.R * sa)
    return np.array([n1, n2, n3])


def _coriolis_along_antisymmetric(s, p):
    """Derivative of ``N`` with respect to eta along ``(-1, 1, 0)``."""
    a, e1, e2, e3 = s[4], s[5], s[6], s[7]
    sa, cs, w = np.sin(a), np.cos(a), e2 - e1
    c = p.mc * p.l
    dn1 = (-c * sa * (2 * w + 2 * (2 * e2 + e3)) - 4 * c * p.l / p.R * sa * cs * e3
           - 4 * p.d**2 * p.k1 / p.R**2)
    dn2 = (c * sa * (-2 * w + 2 * (2 * e1 + e3)) + 4 * c * p.l / p.R * sa * cs * e3
           + 4 * p.d**2 * p.k2 / p.R**2)
    dn3 = -4 * c * sa / p.R * w * (p.R + p.l * cs)
    return np.array([dn1, dn2, dn3])


def input_map(s, p):
    """``input_map(alpha)`` with ``u = input_map (q, v2)``, 2x2.

    With ``a = M11, b = M12, c = M13, e = M33`` and ``beta = 2 d^2 / R``:
    ``u1 + u2 = q ((a + b) e - 2 c^2) / (beta (e - c))``, ``u1 - u2 = -v2 d (a - b) / beta``.
    """
    M = inertia(s, p)
    a, b, c, e = M[0, 0], M[0, 1], M[0, 2], M[2, 2]
    beta = 2 * p.d**2 / p.R
    sym = ((a + b) * e - 2 * c**2) / (2 * beta * (e - c))
    anti = p.d * (a - b) / (2 * beta)
    return np.array([[sym, -anti], [sym, anti]])


def h(s, p):
    """Coefficient of v2 in ``d/dt (P M^-1 N)``: ``d/2 P M^-1 dN``."""
    return p.d / 2 * np.sum(np.linalg.solve(inertia(s, p), _coriolis_along_antisymmetric(s, p)))


def output_velocity(s, p):
    """``y' = eta123 (cos theta, sin theta)`` [m/s]."""
    th = _theta(s, p)
    return np.sum(s[5:8]) * np.array([np.cos(th), np.sin(th)])


def output_acceleration(s, q, p):
    """``y'' = (q - P M^-1 N)(cos, sin) + eta123 theta' (-sin, cos)`` [m/s^2]."""
    th = _theta(s, p)
    along = q - np.sum(np.linalg.solve(inertia(s, p), coriolis(s, p)))
    theta_rate = (s[6] - s[5]) / p.d
    return (along * np.array([np.cos(th), np.sin(th)])
            + np.sum(s[5:8]) * theta_rate * np.array([-np.sin(th), np.cos(th)]))


def decoupling_matrix(s, q, p):
    """Eq. 5: ``D = [[cos, -y2' - h cos], [sin, y1' - h sin]]``, 2x2 (q unused)."""
    del q
    th = _theta(s, p)
    yd = output_velocity(s, p)
    hh = h(s, p)
    return np.array([[np.cos(th), -yd[1] - hh * np.cos(th)],
                     [np.sin(th), yd[0] - hh * np.sin(th)]])

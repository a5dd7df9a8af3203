"""The extended law (docs/extended-law.md): dynamic linearization with integral action and an
extended-state observer, as CasADi expressions generic in the decoupling terms.

The controller's state is ``xc = (q, z1, z2, p1, p2, a1, a2, d1, d2)``:

* ``q`` [m/s^2], the extra state of dynamic linearization (``q' = v1``);
* ``z_i`` [m s], the integral of the tracking error ``y_i - y_id``;
* per axis an observer of the chain ``y_i''' = j_i + delta_i``, driven by the model-predicted
  jerk ``j = g + D v`` and corrected by the measured output velocity ``y_i'``:
  ``p_i`` [m/s] estimates ``y_i'``, ``a_i`` [m/s^2] ``y_i''`` and ``d_i`` [m/s^3] the
  unmodelled jerk ``delta_i``.

The regulator, with the gains of ``e'''' + k_i3 e''' + k_i2 e'' + k_i1 e' + k_i0 e = 0``,

    w_i = y_id''' - k_i3 (A_i - y_id'') - k_i2 (y_i' - y_id') - k_i1 (y_i - y_id) - k_i0 z_i - d_i

uses ``A_i = a_i`` when the observer runs (bandwidth ``b_i > 0``), else the model's ``y_i''``
(computed from s and q, it does not see a plant that differs from the model). The observer
(triple pole ``-b_i``):

    p_i' = a_i + 3 b_i (y_i' - p_i)
    a_i' = j_i + d_i + 3 b_i^2 (y_i' - p_i)
    d_i' = b_i^3 (y_i' - p_i)              (frozen while a torque is at the limit)

Anti-windup: ``z_i' = y_i - y_id`` only while both ``|u_k| < torque_limit`` and the law is
near exact, ``|D v - (w - g)| <= r |w - g|`` (``r = antiwindup_residual``); else 0.

One sample of ``ts`` (:func:`advance`): q and z by Euler, each observer by the linearly
implicit Euler step ``x + ts (I - ts F)^-1 x'`` with F its own error matrix (stable for any
``b ts``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.control import laws

#: ``xc = (q, z1, z2, p1, p2, a1, a2, d1, d2)``.
STATE_SIZE = 9
STATE_NAMES = ("q", "z1", "z2", "p1", "p2", "a1", "a2", "d1", "d2")
#: ``gains = (k10, k11, k12, k13, k20, k21, k22, k23)``; ``k_i0`` multiplies the integral.
GAINS_SIZE = 8
#: ``bandwidth = (b1, b2)`` [rad/s] of the two observers; 0: no observer on that axis.
BANDWIDTH_SIZE = 2
#: ``limits = (torque_limit [N m], antiwindup_residual [-])``.
LIMITS_SIZE = 2


def integral_gains(cubic: tuple[float, float, float], pole: float) -> tuple[float, ...]:
    """``(k0, k1, k2, k3)`` of ``(s^3 + c2 s^2 + c1 s + c0)(s + pole)`` from the cubic's
    ``(c0, c1, c2)``; ``pole = 0`` gives the cubic's gains and no integral (``k0 = 0``)."""
    c0, c1, c2 = cubic
    return (pole * c0, c0 + pole * c1, c1 + pole * c2, c2 + pole)


#: The observer's bandwidth as a multiple of the fastest pole of the error dynamics: the
#: middle of the 2 to 6 times that textbooks give for observer poles.
BANDWIDTH_FACTOR = 4.0
#: Default ``r``: freeze the integral while the law delivers less than half the demanded jerk
#: (for one singular direction of D, ``sigma^2 <= eps``: the paper's ``sigma`` against ``sqrt(eps)``).
ANTIWINDUP_RESIDUAL = 0.5


def default_integral_pole(cubic: tuple[float, float, float]) -> float:
    """The integral's pole by rule [1/s]: the slowest decay rate of the cubic's roots (for the
    paper's gains, the real part of the dominant pair, 0.5176): the integral decays as fast
    as the slowest mode already present, adding none slower."""
    c0, c1, c2 = cubic
    return float(-np.roots([1.0, c2, c1, c0]).real.max())


def default_bandwidth(gains: tuple[float, ...]) -> float:
    """The observer's bandwidth by rule [rad/s]: :data:`BANDWIDTH_FACTOR` times the largest
    root magnitude of ``s^n + ... `` with coefficients ``gains`` (lowest order first), the
    error polynomial of the regulator (for the paper's cubic, 4 x 18.96 = 75.9 rad/s)."""
    return float(BANDWIDTH_FACTOR * np.abs(np.roots([1.0, *gains[::-1]])).max())


@dataclass(frozen=True)
class ChainTerms:
    """The decoupling terms at the controller's symbols: ``position`` y (2), the measured
    output velocity ``velocity`` y' (2), the model's ``acceleration`` y'' (2, from s and q),
    ``drift`` g (2), ``decoupling`` D (2x2) and ``torque(v2)`` u [N m]."""

    position: ca.SX
    velocity: ca.SX
    acceleration: ca.SX
    drift: ca.SX
    decoupling: ca.SX
    torque: Callable[[ca.SX], ca.SX]


#: ``law(D, g, w) -> v``: the original or the robust law.
Law = Callable[[ca.SX, ca.SX, ca.SX], ca.SX]


def _split(xc):
    return xc[0], xc[1:3], xc[3:5], xc[5:7], xc[7:9]


def extended_law(terms: ChainTerms, xc, ref, gains, bandwidth, limits, law: Law):
    """``(u [2], xc' [9])``: the torque and the rate of the controller's state."""
    q, z, p, a, d = _split(xc)
    on = [bandwidth[i] > 0 for i in range(2)]
    w = []
    for i in range(2):
        k0, k1, k2, k3 = (gains[4 * i + j] for j in range(4))
        accel = ca.if_else(on[i], a[i], terms.acceleration[i])
        w.append(ref[6 + i] - k3 * (accel - ref[4 + i]) - k2 * (terms.velocity[i] - ref[2 + i])
                 - k1 * (terms.position[i] - ref[i]) - k0 * z[i] - d[i])
    w = ca.vertcat(*w)
    D, g = terms.decoupling, terms.drift
    v = law(D, g, w)
    u = terms.torque(v[1])
    jerk = g + ca.mtimes(D, v)                   # the model's y''' under this v
    demand, residual = w - g, jerk - w           # residual = D v - (w - g)
    exact = ca.dot(residual, residual) <= limits[1] * limits[1] * ca.dot(demand, demand)
    free = ca.logic_and(ca.fabs(u[0]) < limits[0], ca.fabs(u[1]) < limits[0])
    integrate = ca.logic_and(exact, free)
    z_rate = [ca.if_else(integrate, terms.position[i] - ref[i], 0) for i in range(2)]
    p_rate, a_rate, d_rate = [], [], []
    for i in range(2):
        b = bandwidth[i]
        innovation = terms.velocity[i] - p[i]
        p_rate.append(ca.if_else(on[i], a[i] + 3 * b * innovation, 0))
        a_rate.append(ca.if_else(on[i], jerk[i] + d[i] + 3 * b * b * innovation, 0))
        d_rate.append(ca.if_else(ca.logic_and(on[i], free), b * b * b * innovation, 0))
    return u, ca.vertcat(v[0], *z_rate, *p_rate, *a_rate, *d_rate), free


def advance(xc, rate, bandwidth, free, ts):
    """``xc`` after one sample of ``ts`` [s]: q and z by Euler; each observer ``x`` by
    ``x + ts (I - ts F)^-1 x'`` with ``F = [[-3b, 1, 0], [-3b^2, 0, 1], [-f b^3, 0, 0]]`` (f: 1,
    or 0 while the disturbance estimate is frozen), whose determinant ``det(I - ts F) =
    1 + 3 b ts + 3 (b ts)^2 + f (b ts)^3 >= 1``."""
    _, _, p_rate, a_rate, d_rate = _split(rate)
    nxt = [xc[0] + ts * rate[0], xc[1] + ts * rate[1], xc[2] + ts * rate[2]]
    solved = []
    for i in range(2):
        b = bandwidth[i]
        l1, l2, l3 = 3 * b, 3 * b * b, ca.if_else(free, b * b * b, 0)
        r1, r2, r3 = p_rate[i], a_rate[i], d_rate[i]
        x1 = (r1 + ts * (r2 + ts * r3)) / (1 + ts * (l1 + ts * (l2 + ts * l3)))
        x2 = r2 + ts * r3 - ts * (l2 + ts * l3) * x1
        x3 = r3 - ts * l3 * x1
        solved.append((x1, x2, x3))
    nxt += [xc[3 + i] + ts * solved[i][0] for i in range(2)]
    nxt += [xc[5 + i] + ts * solved[i][1] for i in range(2)]
    nxt += [xc[7 + i] + ts * solved[i][2] for i in range(2)]
    return ca.vertcat(*nxt)


def initial_state(terms: ChainTerms, q) -> ca.SX:
    """``xc(0)``: ``q``, no integral, each observer at the measured ``y'`` and the model's
    ``y''`` with no disturbance (a plant equal to the model gives no observer transient)."""
    v, a = terms.velocity, terms.acceleration
    return ca.vertcat(q, 0, 0, v[0], v[1], a[0], a[1], 0, 0)


def selected(eps, det=None) -> Law:
    """The original law for ``eps[0] <= 0`` (callers pass ``(0, 0)``), else the robust law
    with damping ``eps``; both are computed and one is selected, so a non-finite value of
    the other (``1 / det D`` at ``det D = 0``) is discarded."""
    return lambda D, g, w: ca.if_else(eps[0] > 0, laws.robust_law(D, g, w, eps),
                                      laws.original_law(D, g, w, det=det))


def robust(eps) -> Law:
    """The singularity-robust law with damping ``eps`` (2) bound in."""
    return lambda D, g, w: laws.robust_law(D, g, w, eps)


def original(det=None) -> Law:
    """The original law (``det`` defaults to ``det D``)."""
    return lambda D, g, w: laws.original_law(D, g, w, det=det)

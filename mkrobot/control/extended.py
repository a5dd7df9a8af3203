"""The extended law (docs/extended-law.md): dynamic linearization with integral action and an
extended-state observer, as CasADi expressions generic in the decoupling terms.

The controller's state is ``xc = (q, z1, z2, p1, p2, a1, a2, d1, d2, c1, c2, o1, o2)``:

* ``q`` [m/s^2], the extra state of dynamic linearization (``q' = v1``);
* ``z_i`` [m s], the integral of the tracking error ``y_i - y_id``;
* per axis an observer of the chain ``y_i''' = j_i + delta_i``, driven by the model-predicted
  jerk ``j = g + D v`` and corrected by the measured output velocity ``y_i'``:
  ``p_i`` [m/s] estimates ``y_i'``, ``a_i`` [m/s^2] ``y_i''`` and ``d_i`` [m/s^3] the
  unmodelled jerk ``delta_i``;
* ``c`` (2) [N m]: the last sample's command as applied (clipped to the torque limit the
  controller knows); ``o`` (2): the virtual inputs ``(q, v2)`` [m/s^2, rad/s^2] of the torque
  that acted over the last sample, at its start: what the sampled observer books;
* for an output with states of its own (``mkrobot.outputs``, e.g. the body point's ``xi``),
  those states after them, advanced with their rate (Euler over a sample).

The regulator, with the gains of ``e'''' + k_i3 e''' + k_i2 e'' + k_i1 e' + k_i0 e = 0``,

    w_i = y_id''' - k_i3 (A_i - y_id'') - k_i2 (y_i' - y_id') - k_i1 (y_i - y_id) - k_i0 z_i - d_i

uses ``A_i = a_i`` when the observer runs (bandwidth ``b_i > 0``), else the model's ``y_i''``
(computed from s and q, it does not see a plant that differs from the model). The observer in
continuous time (triple pole ``-b_i``, :func:`extended_law`):

    p_i' = a_i + 3 b_i e_i,   a_i' = j_i + d_i + 3 b_i^2 e_i,   d_i' = b_i^3 e_i,   e_i = y_i' - p_i

(``d_i`` frozen while a torque is at the limit). Anti-windup: ``z_i' = y_i - y_id`` only while
both ``|u_k| < torque_limit`` and the law is near exact, ``|D v - (w - g)| <= r |w - g|``
(``r = antiwindup_residual``); else 0.

One sample of ``T`` (:func:`advance`), as a sampled controller actuates: q and z by Euler;
each observer by the exact discretization of its chain under the torque that *acts* over the
sample, ``u_a`` (the command clipped to the limit; with ``one_sample_delay`` the last
sample's): with ``(q_a, v2_a) = T M^-1 B u_a`` its virtual inputs, the observer's ``a``
jumps at the sample instant by the model's ``y''(s, q_a) - y''(s, q_o)`` (``q_o`` the virtual
q of the torque that acted before, at the start of its sample: the drift of a held torque's
q over the sample is in the jump), and over the sample the output's jerk is the held jerk
``g(s, q_a) + D[:, 2] v2_a`` (a held torque holds ``v2``). The regulator of the sampled law
takes the observer's acceleration at the controller's q, ``a + y''(s, q) - y''(s, q_o)``. A torque at its limit is thus booked as applied, not as
commanded, and the disturbance estimate keeps learning through saturation. The gains
place the error's triple pole at ``exp(-b T)``, the image of ``-b`` under sampling.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.control import laws

#: ``xc = (q, z1, z2, p1, p2, a1, a2, d1, d2, c1, c2, o1, o2)``.
STATE_SIZE = 13
STATE_NAMES = ("q", "z1", "z2", "p1", "p2", "a1", "a2", "d1", "d2", "c1", "c2", "o1", "o2")
#: ``gains = (k10, k11, k12, k13, k20, k21, k22, k23)``; ``k_i0`` multiplies the integral.
GAINS_SIZE = 8
#: ``bandwidth = (b1, b2)`` [rad/s] of the two observers; 0: no observer on that axis.
BANDWIDTH_SIZE = 2
#: ``settings = (torque_limit [N m], antiwindup_residual [-], one_sample_delay [0 or 1],
#: sampled [0 or 1])``: ``sampled`` for the sampled law (``mk_ext_step``), whose regulator
#: takes the observer's acceleration at the controller's q (below).
SETTINGS_SIZE = 4
#: The observer's bandwidth as a multiple of the fastest pole of the error dynamics: the
#: middle of the 2 to 6 times that textbooks give for observer poles.
BANDWIDTH_FACTOR = 4.0
#: Default ``r``: freeze the integral while the law delivers less than half the demanded jerk
#: (for one singular direction of D, ``sigma^2 <= eps``: the paper's ``sigma`` against ``sqrt(eps)``).
ANTIWINDUP_RESIDUAL = 0.5


def integral_gains(cubic: tuple[float, float, float], pole: float) -> tuple[float, ...]:
    """``(k0, k1, k2, k3)`` of ``(s^3 + c2 s^2 + c1 s + c0)(s + pole)`` from the cubic's
    ``(c0, c1, c2)``; ``pole = 0`` gives the cubic's gains and no integral (``k0 = 0``)."""
    c0, c1, c2 = cubic
    return (pole * c0, c0 + pole * c1, c1 + pole * c2, c2 + pole)


def default_integral_pole(cubic: tuple[float, float, float]) -> float:
    """The integral's pole by rule [1/s]: the slowest decay rate of the cubic's roots (for the
    paper's gains, the real part of the dominant pair, 0.5176): the integral decays as fast
    as the slowest mode already present, adding none slower."""
    c0, c1, c2 = cubic
    return float(-np.roots([1.0, c2, c1, c0]).real.max())


def default_bandwidth(gains: tuple[float, ...]) -> float:
    """The observer's bandwidth by rule [rad/s]: :data:`BANDWIDTH_FACTOR` times the largest
    root magnitude of the monic polynomial with lower coefficients ``gains`` (lowest order
    first), the regulator's error polynomial (paper's cubic: 4 x 18.96 = 75.86 rad/s)."""
    return float(BANDWIDTH_FACTOR * np.abs(np.roots([1.0, *gains[::-1]])).max())


@dataclass(frozen=True)
class ChainTerms:
    """The decoupling terms at the controller's symbols: ``position`` y (2), the measured
    output velocity ``velocity`` y' (2), the model's ``acceleration`` y'' (2, from s and q),
    ``drift`` g (2), ``decoupling`` D (2x2) and ``torque(v2)`` u [N m]; for an output with
    states of its own, their rate ``own_rate`` and their value at the start ``own_start``
    (from the measured s); for the sampled observer, ``virtual(u)``, the virtual inputs
    ``(q, v2) = T M^-1 B u`` of a torque, and ``at_q(expr, q)``: ``expr`` (``acceleration``,
    ``drift``) at another q."""

    position: ca.SX
    velocity: ca.SX
    acceleration: ca.SX
    drift: ca.SX
    decoupling: ca.SX
    torque: Callable[[ca.SX], ca.SX]
    own_rate: ca.SX = None
    own_start: ca.SX = None
    virtual: Callable[[ca.SX], ca.SX] = None
    at_q: Callable[[ca.SX, ca.SX], ca.SX] = None

    @property
    def own(self) -> ca.SX:
        """The rate of the output's own states (0 x 1 when it has none)."""
        return self.own_rate if self.own_rate is not None else ca.SX(0, 1)


#: ``law(D, g, w) -> v``: the original or the robust law.
Law = Callable[[ca.SX, ca.SX, ca.SX], ca.SX]


@dataclass(frozen=True)
class Evaluation:
    """What one evaluation of the extended law gives: the torque ``u`` [N m], the state's
    time derivative ``rate`` (13), and for :func:`advance` the model-predicted ``jerk`` and
    its ``held`` part (2 each), the ``innovation`` y' - p (2) and ``free`` (1 while no
    torque is at the limit, else 0); ``applied``, ``u`` clipped to the torque limit."""

    u: ca.SX
    rate: ca.SX
    jerk: ca.SX
    held: ca.SX
    innovation: ca.SX
    free: ca.SX
    applied: ca.SX = None


def _split(xc):
    return xc[0], xc[1:3], xc[3:5], xc[5:7], xc[7:9], xc[9:11], xc[11:13]


def extended_law(terms: ChainTerms, xc, ref, gains, bandwidth, settings, law: Law) -> Evaluation:
    """The extended law at the controller's state ``xc`` (see the module's docstring)."""
    _, z, p, a, d, _, acting = _split(xc)
    on = [bandwidth[i] > 0 for i in range(2)]
    sampled = settings[3] > 0
    if terms.at_q is not None:
        shift = terms.acceleration - terms.at_q(terms.acceleration, acting[0])
    else:
        shift = ca.DM.zeros(2)
    w = []
    for i in range(2):
        k0, k1, k2, k3 = (gains[4 * i + j] for j in range(4))
        accel = ca.if_else(on[i], a[i] + ca.if_else(sampled, shift[i], 0), terms.acceleration[i])
        w.append(ref[6 + i] - k3 * (accel - ref[4 + i]) - k2 * (terms.velocity[i] - ref[2 + i])
                 - k1 * (terms.position[i] - ref[i]) - k0 * z[i] - d[i])
    w = ca.vertcat(*w)
    D, g = terms.decoupling, terms.drift
    v = law(D, g, w)
    u = terms.torque(v[1])
    jerk = g + ca.mtimes(D, v)                   # the model's y''' under this v
    held = g + D[:, 1] * v[1]                    # its part that a held torque holds
    demand, residual = w - g, jerk - w           # residual = D v - (w - g)
    # 0/1 indicators; their products are the logical and (exact in floating point)
    exact = ca.dot(residual, residual) <= settings[1] * settings[1] * ca.dot(demand, demand)
    free = (ca.fabs(u[0]) < settings[0]) * (ca.fabs(u[1]) < settings[0])
    integrate = exact * free
    innovation = terms.velocity - p
    z_rate = [ca.if_else(integrate, terms.position[i] - ref[i], 0) for i in range(2)]
    p_rate, a_rate, d_rate = [], [], []
    for i in range(2):
        b = bandwidth[i]
        p_rate.append(ca.if_else(on[i], a[i] + 3 * b * innovation[i], 0))
        a_rate.append(ca.if_else(on[i], jerk[i] + d[i] + 3 * b * b * innovation[i], 0))
        d_rate.append(ca.if_else(on[i] * free, b * b * b * innovation[i], 0))
    rate = ca.vertcat(v[0], *z_rate, *p_rate, *a_rate, *d_rate, ca.DM.zeros(4), terms.own)
    limit = settings[0]
    # the clip by comparisons, not fmin/fmax: the same bits under every math flag
    applied = ca.vertcat(*[ca.if_else(u[i] > limit, limit,
                                      ca.if_else(u[i] < -limit, -limit, u[i]))
                           for i in range(2)])
    return Evaluation(u, rate, jerk, held, innovation, free, applied)


def observer_gains_sampled(bandwidth, ts):
    """``(L1, L2, L3)`` of the sampled observer: with ``beta = 1 - exp(-b T)``, ``L1 = 3 beta``,
    ``L2 = (3 beta^2 - beta^3 / 2) / T``, ``L3 = beta^3 / T^2``, which make the error matrix
    ``[[1, T, T^2/2], [0, 1, T], [0, 0, 1]] - L [1, 0, 0]`` have the triple eigenvalue
    ``exp(-b T)``: its characteristic polynomial in ``m = z - 1`` is ``m^3 + L1 m^2 +
    (T L2 + T^2 L3 / 2) m + T^2 L3 = (m + beta)^3``."""
    beta = 1 - ca.exp(-bandwidth * ts)
    return (3 * beta, ca.if_else(ts > 0, (3 * beta * beta - beta * beta * beta / 2) / ts, 0),
            ca.if_else(ts > 0, beta * beta * beta / (ts * ts), 0))


def advance(xc, ev: Evaluation, bandwidth, settings, ts, terms: ChainTerms):
    """``xc`` after one sample of ``ts`` [s] (``ts <= 0``: ``xc`` itself, up to the last
    commands; see the module's docstring): q and z by Euler; each observer
    ``x+ = A x + B h + L e`` with ``A = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]]`` after the
    acceleration's jump at the instant, the held jerk ``h`` of the torque that acts over the
    sample entering p by ``T^2/2`` and a by ``T``: this sample's command as applied, or with
    ``one_sample_delay`` the last sample's."""
    _, _, p, a, d, last, before = _split(xc)
    ts = ca.fmax(ts, 0)
    delayed = settings[2] > 0
    acting = ca.vertcat(*[ca.if_else(delayed, last[i], ev.applied[i]) for i in range(2)])
    now = terms.virtual(acting)
    jump = terms.at_q(terms.acceleration, now[0]) - terms.at_q(terms.acceleration, before[0])
    held = terms.at_q(terms.drift, now[0]) + terms.decoupling[:, 1] * now[1]
    nxt_p, nxt_a, nxt_d = [], [], []
    for i in range(2):
        b = bandwidth[i]
        on = b > 0
        l1, l2, l3 = observer_gains_sampled(b, ts)
        e = ev.innovation[i]
        a_now = a[i] + jump[i]
        nxt_p.append(ca.if_else(on, p[i] + ts * a_now + 0.5 * ts * ts * (held[i] + d[i])
                                + l1 * e, p[i]))
        nxt_a.append(ca.if_else(on, a_now + ts * (held[i] + d[i]) + l2 * e, a[i]))
        nxt_d.append(ca.if_else(on, d[i] + l3 * e, d[i]))
    rate = ev.rate
    own = [xc[STATE_SIZE + k] + ts * rate[STATE_SIZE + k] for k in range(rate.numel() - STATE_SIZE)]
    return ca.vertcat(xc[0] + ts * rate[0], xc[1] + ts * rate[1], xc[2] + ts * rate[2],
                      *nxt_p, *nxt_a, *nxt_d, ev.applied, now, *own)


def initial_state(terms: ChainTerms, q) -> ca.SX:
    """``xc(0)``: ``q``, no integral, each observer at the measured ``y'`` and the model's
    ``y''`` with no disturbance (a plant equal to the model gives no observer transient), the
    last command the torque of ``(q, v2 = 0)`` (zero for the usual ``q = 0``, as the
    actuator starts) and its virtual inputs ``(q, 0)``; the output's own states at their
    start."""
    v, a = terms.velocity, terms.acceleration
    own = terms.own_start if terms.own_start is not None else ca.SX(0, 1)
    return ca.vertcat(q, 0, 0, v[0], v[1], a[0], a[1], 0, 0, terms.torque(0), q, 0, own)


def selected(eps, det=None) -> Law:
    """The original law for ``eps[0] <= 0`` (callers pass ``(0, 0)``), else the robust law
    with damping ``eps``; both are computed and one is selected, so a non-finite value of
    the other (``1 / det D`` at ``det D = 0``) is discarded."""
    return lambda D, g, w: ca.if_else(eps[0] > 0, laws.robust_law(D, g, w, eps),
                                      laws.original_law(D, g, w, det=det))

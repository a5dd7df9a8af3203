"""The extended law's observer bandwidth for the run it runs in (docs/extended-law.md):
the rule's (4 x the fastest error pole), lowered where the sampled observer would turn the
measurement noise into more torque noise than a tenth of the torque limit.

For a sampled controller with a torque limit ``U`` and a noisy measurement of the output's
velocity ``y'`` (the estimator's error covariance with sensors, or ``noise_std`` on the
measured state), per axis the observer's estimation error obeys ``e+ = (A - L C) e + L n``
(``A`` the chain's transition over the sample, ``L`` its gains for the bandwidth ``b``,
``n`` the velocity noise of standard deviation ``sigma_v``); its steady covariance (the
discrete Lyapunov equation) gives the noise it adds to the regulator's demand,
``k_i3 e_a + e_d``, and that demand's noise reaches the torque by the law's map ``dv =
D* dw``, ``du = G[:, 2] dv2`` (the robust law's damped inverse, or ``D^-1``) at straight
motion at :data:`TRIM_SPEED`. The bandwidths are the rule's times the largest factor in
(0, 1] whose torque noise (each wheel's standard deviation) stays within
:data:`TORQUE_NOISE_SHARE` of ``U``; without a limit, a sample time or noise, the rule's.

The sampling also bounds it: the loop's dead time ``tau = (delay_samples + 1/2) ts`` (the
delay, and the zero-order hold's half sample; with ``predict_delay`` the predictor takes the
delay, and ``tau = ts / 2``) costs ``omega tau`` of phase at ``omega``; the
observer's velocity loop crosses over near ``3 b`` (its first gain), so each bandwidth is at
most ``DELAY_PHASE / (3 tau)``: the dead time takes at most :data:`DELAY_PHASE` (20 degrees,
a third of the 60 degrees of phase margin a loop is commonly given) of the observer's margin.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from mkrobot.control import extended

#: The share of the torque limit the observer's torque noise may take.
TORQUE_NOISE_SHARE = 0.1
#: The phase the loop's dead time may take at the observer's crossover [rad] (20 degrees).
DELAY_PHASE = float(np.deg2rad(20.0))
#: The straight motion at which the noise is mapped to the torque [m/s] (the paper's
#: ellipses' top speed, pi/12 m/s, rounded).
TRIM_SPEED = 0.25


def observer_bandwidths(options, model) -> tuple[float, float]:
    """The bandwidth of each axis [rad/s] for the run ``options`` (resolved) of ``model``'s
    controller (0 without the observer)."""
    rule = options.observer_bandwidths
    if not options.observer or options.observer_bandwidth is not None:
        return rule
    if options.sample_time is not None:
        delay = 0 if options.predict_delay else options.conditions.delay_samples
        rule = tuple(min(b, delay_bound(options.sample_time, delay)) for b in rule)
    limit = options.conditions.torque_limit
    if options.sample_time is None or limit is None:
        return rule
    sigma = velocity_noise(options, model)
    if not np.any(sigma > 0):
        return rule
    gains = options.extended_gains
    k3 = (gains[3], gains[7])
    K = torque_map(model, options.tracked, options.damping)
    budget = TORQUE_NOISE_SHARE * limit

    def within(factor: float) -> bool:
        var = [demand_variance(factor * rule[i], options.sample_time, k3[i]) * sigma[i] ** 2
               for i in range(2)]
        return bool(np.sqrt(np.diag(K @ np.diag(var) @ K.T)).max() <= budget)

    if within(1.0):
        return rule
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if within(mid) else (lo, mid)
    return (lo * rule[0], lo * rule[1])


def delay_bound(ts: float, delay_samples: int) -> float:
    """The largest bandwidth [rad/s] whose crossover (``3 b``) loses at most
    :data:`DELAY_PHASE` to the dead time ``(delay_samples + 1/2) ts`` [s]."""
    return DELAY_PHASE / (3.0 * (delay_samples + 0.5) * ts)


def demand_variance(bandwidth: float, ts: float, k3: float) -> float:
    """The variance of ``k3 e_a + e_d`` per unit velocity noise variance of the sampled
    observer of ``bandwidth`` [rad/s] at ``ts`` [s] (see the module's docstring)."""
    if bandwidth <= 0:
        return 0.0
    l1, l2, l3 = (float(ca.evalf(g)) for g in extended.observer_gains_sampled(bandwidth, ts))
    A = np.array([[1, ts, ts * ts / 2], [0, 1, ts], [0, 0, 1]])
    L = np.array([[l1], [l2], [l3]])
    Phi = A - L @ np.array([[1.0, 0.0, 0.0]])
    Sigma = solve_discrete_lyapunov(Phi, L @ L.T)
    c = np.array([0.0, k3, 1.0])
    return float(c @ Sigma @ c)


def velocity_noise(options, model) -> np.ndarray:
    """The standard deviation of the measured output velocity's error per axis [m/s]."""
    from mkrobot.outputs.internal import trim

    t = trim(model, options.tracked, TRIM_SPEED)
    s = ca.SX.sym("s", 8)
    J = np.array(ca.Function("J", [s], [ca.jacobian(options.tracked.velocity(
        s, ca.DM(t.xi), model), s)])(t.s))
    if options.measured_by_sensors:
        from mkrobot.estimation.design import design_estimator
        from mkrobot.simulation.simulate import scaled_sensors

        design = design_estimator(model, scaled_sensors(options.sensors,
                                                        options.sensor_noise_scale),
                                  options.sample_time)
        P = np.array(design.covariance).reshape(9, 9)
        cov = np.zeros((8, 8))
        cov[2:, 2:] = P[:6, :6]
    else:
        pos, angle, speed = options.conditions.noise_std
        cov = np.diag([pos, pos, angle, angle, angle, speed, speed, speed]) ** 2
    return np.sqrt(np.clip(np.diag(J @ cov @ J.T), 0, None))


def torque_map(model, output, eps) -> np.ndarray:
    """``du / dw`` (2 x 2) at straight motion: ``G[:, 2]`` times the second row of the law's
    inverse of D (``D^T (D D^T + diag(eps))^-1``, or ``D^-1`` for ``eps = 0``)."""
    return np.array(_torque_map(model, output, tuple(eps)))


@lru_cache(maxsize=32)
def _torque_map(model, output, eps):
    from mkrobot.derivation.decoupling import derive
    from mkrobot.outputs.internal import trim

    t = trim(model, output, TRIM_SPEED)
    terms = derive(model, output)
    own = (t.xi,) if len(output.state_names) else ()
    D = np.array(terms.decoupling_matrix(t.s, *own))
    G = np.array(terms.input_map(t.s))
    inverse = (np.linalg.inv(D) if eps[0] <= 0
               else D.T @ np.linalg.inv(D @ D.T + np.diag(eps)))
    return np.outer(G[:, 1], inverse[1, :])


__all__ = ["observer_bandwidths", "demand_variance", "velocity_noise", "torque_map",
           "TORQUE_NOISE_SHARE", "TRIM_SPEED"]

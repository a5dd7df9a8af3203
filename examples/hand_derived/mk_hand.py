"""Hand-derived decoupling terms of the MK robot, in numpy: a file for `mkrobot compare --hand`.

    mkrobot compare --hand examples/hand_derived/mk_hand.py

Each function takes one state ``s = (x, y, phi1, phi2, alpha, eta1, eta2, eta3)`` (8,)
[m, m, rad, rad, rad, m/s, m/s, m/s], for some terms ``q`` [m/s^2], and ``p`` (the robot's
parameters: ``p.R p.d p.l p.lc p.rc`` [m], ``p.mc p.mo p.mk`` [kg], ``p.k1 p.k2`` [kg m^2/s],
``p.gravity`` [m/s^2]). The format: docs/guide/hand-derived.md. Nothing here imports
mkrobot: this is the independent side of the comparison.
"""
import numpy as np

# Row vectors with P eta = eta1 + eta2 + eta3 (speed along the heading) and
# Q eta = eta2 - eta1 (d times the turning rate).
P = np.array([1.0, 1.0, 1.0])
Q = np.array([-1.0, 1.0, 0.0])


def _heading(s, p):
    """theta = R / (2 d) (phi2 - phi1) [rad]."""
    return p.R / (2 * p.d) * (s[3] - s[2])


def inertia(s, p):
    """M(alpha) [kg m^2], 3x3, from the kinetic energy of body, axle and wheels."""
    a = s[4]
    m = p.mc + p.mo + 4 * p.mk
    body = p.mc * (p.l**2 * np.sin(a) ** 2 + p.lc**2 / 3 + p.rc**2 / 2)   # J(alpha)
    m11 = (p.mc + 4 * p.mo / 3 + 8 * p.mk) * p.d**2 + p.mk * p.R**2 + body
    m12 = (p.mc + 2 * p.mo / 3) * p.d**2 - p.mk * p.R**2 - body
    m13 = (m + p.mc * p.l / p.R * np.cos(a)) * p.d**2
    m33 = (m + 2 * p.mc * p.l / p.R * np.cos(a) + p.mc / p.R**2 * (p.l**2 + p.rc**2 / 2)) * p.d**2
    return np.array([[m11, m12, m13], [m12, m11, m13], [m13, m13, m33]])


def coriolis(s, p):
    """N(alpha, eta) [N m], 3: Coriolis and centrifugal moments, gravity, viscous friction."""
    a, e1, e2, e3 = s[4], s[5], s[6], s[7]
    sa, ca, w = np.sin(a), np.cos(a), e2 - e1
    c = p.mc * p.l
    n1 = (-c * sa * (2 * e2 + e3) * w - 2 * c * p.l / p.R * sa * ca * e3 * w
          - c * p.d**2 * sa / p.R**2 * e3**2 + 4 * p.d**2 * p.k1 / p.R**2 * e1)
    n2 = (c * sa * (2 * e1 + e3) * w + 2 * c * p.l / p.R * sa * ca * e3 * w
          - c * p.d**2 * sa / p.R**2 * e3**2 + 4 * p.d**2 * p.k2 / p.R**2 * e2)
    n3 = (-c * sa / p.R * w**2 * (p.R + p.l * ca) - c * p.d**2 / p.R**2 * sa * e3**2
          + c * p.gravity * p.d**2 / p.R * sa)
    return np.array([n1, n2, n3])


def _B(p):
    """B = 2 d^2 / R [e1 e2] [m]: the wheel torques act on eta1 and eta2."""
    return 2 * p.d**2 / p.R * np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def input_map(s, p):
    """The 2x2 map with u = input_map (q, v2): the torques that make P eta' = q and
    Q eta' / d = v2 when N = 0, i.e. the inverse of [P; Q / d] M^-1 B."""
    Minv_B = np.linalg.solve(inertia(s, p), _B(p))
    return np.linalg.inv(np.vstack([P @ Minv_B, Q @ Minv_B / p.d]))


def _along(s, p):
    """P M^-1 N at s [m/s^2] (complex-safe: used with complex steps below)."""
    return P @ np.linalg.solve(inertia(s, p), coriolis(s, p))


def _rate(f, s, s_dot, step=1e-30):
    """d/dt f(s) along s' = s_dot, exact to rounding: the complex step Im f(s + i h s') / h."""
    return np.imag(f(s + 1j * step * s_dot)) / step


def _state_rate(s, q, v2, p):
    """s' with u = input_map (q, v2): kinematics and eta' = M^-1 (B u - N)."""
    theta = _heading(s, p)
    u = input_map(s, p) @ np.array([q, v2])
    eta_dot = np.linalg.solve(inertia(s, p), _B(p) @ u - coriolis(s, p))
    speed = np.sum(s[5:8])
    return np.concatenate([[speed * np.cos(theta), speed * np.sin(theta),
                            2 * s[5] / p.R, 2 * s[6] / p.R, s[7] / p.R], eta_dot])


def h(s, p):
    """The coefficient of v2 in d/dt (P M^-1 N): that derivative along s' with q = 0,
    v2 = 1 minus the one with v2 = 0 (it is affine in v2)."""
    with_v2 = _rate(lambda z: _along(z, p), s, _state_rate(s, 0.0, 1.0, p))
    without = _rate(lambda z: _along(z, p), s, _state_rate(s, 0.0, 0.0, p))
    return with_v2 - without


def output_velocity(s, p):
    """y' = eta123 (cos theta, sin theta) [m/s]."""
    theta = _heading(s, p)
    return np.sum(s[5:8]) * np.array([np.cos(theta), np.sin(theta)])


def output_acceleration(s, q, p):
    """y'' = (q - P M^-1 N) (cos, sin) + eta123 theta' (-sin, cos) [m/s^2]."""
    theta = _heading(s, p)
    theta_rate = (s[6] - s[5]) / p.d
    return ((q - _along(s, p)) * np.array([np.cos(theta), np.sin(theta)])
            + np.sum(s[5:8]) * theta_rate * np.array([-np.sin(theta), np.cos(theta)]))


def decoupling_matrix(s, q, p):
    """D with y''' = g + D (q', v2): [[cos, -y2' - h cos], [sin, y1' - h sin]] (q unused)."""
    del q
    theta = _heading(s, p)
    yd = output_velocity(s, p)
    hh = h(s, p)
    return np.array([[np.cos(theta), -yd[1] - hh * np.cos(theta)],
                     [np.sin(theta), yd[0] - hh * np.sin(theta)]])


def drift(s, q, p):
    """g = y''' with q' = 0 and v2 = 0 [m/s^3]: the rate of y''(s, q) along s' with
    u = input_map (q, 0), q held."""
    return _rate(lambda z: output_acceleration(z, q, p), s, _state_rate(s, q, 0.0, p))

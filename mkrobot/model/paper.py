"""The MK robot's kinematics and dynamics (paper eqs. 1-2) as CasADi SX expressions.

State ``s = (x, y, phi1, phi2, alpha, eta1, eta2, eta3)``: position [m], wheel angles
relative to the body [rad], body swing [rad], and the velocity coordinates eta [m/s].
Inputs ``u = (u1, u2)``: wheel torques [N m] measured against the body.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import casadi as ca

from mkrobot.params import RobotParams

STATE_NAMES = ("x", "y", "phi1", "phi2", "alpha", "eta1", "eta2", "eta3")
STATE_SIZE = len(STATE_NAMES)


@dataclass(frozen=True)
class MKModel:
    """The MK robot model for one set of parameters.

    Methods take and return CasADi SX (or numbers that CasADi accepts); subclasses may
    override a single term, which is how the tests build perturbed models.
    """

    params: RobotParams = field(default_factory=RobotParams)

    @property
    def half_track(self) -> float:
        """d [m]."""
        return self.params.d

    @property
    def wheel_radius(self) -> float:
        """R [m]."""
        return self.params.R

    def body_inertia(self, alpha):
        """``J(alpha) = mc (l^2 sin^2 alpha + lc^2/3 + rc^2/2)`` [kg m^2]."""
        p = self.params
        return p.mc * (p.l**2 * ca.sin(alpha) ** 2 + p.lc**2 / 3 + p.rc**2 / 2)

    def inertia(self, alpha):
        """Inertia matrix ``M(alpha)``, 3x3 symmetric [kg m^2]."""
        p = self.params
        J = self.body_inertia(alpha)
        d2 = p.d**2
        m11 = (p.mc + 4 * p.mo / 3 + 8 * p.mk) * d2 + p.mk * p.R**2 + J
        m12 = (p.mc + 2 * p.mo / 3) * d2 - p.mk * p.R**2 - J
        m13 = (p.mc + p.mo + 4 * p.mk + p.mc * p.l / p.R * ca.cos(alpha)) * d2
        m33 = (p.mc + p.mo + 4 * p.mk + 2 * p.mc * p.l / p.R * ca.cos(alpha)
               + p.mc / p.R**2 * (p.l**2 + p.rc**2 / 2)) * d2
        return ca.vertcat(ca.horzcat(m11, m12, m13),
                          ca.horzcat(m12, m11, m13),
                          ca.horzcat(m13, m13, m33))

    def coriolis(self, alpha, eta):
        """Coriolis, centrifugal, gravity and viscous friction moments ``N(alpha, eta)`` [N m]."""
        p = self.params
        e1, e2, e3 = eta[0], eta[1], eta[2]
        w = e2 - e1
        sa, ca_ = ca.sin(alpha), ca.cos(alpha)
        d2, R = p.d**2, p.R
        n1 = (-p.mc * p.l * sa * (2 * e2 + e3) * w - 2 * p.mc * p.l**2 / R * sa * ca_ * e3 * w
              - p.mc * d2 * p.l * sa / R**2 * e3**2 + 4 * d2 * p.k1 / R**2 * e1)
        n2 = (p.mc * p.l * sa * (2 * e1 + e3) * w + 2 * p.mc * p.l**2 / R * sa * ca_ * e3 * w
              - p.mc * d2 * p.l * sa / R**2 * e3**2 + 4 * d2 * p.k2 / R**2 * e2)
        n3 = (-p.mc * p.l * sa / R * w**2 * (R + p.l * ca_) - p.mc * p.l * d2 / R**2 * sa * e3**2
              + p.mc * p.gravity * p.l * d2 / R * sa)
        return ca.vertcat(n1, n2, n3)

    def input_matrix(self):
        """Input matrix ``B = 2 d^2 / R [[1, 0], [0, 1], [0, 0]]`` [m]."""
        p = self.params
        return 2 * p.d**2 / p.R * ca.DM([[1, 0], [0, 1], [0, 0]])

    def heading(self, s):
        """Orientation ``theta = R / (2 d) (phi2 - phi1)`` [rad]."""
        p = self.params
        return p.R / (2 * p.d) * (s[3] - s[2])

    def kinematics(self, s):
        """Rates ``(xdot, ydot, phi1dot, phi2dot, alphadot)`` of eq. 1."""
        p = self.params
        eta123 = s[5] + s[6] + s[7]
        theta = self.heading(s)
        return ca.vertcat(eta123 * ca.cos(theta), eta123 * ca.sin(theta),
                          2 * s[5] / p.R, 2 * s[6] / p.R, s[7] / p.R)

    def dynamics(self, s, u):
        """Forward dynamics ``sdot = f(s, u)`` with ``etadot = M^-1 (B u - N)``."""
        alpha, eta = s[4], s[5:8]
        rhs = ca.mtimes(self.input_matrix(), u) - self.coriolis(alpha, eta)
        return ca.vertcat(self.kinematics(s), ca.solve(self.inertia(alpha), rhs))

    def potential(self, s):
        """Potential energy ``-mc g l d^2 cos(alpha)`` in the model's scaling [kg m^4/s^2]."""
        p = self.params
        return -p.mc * p.gravity * p.l * p.d**2 * ca.cos(s[4])

    def energy(self, s):
        """Energy ``E = 1/2 eta^T M eta - mc g l d^2 cos(alpha)`` in the model's scaling [kg m^4/s^2]."""
        eta = s[5:8]
        return 0.5 * ca.dot(eta, ca.mtimes(self.inertia(s[4]), eta)) + self.potential(s)

    def friction_power(self, s):
        """Power dissipated by viscous friction, ``eta^T (N - N|_{k1=k2=0})`` [kg m^4/s^3]."""
        alpha, eta = s[4], s[5:8]
        return ca.dot(eta, self.coriolis(alpha, eta) - self.frictionless().coriolis(alpha, eta))

    def frictionless(self) -> "MKModel":
        """The same model (and subclass) with ``k1 = k2 = 0``."""
        return dataclasses.replace(self, params=dataclasses.replace(self.params, k1=0.0, k2=0.0))

    def description(self) -> dict[str, float]:
        """The parameters baked into generated C (its banner)."""
        return self.params.as_dict()

    def cache_key(self) -> str:
        """Text equal for equal parameters (and model class)."""
        return f"{type(self).__name__}:{json.dumps(self.params.as_dict(), sort_keys=True)}"

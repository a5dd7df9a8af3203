"""The equations derived from a description with its quantities as values or SX symbols: the
model of a plant family (``simulation.plant.description_family``) whose parameters are the
description's quantities (``m_body``, ``z_body``, ``k1`` ...), and of the robustness screen.
"""
from __future__ import annotations

import casadi as ca

from mkrobot.model.mechanics.derived import quantity_expressions
from mkrobot.model.mechanics.description import RobotDescription


class QuantityModel:
    """M, N, B and the kinematics of ``robot`` with ``quantities`` (name -> number or SX) in
    place of its values (the others as described); the interface the plant needs of a model
    (``inertia``, ``coriolis``, ``input_matrix``, ``kinematics``, ``heading``, ``dynamics``).
    """

    def __init__(self, robot: RobotDescription, quantities: dict):
        self.robot = robot
        self.quantities = dict(quantities)
        self._alpha = ca.SX.sym("alpha")
        self._eta = ca.SX.sym("eta", 3)
        self._terms = quantity_expressions(robot, self._alpha, self._eta, self.quantities)
        values = {**dict(zip(*_names_values(robot))), **self.quantities}
        self.wheel_radius, self.half_track = values["R"], values["d"]

    def _at(self, expr, alpha, eta=None):
        old, new = [self._alpha], [alpha]
        if eta is not None:
            old.append(self._eta)
            new.append(eta)
        return ca.substitute(expr, ca.vertcat(*old), ca.vertcat(*new))

    def inertia(self, alpha):
        """``M(alpha)`` [kg m^2]."""
        return self._at(self._terms["inertia"], alpha)

    def coriolis(self, alpha, eta):
        """``N(alpha, eta)`` with gravity and friction [N m]."""
        t = self._terms
        return self._at(t["velocity"] + t["gravity"] + t["friction"], alpha, eta)

    def input_matrix(self):
        """``B`` [m]."""
        return self._terms["input_matrix"]

    def heading(self, s):
        """``theta = R / (2 d) (phi2 - phi1)`` [rad]."""
        return self.wheel_radius / (2 * self.half_track) * (s[3] - s[2])

    def kinematics(self, s):
        """``(x', y', phi1', phi2', alpha')`` of eq. 1."""
        R = self.wheel_radius
        eta123 = s[5] + s[6] + s[7]
        theta = self.heading(s)
        return ca.vertcat(eta123 * ca.cos(theta), eta123 * ca.sin(theta),
                          2 * s[5] / R, 2 * s[6] / R, s[7] / R)

    def dynamics(self, s, u):
        """``sdot`` with ``eta' = M^-1 (B u - N)``."""
        rhs = ca.mtimes(self.input_matrix(), u) - self.coriolis(s[4], s[5:8])
        return ca.vertcat(self.kinematics(s), ca.solve(self.inertia(s[4]), rhs))


def _names_values(robot: RobotDescription):
    from mkrobot.model.mechanics.derived import derive_equations

    eq = derive_equations(robot)
    return eq.names, eq.values

"""The MK robot's configuration, frames and constraints, for a robot description.

Configuration ``q = (X, Y, theta, alpha, phi1, phi2)``: the axle's centre on the ground [m],
heading, body swing, and the wheel angles relative to the body [rad]. Frames:

* heading ``H = Rz(theta)``; the axle's centre at ``(X, Y, R)``;
* body ``H Ry(alpha)``: positive alpha turns the body the way a wheel turns when it rolls
  forward; the parts are placed in it (x forward, y toward wheel 1, z up at alpha = 0);
* wheel i: ``H Ry(alpha + phi_i)`` centred at ``y = +d`` (wheel 1) or ``-d`` (wheel 2);
* rotor i: ``H Ry(alpha + n phi_i)`` (gear ratio n).

Velocity coordinates (the paper's eq. 1): ``X' = eta123 cos theta``, ``Y' = eta123 sin
theta``, ``theta' = (eta2 - eta1) / d``, ``alpha' = eta3 / R``, ``phi_i' = 2 eta_i / R``;
each wheel's contact point then has zero velocity (:func:`contact_velocities` shows it).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from mkrobot.model.mechanics.bodies import RigidBody, inertia_entries
from mkrobot.model.mechanics.description import DescriptionError, RobotDescription
from mkrobot.model.mechanics.lagrange import ConstrainedSystem, PlacedBody, angular_velocity

CONFIGURATION = ("X", "Y", "theta", "alpha", "phi1", "phi2")


def rot_z(angle) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rot_y(angle) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


class Quantities:
    """The description's numbers as named SX symbols (a zero stays the number 0).

    ``symbols`` and ``values`` list them in creation order; names follow
    ``docs/mechanics.md`` (``R``, ``d``, ``m_w``, ``m_<part>``, ``z_<part>`` ...).
    """

    def __init__(self) -> None:
        self.symbols: list[ca.SX] = []
        self.values: list[float] = []
        self._names: set[str] = set()

    def __call__(self, name: str, value: float):
        if name in self._names:
            raise DescriptionError(f"quantity {name!r} named twice: rename a part of the body")
        self._names.add(name)
        if value == 0:
            return ca.SX(0)
        symbol = ca.SX.sym(name)
        self.symbols.append(symbol)
        self.values.append(float(value))
        return symbol

    @property
    def vector(self) -> ca.SX:
        return ca.vertcat(*self.symbols) if self.symbols else ca.SX(0, 1)

    @property
    def names(self) -> list[str]:
        return [s.name() for s in self.symbols]


#: How each dimension of a shape is named: ``<prefix>_<part>``.
_DIM_PREFIX = {"radius": "r", "length": "L", "size_x": "sx", "size_y": "sy", "size_z": "sz",
               "Ixx": "Ixx", "Iyy": "Iyy", "Izz": "Izz", "Ixy": "Ixy", "Ixz": "Ixz",
               "Iyz": "Iyz"}


def _tensor(entries) -> ca.SX:
    xx, yy, zz, xy, xz, yz = entries
    return ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))


def _part(body: RigidBody, quantity: Quantities):
    """``(mass, tensor, com)`` of a part in symbols."""
    mass = quantity(f"m_{body.name}", body.mass)
    dims = {k: quantity(f"{_DIM_PREFIX[k]}_{body.name}", v) for k, v in body.dims}
    com = ca.vertcat(*(quantity(f"{axis}_{body.name}", c) for axis, c in zip("xyz", body.com)))
    return mass, _tensor(inertia_entries(body.shape, mass, dims, body.axis)), com


def wheel_placement(heading, axle, alpha, phi, offset) -> tuple[ca.SX, ca.SX]:
    """``(centre, frame)`` of a wheel at lateral ``offset`` turned by ``phi`` against the body."""
    return axle + ca.mtimes(heading, ca.vertcat(0, offset, 0)), ca.mtimes(heading,
                                                                       rot_y(alpha + phi))


def part_placement(heading, axle, alpha, com, swing) -> tuple[ca.SX, ca.SX]:
    """``(CoM, frame)`` of a part of the body: frame ``H Ry(swing alpha)``, CoM ``com`` in it."""
    frame = ca.mtimes(heading, rot_y(swing * alpha))
    return axle + ca.mtimes(frame, com), frame


@dataclass(frozen=True)
class RobotSystem:
    """The constrained system of a description, in symbols.

    Attributes
    ----------
    system : for :func:`~mkrobot.model.mechanics.lagrange.lagrange_dalembert`.
    quantities : the description's numbers as symbols.
    kappa : ``d^2``, the paper's scaling of the equations.
    wheel_centres, wheel_frames : per wheel, for the rolling constraint.
    radius : the wheel radius symbol.
    """

    system: ConstrainedSystem
    quantities: Quantities
    kappa: ca.SX
    wheel_centres: tuple[ca.SX, ca.SX]
    wheel_frames: tuple[ca.SX, ca.SX]
    radius: ca.SX


def robot_system(robot: RobotDescription) -> RobotSystem:
    """Place every body of ``robot`` by the configuration; see the module docstring."""
    quantity = Quantities()
    R = quantity("R", robot.wheels.radius)
    d = quantity("d", robot.wheels.half_track)
    q = ca.vertcat(*(ca.SX.sym(name) for name in CONFIGURATION))
    X, Y, theta, alpha, phi1, phi2 = (q[i] for i in range(6))
    eta = ca.vertcat(*(ca.SX.sym(f"eta{i}") for i in (1, 2, 3)))
    heading = rot_z(theta)
    axle = ca.vertcat(X, Y, R)
    bodies = []

    w = robot.wheels
    m_w = quantity("m_w", w.mass)
    if w.shape == "explicit":
        axial, diametral = quantity("Ia_w", w.inertia[0]), quantity("Id_w", w.inertia[1])
        wheel_tensor = _tensor((diametral, axial, diametral, 0, 0, 0))
    else:
        wheel_tensor = _tensor(inertia_entries(w.shape, m_w, {"radius": R}, "y"))
    centres, frames = [], []
    for side, phi in ((1, phi1), (-1, phi2)):
        centre, frame = wheel_placement(heading, axle, alpha, phi, side * d)
        centres.append(centre)
        frames.append(frame)
        bodies.append(PlacedBody(m_w, wheel_tensor, centre, frame))

    m = robot.motors
    rotor = quantity("I_r", m.rotor_inertia)
    gear = quantity("n", m.gear_ratio) if m.rotor_inertia != 0 else ca.SX(m.gear_ratio)
    if m.rotor_inertia != 0:
        for phi in (phi1, phi2):
            bodies.append(PlacedBody(0, _tensor((0, rotor, 0, 0, 0, 0)), axle,
                                     ca.mtimes(heading, rot_y(alpha + gear * phi))))

    for part in robot.bodies:
        mass, tensor, com = _part(part, quantity)
        position, frame = part_placement(heading, axle, alpha, com, part.swing)
        bodies.append(PlacedBody(mass, tensor, position, frame))

    k1, k2 = quantity("k1", m.friction[0]), quantity("k2", m.friction[1])
    g = quantity("g", robot.gravity)
    speed = eta[0] + eta[1] + eta[2]
    qdot = ca.vertcat(speed * ca.cos(theta), speed * ca.sin(theta), (eta[1] - eta[0]) / d,
                      eta[2] / R, 2 * eta[0] / R, 2 * eta[1] / R)
    damping = ca.diag(ca.vertcat(0, 0, 0, 0, k1, k2))
    input_force = ca.vertcat(ca.SX.zeros(4, 2), ca.SX.eye(2))
    system = ConstrainedSystem(q=q, eta=eta, velocity_map=ca.jacobian(qdot, eta),
                               bodies=tuple(bodies), gravity=g, damping=damping,
                               input_force=input_force)
    return RobotSystem(system, quantity, d * d, tuple(centres), tuple(frames), R)


def contact_velocities(robot: RobotSystem) -> ca.SX:
    """Velocity of each wheel's material point at its ground contact, 6 (wheel 1, wheel 2),
    with ``qdot = G eta``: zero for rolling without slipping."""
    system = robot.system
    qdot = ca.mtimes(system.velocity_map, system.eta)
    out = []
    for centre, frame in zip(robot.wheel_centres, robot.wheel_frames):
        omega = angular_velocity(frame, system.q, qdot, body_axes=False)
        out.append(ca.jtimes(centre, system.q, qdot)
                   + ca.cross(omega, ca.vertcat(0, 0, -robot.radius)))
    return ca.vertcat(*out)

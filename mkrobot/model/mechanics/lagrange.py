"""Lagrange-d'Alembert equations of rigid bodies under velocity constraints, by CasADi.

Knows no robot: a :class:`ConstrainedSystem` is the configuration ``q`` (n), velocity
coordinates ``eta`` (k) with ``qdot = G(q) eta``, the bodies placed as functions of ``q``,
gravity along ``-Z``, viscous friction and the inputs as generalized forces. From the kinetic
energy ``T = sum 1/2 m |p'|^2 + 1/2 w^T I w`` (``w`` the angular velocity in the body's axes,
``vee(R^T R')``) and the potential ``V = sum m g p_Z``, with ``M_q = d^2 T / dqdot^2``:

    M = kappa G^T M_q G
    N = kappa G^T (M_q G' eta + M_q' qdot - dT/dq + dV/dq + C qdot)
    B = kappa G^T F

so that ``M(q) eta' + N(q, eta) = B u``. ``kappa`` is a constant scaling of the equations.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class PlacedBody:
    """A rigid body placed by the configuration.

    Attributes
    ----------
    mass : [kg] (SX scalar or number).
    inertia : 3x3 tensor about the CoM in the body's axes [kg m^2].
    position : CoM in the ground frame, 3 (a function of ``q``) [m].
    rotation : the body's axes in the ground frame, 3x3 (a function of ``q``).
    """

    mass: object
    inertia: ca.SX
    position: ca.SX
    rotation: ca.SX


@dataclass(frozen=True)
class ConstrainedSystem:
    """Bodies, constraints and forces; see the module docstring.

    Attributes
    ----------
    q : configuration symbols (n).
    eta : velocity coordinates (k).
    velocity_map : ``G(q)``, n x k: ``qdot = G eta`` spans the admissible velocities.
    bodies : the placed bodies.
    gravity : [m/s^2] along -Z.
    damping : ``C``, n x n: viscous generalized force ``-C qdot``.
    input_force : ``F``, n x m: generalized force ``F u`` of the inputs.
    """

    q: ca.SX
    eta: ca.SX
    velocity_map: ca.SX
    bodies: tuple[PlacedBody, ...]
    gravity: object
    damping: ca.SX
    input_force: ca.SX


@dataclass(frozen=True)
class ReducedEquations:
    """``M eta' + N = B u`` with ``N = velocity + gravity + friction``; SX in ``q`` and ``eta``.

    ``kinetic`` and ``potential`` are ``kappa T`` and ``kappa V``: the energy in the
    equations' scaling.
    """

    inertia: ca.SX
    velocity: ca.SX
    gravity: ca.SX
    friction: ca.SX
    input_matrix: ca.SX
    kinetic: ca.SX
    potential: ca.SX


def vee(skew: ca.SX) -> ca.SX:
    """``(W32, W13, W21)`` of a 3x3 skew matrix ``W``."""
    return ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0])


def angular_velocity(rotation: ca.SX, q: ca.SX, qdot: ca.SX, body_axes: bool = True) -> ca.SX:
    """Angular velocity of a frame ``R(q)``: in its own axes ``vee(R^T R')``, or in the
    ground's ``vee(R' R^T)``."""
    rate = ca.reshape(ca.jtimes(ca.vec(rotation), q, qdot), 3, 3)
    return vee(ca.mtimes(rotation.T, rate) if body_axes else ca.mtimes(rate, rotation.T))


def kinetic_energy(system: ConstrainedSystem, qdot: ca.SX) -> ca.SX:
    """``T(q, qdot)`` of every body [J]."""
    total = 0
    for body in system.bodies:
        velocity = ca.jtimes(body.position, system.q, qdot)
        omega = angular_velocity(body.rotation, system.q, qdot)
        total += 0.5 * body.mass * ca.dot(velocity, velocity)
        total += 0.5 * ca.dot(omega, ca.mtimes(body.inertia, omega))
    return total


def potential_energy(system: ConstrainedSystem) -> ca.SX:
    """``V(q) = sum m g p_Z`` [J]."""
    return sum(system.gravity * body.mass * body.position[2] for body in system.bodies)


def constraint_acceleration(system: ConstrainedSystem) -> ca.SX:
    """``G' eta = (dG/dq G eta) eta``: the part of ``qddot`` at ``eta' = 0``."""
    admissible = ca.mtimes(system.velocity_map, system.eta)
    return ca.jtimes(admissible, system.q, admissible)


def lagrange_dalembert(system: ConstrainedSystem, kappa=1.0) -> ReducedEquations:
    """The projected equations of motion, scaled by ``kappa``; see the module docstring."""
    q, eta, G = system.q, system.eta, system.velocity_map
    qdot = ca.SX.sym("qdot", q.numel())
    T = kinetic_energy(system, qdot)
    V = potential_energy(system)
    momentum = ca.gradient(T, qdot)                      # M_q qdot
    mass_matrix = ca.jacobian(momentum, qdot)            # M_q(q)
    convective = ca.jtimes(momentum, q, qdot) - ca.gradient(T, q)   # M_q' qdot - dT/dq
    admissible = ca.mtimes(G, eta)
    g_rate_eta = constraint_acceleration(system)
    mass_matrix = ca.substitute(mass_matrix, qdot, admissible)
    convective = ca.substitute(convective, qdot, admissible)
    velocity = ca.mtimes(G.T, ca.mtimes(mass_matrix, g_rate_eta) + convective)
    return ReducedEquations(
        inertia=kappa * ca.mtimes([G.T, mass_matrix, G]),
        velocity=kappa * velocity,
        gravity=kappa * ca.mtimes(G.T, ca.gradient(V, q)),
        friction=kappa * ca.mtimes([G.T, system.damping, admissible]),
        input_matrix=kappa * ca.mtimes(G.T, system.input_force),
        kinetic=kappa * ca.substitute(T, qdot, admissible),
        potential=kappa * V)

"""Decoupling terms of dynamic linearization (paper section 3), derived with CasADi.

Nothing here is a closed form typed in: the outputs ``y = (x, y)`` are differentiated
along the extended vector field ``(sdot, qdot = v1)`` with ``u = input_map(alpha) (q, v2)``,
and ``y''' = g + D v`` is split by differentiation with respect to ``v``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from mkrobot.model import STATE_SIZE, RobotModel

#: Row vectors with ``P eta = eta123`` and ``Q eta = theta_dot`` (Q is scaled by 1/d).
P_ROW = (1.0, 1.0, 1.0)
Q_ROW = (-1.0, 1.0, 0.0)


@dataclass(frozen=True)
class DecouplingExpressions:
    """SX expressions of the decoupling terms in the symbols ``s`` (8), ``q`` and ``v`` (2)."""

    s: ca.SX
    q: ca.SX
    v: ca.SX
    input_map: ca.SX          #: 2x2, ``u = input_map (q, v2)`` [N m per m/s^2, N m per rad/s^2]
    torque: ca.SX             #: 2, ``u`` as a function of ``(s, q, v2)`` [N m]
    state_rate: ca.SX         #: 8, ``sdot`` with that ``u``
    output_velocity: ca.SX    #: 2, ``y'`` [m/s]
    output_acceleration: ca.SX  #: 2, ``y''`` [m/s^2], independent of v
    drift: ca.SX              #: 2, ``g`` [m/s^3]
    decoupling_matrix: ca.SX  #: 2x2, ``D``
    h: ca.SX                  #: coefficient of v2 in ``d/dt (P M^-1 N)``


@dataclass(frozen=True)
class DecouplingTerms:
    """CasADi Functions of the decoupling terms.

    ``output_velocity(s)``, ``output_acceleration(s, q)``, ``drift(s, q)``,
    ``decoupling_matrix(s)``, ``h(s)``, ``input_map(s)``; ``D`` and ``input_map`` are 2x2.
    """

    output_velocity: ca.Function
    output_acceleration: ca.Function
    drift: ca.Function
    decoupling_matrix: ca.Function
    h: ca.Function
    input_map: ca.Function


def derive_expressions(model: RobotModel) -> DecouplingExpressions:
    """Derive g, D, h, the input map and the output derivatives of ``model`` symbolically."""
    s = ca.SX.sym("s", STATE_SIZE)
    q = ca.SX.sym("q")
    v = ca.SX.sym("v", 2)
    alpha, eta = s[4], s[5:8]
    p_row = ca.DM(P_ROW).T
    q_row = ca.DM(Q_ROW).T / model.half_track

    inertia = model.inertia(alpha)
    inertia_inv_b = ca.solve(inertia, model.input_matrix())
    input_map = ca.inv(ca.vertcat(ca.mtimes(p_row, inertia_inv_b), ca.mtimes(q_row, inertia_inv_b)))
    torque = ca.mtimes(input_map, ca.vertcat(q, v[1]))
    state_rate = model.dynamics(s, torque)
    z = ca.vertcat(s, q)
    z_rate = ca.vertcat(state_rate, v[0])
    zero_v = ca.DM.zeros(2)

    y = s[0:2]
    output_velocity = ca.jtimes(y, s, state_rate)
    # y'' is independent of v: P M^-1 B input_map = [1, 0] and theta'' has no v either.
    output_acceleration = ca.substitute(ca.jtimes(output_velocity, s, state_rate), v, zero_v)
    third = ca.jtimes(output_acceleration, z, z_rate)
    drift = ca.substitute(third, v, zero_v)
    decoupling_matrix = ca.jacobian(third, v)

    p_inv_n = ca.mtimes(p_row, ca.solve(inertia, model.coriolis(alpha, eta)))
    h = ca.jacobian(ca.jtimes(p_inv_n, s, state_rate), v[1])

    return DecouplingExpressions(s=s, q=q, v=v, input_map=input_map, torque=torque,
                                 state_rate=state_rate, output_velocity=output_velocity,
                                 output_acceleration=output_acceleration, drift=drift,
                                 decoupling_matrix=decoupling_matrix, h=h)


def make_functions(expr: DecouplingExpressions) -> DecouplingTerms:
    """Wrap the expressions as CasADi Functions with named inputs and outputs."""
    s, q = expr.s, expr.q

    def fn(name, args, out):
        names = ["s", "q"][: len(args)]
        return ca.Function(name, args, [out], names, [name])

    return DecouplingTerms(
        output_velocity=fn("output_velocity", [s], expr.output_velocity),
        output_acceleration=fn("output_acceleration", [s, q], expr.output_acceleration),
        drift=fn("drift", [s, q], expr.drift),
        decoupling_matrix=fn("decoupling_matrix", [s], expr.decoupling_matrix),
        h=fn("h", [s], expr.h),
        input_map=fn("input_map", [s], expr.input_map),
    )


def derive(model: RobotModel) -> DecouplingTerms:
    """Derive the decoupling terms of ``model`` and return them as CasADi Functions."""
    return make_functions(derive_expressions(model))

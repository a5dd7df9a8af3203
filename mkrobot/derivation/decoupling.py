"""Decoupling terms of dynamic linearization (paper section 3), derived with CasADi.

Nothing here is a closed form typed in: the output ``y`` (the paper's ``(x, y)``, or another
of :mod:`mkrobot.outputs`) is differentiated along the extended vector field ``(sdot, xi',
qdot = v1)`` with ``u = input_map(alpha) (q, v2)``, ``input_map = (T M^-1 B)^-1`` for the
output's rows ``T``, and ``y''' = g + D v`` is split by differentiation with respect to ``v``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.outputs.tracked import AXLE, P_ROW, Q_ROW, Output  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class DecouplingExpressions:
    """SX expressions of the decoupling terms in the symbols ``s`` (8), ``xi`` (the output's
    own states; none for the axle), ``q`` and ``v`` (2)."""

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
    h: ca.SX                  #: coefficient of v2 in ``d/dt (T1 M^-1 N)``
    xi: ca.SX = None          #: the output's own states (0 x 1 for the axle)
    xi_rate: ca.SX = None     #: their rate ``xi'``
    position: ca.SX = None    #: 2, ``y`` [m]
    output: Output = AXLE


@dataclass(frozen=True)
class DecouplingTerms:
    """CasADi Functions of the decoupling terms.

    For the axle ``output_velocity(s)``, ``output_acceleration(s, q)``, ``drift(s, q)``,
    ``decoupling_matrix(s)``, ``h(s)``, ``input_map(s)``; for an output with states of its
    own, ``xi`` follows ``s`` in every argument list but ``input_map``'s. ``D`` and
    ``input_map`` are 2x2.
    """

    output_velocity: ca.Function
    output_acceleration: ca.Function
    drift: ca.Function
    decoupling_matrix: ca.Function
    h: ca.Function
    input_map: ca.Function


def derive_expressions(model: RobotModel, output: Output = AXLE) -> DecouplingExpressions:
    """Derive g, D, h, the input map and the output derivatives of ``model`` for ``output``
    symbolically."""
    s = ca.SX.sym("s", STATE_SIZE)
    q = ca.SX.sym("q")
    v = ca.SX.sym("v", 2)
    xi = ca.SX.sym("xi", len(output.state_names))
    alpha, eta = s[4], s[5:8]
    if output is AXLE or output == AXLE:
        p_row = ca.DM(P_ROW).T
        q_row = ca.DM(Q_ROW).T / model.half_track
    else:
        rows = output.rows(model)
        p_row, q_row = ca.DM(rows[0]).T, ca.DM(rows[1]).T

    inertia = model.inertia(alpha)
    inertia_inv_b = ca.solve(inertia, model.input_matrix())
    input_map = ca.inv(ca.vertcat(ca.mtimes(p_row, inertia_inv_b), ca.mtimes(q_row, inertia_inv_b)))
    torque = ca.mtimes(input_map, ca.vertcat(q, v[1]))
    state_rate = model.dynamics(s, torque)
    xi_rate = output.state_rate(s, xi, model)
    position = ca.vertcat(s, xi)
    position_rate = ca.vertcat(state_rate, xi_rate)
    z = ca.vertcat(s, xi, q)
    z_rate = ca.vertcat(state_rate, xi_rate, v[0])
    zero_v = ca.DM.zeros(2)

    y = output.position(s, xi, model)
    output_velocity = ca.jtimes(y, position, position_rate)
    # y'' is independent of v: T1 M^-1 B input_map = [1, 0], and the output's y' depends on
    # eta through T eta only
    output_acceleration = ca.substitute(ca.jtimes(output_velocity, position, position_rate),
                                        v, zero_v)
    third = ca.jtimes(output_acceleration, z, z_rate)
    drift = ca.substitute(third, v, zero_v)
    decoupling_matrix = ca.jacobian(third, v)

    p_inv_n = ca.mtimes(p_row, ca.solve(inertia, model.coriolis(alpha, eta)))
    h = ca.jacobian(ca.jtimes(p_inv_n, s, state_rate), v[1])

    return DecouplingExpressions(s=s, q=q, v=v, input_map=input_map, torque=torque,
                                 state_rate=state_rate, output_velocity=output_velocity,
                                 output_acceleration=output_acceleration, drift=drift,
                                 decoupling_matrix=decoupling_matrix, h=h, xi=xi,
                                 xi_rate=xi_rate, position=y, output=output)


def make_functions(expr: DecouplingExpressions) -> DecouplingTerms:
    """Wrap the expressions as CasADi Functions with named inputs and outputs."""
    s, q = expr.s, expr.q
    xi = expr.xi if expr.xi is not None and expr.xi.numel() else None

    def fn(name, args, out):
        names = ["s", "q"][: len(args)]
        if xi is not None and name != "input_map":
            args, names = [args[0], xi, *args[1:]], [names[0], "xi", *names[1:]]
        return ca.Function(name, args, [out], names, [name])

    return DecouplingTerms(
        output_velocity=fn("output_velocity", [s], expr.output_velocity),
        output_acceleration=fn("output_acceleration", [s, q], expr.output_acceleration),
        drift=fn("drift", [s, q], expr.drift),
        decoupling_matrix=fn("decoupling_matrix", [s], expr.decoupling_matrix),
        h=fn("h", [s], expr.h),
        input_map=fn("input_map", [s], expr.input_map),
    )


def derive(model: RobotModel, output: Output = AXLE) -> DecouplingTerms:
    """Derive the decoupling terms of ``model`` for ``output`` as CasADi Functions."""
    return make_functions(derive_expressions(model, output))

"""The derivation as a user of a symbolic code generator writes it, in that library's own
symbols: the model's closed forms (M, N, B and the kinematics, eqs. 1-2) typed into the
library (here translated from the model's small SX graphs, :mod:`.bridge`), then the
library's own Jacobians and substitutions for y', y'', y''' = g + D v, the input map and
M^-1 by the adjugate over the determinant (one reciprocal each; neither wrenfold nor
SymForce's symengine backend has a symbolic inverse that avoids nested divisions), the
regulator and the robust law. Nothing of CasADi's expanded derivation reaches the peer:
each library simplifies and shares what it can of its own expressions.

This is the mathematics of :mod:`mkrobot.derivation.decoupling` (which differentiates along
the vector field with CasADi's ``jtimes``), written with Jacobians: ``y' = (dy/ds) f``,
``y'' = (dy'/ds) f`` at ``v = 0``, ``y''' = (dy''/dz) (f, v1)`` with ``z = (s, q)``, ``g`` its
value at ``v = 0`` and ``D`` its Jacobian in ``v``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from mkrobot.derivation.decoupling import P_ROW, Q_ROW
from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.reports.peers.bridge import SymbolicOps, translate


@dataclass(frozen=True)
class Algebra:
    """What the derivation needs of a peer's symbolic library.

    Attributes
    ----------
    ops : its literals, sin, cos and sqrt (for the model's closed forms).
    symbols : ``symbols(name, n)``, n fresh scalar symbols.
    jacobian : ``jacobian(exprs, variables)``, the rows ``d expr_i / d variable_j``.
    subs : ``subs(expr, pairs)``, ``expr`` with each ``(symbol, value)`` substituted.
    """

    ops: SymbolicOps
    symbols: Callable[[str, int], list]
    jacobian: Callable[[Sequence, Sequence], list[list]]
    subs: Callable[[Any, list[tuple[Any, Any]]], Any]


def _matmul(a, b):
    return [[sum((a[i][k] * b[k][j] for k in range(1, len(b))), a[i][0] * b[0][j])
             for j in range(len(b[0]))] for i in range(len(a))]


def _column(values) -> list[list]:
    return [[v] for v in values]


def inverse(m) -> list[list]:
    """``m^-1`` (2x2 or 3x3) as the adjugate times one reciprocal of the determinant."""
    if len(m) == 2:
        inv_det = 1 / (m[0][0] * m[1][1] - m[0][1] * m[1][0])
        return [[m[1][1] * inv_det, -m[0][1] * inv_det], [-m[1][0] * inv_det, m[0][0] * inv_det]]
    cof = [[(m[(i + 1) % 3][(j + 1) % 3] * m[(i + 2) % 3][(j + 2) % 3]
             - m[(i + 1) % 3][(j + 2) % 3] * m[(i + 2) % 3][(j + 1) % 3]) for j in range(3)]
           for i in range(3)]
    inv_det = 1 / (m[0][0] * cof[0][0] + m[0][1] * cof[0][1] + m[0][2] * cof[0][2])
    return [[cof[j][i] * inv_det for j in range(3)] for i in range(3)]


class _Model:
    """The model's closed forms in the peer's symbols."""

    def __init__(self, model: RobotModel, algebra: Algebra):
        self.ops = algebra.ops
        s, alpha, eta = ca.SX.sym("s", STATE_SIZE), ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
        self.kin = ca.Function("kinematics", [s], [ca.densify(model.kinematics(s))])
        self.inertia = ca.Function("M", [alpha], [ca.densify(model.inertia(alpha))])
        self.coriolis = ca.Function("N", [alpha, eta], [ca.densify(model.coriolis(alpha, eta))])
        self.B = np.array(ca.DM(model.input_matrix()))
        self.d = model.half_track

    def constant(self, value: float):
        return self.ops.constant(float(value))

    def terms(self, s):
        """``(kinematics (5), M (3x3 rows), N (3), B (3x2 rows))`` at the symbols ``s``."""
        (kin,) = translate(self.kin, [s], self.ops)
        (m,) = translate(self.inertia, [[s[4]]], self.ops)
        (n,) = translate(self.coriolis, [[s[4]], s[5:8]], self.ops)
        M = [[m[i + 3 * j] for j in range(3)] for i in range(3)]    # column-major
        B = [[self.constant(self.B[i, j]) for j in range(2)] for i in range(3)]
        return kin, M, n, B


def _rates(mdl: _Model, s, torque):
    """``sdot`` with the torque ``u`` (2): the kinematics and ``M^-1 (B u - N)``."""
    kin, M, N, B = mdl.terms(s)
    Bu = _matmul(B, _column(torque))
    eta_dot = _matmul(inverse(M), [[Bu[i][0] - N[i]] for i in range(3)])
    return [*kin, *(row[0] for row in eta_dot)]


def _decoupling(mdl: _Model, A: Algebra, s, q):
    """``(y', y'', g, D rows, input map rows, v)`` of dynamic linearization at ``(s, q)``."""
    v = A.symbols("v", 2)
    zero = mdl.constant(0.0)
    _, M, _, B = mdl.terms(s)
    minv_b = _matmul(inverse(M), B)
    rows = [[mdl.constant(c) for c in P_ROW], [mdl.constant(c / mdl.d) for c in Q_ROW]]
    G = inverse(_matmul(rows, minv_b))
    torque = [row[0] for row in _matmul(G, _column([q, v[1]]))]
    f = _rates(mdl, s, torque)
    ydot = [sum((a * b for a, b in zip(row[1:], f[1:])), row[0] * f[0])
            for row in A.jacobian(s[0:2], s)]
    yddot = [A.subs(sum((a * b for a, b in zip(row[1:], f[1:])), row[0] * f[0]), [(v[1], zero)])
             for row in A.jacobian(ydot, s)]
    z_rate = [*f, v[0]]
    third = [sum((a * b for a, b in zip(row[1:], z_rate[1:])), row[0] * z_rate[0])
             for row in A.jacobian(yddot, [*s, q])]
    g = [A.subs(t, [(v[0], zero), (v[1], zero)]) for t in third]
    return ydot, yddot, g, A.jacobian(third, v), G


def _regulator(s, ydot, yddot, ref, gains):
    return [ref[6 + i] - gains[3 * i + 2] * (yddot[i] - ref[4 + i])
            - gains[3 * i + 1] * (ydot[i] - ref[2 + i]) - gains[3 * i] * (s[i] - ref[i])
            for i in range(2)]


def _robust_law(D, g, w, eps):
    """``v = D^T (D D^T + diag(eps))^-1 (w - g)`` (eq. 9)."""
    r = [w[0] - g[0], w[1] - g[1]]
    a11 = D[0][0] * D[0][0] + D[0][1] * D[0][1] + eps[0]
    a22 = D[1][0] * D[1][0] + D[1][1] * D[1][1] + eps[1]
    a12 = D[0][0] * D[1][0] + D[0][1] * D[1][1]
    inv_det = 1 / (a11 * a22 - a12 * a12)
    z0 = (a22 * r[0] - a12 * r[1]) * inv_det
    z1 = (a11 * r[1] - a12 * r[0]) * inv_det
    return [D[0][0] * z0 + D[1][0] * z1, D[0][1] * z0 + D[1][1] * z1]


#: The functions derived, with the reference's inputs and outputs
#: (``exports.reference_functions``).
FUNCTIONS = ("decoupling", "control_robust", "dynamics")


def derive_function(model: RobotModel, algebra: Algebra, name: str, inputs: list[list]) -> list[list]:
    """The outputs of reference function ``name`` in the peer's symbols, from its inputs (one
    list of scalar symbols per input, as the reference orders them): ``decoupling(s, q) ->
    (g, D row-major)``, ``control_robust(s, q, ref, gains, eps) -> (u, qdot)``,
    ``dynamics(s, u) -> sdot``."""
    mdl = _Model(model, algebra)
    if name == "dynamics":
        s, u = inputs
        return [_rates(mdl, s, u)]
    s, (q,) = inputs[0], inputs[1]
    ydot, yddot, g, D, G = _decoupling(mdl, algebra, s, q)
    if name == "decoupling":
        return [g, [D[0][0], D[0][1], D[1][0], D[1][1]]]
    if name != "control_robust":
        raise ValueError(f"{name}: not derived naturally (one of {', '.join(FUNCTIONS)})")
    ref, gains, eps = inputs[2:]
    v = _robust_law(D, g, _regulator(s, ydot, yddot, ref, gains), eps)
    u = [row[0] for row in _matmul(G, _column([q, v[1]]))]
    return [u, [v[0]]]


__all__ = ["Algebra", "FUNCTIONS", "derive_function", "inverse"]

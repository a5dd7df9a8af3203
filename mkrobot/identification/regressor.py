"""The equations of motion written linear in the model's standard parameters.

``M(alpha) eta' + N(alpha, eta) = B u`` is a polynomial in the model's parameters (the
printed model's ``mc mo mk l lc rc k1 k2``, or a description's quantities). With the
*calibrated* ones (``R``, ``d``, gravity, a gear ratio) held at their values, every term is
a product of a **standard parameter** (a monomial of the unknown ones: ``m_body``,
``m_body z_body``, ``m_body z_body^2``, ``k1`` ...) and a function of the state:

    sum_j Y_j(alpha, eta, eta') pi_j + Y_0(alpha, eta, eta') = B u.

:func:`regressor_of` derives the ``Y_j`` symbolically from the model (the description's
collected polynomials, ``model/mechanics/polynomial.py``, or the printed model's SX expanded
the same way) and returns them as CasADi Functions, with the split used by the windowed form
(``windows.py``): ``Y_j = m_j(alpha) eta' + n_j(alpha, eta)``, where ``m_j`` is the part of
M that multiplies ``pi_j``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from types import SimpleNamespace

import casadi as ca
import numpy as np

from mkrobot.model.mechanics.polynomial import Poly, expand, is_trig, to_sx

#: Quantities that are calibrated, not identified, unless asked: wheel radius and half track
#: (measured with a rule: the odometry's calibration), gravity, the gear ratio.
CALIBRATED = ("R", "d", "g", "gravity", "n")
#: The printed model's parameters in :class:`~mkrobot.params.RobotParams` order.
PRINTED_PARAMETERS = ("R", "d", "l", "lc", "rc", "mc", "mo", "mk", "k1", "k2", "gravity")
_STATE_ATOMS = ("alpha", "eta1", "eta2", "eta3")


class RegressorError(ValueError):
    """A model or a choice of unknowns the identification cannot use; one line."""


def _is_state(atom: str) -> bool:
    return is_trig(atom) or atom in _STATE_ATOMS


@dataclass(frozen=True)
class ModelPolynomials:
    """A model's M (3x3), N (3) and B (3x2) as polynomials in its parameters and the state.

    Attributes
    ----------
    kind : ``"params"`` (the printed model) or ``"robot"`` (a description).
    names : the parameters (quantities), in the model's order.
    values : their values in the model [SI].
    inertia, forces, input_matrix : the entries, as :class:`Poly` in ``names``,
        ``sin(alpha)``, ``cos(alpha)``, ``eta1..3``.
    """

    kind: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    inertia: tuple[tuple[Poly, ...], ...]
    forces: tuple[Poly, ...]
    input_matrix: tuple[tuple[Poly, ...], ...]

    @property
    def value_map(self) -> dict[str, float]:
        return dict(zip(self.names, self.values))


def model_polynomials(model) -> ModelPolynomials:
    """The polynomials of an :class:`~mkrobot.model.MKModel` or a
    :class:`~mkrobot.model.mechanics.DerivedModel` (its quantity overrides included).

    Raises
    ------
    RegressorError
        For another kind of model.
    """
    if hasattr(model, "quantity_values"):
        eq = model.equations
        values = model.quantity_values()
        if not model.with_friction:
            raise RegressorError("a frictionless model: identify the model with its friction")
        forces = tuple(v + g + f for v, g, f in zip(eq.velocity, eq.gravity, eq.friction))
        return ModelPolynomials("robot", eq.names, tuple(values[n] for n in eq.names),
                                eq.inertia, forces, eq.input_matrix)
    if hasattr(model, "params") and hasattr(model.params, "as_dict"):
        return _printed_polynomials(model)
    raise RegressorError(f"{type(model).__name__}: not a model the identification knows "
                         "(the printed MKModel or a DerivedModel)")


def _printed_polynomials(model) -> ModelPolynomials:
    """The printed model's SX with every parameter a symbol, expanded into polynomials."""
    values = model.params.as_dict()
    symbols = {k: ca.SX.sym(k) for k in PRINTED_PARAMETERS}
    symbolic = type(model)(params=SimpleNamespace(**symbols))
    alpha = ca.SX.sym("alpha")
    eta = ca.vertcat(*(ca.SX.sym(f"eta{i}") for i in (1, 2, 3)))
    inertia = expand(symbolic.inertia(alpha))
    forces = expand(symbolic.coriolis(alpha, eta))
    B = expand(symbolic.input_matrix())
    return ModelPolynomials(
        "params", PRINTED_PARAMETERS, tuple(float(values[k]) for k in PRINTED_PARAMETERS),
        tuple(tuple(inertia[j * 3 + i] for j in range(3)) for i in range(3)), tuple(forces),
        tuple(tuple(B[j * 3 + i] for j in range(2)) for i in range(3)))


def monomial_text(monomial, order: tuple[str, ...] = ()) -> str:
    """``m_body*z_body^2`` for ``(("m_body", 1), ("z_body", 2))``; the factors in the order
    of ``order`` (the model's parameters), others by name."""
    rank = {n: i for i, n in enumerate(order)}
    factors = sorted(monomial, key=lambda f: (rank.get(f[0], len(rank)), f[0]))
    return "*".join(a if e == 1 else f"{a}^{e}" for a, e in factors) or "1"


def _split(poly: Poly) -> dict:
    """parameter monomial -> state polynomial."""
    out: dict = {}
    for m, c in poly.terms.items():
        params = tuple((a, e) for a, e in m if not _is_state(a))
        state = tuple((a, e) for a, e in m if _is_state(a))
        group = out.setdefault(params, {})
        group[state] = group.get(state, Fraction(0)) + c
    return {k: Poly(v) for k, v in out.items()}


@dataclass(frozen=True)
class Regressor:
    """The equations of one model linear in its standard parameters.

    Attributes
    ----------
    polynomials : the model's.
    unknown : the parameters identified (the others held at their values).
    standard : the standard parameters, monomials of ``unknown`` (``(name, exponent)``
        tuples), in a fixed order: fewer factors first, then the model's order.
    """

    polynomials: ModelPolynomials
    unknown: tuple[str, ...]
    standard: tuple[tuple[tuple[str, int], ...], ...]
    _inertia: tuple   # per standard parameter (and the known part last): 3x3 state polys
    _forces: tuple    # the same for N: 3 state polys

    @property
    def names(self) -> tuple[str, ...]:
        """The standard parameters as text (``m_body*z_body``)."""
        return tuple(monomial_text(m, self.polynomials.names) for m in self.standard)

    @property
    def wheel_radius(self) -> float:
        return self.polynomials.value_map["R"]

    def standard_values(self, values: dict | None = None) -> np.ndarray:
        """The standard parameters at ``values`` (name -> value; missing: the model's)."""
        merged = {**self.polynomials.value_map, **(values or {})}
        return np.array([math.prod(merged[a] ** e for a, e in m) for m in self.standard])

    def standard_expression(self, symbols: dict) -> ca.SX:
        """The standard parameters as SX of ``symbols`` (unknown name -> SX)."""
        return ca.vertcat(*(math.prod((symbols[a] ** e for a, e in m), start=ca.SX(1))
                            for m in self.standard))

    @cached_property
    def input_matrix(self) -> np.ndarray:
        """``B`` [m] at the calibrated values."""
        values = {k: v for k, v in self.polynomials.value_map.items() if k not in self.unknown}
        B = np.zeros((3, 2))
        for i, row in enumerate(self.polynomials.input_matrix):
            for j, p in enumerate(row):
                rest = p.substitute(values)
                if set(rest.terms) - {()}:
                    raise RegressorError("the input matrix depends on the state or on an "
                                         "unknown: not a model of this identification")
                B[i, j] = float(rest.terms.get((), 0))
        return B

    @cached_property
    def functions(self) -> dict[str, ca.Function]:
        """CasADi Functions of ``(alpha, eta[3], etadot[3])`` or ``(alpha, eta[3])``:

        * ``pointwise``: ``Y`` (3 x p) and ``Y0`` (3), ``Y pi + Y0 = B u``;
        * ``momentum``: ``P`` (3 x p) and ``P0``: ``m_j(alpha) eta``;
        * ``rest``: ``Q`` and ``Q0``: ``n_j(alpha, eta) - (dm_j/dalpha) eta eta3 / R``,

        so that ``Y_j = d/dt P_j + Q_j`` along a motion (``alpha' = eta3 / R``).
        """
        alpha = ca.SX.sym("alpha")
        eta, etadot = ca.SX.sym("eta", 3), ca.SX.sym("etadot", 3)
        symbols = {"alpha": alpha, "eta1": eta[0], "eta2": eta[1], "eta3": eta[2]}
        R = self.wheel_radius
        P, Q, Y = [], [], []
        for inertia, forces in zip(self._inertia, self._forces):
            m = ca.vertcat(*(ca.horzcat(*(to_sx(p, symbols) for p in row)) for row in inertia))
            n = ca.vertcat(*(to_sx(p, symbols) for p in forces))
            p_col = ca.mtimes(m, eta)
            dm = ca.jacobian(ca.vec(m), alpha).reshape((3, 3))
            P.append(p_col)
            Q.append(n - ca.mtimes(dm, eta) * eta[2] / R)
            Y.append(ca.mtimes(m, etadot) + n)
        cols = len(self.standard)

        def matrix(parts):
            return ca.densify(ca.horzcat(*parts[:cols])) if cols else ca.SX(3, 0)

        jump = ca.SX.sym("jump", 3)
        dQ = [ca.jtimes(q, eta, jump) for q in Q]
        inertia = [ca.vertcat(*(ca.horzcat(*(to_sx(p, symbols) for p in row)) for row in part))
                   for part in self._inertia]
        weights = ca.SX.sym("pi", cols)
        z = ca.vertcat(alpha, eta)
        q_total = (ca.mtimes(matrix(Q), weights) if cols else 0) + Q[cols]
        p_total = (ca.mtimes(matrix(P), weights) if cols else 0) + P[cols]
        return {
            "sensitivity": ca.Function(
                "sensitivity", [alpha, eta, weights],
                [ca.densify(ca.jacobian(q_total, z)), ca.densify(ca.jacobian(p_total, z))],
                ["alpha", "eta", "pi"], ["dQ", "dP"]),
            "inertia": ca.Function("inertia", [alpha], [ca.densify(ca.horzcat(*inertia))], ["alpha"],
                                   ["M_parts"]),
            "rest_rate": ca.Function("rest_rate", [alpha, eta, jump], [matrix(dQ), ca.densify(dQ[cols])],
                                     ["alpha", "eta", "jump"], ["dQ", "dQ0"]),
            "pointwise": ca.Function("pointwise", [alpha, eta, etadot],
                                     [matrix(Y), ca.densify(Y[cols])], ["alpha", "eta", "etadot"],
                                     ["Y", "Y0"]),
            "momentum": ca.Function("momentum", [alpha, eta], [matrix(P), ca.densify(P[cols])],
                                    ["alpha", "eta"], ["P", "P0"]),
            "rest": ca.Function("rest", [alpha, eta], [matrix(Q), ca.densify(Q[cols])],
                                ["alpha", "eta"], ["Q", "Q0"]),
        }

    def inertia(self, alpha: float, standard: np.ndarray) -> np.ndarray:
        """``M(alpha)`` [kg m^2] at standard parameters ``standard`` (the known part added)."""
        parts = np.asarray(self.functions["inertia"](alpha)).reshape(3, -1, 3)
        weights = np.append(np.asarray(standard, dtype=float), 1.0)
        return np.einsum("ipj,p->ij", parts, weights)

    def inertia_at(self, alpha, standard: np.ndarray) -> np.ndarray:
        """``M`` at every ``alpha`` (n,): ``(n, 3, 3)``, as :meth:`inertia`."""
        parts, = evaluate_samples(self.functions["inertia"], np.asarray(alpha, dtype=float))
        parts = parts.reshape(len(parts), 3, -1, 3)        # (n, i, part, j)
        weights = np.append(np.asarray(standard, dtype=float), 1.0)
        return np.einsum("nipj,p->nij", parts, weights)

    def pointwise(self, alpha, eta, etadot) -> tuple[np.ndarray, np.ndarray]:
        """``(Y, Y0)`` stacked over samples: ``(3 n, p)`` and ``(3 n,)``, rows sample-major."""
        return _mapped(self.functions["pointwise"], alpha, eta, etadot)

    def sensitivity(self, alpha, eta, standard: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(d(Q pi + Q0)/dz, d(P pi + P0)/dz)`` per sample, ``z = (alpha, eta)``: ``(n, 3,
        4)`` each, at standard parameters ``standard``."""
        weights = np.broadcast_to(np.asarray(standard, dtype=float), (len(alpha), len(standard)))
        return tuple(evaluate_samples(self.functions["sensitivity"], alpha, eta, weights))

    def momentum(self, alpha, eta) -> tuple[np.ndarray, np.ndarray]:
        """``(P, P0)`` per sample: ``(n, 3, p)``, ``(n, 3)``."""
        return _mapped(self.functions["momentum"], alpha, eta, shaped=True)

    def rest_rate(self, alpha, eta, jump) -> tuple[np.ndarray, np.ndarray]:
        """``(dQ/deta jump, dQ0/deta jump)`` per sample: ``(n, 3, p)``, ``(n, 3)``."""
        return _mapped(self.functions["rest_rate"], alpha, eta, jump, shaped=True)

    def momentum_rest(self, alpha, eta) -> tuple[np.ndarray, ...]:
        """``(P, P0, Q, Q0)`` per sample: ``(n, 3, p)``, ``(n, 3)``, ``(n, 3, p)``, ``(n, 3)``."""
        P, P0 = _mapped(self.functions["momentum"], alpha, eta, shaped=True)
        Q, Q0 = _mapped(self.functions["rest"], alpha, eta, shaped=True)
        return P, P0, Q, Q0


def evaluate_samples(fn: ca.Function, *args) -> list[np.ndarray]:
    """Evaluate ``fn`` at every sample: ``args[i]`` is ``(n, rows_i)`` (or ``(n,)``), one row
    per sample; each output comes back as ``(n, rows, cols)``. One call of the mapped
    Function on numpy buffers (no conversion through CasADi's matrices)."""
    columns = [np.ascontiguousarray(np.asarray(a, dtype=float).reshape(len(args[0]), -1))
               for a in args]
    n = len(columns[0])
    if n == 0:
        return [np.zeros((0, fn.size1_out(j), fn.size2_out(j))) for j in range(fn.n_out())]
    mapped = fn.map(n)
    buffer, run = mapped.buffer()
    flat_in = [c.reshape(-1) for c in columns]
    for i, c in enumerate(flat_in):
        buffer.set_arg(i, memoryview(c))
    outputs = []
    for j in range(fn.n_out()):
        rows, cols = fn.size1_out(j), fn.size2_out(j)
        out = np.zeros(n * rows * cols)
        buffer.set_res(j, memoryview(out))
        outputs.append((out, rows, cols))
    run()
    if buffer.ret() != 0:
        raise RuntimeError(f"{fn.name()}: evaluation failed ({buffer.ret()})")
    return [out.reshape(n, cols, rows).transpose(0, 2, 1) for out, rows, cols in outputs]


def _mapped(fn: ca.Function, *args, shaped: bool = False):
    """``(matrix, vector)`` outputs of ``fn`` at every sample: ``(n, 3, p)`` and ``(n, 3)``
    (``shaped``), else stacked ``(3 n, p)`` and ``(3 n,)``, rows sample-major."""
    mat, vec = evaluate_samples(fn, *args)
    vec = vec[:, :, 0]
    if shaped:
        return mat, vec
    n, _, p = mat.shape
    return mat.reshape(3 * n, p), vec.reshape(3 * n)


def regressor_of(model, unknown: tuple[str, ...] | None = None) -> Regressor:
    """The regressor of ``model`` with ``unknown`` identified (default: every parameter but
    :data:`CALIBRATED`).

    Raises
    ------
    RegressorError
        For an unknown that is not a parameter of the model, a calibrated quantity asked to
        be identified while B depends on it, or a model with nothing left to identify.
    """
    polys = model_polynomials(model)
    if unknown is None:
        unknown = tuple(n for n in polys.names if n not in CALIBRATED)
    bad = [n for n in unknown if n not in polys.names]
    if bad:
        raise RegressorError(f"{bad[0]}: not a parameter of the model (its parameters: "
                             f"{' '.join(polys.names)})")
    unknown = tuple(n for n in polys.names if n in unknown)
    if not unknown:
        raise RegressorError("nothing to identify: every parameter is held")
    known = {k: v for k, v in polys.value_map.items() if k not in unknown}
    order = {n: i for i, n in enumerate(polys.names)}
    groups: dict = {}

    def collect(poly: Poly, slot):
        for monomial, state in _split(poly.substitute(known)).items():
            groups.setdefault(monomial, {})[slot] = state

    for i, row in enumerate(polys.inertia):
        for j, p in enumerate(row):
            collect(p, ("M", i, j))
    for i, p in enumerate(polys.forces):
        collect(p, ("N", i))
    for monomial in groups:
        if any(e < 0 for _, e in monomial):
            raise RegressorError(f"{monomial_text(monomial)}: the equations divide by an "
                                 "unknown; hold it (calibrate it) instead")
    standard = sorted((m for m in groups if m),
                      key=lambda m: (sum(e for _, e in m), [order[a] for a, _ in m]))
    inertia, forces = [], []
    for m in (*standard, ()):
        slots = groups.get(m, {})
        inertia.append(tuple(tuple(slots.get(("M", i, j), Poly()) for j in range(3))
                             for i in range(3)))
        forces.append(tuple(slots.get(("N", i), Poly()) for i in range(3)))
    reg = Regressor(polys, unknown, tuple(standard), tuple(inertia), tuple(forces))
    reg.input_matrix  # noqa: B018  (raises for a B that depends on an unknown)
    return reg


__all__ = ["CALIBRATED", "ModelPolynomials", "Regressor", "RegressorError", "model_polynomials",
           "monomial_text", "regressor_of"]

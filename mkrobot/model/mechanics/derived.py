"""M(alpha), N(alpha, eta) and B derived from a robot description, as a model object.

:func:`derive_equations` places the bodies (``placement``), projects the Lagrange-d'Alembert
equations on the paper's velocity coordinates (``lagrange``, scaling ``kappa = d^2``: the
paper's ``B = 2 d^2 / R [e1 e2]`` is ``d^2 G^T F``), fixes the configuration the equations
cannot depend on (X = Y = theta = phi1 = phi2 = 0; ``checks.invariance`` proves it) and
expands every entry into a collected polynomial in the description's quantities, sin(alpha),
cos(alpha) and eta (``polynomial``). :class:`DerivedModel` evaluates those polynomials at the
description's values and has the interface of :class:`mkrobot.model.MKModel`.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca

from mkrobot.model.mechanics.description import DescriptionError, RobotDescription
from mkrobot.model.mechanics.lagrange import ReducedEquations, lagrange_dalembert
from mkrobot.model.mechanics.placement import CONFIGURATION, RobotSystem, robot_system
from mkrobot.model.mechanics.polynomial import Poly, expand, to_sx


@dataclass(frozen=True)
class DerivedEquations:
    """The derived equations of one description.

    Attributes
    ----------
    robot : the description.
    names, values : its quantities (symbol names, SI values).
    inertia : 3x3 polynomials, ``M`` [kg m^2]; ``velocity``, ``gravity``, ``friction``: 3 each,
        the parts of ``N`` [N m]; ``input_matrix`` 3x2 ``B`` [m]; ``kinetic``, ``potential``:
        the energy in the equations' scaling [kg m^4/s^2]. All in the symbols.
    raw : the unexpanded CasADi expressions (full configuration), for the checks.
    system : the placed bodies and constraints.
    """

    robot: RobotDescription
    names: tuple[str, ...]
    values: tuple[float, ...]
    inertia: tuple[tuple[Poly, ...], ...]
    velocity: tuple[Poly, ...]
    gravity: tuple[Poly, ...]
    friction: tuple[Poly, ...]
    input_matrix: tuple[tuple[Poly, ...], ...]
    kinetic: Poly
    potential: Poly
    raw: ReducedEquations
    system: RobotSystem

    @property
    def value_map(self) -> dict[str, float]:
        return dict(zip(self.names, self.values))

    def numeric(self, poly: Poly) -> Poly:
        """``poly`` with the description's values in: a polynomial in the state only."""
        return poly.substitute(self.value_map)


def _matrix(polys: list[Poly], rows: int, cols: int) -> tuple[tuple[Poly, ...], ...]:
    """Column-major nonzeros of a dense ``rows x cols`` matrix, as rows."""
    return tuple(tuple(polys[j * rows + i] for j in range(cols)) for i in range(rows))


@lru_cache(maxsize=64)
def derive_equations(robot: RobotDescription) -> DerivedEquations:
    """Derive M, N, B of ``robot``; see the module docstring."""
    placed = robot_system(robot)
    eqs = lagrange_dalembert(placed.system, kappa=placed.kappa)
    q = placed.system.q
    fixed = ca.vertcat(0, 0, 0, q[CONFIGURATION.index("alpha")], 0, 0)

    def polys(expr):
        return expand(ca.substitute(ca.densify(expr), q, fixed))

    return DerivedEquations(
        robot=robot, names=tuple(placed.quantities.names),
        values=tuple(placed.quantities.values),
        inertia=_matrix(polys(eqs.inertia), 3, 3),
        velocity=tuple(polys(eqs.velocity)), gravity=tuple(polys(eqs.gravity)),
        friction=tuple(polys(eqs.friction)),
        input_matrix=_matrix(polys(eqs.input_matrix), 3, 2),
        kinetic=polys(eqs.kinetic)[0], potential=polys(eqs.potential)[0],
        raw=eqs, system=placed)


#: The range of a normal double: a coefficient outside it cannot be evaluated in double
#: (overflow, or underflow that loses its digits).
_NORMAL = (sys.float_info.min, sys.float_info.max)


def check_range(robot: RobotDescription) -> None:
    """Every coefficient of M, N, B and the energies at ``robot``'s values is zero or a
    normal double (the model is evaluated in double).

    Raises
    ------
    DescriptionError
        Naming the entry and the coefficient's order of magnitude.
    """
    eq = derive_equations(robot)
    entries = [(f"M{i + 1}{j + 1}", p) for i, row in enumerate(eq.inertia)
               for j, p in enumerate(row)]
    entries += [(f"N{i + 1}", v + g + f) for i, (v, g, f) in
                enumerate(zip(eq.velocity, eq.gravity, eq.friction))]
    entries += [(f"B{i + 1}{j + 1}", p) for i, row in enumerate(eq.input_matrix)
                for j, p in enumerate(row)]
    entries += [("the kinetic energy", eq.kinetic), ("the potential energy", eq.potential)]
    for label, poly in entries:
        for c in eq.numeric(poly).terms.values():
            magnitude = abs(c)
            if not _NORMAL[0] <= magnitude <= _NORMAL[1]:
                exponent = (math.log10(magnitude.numerator)
                            - math.log10(magnitude.denominator))
                raise DescriptionError(
                    f"{label} has a coefficient of about 1e{exponent:.0f}, beyond a double "
                    f"(normal doubles span 1e-308 to 1e308): the sizes or masses are out of "
                    "range")


@dataclass(frozen=True)
class _Functions:
    inertia: ca.Function      #: alpha -> M
    velocity: ca.Function     #: (alpha, eta) -> N velocity part
    gravity: ca.Function      #: alpha -> N gravity part
    friction: ca.Function     #: (alpha, eta) -> N friction part
    potential: ca.Function    #: alpha -> V (scaled)
    input_matrix: ca.DM


def quantity_expressions(robot: RobotDescription, alpha, eta, quantities: dict) -> dict:
    """M, N (velocity, gravity, friction parts), V and B of ``robot`` as SX in ``alpha``,
    ``eta`` (3) and the entries of ``quantities`` (name -> number or SX) in place of the
    description's values of those quantities.

    Raises
    ------
    ValueError
        For a name that is not one of the description's quantities.
    """
    eq = derive_equations(robot)
    unknown = sorted(set(quantities) - set(eq.names))
    if unknown:
        raise ValueError(f"{unknown[0]}: not a quantity of {robot.name!r} (its quantities: "
                         f"{' '.join(eq.names)})")
    fixed = {k: v for k, v in eq.value_map.items() if k not in quantities}
    symbols = {"alpha": alpha, "eta1": eta[0], "eta2": eta[1], "eta3": eta[2], **quantities}

    def sx(poly):
        return to_sx(poly.substitute(fixed), symbols)

    def vec(polys):
        return ca.vertcat(*(sx(p) for p in polys))

    return {"inertia": ca.vertcat(*(ca.horzcat(*(sx(p) for p in row)) for row in eq.inertia)),
            "velocity": vec(eq.velocity), "gravity": vec(eq.gravity),
            "friction": vec(eq.friction), "potential": sx(eq.potential),
            "input_matrix": ca.vertcat(*(ca.horzcat(*(sx(p) for p in row))
                                         for row in eq.input_matrix))}


@lru_cache(maxsize=256)
def _functions(robot: RobotDescription, quantities: tuple = ()) -> _Functions:
    eq = derive_equations(robot)
    alpha = ca.SX.sym("alpha")
    eta = ca.vertcat(*(ca.SX.sym(f"eta{i}") for i in (1, 2, 3)))
    symbols = {"alpha": alpha, "eta1": eta[0], "eta2": eta[1], "eta3": eta[2]}
    values = {**eq.value_map, **dict(quantities)}

    def sx(poly):
        return to_sx(poly.substitute(values), symbols)

    def vec(polys):
        return ca.vertcat(*(sx(p) for p in polys))

    inertia = ca.vertcat(*(ca.horzcat(*(sx(p) for p in row)) for row in eq.inertia))
    B = ca.vertcat(*(ca.horzcat(*(sx(p) for p in row)) for row in eq.input_matrix))
    if ca.depends_on(B, ca.vertcat(alpha, eta)):
        raise ValueError("input matrix depends on the state: not a model of this interface")
    return _Functions(
        inertia=ca.Function("M", [alpha], [inertia]),
        velocity=ca.Function("N_velocity", [alpha, eta], [vec(eq.velocity)]),
        gravity=ca.Function("N_gravity", [alpha], [vec(eq.gravity)]),
        friction=ca.Function("N_friction", [alpha, eta], [vec(eq.friction)]),
        potential=ca.Function("V", [alpha], [sx(eq.potential)]),
        input_matrix=ca.DM(ca.evalf(B)))


@dataclass(frozen=True)
class DerivedModel:
    """The model derived from a robot description; the interface of ``MKModel``.

    Attributes
    ----------
    robot : the description.
    with_friction : False drops the viscous friction (:meth:`frictionless`).
    quantities : ``((name, value), ...)``: these quantities of the description at other
        values (a perturbed plant: ``mkrobot.outputs.screen``, studies); SI units.
    """

    robot: RobotDescription
    with_friction: bool = True
    quantities: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        names = set(self.equations.names)
        for name, value in self.quantities:
            if name not in names:
                raise ValueError(f"{name}: not a quantity of {self.robot.name!r} (its "
                                 f"quantities: {' '.join(self.equations.names)})")
        object.__setattr__(self, "quantities",
                           tuple((str(k), float(v)) for k, v in self.quantities))

    @cached_property
    def equations(self) -> DerivedEquations:
        return derive_equations(self.robot)

    @property
    def _fns(self) -> _Functions:
        return _functions(self.robot, self.quantities)

    def with_quantities(self, values: dict) -> "DerivedModel":
        """The same description with the quantities of ``values`` (name -> value) at those
        values (the others as described, or as already overridden)."""
        merged = {**dict(self.quantities), **{k: float(v) for k, v in values.items()}}
        return dataclasses.replace(self, quantities=tuple(sorted(merged.items())))

    def quantity_values(self) -> dict[str, float]:
        """Every quantity's value (SI), overrides included."""
        return {**self.equations.value_map, **dict(self.quantities)}

    @property
    def half_track(self) -> float:
        """d [m] (the quantity ``d``: overrides included)."""
        return dict(self.quantities).get("d", self.robot.wheels.half_track)

    @property
    def wheel_radius(self) -> float:
        """R [m] (the quantity ``R``: overrides included)."""
        return dict(self.quantities).get("R", self.robot.wheels.radius)

    def inertia(self, alpha):
        """Inertia matrix ``M(alpha)``, 3x3 [kg m^2]."""
        return self._fns.inertia(alpha)

    def coriolis(self, alpha, eta):
        """Coriolis, centrifugal, gravity and (unless frictionless) friction moments [N m]."""
        n = self._fns.velocity(alpha, eta) + self._fns.gravity(alpha)
        return n + self._fns.friction(alpha, eta) if self.with_friction else n

    def input_matrix(self):
        """Input matrix ``B`` [m] (constant)."""
        return self._fns.input_matrix

    def heading(self, s):
        """``theta = R / (2 d) (phi2 - phi1)`` [rad]."""
        return self.wheel_radius / (2 * self.half_track) * (s[3] - s[2])

    def kinematics(self, s):
        """Rates ``(xdot, ydot, phi1dot, phi2dot, alphadot)`` of the paper's eq. 1."""
        R = self.wheel_radius
        eta123 = s[5] + s[6] + s[7]
        theta = self.heading(s)
        return ca.vertcat(eta123 * ca.cos(theta), eta123 * ca.sin(theta),
                          2 * s[5] / R, 2 * s[6] / R, s[7] / R)

    def dynamics(self, s, u):
        """``sdot = f(s, u)`` with ``etadot = M^-1 (B u - N)``."""
        alpha, eta = s[4], s[5:8]
        rhs = ca.mtimes(self.input_matrix(), u) - self.coriolis(alpha, eta)
        return ca.vertcat(self.kinematics(s), ca.solve(self.inertia(alpha), rhs))

    def potential(self, s):
        """Potential energy in the equations' scaling, ``d^2 V`` [kg m^4/s^2]."""
        return self._fns.potential(s[4])

    def energy(self, s):
        """``1/2 eta^T M eta + d^2 V`` [kg m^4/s^2]."""
        eta = s[5:8]
        return 0.5 * ca.dot(eta, ca.mtimes(self.inertia(s[4]), eta)) + self.potential(s)

    def friction_power(self, s):
        """Power dissipated by the viscous friction, ``eta^T N_friction`` [kg m^4/s^3]."""
        if not self.with_friction:
            return 0 * s[0]
        return ca.dot(s[5:8], self._fns.friction(s[4], s[5:8]))

    def frictionless(self) -> "DerivedModel":
        """The same model without viscous friction."""
        return dataclasses.replace(self, with_friction=False)

    def description(self) -> dict[str, object]:
        """What the generated C's banner records: the robot's name and every quantity."""
        values = {"robot": self.robot.name}
        values.update(self.quantity_values())
        if not self.with_friction:
            values.update(k1=0.0, k2=0.0)
        return values

    def cache_key(self) -> str:
        """Text that identifies the model: equal for equal descriptions."""
        overrides = f":quantities={list(self.quantities)}" if self.quantities else ""
        return f"robot:{self.robot.key()}:friction={self.with_friction}{overrides}"

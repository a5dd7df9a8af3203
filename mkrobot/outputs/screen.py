"""The robustness screen: the closed loop's eigenvalues at the corners of a box of plant
parameters, the controller at nominal.

The closed loop (plant with perturbed parameters; the controller of the nominal model, its
output and law, from the plain derivation) tracks straight motion along x at a speed V. It
is invariant under a shift along x and does not depend on the wheels' mean angle, so in
the coordinates ``(x - V t, y, phi2 - phi1, alpha, eta, xi - (V t, 0), q)`` it has an
equilibrium (found by Newton's method from the nominal trim); the eigenvalues of its
Jacobian there decide local stability. A corner passes when every eigenvalue has a negative
real part.

The box: each parameter times ``1 +- a`` (default 10 %). For the paper's printed model the
parameters are ``mc mo mk l lc rc k1 k2``; for a robot's description, its quantities but the
wheel radius, the half track, the gear ratio and gravity (``R d n g``): the masses, the parts'
dimensions and centres of mass, rotor inertia and friction. R and d are the odometry's
calibration, which no law survives 10 % of. Up to :data:`MAX_CORNERS` corners are screened;
beyond, that many in a fixed sequence.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from mkrobot.control import laws
from mkrobot.model import MKModel, RobotModel
from mkrobot.outputs.tracked import AXLE, Output
from mkrobot.params import Damping, Gains

#: The screen's corners at most (2^12).
MAX_CORNERS = 4096
#: Quantities of a description that the box leaves alone.
FIXED_QUANTITIES = ("R", "d", "n", "g")
#: Parameters of the paper's printed model that the box perturbs.
PAPER_PARAMETERS = ("mc", "mo", "mk", "l", "lc", "rc", "k1", "k2")


@dataclass(frozen=True)
class ScreenResult:
    """The screen's outcome.

    Attributes
    ----------
    names : the perturbed parameters.
    corners : corners screened; ``total``: of how many.
    worst : the largest real part over all corners [1/s] (negative: every corner stable).
    worst_corner : the signs (+1, -1) of the corner where it is reached.
    unstable : corners with an eigenvalue of positive real part.
    nominal : the nominal closed loop's eigenvalues.
    speed, relative : the straight motion's speed [m/s] and the box's half width.
    """

    names: tuple[str, ...]
    corners: int
    total: int
    worst: float
    worst_corner: tuple[int, ...]
    unstable: int
    nominal: tuple[complex, ...]
    speed: float
    relative: float

    @property
    def passed(self) -> bool:
        return self.unstable == 0 and self.worst < 0

    def corner_text(self) -> str:
        """The worst corner as ``name +10 %`` items."""
        return ", ".join(f"{n} {'+' if s > 0 else '-'}{100 * self.relative:g} %"
                         for n, s in zip(self.names, self.worst_corner))


def _family(model: RobotModel):
    """``(names, nominal values, symbolic plant model of p)`` for ``model``'s parameters."""
    if isinstance(model, MKModel):
        from mkrobot.params import PARAM_KEYS

        values = model.params.as_dict()
        names = PAPER_PARAMETERS
        p = ca.SX.sym("p", len(names))
        symbols = {k: (p[names.index(k)] if k in names else values[k]) for k in PARAM_KEYS}
        plant = type(model)(SimpleNamespace(**symbols))
        return names, np.array([values[k] for k in names]), p, plant
    from mkrobot.model.mechanics.parametric import QuantityModel

    values = model.quantity_values()
    names = tuple(k for k in values if k not in FIXED_QUANTITIES and values[k] != 0)
    p = ca.SX.sym("p", len(names))
    plant = QuantityModel(model.robot, {k: p[i] for i, k in enumerate(names)})
    return names, np.array([values[k] for k in names]), p, plant


def _corners(n: int):
    """The corners' signs: all ``2^n``, or :data:`MAX_CORNERS` distinct ones in a fixed
    (seeded) sequence."""
    total = 2 ** n
    if total <= MAX_CORNERS:
        return list(itertools.product((-1, 1), repeat=n)), total
    rng = np.random.default_rng(20261222)
    chosen = set()
    while len(chosen) < MAX_CORNERS:
        chosen.update(int(x) for x in rng.integers(0, total, MAX_CORNERS - len(chosen),
                                                    dtype=np.uint64))
    signs = [tuple(1 if (k >> i) & 1 else -1 for i in range(n)) for k in sorted(chosen)]
    return signs, total


def screen(model: RobotModel, output: Output = AXLE, gains: Gains = Gains(),
           eps: Damping = Damping(), relative: float = 0.1, speed: float = 0.25) -> ScreenResult:
    """Screen ``model``'s controller (``output``, ``gains``, robust law with ``eps``; the
    original law for eps = 0) over the box (module docstring).

    Raises
    ------
    ValueError
        When the nominal closed loop has no equilibrium near the trim.
    """
    from mkrobot.derivation.decoupling import derive_expressions

    names, nominal, p, plant = _family(model)
    e = derive_expressions(model, output)
    ref = ca.SX.sym("ref", 8)
    g = ca.DM(gains.as_tuple())
    w = laws.regulator(e.position, e.output_velocity, e.output_acceleration, ref, g)
    damping = eps.as_tuple()
    v = (laws.robust_law(e.decoupling_matrix, e.drift, w, damping) if damping[0] > 0
         else laws.original_law(e.decoupling_matrix, e.drift, w))
    u = ca.substitute(e.torque, e.v, v)
    n_xi = e.xi.numel()
    control = ca.Function("control", [e.s, e.xi, e.q, ref], [u, e.xi_rate, v[0]])
    r = ca.SX.sym("r", 8 + n_xi)     # x - Vt, y, phi_d, alpha, eta, xi - (Vt, 0), q
    s = ca.vertcat(r[0], r[1], -r[2] / 2, r[2] / 2, r[3], r[4], r[5], r[6])
    xi, q = r[7:7 + n_xi], r[7 + n_xi]
    u_r, xi_rate, qdot = control(s, xi, q, ca.DM([0, 0, speed, 0, 0, 0, 0, 0]))
    sdot = plant.dynamics(s, u_r)
    shift = ca.DM([speed, 0.0][:n_xi]) if n_xi else ca.DM(0, 1)
    F = ca.vertcat(sdot[0] - speed, sdot[1], sdot[3] - sdot[2], sdot[4:8], xi_rate - shift, qdot)
    f = ca.Function("closed_loop", [r, p], [F, ca.jacobian(F, r)])

    start = np.zeros(8 + n_xi)
    start[4:6] = speed / 2

    def eigenvalues(values):
        z = start.copy()
        for _ in range(60):
            F_, J_ = (np.array(x) for x in f(z, values))
            try:
                dz = np.linalg.solve(J_, -F_.ravel())
            except np.linalg.LinAlgError:
                return None
            z = z + dz
            if not np.all(np.isfinite(z)):
                return None
            if np.abs(dz).max() < 1e-12:
                break
        F_, J_ = (np.array(x) for x in f(z, values))
        if np.abs(F_).max() > 1e-8:
            return None
        return np.linalg.eigvals(J_)

    nominal_eigs = eigenvalues(nominal)
    if nominal_eigs is None:
        raise ValueError("screen: the nominal closed loop has no equilibrium at straight motion")
    corners, total = _corners(len(names))
    worst, worst_corner, unstable = -np.inf, corners[0], 0
    for signs in corners:
        ev = eigenvalues(nominal * (1 + relative * np.array(signs)))
        top = np.inf if ev is None else float(ev.real.max())
        unstable += top >= 0
        if top > worst:
            worst, worst_corner = top, signs
    return ScreenResult(names, len(corners), total, float(worst), tuple(worst_corner), unstable,
                        tuple(np.sort_complex(nominal_eigs)), speed, relative)


__all__ = ["ScreenResult", "screen", "MAX_CORNERS", "FIXED_QUANTITIES", "PAPER_PARAMETERS"]

"""Checks on a derived model (and, where they apply, on any model of the interface).

* ``rolling_constraint``: each wheel's contact point has zero velocity under the paper's
  velocity coordinates (the placements and eq. 1 agree);
* ``expanded_form``: the collected polynomials equal CasADi's raw derivation at random full
  configurations (so M and N depend on alpha alone, and the expansion is exact);
* ``inertia_positive_definite``: M symmetric positive definite on a grid of alpha in [-pi, pi];
* ``energy_consistency``: ``eta^T N_velocity = 1/2 eta^T M' eta`` with ``M' = dM/dalpha
  eta3 / R`` at random states: the constraint forces do no work.

The CVODES energy balance is ``mkrobot.derivation.checks.energy_balance``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.derivation.checks import CheckResult
from mkrobot.model.mechanics.derived import DerivedModel, derive_equations
from mkrobot.model.mechanics.placement import contact_velocities


@dataclass(frozen=True)
class MechanicsCheckOptions:
    """Sample sizes, seed and tolerances (relative, as stated per check)."""

    samples: int = 500
    seed: int = 0
    alpha_grid: int = 721
    tolerance: float = 1e-10


def _states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded ``q`` (n, 6) over wide ranges and ``eta`` (n, 3) in [-3, 3] m/s."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-10, 10, (n, 6))
    q[:, 3] = rng.uniform(-np.pi, np.pi, n)
    return q, rng.uniform(-3, 3, (n, 3))


def rolling_constraint(model: DerivedModel,
                       options: MechanicsCheckOptions = MechanicsCheckOptions()) -> CheckResult:
    """Contact-point velocities ``/ (1 + |eta|)`` vanish at random ``(q, eta)``."""
    eq = derive_equations(model.robot)
    system = eq.system.system
    params = eq.system.quantities.vector
    fn = ca.Function("contact", [system.q, system.eta, params], [contact_velocities(eq.system)])
    q, eta = _states(options.samples, options.seed)
    values = np.array(eq.values)
    worst = max(float(np.max(np.abs(np.array(fn(qi, ei, values)))) / (1 + np.abs(ei).max()))
                for qi, ei in zip(q, eta))
    return CheckResult("rolling_constraint", worst <= options.tolerance, worst, options.tolerance,
                       f"max |contact velocity| / (1 + |eta|) at {options.samples} states")


def expanded_form(model: DerivedModel,
                  options: MechanicsCheckOptions = MechanicsCheckOptions()) -> CheckResult:
    """M, N, B from the collected polynomials against CasADi's raw derivation at random full
    configurations; relative ``|a - b| / (1 + |b|)``."""
    eq = derive_equations(model.robot)
    system = eq.system.system
    raw = eq.raw
    params = eq.system.quantities.vector
    n_raw = raw.velocity + raw.gravity + raw.friction
    fn = ca.Function("raw", [system.q, system.eta, params],
                     [raw.inertia, n_raw, raw.input_matrix])
    values = np.array(eq.values)
    full = DerivedModel(model.robot)
    alpha, e = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
    mine = ca.Function("expanded", [alpha, e], [full.inertia(alpha), full.coriolis(alpha, e),
                                                full.input_matrix()])
    q, eta = _states(options.samples, options.seed + 1)
    worst = 0.0
    for qi, ei in zip(q, eta):
        for a, b in zip(mine(qi[3], ei), fn(qi, ei, values)):
            a, b = np.array(a), np.array(b)
            worst = max(worst, float(np.max(np.abs(a - b) / (1 + np.abs(b)))))
    return CheckResult("expanded_form", worst <= options.tolerance, worst, options.tolerance,
                       f"max rel |expanded - raw| of M, N, B at {options.samples} configurations")


def inertia_over_alpha(model, points: int = 721) -> np.ndarray:
    """``M`` at ``points`` values of alpha in [-pi, pi], shape (points, 3, 3)."""
    alpha = ca.SX.sym("alpha")
    fn = ca.Function("M", [alpha], [model.inertia(alpha)])
    grid = np.linspace(-np.pi, np.pi, points)
    return np.array(fn.map(points)(grid.reshape(1, -1))).reshape(3, points, 3).transpose(1, 0, 2)


def inertia_positive_definite(model, options: MechanicsCheckOptions = MechanicsCheckOptions()
                              ) -> CheckResult:
    """``M = M^T`` (relative to max |M|) and ``min eig M > 0`` over alpha."""
    Ms = inertia_over_alpha(model, options.alpha_grid)
    scale = float(np.abs(Ms).max())
    asym = float(np.max(np.abs(Ms - Ms.transpose(0, 2, 1)))) / scale
    eigs = np.linalg.eigvalsh(0.5 * (Ms + Ms.transpose(0, 2, 1)))
    min_eig = float(eigs.min())
    passed = bool(asym <= options.tolerance and min_eig > 1e-12 * scale)
    return CheckResult("inertia_positive_definite", passed, asym, options.tolerance,
                       f"min eig M {min_eig:.6g} kg m^2, max eig {float(eigs.max()):.6g}, "
                       f"max |M - M^T| / max |M| {asym:.3g}, {options.alpha_grid} alphas")


def energy_consistency(model, options: MechanicsCheckOptions = MechanicsCheckOptions()
                       ) -> CheckResult:
    """``eta^T N_velocity = 1/2 eta^T (dM/dalpha eta3 / R) eta``, relative to ``1 + |rhs|``;
    ``N_velocity = N(alpha, eta) - N(alpha, 0)`` without friction."""
    alpha, eta = ca.SX.sym("alpha"), ca.SX.sym("eta", 3)
    free = model.frictionless()
    n_velocity = free.coriolis(alpha, eta) - free.coriolis(alpha, ca.DM.zeros(3))
    inertia = model.inertia(alpha)
    m_rate = ca.jacobian(ca.vec(inertia), alpha).reshape((3, 3)) * eta[2] / model.wheel_radius
    fn = ca.Function("power", [alpha, eta], [ca.dot(eta, n_velocity),
                                             0.5 * ca.dot(eta, ca.mtimes(m_rate, eta))])
    q, e = _states(options.samples, options.seed + 2)
    lhs, rhs = (np.array(x).ravel() for x in fn.map(options.samples)(q[:, 3].reshape(1, -1),
                                                                     e.T))
    worst = float(np.max(np.abs(lhs - rhs) / (1 + np.abs(rhs))))
    return CheckResult("energy_consistency", worst <= options.tolerance, worst,
                       options.tolerance,
                       f"max rel |eta^T N_velocity - 1/2 eta^T M' eta| at {options.samples} states")


def derived_model_checks(model: DerivedModel,
                         options: MechanicsCheckOptions = MechanicsCheckOptions()
                         ) -> list[CheckResult]:
    """Every check of this module, in the order of the module docstring."""
    return [rolling_constraint(model, options), expanded_form(model, options),
            inertia_positive_definite(model, options), energy_consistency(model, options)]

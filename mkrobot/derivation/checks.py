"""Checks that the derived decoupling terms are right (docs/design.md, derivation and model).

Each check returns a :class:`CheckResult`; its ``max_error`` is the largest error measure
seen (dimensionless, relative as stated per check) and ``passed`` compares it with the
check's tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.derivation import closed_forms
from mkrobot.derivation.decoupling import DecouplingTerms, derive
from mkrobot.model import STATE_SIZE, RobotModel


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check."""

    name: str
    passed: bool
    max_error: float
    tolerance: float
    detail: str = ""


@dataclass(frozen=True)
class CheckOptions:
    """Sample sizes, seed and tolerances of the checks."""

    samples: int = 1000
    seed: int = 0
    identity_tolerance: float = 1e-8
    energy_runs: int = 4
    energy_horizon: float = 25.0
    energy_tolerance: float = 1e-8


def random_points(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded random ``(s, q, v)``: s (n, 8), q (n,), v (n, 2) over wide ranges.

    Positions and wheel angles in [-10, 10], alpha in [-pi, pi], eta in [-2, 2] m/s,
    q in [-5, 5] m/s^2, v in [-5, 5].
    """
    rng = np.random.default_rng(seed)
    s = np.empty((n, STATE_SIZE))
    s[:, 0:4] = rng.uniform(-10, 10, (n, 4))
    s[:, 4] = rng.uniform(-np.pi, np.pi, n)
    s[:, 5:8] = rng.uniform(-2, 2, (n, 3))
    return s, rng.uniform(-5, 5, n), rng.uniform(-5, 5, (n, 2))


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """``max |actual - expected| / (1 + |expected|)`` over all entries."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    return float(np.max(np.abs(actual - expected) / (1.0 + np.abs(expected))))


def _mapped(fn: ca.Function, *columns: np.ndarray) -> np.ndarray:
    """Evaluate ``fn`` at n points (rows of each argument): (n, rows) or (n, rows, cols)."""
    n = columns[0].shape[0]
    out = np.array(fn.map(n)(*[c.reshape(n, -1).T for c in columns]))
    rows, cols = out.shape[0], out.shape[1] // n
    stacked = out.reshape(rows, n, cols).transpose(1, 0, 2)
    return stacked[:, :, 0] if cols == 1 else stacked


def brute_force_lie_derivatives(model: RobotModel) -> ca.Function:
    """``(s, q, v) -> (d L2/dv as 4-vector, L3)``: Lie derivatives of ``y = (x, y)`` along the
    extended field ``(f(s, u), v1)`` with ``u`` solving ``[P M^-1 B; Q M^-1 B] u = (q, v2)``."""
    s = ca.SX.sym("s", STATE_SIZE)
    q = ca.SX.sym("q")
    v = ca.SX.sym("v", 2)
    d = model.half_track
    inertia_inv_b = ca.solve(model.inertia(s[4]), model.input_matrix())
    selection = ca.vertcat(ca.mtimes(ca.DM([[1, 1, 1]]), inertia_inv_b),
                           ca.mtimes(ca.DM([[-1, 1, 0]]) / d, inertia_inv_b))
    u = ca.solve(selection, ca.vertcat(q, v[1]))
    z = ca.vertcat(s, q)
    field = ca.vertcat(model.dynamics(s, u), v[0])
    lie = [s[0:2]]
    for _ in range(3):
        lie.append(ca.mtimes(ca.jacobian(lie[-1], z), field))
    return ca.Function("brute", [s, q, v], [ca.jacobian(lie[2], v).reshape((4, 1)), lie[3]])


def lie_derivative_identity(model: RobotModel, terms: DecouplingTerms,
                            options: CheckOptions = CheckOptions()) -> CheckResult:
    """Third Lie derivative of y along ``(sdot, q' = v1)`` equals ``g + D v``; the second has no v."""
    brute = brute_force_lie_derivatives(model)
    S, Qv, V = random_points(options.samples, options.seed)
    n = options.samples
    second_v, third = brute.map(n)(S.T, Qv.reshape(1, n), V.T)
    g = _mapped(terms.drift, S, Qv)
    D = _mapped(terms.decoupling_matrix, S)
    predicted = g + np.einsum("nij,nj->ni", D, V)
    v_dependence = float(np.max(np.abs(np.array(second_v))))
    identity = relative_error(np.array(third).T, predicted)
    worst = max(v_dependence, identity)
    return CheckResult("lie_derivative_identity", worst <= options.identity_tolerance, worst,
                       options.identity_tolerance,
                       f"max |d y''/dv| = {v_dependence:.3g}, max rel |y''' - (g + D v)| = "
                       f"{identity:.3g} at {n} states")


def closed_form_decoupling(model: RobotModel, terms: DecouplingTerms,
                           options: CheckOptions = CheckOptions(),
                           hand: ModuleType | None = None) -> CheckResult:
    """D, h, y', y'' and the input map agree with the closed forms: the hand-derived ones of
    the paper's model, or for another model the general ones of ``closed_forms``."""
    S, Qv, _ = random_points(options.samples, options.seed + 1)
    n = options.samples
    default_hand, p = closed_forms.closed_form_side(model)
    hand = default_hand if hand is None else hand
    derived = {
        "decoupling_matrix": _mapped(terms.decoupling_matrix, S),
        "h": _mapped(terms.h, S).reshape(n),
        "output_velocity": _mapped(terms.output_velocity, S),
        "output_acceleration": _mapped(terms.output_acceleration, S, Qv),
        "input_map": _mapped(terms.input_map, S),
    }
    by_hand = {
        "decoupling_matrix": np.array([hand.decoupling_matrix(si, qi, p) for si, qi in zip(S, Qv)]),
        "h": np.array([hand.h(si, p) for si in S]),
        "output_velocity": np.array([hand.output_velocity(si, p) for si in S]),
        "output_acceleration": np.array([hand.output_acceleration(si, qi, p)
                                         for si, qi in zip(S, Qv)]),
        "input_map": np.array([hand.input_map(si, p) for si in S]),
    }
    errors = {k: relative_error(derived[k], by_hand[k]) for k in derived}
    worst = max(errors.values())
    detail = ", ".join(f"{k} {e:.3g}" for k, e in errors.items())
    return CheckResult("closed_form_decoupling", worst <= options.identity_tolerance, worst,
                       options.identity_tolerance, detail)


def det_d_equals_eta123(model: RobotModel, terms: DecouplingTerms,
                        options: CheckOptions = CheckOptions()) -> CheckResult:
    """``det D = eta1 + eta2 + eta3`` at random states."""
    del model
    S, _, _ = random_points(options.samples, options.seed + 2)
    n = options.samples
    D = _mapped(terms.decoupling_matrix, S)
    err = relative_error(np.linalg.det(D), S[:, 5:8].sum(axis=1))
    return CheckResult("det_D_equals_eta123", err <= options.identity_tolerance, err,
                       options.identity_tolerance, f"max rel |det D - eta123| at {n} states")


def _energy_runs(model: RobotModel, options: CheckOptions, seed: int) -> list[float]:
    """Free runs (u = 0) from random states; per run ``|E(T) - E(0) + W(T)| / scale``, max over t.

    ``W`` is the friction work integrated alongside by CVODES; ``scale`` is
    ``1/2 eta^T M eta`` at t = 0 plus half the potential's range over alpha (for the paper's
    model ``mc g l d^2``).
    """
    s = ca.SX.sym("s", STATE_SIZE)
    rate = model.dynamics(s, ca.DM.zeros(2))
    grid = np.linspace(0.0, options.energy_horizon, 101)[1:]
    integ = ca.integrator("energy", "cvodes",
                          {"x": s, "ode": rate, "quad": model.friction_power(s)}, 0.0, grid,
                          {"abstol": 1e-13, "reltol": 1e-13, "max_num_steps": 200000,
                           "disable_internal_warnings": True, "show_eval_warnings": False})
    energy = ca.Function("E", [s], [model.energy(s)])
    kinetic = ca.Function("T", [s], [model.energy(s) - model.potential(s)])
    potential = ca.Function("V", [s], [model.potential(s)])
    swing = np.zeros((STATE_SIZE, 721))
    swing[4] = np.linspace(-np.pi, np.pi, 721)
    heights = np.array(potential.map(swing.shape[1])(swing)).ravel()
    amplitude = 0.5 * float(heights.max() - heights.min())
    rng = np.random.default_rng(seed)
    drifts = []
    for _ in range(options.energy_runs):
        s0 = np.zeros(STATE_SIZE)
        s0[2:4] = rng.uniform(-3, 3, 2)
        s0[4] = rng.uniform(-np.pi, np.pi)
        s0[5:8] = rng.uniform(-1, 1, 3)
        try:
            out = integ(x0=s0)
        except RuntimeError:  # CVODES gave up: the model is not a sound mechanical system
            drifts.append(float("inf"))
            continue
        xs, work = np.array(out["xf"]), np.array(out["qf"]).ravel()
        e = np.array(energy.map(xs.shape[1])(xs)).ravel()
        scale = float(kinetic(s0)) + amplitude
        drifts.append(float(np.max(np.abs(e - float(energy(s0)) + work)) / scale))
    return drifts


def energy_balance(model: RobotModel, terms: DecouplingTerms | None = None,
                   options: CheckOptions = CheckOptions()) -> CheckResult:
    """M symmetric positive definite on [-pi, pi]; E conserved without friction, and with
    friction E's decrease equals the friction work (CVODES, tight tolerance)."""
    del terms
    alpha = ca.SX.sym("alpha")
    inertia = ca.Function("M", [alpha], [model.inertia(alpha)])
    grid = np.linspace(-np.pi, np.pi, 721)
    Ms = np.array(inertia.map(grid.size)(grid.reshape(1, -1))).reshape(3, grid.size, 3)
    Ms = Ms.transpose(1, 0, 2)
    asym = float(np.max(np.abs(Ms - Ms.transpose(0, 2, 1))))
    min_eig = float(np.min(np.linalg.eigvalsh(0.5 * (Ms + Ms.transpose(0, 2, 1)))))
    conserved = max(_energy_runs(model.frictionless(), options, options.seed + 3))
    dissipated = max(_energy_runs(model, options, options.seed + 4))
    worst = max(conserved, dissipated, asym)
    passed = bool(worst <= options.energy_tolerance and min_eig > 0)
    return CheckResult("energy_balance", passed, worst, options.energy_tolerance,
                       f"min eig M {min_eig:.3g}, max |M - M^T| {asym:.3g}, relative energy "
                       f"drift {conserved:.3g} (k = 0), friction balance {dissipated:.3g}")


CHECKS: tuple[Callable[..., CheckResult], ...] = (
    lie_derivative_identity, closed_form_decoupling, det_d_equals_eta123, energy_balance)


def run_checks(model: RobotModel, terms: DecouplingTerms | None = None,
               options: CheckOptions = CheckOptions(),
               progress: Callable[[CheckResult], None] | None = None) -> list[CheckResult]:
    """Run every check on ``model`` (terms derived from it unless given); report each to ``progress``."""
    terms = derive(model) if terms is None else terms
    results = []
    for check in CHECKS:
        result = check(model, terms, options=options)
        results.append(result)
        if progress is not None:
            progress(result)
    return results

"""The checks of a tracked output: its decoupling terms (as ``derivation.checks`` checks the
axle's), its internal dynamics, its relative degree, and the robustness screen.

* ``lie_derivative_identity``: a brute-force third Lie derivative of ``y`` along the
  extended field ``(sdot, xi', q' = v1)``, the torque solved from ``T M^-1 B u = (q, v2)``
  (a solve of its own), equals ``g + D v`` at random states; the second has no ``v``.
* ``closed_form_decoupling``: ``D = [e, det e_perp - h e]`` with the first column the heading
  ``e = (cos theta, sin theta)`` and ``e_perp . D[:, 1]`` the closed form of ``det D``.
* ``det_D_closed_form``: ``det D`` equals the output's closed form (``sig - kappa rho alpha``
  for the body point).
* ``internal_dynamics``: no invariant zero of the linearization at straight motion in the
  right half plane, and the held swing at rest not an inverted pendulum
  (``outputs.internal``).
* ``relative_degree``: the torques reach ``y''`` through one combination at every sampled
  state (alpha = 0 and rest among them), and ``D`` is regular at almost all of them.

:func:`internal_dynamics_report` gathers the last two and the screen (``outputs.screen``) into
the ``internal_dynamics`` table of ``mkrobot check --json``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from mkrobot.derivation.checks import (CheckOptions, CheckResult, _mapped, random_points,
                                       relative_error)
from mkrobot.derivation.decoupling import DecouplingTerms
from mkrobot.model import STATE_SIZE, RobotModel
from mkrobot.outputs import internal
from mkrobot.outputs.tracked import AXLE, Output

#: An invariant zero counts as unstable when its real part exceeds this fraction of its
#: magnitude (or of 1/s): zeros on the imaginary axis (an undamped pendulum) are marginal.
ZERO_TOLERANCE = 1e-8


def _states(n: int, seed: int, output: Output, model: RobotModel):
    """Random ``(s, xi, q, v)``: s as ``derivation.checks.random_points``, xi near the
    output's start from s."""
    S, Qv, V = random_points(n, seed)
    rng = np.random.default_rng(seed + 100)
    k = len(output.state_names)
    if not k:
        return S, np.zeros((n, 0)), Qv, V
    s = ca.SX.sym("s", STATE_SIZE)
    start = ca.Function("start", [s], [output.initial_state(s, model)])
    X = np.array(start.map(n)(S.T)).T + rng.uniform(-0.5, 0.5, (n, k))
    return S, X, Qv, V


def _brute(model: RobotModel, output: Output) -> ca.Function:
    s, q, v = ca.SX.sym("s", STATE_SIZE), ca.SX.sym("q"), ca.SX.sym("v", 2)
    xi = ca.SX.sym("xi", len(output.state_names))
    T = ca.DM(output.rows(model))
    selection = ca.mtimes(T, ca.solve(model.inertia(s[4]), model.input_matrix()))
    u = ca.solve(selection, ca.vertcat(q, v[1]))
    z = ca.vertcat(s, xi, q)
    field = ca.vertcat(model.dynamics(s, u), output.state_rate(s, xi, model), v[0])
    lie = [output.position(s, xi, model)]
    for _ in range(3):
        lie.append(ca.mtimes(ca.jacobian(lie[-1], z), field))
    return ca.Function("brute", [s, xi, q, v], [ca.jacobian(lie[2], v).reshape((4, 1)), lie[3]])


def output_checks(model: RobotModel, output: Output, terms: DecouplingTerms,
                  options: CheckOptions = CheckOptions()) -> list[CheckResult]:
    """The decoupling checks of an output with states of its own (module docstring)."""
    n = options.samples
    S, X, Qv, V = _states(n, options.seed, output, model)
    second_v, third = _brute(model, output).map(n)(S.T, X.T, Qv.reshape(1, n), V.T)
    g = _mapped(terms.drift, S, X, Qv)
    D = _mapped(terms.decoupling_matrix, S, X)
    predicted = g + np.einsum("nij,nj->ni", D, V)
    v_dependence = float(np.max(np.abs(np.array(second_v))))
    identity = relative_error(np.array(third).T, predicted)
    worst = max(v_dependence, identity)
    tol = options.identity_tolerance
    results = [CheckResult("lie_derivative_identity", worst <= tol, worst, tol,
                           f"max |d y''/dv| = {v_dependence:.3g}, max rel |y''' - (g + D v)| = "
                           f"{identity:.3g} at {n} states of {output.name}")]
    s = ca.SX.sym("s", STATE_SIZE)
    closed = ca.Function("det", [s], [output.determinant(s, model)])
    theta = ca.Function("theta", [s], [model.heading(s)])
    det = np.array(closed.map(n)(S.T)).ravel()
    heading = np.array(theta.map(n)(S.T)).ravel()
    e = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    e_perp = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    first = relative_error(D[:, :, 0], e)
    across = relative_error(np.einsum("ni,ni->n", e_perp, D[:, :, 1]), det)
    worst = max(first, across)
    results.append(CheckResult("closed_form_decoupling", worst <= tol, worst, tol,
                               f"D[:, 1] = e {first:.3g}, e_perp . D[:, 2] = det D {across:.3g}"))
    err = relative_error(np.linalg.det(D), det)
    results.append(CheckResult("det_D_closed_form", err <= tol, err, tol,
                               f"max rel |det D - (sig - kappa rho alpha)| at {n} states"))
    return results


def internal_dynamics_report(model: RobotModel, output: Output = AXLE, gains=None, eps=None,
                             speed: float = 0.25, relative: float = 0.1,
                             screen: bool = True) -> tuple[dict, list[CheckResult]]:
    """``(internal_dynamics table, [internal_dynamics, relative_degree] checks)`` of
    ``model`` with ``output`` (the screen with the controller ``gains``, ``eps`` when
    ``screen``)."""
    from mkrobot.outputs.screen import screen as run_screen
    from mkrobot.params import Damping, Gains

    zeros = internal.invariant_zeros(model, output, speed)
    bad = [z for z in zeros if z.real > ZERO_TOLERANCE * max(1.0, abs(z))]
    coefficients = internal.swing_coefficients(model)
    rows = output.rows(model)
    held = internal.scan(model, output)
    rest = internal.scan(model, output, np.array([coefficients.alpha0]))
    rest_rate = float(rest.rate[0])
    unstable_rate = max([z.real for z in bad] + ([rest_rate] if rest_rate > 0 else []),
                        default=None)
    stable = unstable_rate is None
    degree = internal.relative_degree(model, output)
    table = {
        "output": output.description(),
        "stable": stable,
        "unstable_rate": None if stable else float(unstable_rate),
        "rest": {"alpha": coefficients.alpha0, "inertia": float(rest.inertia[0]),
                 "stiffness": float(rest.stiffness[0]),
                 "kind": "inverted pendulum" if rest_rate > 0 else "pendulum",
                 "rate": rest_rate if rest_rate > 0 else None,
                 "frequency": (None if rest_rate > 0 else
                               float(np.sqrt(abs(rest.stiffness[0] / rest.inertia[0]))))},
        "rho_min": coefficients.rho_min,
        "scan": {"alpha": [float(held.alpha[0]), float(held.alpha[-1])],
                 "points": int(held.alpha.size),
                 "unstable_intervals": held.unstable_intervals(),
                 "max_rate": float(held.rate.max())},
        "zeros": {"speed": speed, "values": [[float(z.real), float(z.imag)] for z in zeros],
                  "unstable": [[float(z.real), float(z.imag)] for z in bad]},
        "rows": rows.tolist(),
        "relative_degree": {"degrees": list(degree.degrees) if degree.degrees else None,
                            "structural": degree.structural,
                            "samples": len(degree.ranks),
                            "ranks_of_d2y_du": sorted(set(degree.ranks)),
                            "singular_samples": sum(r < 2 for r in degree.extended_ranks)},
    }
    if screen:
        result = run_screen(model, output, gains or Gains(), eps or Damping(), relative, speed)
        table["screen"] = {
            "passed": result.passed, "worst_real_part": result.worst,
            "worst_corner": result.corner_text(), "unstable_corners": result.unstable,
            "corners": result.corners, "of": result.total, "parameters": list(result.names),
            "relative": relative, "speed": speed,
            "nominal": [[float(z.real), float(z.imag)] for z in result.nominal]}
    if stable:
        what = (f"{table['rest']['kind']} at rest ({table['rest']['frequency']:.3g} rad/s); "
                f"zeros at {speed:g} m/s: {_zeros_text(zeros)}")
    else:
        what = (f"UNSTABLE at {unstable_rate:.3g} 1/s ({table['rest']['kind']} at rest); zeros "
                f"at {speed:g} m/s: {_zeros_text(zeros)}")
    results = [
        CheckResult("internal_dynamics", stable, 0.0 if stable else float(unstable_rate), 0.0,
                    f"{output.name}: {what}"),
        CheckResult("relative_degree", degree.degrees is not None,
                    0.0 if degree.degrees else 1.0, 0.0,
                    f"{output.name}: rank of dy''/du {sorted(set(degree.ranks))} at "
                    f"{len(degree.ranks)} states (alpha = 0 and rest among them); D singular "
                    f"at {table['relative_degree']['singular_samples']}; relative degree "
                    f"{tuple(degree.degrees) if degree.degrees else 'undefined'}"),
    ]
    return table, results


def _zeros_text(zeros) -> str:
    return ", ".join(f"{z.real:.3g}{z.imag:+.3g}i" if abs(z.imag) > 1e-9 else f"{z.real:.3g}"
                     for z in zeros)


__all__ = ["output_checks", "internal_dynamics_report", "ZERO_TOLERANCE"]

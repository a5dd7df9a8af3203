"""Validation on the held-out part of a log: the identified model against what was logged.

Two measures, each for the identified model and for the model as described (the
comparison says what the identification bought):

* **prediction**: the windowed equations of the held-out part (``windows.py``) with the
  model's base parameters, against the logged torque: the relative RMS error of the two
  wheels' equations;
* **simulation**: the model driven by the logged torque (held per sample, RK4 per sample)
  from the logged state at the start of each :data:`SEGMENT` seconds, its swing and
  velocities against the logged ones: RMS errors [rad, m/s]. The logged state carries the
  sensors' noise, which is in both models' numbers alike.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.identification.estimate import whitened
from mkrobot.identification.log import ExperimentLog
from mkrobot.identification.windows import WindowedRows

#: Length of one simulated stretch [s].
SEGMENT = 2.0


@dataclass(frozen=True)
class ModelCheck:
    """One model on the held-out part.

    Attributes
    ----------
    prediction_error : relative RMS error of the wheels' windowed equations.
    alpha_rms : RMS error of the simulated swing [rad].
    eta_rms : RMS error of each simulated velocity coordinate [m/s], (3,).
    """

    prediction_error: float
    alpha_rms: float
    eta_rms: np.ndarray


@dataclass(frozen=True)
class Validation:
    """Both models on the held-out part ``[start, end]`` [s].

    Attributes
    ----------
    identified, nominal : the checks of each model.
    signal_alpha_rms, signal_eta_rms : RMS of the logged swing [rad] and velocities
        [m/s] (deviation from their mean), for scale.
    traces : ``(t, logged, identified, nominal)`` of the first segment: (n,), and (n, 4)
        of ``(alpha, eta1, eta2, eta3)`` each, for the plot.
    """

    start: float
    end: float
    segments: int
    identified: ModelCheck
    nominal: ModelCheck
    signal_alpha_rms: float
    signal_eta_rms: np.ndarray
    traces: tuple


def _rk4_segment(model, dt: float, steps: int) -> ca.Function:
    """``(z0, U) -> Z``: RK4 of ``z = (alpha, eta)`` under held torques, ``steps`` samples."""
    z, u = ca.SX.sym("z", 4), ca.SX.sym("u", 2)
    R = model.wheel_radius

    def rate(zz):
        rhs = ca.mtimes(model.input_matrix(), u) - model.coriolis(zz[0], zz[1:4])
        return ca.vertcat(zz[3] / R, ca.solve(model.inertia(zz[0]), rhs))

    k1 = rate(z)
    k2 = rate(z + dt / 2 * k1)
    k3 = rate(z + dt / 2 * k2)
    k4 = rate(z + dt * k3)
    step = ca.Function("step", [z, u], [z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    return step.mapaccum("segment", steps)


def simulate_segments(model, log: ExperimentLog, segment: float = SEGMENT):
    """The model along ``log`` in stretches of ``segment`` seconds, each from the logged
    state: ``(t, logged, simulated)`` with (n,), (n, 4), (n, 4) of ``(alpha, eta)``."""
    dt = float(np.median(np.diff(log.t)))
    steps = max(1, int(round(segment / dt)))
    count = (len(log.t) - 1) // steps
    if count == 0:
        return np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4))
    fn = _rk4_segment(model, dt, steps).map(count)
    logged = log.measured[:, 4:8]
    starts = np.arange(count) * steps
    z0 = logged[starts].T
    U = np.concatenate([log.u[s:s + steps] for s in starts]).T
    Z = np.asarray(fn(z0, U))                            # (4, steps * count)
    simulated = Z.T
    index = np.concatenate([np.arange(s + 1, s + steps + 1) for s in starts])
    return log.t[index], logged[index], simulated


def _check(model, base_values, rows: WindowedRows, base, log, segment) -> ModelCheck:
    X, y = whitened(rows, base)
    predicted = np.einsum("kib,b->ki", X, base_values)
    wheels = rows.equation < 2
    error = float(np.linalg.norm(predicted[:, wheels] - y[:, wheels])
                  / max(np.linalg.norm(y[:, wheels]), 1e-300))
    _, logged, simulated = simulate_segments(model, log, segment)
    diff = simulated - logged
    return ModelCheck(error, float(np.sqrt(np.mean(diff[:, 0] ** 2))),
                      np.sqrt(np.mean(diff[:, 1:] ** 2, axis=0)))


def validate(log: ExperimentLog, rows: WindowedRows, base, identified, identified_base,
             nominal, nominal_base, segment: float = SEGMENT) -> Validation:
    """Both checks of the module docstring on the held-out ``log`` (its windowed ``rows``)
    for the ``identified`` and ``nominal`` models (with their base parameters)."""
    ident = _check(identified, identified_base, rows, base, log, segment)
    nom = _check(nominal, nominal_base, rows, base, log, segment)
    signal = log.measured[:, 4:8] - log.measured[:, 4:8].mean(axis=0)
    t, logged, sim_i = simulate_segments(identified, log, segment)
    _, _, sim_n = simulate_segments(nominal, log, segment)
    steps = max(1, int(round(segment / float(np.median(np.diff(log.t))))))
    first = slice(0, steps)
    return Validation(float(log.t[0]), float(log.t[-1]), (len(log.t) - 1) // steps, ident, nom,
                      float(np.sqrt(np.mean(signal[:, 0] ** 2))),
                      np.sqrt(np.mean(signal[:, 1:] ** 2, axis=0)),
                      (t[first], logged[first], sim_i[first], sim_n[first]))


__all__ = ["SEGMENT", "ModelCheck", "Validation", "simulate_segments", "validate"]

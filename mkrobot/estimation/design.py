"""The estimator's gain, designed from the sensor description: the steady-state Kalman gain
of the filter (``estimation.filter``) linearized at rest, and what it promises.

* Readings' noise ``R``: an encoder's quantization ``q^2 / 12`` (``q`` one count), each
  IMU axis's white noise per reading (``density sqrt(rate / 2)``) plus its resolution's
  ``res^2 / 12``.
* Process noise ``Q``: the torque the model does not know, ``torque_noise`` [N m] per sample
  on each wheel and on the body (``sensors.EstimatorAssumptions``), mapped to the speeds by
  ``ts M^-1 B_w`` (``B_w`` the generalized force of those torques,
  ``simulation.plant.generalized_disturbance``); the gyro bias's random walk (at least
  ``bias_walk_floor``) over a sample; nothing on the angles (their kinematics are exact).
* ``K = P H^T (H P H^T + R)^-1`` with ``P`` the a priori solution of the discrete algebraic
  Riccati equation (SciPy's ``solve_discrete_are``) for the linearization ``(F, H)`` at rest.

A constant gain keeps the filter's cost a fixed matrix product per sample (float-clean on a
Cortex-M4F; no covariance to propagate in single precision). Its promise (:class:`EstimatorDesign`):
the a posteriori standard deviation of each corrected state, and the steady offset that the
accelerometer's bias (which the filter does not estimate) leaves, ``-(I - A) ^-1 K beta`` with
``A = (I - K H) F`` the error's transition.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from mkrobot.estimation import filter as est
from mkrobot.sensors.description import SensorDescription

#: Standard deviations in the stated bound on the estimate's error (beside the offsets).
BOUND_SIGMAS = 5.0


@dataclass(frozen=True)
class EstimatorDesign:
    """A designed estimator.

    Attributes
    ----------
    gains : K, 9 x 8 (``filter.CORRECTED`` x ``filter.READINGS``), row-major tuple.
    config : ``(counts_per_turn, r_x, r_y, r_z)``.
    sigma : a posteriori standard deviation of each corrected state (rad, m/s, rad/s) by the
        Riccati solution (every reading's error taken as white noise).
    offset : the steady error the accelerometer's bias leaves in each corrected state.
    quantization : the most each corrected state's error can take from the encoders'
        rounding, whatever its sequence (each reading within half a count of the truth):
        ``sum_j |A^j K|`` on the encoders' columns, times half a count.
    random : the standard deviation from the IMU's white noise and the assumed unknown
        torque alone (the discrete Lyapunov equation of ``A``).
    covariance : the a posteriori covariance of the corrected states, row-major 9 x 9.
    sample_time : the sample time it was designed for [s].
    """

    gains: tuple[float, ...]
    config: tuple[float, ...]
    sigma: tuple[float, ...]
    offset: tuple[float, ...]
    quantization: tuple[float, ...]
    random: tuple[float, ...]
    sample_time: float
    covariance: tuple[float, ...] = ()

    @property
    def bound(self) -> tuple[float, ...]:
        """The stated bound on each corrected state's error once converged, on a robot that
        is its model: ``|offset| + quantization + 5 random``."""
        return tuple(abs(o) + q + BOUND_SIGMAS * r
                     for o, q, r in zip(self.offset, self.quantization, self.random))

    def gain_matrix(self) -> np.ndarray:
        """K as a 9 x 8 array."""
        return np.array(self.gains).reshape(len(est.CORRECTED), len(est.READINGS))


def rest_point(model) -> tuple[np.ndarray, np.ndarray]:
    """``(est, u)`` at rest: the swing at its rest angle, no speed, no bias, and the torque
    that holds it there (zero for a body balanced over the axle's vertical)."""
    from mkrobot.outputs.internal import rest_angle

    alpha = rest_angle(model)
    state = np.zeros(est.STATE_SIZE)
    state[4] = alpha
    N = np.array(ca.evalf(model.coriolis(alpha, ca.DM.zeros(3)))).ravel()
    B = np.array(ca.evalf(ca.DM(model.input_matrix())))
    u = np.linalg.lstsq(B, N, rcond=None)[0]
    return state, u


def _linearization(model, sample_time: float, config) -> tuple[np.ndarray, np.ndarray]:
    """``(F, H)`` of the corrected states at rest."""
    x, u = ca.SX.sym("x", est.STATE_SIZE), ca.SX.sym("u", 2)
    prior = est.predicted(model, x, u, sample_time)
    h = est.readings(model, x, u, ca.DM(config))
    rest, u0 = rest_point(model)
    F = ca.Function("F", [x, u], [ca.jacobian(prior[2:], x[2:])])
    H = ca.Function("H", [x, u], [ca.jacobian(h, x[2:])])
    return np.array(F(rest, u0)), np.array(H(rest, u0))


def _process_noise(model, sensors: SensorDescription, sample_time: float) -> np.ndarray:
    from mkrobot.simulation.plant import generalized_disturbance

    rest, _ = rest_point(model)
    s, w = ca.SX.sym("s", 8), ca.SX.sym("w", 3)
    force = ca.Function("Bw", [s, w], [ca.jacobian(generalized_disturbance(model, s, w), w)])
    Bw = np.array(force(rest[:8], np.zeros(3)))
    M = np.array(ca.evalf(model.inertia(rest[4])))
    G = sample_time * np.linalg.solve(M, Bw)
    Q = np.zeros((len(est.CORRECTED), len(est.CORRECTED)))
    Q[3:6, 3:6] = sensors.estimator.torque_noise ** 2 * G @ G.T
    walk = max(sensors.gyro.bias_random_walk, sensors.estimator.bias_walk_floor)
    Q[6:9, 6:9] = np.eye(3) * walk ** 2 * sample_time
    return Q


def _reading_noise(sensors: SensorDescription, sample_time: float) -> np.ndarray:
    gyro_std, acc_std = sensors.reading_std(sample_time)
    quantum = sensors.encoders.quantum
    variances = [quantum ** 2 / 12] * 2
    variances += [gyro_std ** 2 + sensors.gyro.resolution ** 2 / 12] * 3
    variances += [acc_std ** 2 + sensors.accelerometer.resolution ** 2 / 12] * 3
    # a reading with neither noise nor rounding still carries the float rounding of its
    # conversion: a floor keeps R positive definite
    return np.diag([max(v, 1e-18) for v in variances])


def design_estimator(model, sensors: SensorDescription, sample_time: float) -> EstimatorDesign:
    """The estimator of ``model`` for ``sensors`` at ``sample_time`` [s] (cached).

    Raises
    ------
    ValueError
        For an ideal sensor description (nothing to estimate from).
    """
    if sensors.ideal:
        raise ValueError("an ideal sensor description: the controller sees the state")
    return _design(model, sensors, float(sample_time))


@lru_cache(maxsize=64)
def _design(model, sensors: SensorDescription, sample_time: float) -> EstimatorDesign:
    config = (float(sensors.encoders.counts_per_turn), *sensors.accelerometer.position)
    F, H = _linearization(model, sample_time, config)
    Q = _process_noise(model, sensors, sample_time)
    R = _reading_noise(sensors, sample_time)
    P = solve_discrete_are(F.T, H.T, Q, R)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    posterior = (np.eye(len(P)) - K @ H) @ P
    A = (np.eye(len(P)) - K @ H) @ F
    beta = np.zeros(len(est.READINGS))
    beta[5:8] = sensors.accelerometer.bias
    offset = -np.linalg.solve(np.eye(len(P)) - A, K @ beta)
    sigma = np.sqrt(np.clip(np.diag(posterior), 0, None))
    if not np.all(np.abs(np.linalg.eigvals(A)) < 1):
        raise ValueError("the estimator's error dynamics are not stable at rest")
    quantization = _l1_gain(A, K[:, :2]) * sensors.encoders.quantum / 2
    I_KH = np.eye(len(P)) - K @ H
    imu = K[:, 2:] @ R[2:, 2:] @ K[:, 2:].T + I_KH @ Q @ I_KH.T
    random = np.sqrt(np.clip(np.diag(solve_discrete_lyapunov(A, imu)), 0, None))
    return EstimatorDesign(*(tuple(float(v) for v in x) for x in (K.ravel(), config, sigma,
                                                                    offset, quantization,
                                                                    random)), sample_time,
                           tuple(float(v) for v in posterior.ravel()))


def _l1_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``sum_j sum_m |(A^j B)_im|`` per row i: the most ``|e_i|`` of ``e+ = A e + B v`` takes
    from inputs ``|v_m| <= 1`` (the sum to where its terms are below 1e-12 of it)."""
    total, term = np.zeros(A.shape[0]), B.copy()
    for _ in range(10_000_000):
        size = np.abs(term).sum(axis=1)
        total += size
        if size.max() <= 1e-12 * max(total.min(), 1e-300):
            break
        term = A @ term
    return total


__all__ = ["EstimatorDesign", "design_estimator", "rest_point", "BOUND_SIGMAS"]

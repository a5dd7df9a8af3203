"""The state estimator's equations, as CasADi expressions of a robot model: a constant-gain
extended Kalman filter from wheel encoders and a body IMU (docs/estimation.md).

Its state is ``est = (x, y, phi1, phi2, alpha, eta1, eta2, eta3, b_x, b_y, b_z)``: the
robot's state ``s`` and the gyro's bias per axis [rad/s]. One sample of ``ts`` with the
torque ``u`` that acted over it (:func:`predicted`, :func:`step`):

1. predict by the model, semi-implicit Euler: ``eta += ts eta'(s, u)``, then the
   positions ``(x, y, phi, alpha) += ts kinematics(s with the new eta)``; the bias holds;
2. predict the readings ``h``: the encoders' angles, the IMU's gyro (plus the bias) and
   accelerometer (``mkrobot.sensors.imu``, with ``eta'`` of the model under ``u``);
3. correct the nine states after ``(x, y)`` by ``K (z - h)``, ``z`` the readings with the
   encoders' counts as angles ``(c + 1/2) 2 pi / N`` (the middle of the count).

``(x, y)`` are dead reckoning (step 1 only): nothing the robot measures observes them.
The gain ``K`` (9 x 8) is an input, designed from the sensor description by
:mod:`mkrobot.estimation.design`; ``config = (N, r_x, r_y, r_z)``: the encoders' counts per
turn and the IMU's position in the body frame [m].
"""
from __future__ import annotations

import math

import casadi as ca

from mkrobot.sensors.imu import body_swing, geometry_of, imu_readings
from mkrobot.simulation.plant import ldl_solve

#: The estimator's state.
STATE_NAMES = ("x", "y", "phi1", "phi2", "alpha", "eta1", "eta2", "eta3", "b_x", "b_y", "b_z")
STATE_SIZE = len(STATE_NAMES)
#: The corrected states (after x, y) and the readings, in the gain's row and column order.
CORRECTED = STATE_NAMES[2:]
READINGS = ("phi1", "phi2", "gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
#: ``config = (counts_per_turn, r_x, r_y, r_z)``.
CONFIG_SIZE = 4
GAINS_SIZE = len(CORRECTED) * len(READINGS)


def rates(model, s, u) -> ca.SX:
    """``s' = f(s, u)`` of the model, ``eta' = M^-1 (B u - N)`` by ``L D L^T`` (no removable
    0/0 in the emitted code, float or double)."""
    rhs = ca.mtimes(model.input_matrix(), u) - model.coriolis(s[4], s[5:8])
    return ca.vertcat(model.kinematics(s), ldl_solve(model.inertia(s[4]), rhs))


def _geometry(model, config) -> ca.SX:
    R, d, g, swing, *_ = geometry_of(model, (0.0, 0.0, 0.0))
    return ca.vertcat(R, d, g, swing, config[1:4])


def predicted(model, est, u, ts) -> ca.SX:
    """Step 1: the state after ``ts`` [s] under ``u`` [N m] by the model."""
    s = est[:8]
    eta = s[5:8] + ts * rates(model, s, u)[5:8]
    moved = ca.vertcat(s[:5], eta)
    positions = s[:5] + ts * model.kinematics(moved)
    return ca.vertcat(positions, eta, est[8:11])


def readings(model, est, u, config) -> ca.SX:
    """Step 2: the readings ``h`` the model predicts at ``est`` with ``u`` acting."""
    s = est[:8]
    eta_dot = rates(model, s, u)[5:8]
    imu = imu_readings(s, eta_dot, _geometry(model, config))
    return ca.vertcat(s[2], s[3], imu[0:3] + est[8:11], imu[3:6])


def measured(counts, gyro, acc, config) -> ca.SX:
    """``z``: the encoders' counts as angles (the middle of each count), gyro, accelerometer."""
    quantum = 2 * math.pi / config[0]
    return ca.vertcat((counts[0] + 0.5) * quantum, (counts[1] + 0.5) * quantum, gyro, acc)


def step(model, est, counts, gyro, acc, u, ts, gains, config) -> ca.SX:
    """The estimator's state after one sample (steps 1 to 3)."""
    prior = predicted(model, est, u, ts)
    innovation = measured(counts, gyro, acc, config) - readings(model, prior, u, config)
    K = ca.reshape(gains, len(READINGS), len(CORRECTED)).T    # row-major 9 x 8
    return ca.vertcat(prior[:2], prior[2:] + ca.mtimes(K, innovation))


def initial(model, pose, counts, acc, config) -> ca.SX:
    """The state from a first reading at rest: ``(x, y)`` = ``pose``, the wheel angles from
    the counts, the swing from the accelerometer's direction of gravity (at rest it reads
    ``Ry(swing alpha)^T (0, 0, g)``), no speed, no bias."""
    swing = body_swing(model)
    alpha = swing * ca.atan2(-acc[0], acc[2])
    z = measured(counts, ca.DM.zeros(3), acc, config)
    return ca.vertcat(pose[0], pose[1], z[0], z[1], alpha, 0, 0, 0, 0, 0, 0)


def predict_ahead(model, s, u, ts) -> ca.SX:
    """``s`` after one sample of ``ts`` under the held torque ``u``: classical RK4 of the
    model (the predictor over a known delay applies it once per sample in flight)."""
    k1 = rates(model, s, u)
    k2 = rates(model, s + 0.5 * ts * k1, u)
    k3 = rates(model, s + 0.5 * ts * k2, u)
    k4 = rates(model, s + ts * k3, u)
    return s + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def functions(model) -> dict[str, ca.Function]:
    """``est_readings(s[8], u[2], config[4]) -> imu[6]`` (the IMU's readings the model
    predicts, gyro then accelerometer, no bias), ``est_init(pose[2], counts[2], acc[3],
    config[4]) -> est[11]``, ``est_step(est[11],
    counts[2], gyro[3], acc[3], u[2], ts, gains[72], config[4]) -> next[11]`` and
    ``est_predict(s[8], u[2], ts) -> s_next[8]``."""
    est, pose = ca.SX.sym("est", STATE_SIZE), ca.SX.sym("pose", 2)
    counts, gyro, acc = ca.SX.sym("counts", 2), ca.SX.sym("gyro", 3), ca.SX.sym("acc", 3)
    u, ts = ca.SX.sym("u", 2), ca.SX.sym("ts")
    gains, config = ca.SX.sym("gains", GAINS_SIZE), ca.SX.sym("config", CONFIG_SIZE)
    s = ca.SX.sym("s", 8)
    imu = readings(model, ca.vertcat(s, ca.DM.zeros(3)), u, config)[2:]
    return {
        "est_readings": ca.Function("est_readings", [s, u, config], [imu],
                                    ["s", "u", "config"], ["imu"]),
        "est_init": ca.Function("est_init", [pose, counts, acc, config],
                                [initial(model, pose, counts, acc, config)],
                                ["pose", "counts", "acc", "config"], ["est"]),
        "est_step": ca.Function("est_step", [est, counts, gyro, acc, u, ts, gains, config],
                                [step(model, est, counts, gyro, acc, u, ts, gains, config)],
                                ["est", "counts", "gyro", "acc", "u", "ts", "gains", "config"],
                                ["next"]),
        "est_predict": ca.Function("est_predict", [s, u, ts], [predict_ahead(model, s, u, ts)],
                                   ["s", "u", "ts"], ["s_next"]),
    }


__all__ = ["STATE_NAMES", "STATE_SIZE", "CORRECTED", "READINGS", "CONFIG_SIZE", "GAINS_SIZE",
           "rates", "predicted", "readings", "measured", "step", "initial", "predict_ahead", "functions"]

"""What an IMU on the body reads, as CasADi expressions of the state and its rate.

The body's frame is ``Rz(theta) Ry(swing alpha)`` with the axle's centre at ``(x, y, R)``
(``model.mechanics.placement``; ``swing = -1`` for the body of the paper's printed model,
whose body turns by minus alpha, +1 for a rigid robot). A sensor at ``r`` in that frame
reads

* gyro: ``omega_b``, the frame's angular velocity in its own axes, ``vee(F^T F')``;
* accelerometer: ``F^T (p'' + (0, 0, g))``, the specific force of ``p = axle + F r``,

with ``F'`` and ``p''`` along the model's kinematics (eq. 1) and the velocity rates
``eta'``: ``imu_function`` takes ``s``, ``eta'`` and the geometry ``(R, d, g, swing, r)``
as inputs, so one kernel serves every robot (the plant's geometry in the simulation, the
controller's model in the estimator).
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca

from mkrobot.model.mechanics.placement import rot_y, rot_z

#: ``geometry = (R, d, g, swing, rx, ry, rz)``: wheel radius, half track [m], gravity
#: [m/s^2], the body frame's swing sign, the sensor's position in the body frame [m].
GEOMETRY_NAMES = ("R", "d", "g", "swing", "rx", "ry", "rz")
#: Outputs: gyro (x, y, z) [rad/s], then accelerometer (x, y, z) [m/s^2].
READING_NAMES = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")


def state_rate(s, eta_dot, R, d):
    """``s'`` of the paper's kinematics (eq. 1) with the velocity rates ``eta_dot``."""
    eta123 = s[5] + s[6] + s[7]
    theta = R / (2 * d) * (s[3] - s[2])
    return ca.vertcat(eta123 * ca.cos(theta), eta123 * ca.sin(theta), 2 * s[5] / R,
                      2 * s[6] / R, s[7] / R, eta_dot)


def imu_readings(s, eta_dot, geometry) -> ca.SX:
    """The six ideal readings (gyro, accelerometer) at ``s`` with ``eta' = eta_dot`` (any
    expressions)."""
    return imu_function()(s, eta_dot, geometry)


def _readings(s, eta_dot, geometry) -> ca.SX:
    """:func:`imu_readings` at the symbols ``s`` (the derivatives are taken along them)."""
    R, d, g, swing = geometry[0], geometry[1], geometry[2], geometry[3]
    r = geometry[4:7]
    theta = R / (2 * d) * (s[3] - s[2])
    frame = ca.mtimes(rot_z(theta), rot_y(swing * s[4]))
    position = ca.vertcat(s[0], s[1], R) + ca.mtimes(frame, r)
    sdot = state_rate(s, eta_dot, R, d)
    velocity = ca.jtimes(position, s, sdot)
    acceleration = ca.jtimes(velocity, s, sdot)
    frame_rate = ca.reshape(ca.jtimes(ca.reshape(frame, 9, 1), s, sdot), 3, 3)
    omega = ca.mtimes(frame.T, frame_rate)
    gyro = ca.vertcat(omega[2, 1], omega[0, 2], omega[1, 0])
    acc = ca.mtimes(frame.T, acceleration + ca.vertcat(0, 0, g))
    return ca.vertcat(gyro, acc)


@lru_cache(maxsize=1)
def imu_function() -> ca.Function:
    """``(s[8], eta_dot[3], geometry[7]) -> readings[6]`` (see the module's docstring)."""
    s, eta_dot = ca.SX.sym("s", 8), ca.SX.sym("eta_dot", 3)
    geometry = ca.SX.sym("geometry", len(GEOMETRY_NAMES))
    return ca.Function("imu", [s, eta_dot, geometry], [_readings(s, eta_dot, geometry)],
                       ["s", "eta_dot", "geometry"], ["readings"])


def body_swing(model) -> int:
    """The swing sign of the body frame the IMU sits in: -1 for the paper's printed model
    (its description, ``paper_printed.toml``, turns the body by minus alpha), else that of
    the description's heaviest part."""
    robot = getattr(model, "robot", None)
    if robot is None:
        return -1
    part = max(robot.bodies, key=lambda b: b.mass)
    return int(part.swing)


def geometry_of(model, position, quantities: dict | None = None) -> tuple[float, ...]:
    """The ``geometry`` input for ``model`` (its R, d and gravity; ``quantities`` override
    a described robot's) with the sensor at ``position`` [m]."""
    if hasattr(model, "params"):
        p = model.params
        R, d, g = p.R, p.d, p.gravity
    else:
        values = model.quantity_values() if hasattr(model, "quantity_values") else {}
        values = {**values, **(quantities or {})}
        R, d = values.get("R", model.wheel_radius), values.get("d", model.half_track)
        g = values.get("g", getattr(getattr(model, "robot", None), "gravity", 9.81))
    return (float(R), float(d), float(g), float(body_swing(model)), *map(float, position))


__all__ = ["imu_readings", "imu_function", "state_rate", "body_swing", "geometry_of",
           "GEOMETRY_NAMES", "READING_NAMES"]

"""The robot's state at a path's start: on its first point, heading along it.

An open path starts at rest; a periodic one moving, with the path's velocity and turn rate
(``eta1, eta2`` from the speed ``v`` and turn rate ``w``: ``eta1 + eta2 = v``,
``(eta2 - eta1) / d = w``; ``alpha = eta3 = 0``). The wheel angles give the heading through
the model's kinematics, ``theta = R / (2 d) (phi2 - phi1)``, with ``phi1 = -phi2``.
"""
from __future__ import annotations

import math

import numpy as np

from mkrobot.paths.polynomial import PolynomialPath


def wheel_geometry(model) -> tuple[float, float]:
    """``(R, d)`` [m]: the wheel radius and half the track of a printed model (or its
    :class:`~mkrobot.params.RobotParams`) or of a model derived from a description."""
    params = getattr(model, "params", model)
    if hasattr(params, "R") and hasattr(params, "d"):
        return float(params.R), float(params.d)
    return float(model.wheel_radius), float(model.half_track)


def start_state(path: PolynomialPath, model) -> tuple[float, ...]:
    """``s(0) = (x, y, phi1, phi2, alpha, eta1, eta2, eta3)`` on the path's first point."""
    R, d = wheel_geometry(model)
    ref = path.sample(np.array([0.0]))[0]
    speed = math.hypot(ref[2], ref[3]) if path.periodic else 0.0
    if speed > 0:
        heading = math.atan2(ref[3], ref[2])
        turn = (ref[2] * ref[5] - ref[3] * ref[4]) / speed**2
    else:
        heading, turn = path.heading_at_start(), 0.0
    phi = heading * d / R            # phi2 - phi1 = 2 d theta / R, phi1 = -phi2
    eta1, eta2 = (speed - d * turn) / 2, (speed + d * turn) / 2
    return (float(ref[0]), float(ref[1]), -phi, phi, 0.0, eta1, eta2, 0.0)


__all__ = ["start_state", "wheel_geometry"]

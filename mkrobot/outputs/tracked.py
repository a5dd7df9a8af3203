"""The tracked output of dynamic linearization: the point that the controller makes follow
the path ``(x_d(t), y_d(t))``.

An output is generic in the model (any :class:`~mkrobot.model.RobotModel`, the paper's
kinematics of eq. 1): it names the output ``y`` (2) as a function of the robot's state ``s``
and of controller states ``xi`` of its own, the rate of ``xi``, and the two rows ``T`` of
velocity combinations through which the torques reach ``y''`` and ``y'''`` (``q = T1 M^-1 B
u`` is the extra state of the dynamic extension, ``v2 = T2 M^-1 B u``). ``derivation.
decoupling`` and ``emission.general`` differentiate ``y`` along the model for each output in
the same way.

* :class:`AxleOutput` (``axle``): the axle's centre ``(x, y)``, the paper's output; no state
  of its own; ``T = [P; Q]`` (``P eta = eta123``, ``Q eta = theta'``).
* :class:`BodyPointOutput` (``body_point``): a point that moves with the body's swing,
  filtered into a point that moves along the heading (docs/outputs.md):

      P^  = (x, y) - rho alpha e            (e = (cos theta, sin theta))
      sig = T1 eta - nu sin(alpha),         T1 eta = e . (x', y') - rho alpha'
      xi' = sig e + kappa (P^ - xi),        y = xi

  ``P^`` is, to first order in alpha, the ground projection of the body's point at distance
  rho from the axle on its axis (``rho sin alpha``); with ``rho alpha`` its along-heading
  speed is ``T1 eta`` with the constant row ``T1 = P - rho e3^T / R``. The dynamic
  extension then gives ``y''' = g + D v`` with relative degree (3, 3) and ``det D = sig -
  kappa rho alpha``; on a rigid robot whose axle output has an inverted-pendulum zero
  dynamics, ``rho`` above ``rho_min`` makes the zero dynamics a pendulum, ``nu`` damps it and
  ``kappa`` pulls the filter onto the body point (``outputs.internal``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import casadi as ca
import numpy as np

#: Row vectors with ``P eta = eta123`` and ``Q eta = theta_dot`` (Q is scaled by 1/d): the
#: axle output's ``T``.
P_ROW = (1.0, 1.0, 1.0)
Q_ROW = (-1.0, 1.0, 0.0)
#: The names of the outputs, the values of ``--output``.
OUTPUT_NAMES = ("axle", "body_point")


class OutputError(ValueError):
    """An output's parameters that break a rule; the message names the key and the rule."""


@runtime_checkable
class Output(Protocol):
    """What the derivation and the emission need of a tracked output."""

    name: str
    #: names of the output's own controller states ``xi`` (after ``q``)
    state_names: tuple[str, ...]

    def rows(self, model) -> np.ndarray:
        """``T`` (2 x 3): ``q = T[0] M^-1 B u``, ``v2 = T[1] M^-1 B u``."""
        ...

    def position(self, s, xi, model) -> ca.SX:
        """``y`` [m]."""
        ...

    def velocity(self, s, xi, model) -> ca.SX:
        """``y'`` [m/s]: a function of ``s`` and ``xi`` that depends on ``eta`` through
        ``T eta`` only."""
        ...

    def state_rate(self, s, xi, model) -> ca.SX:
        """``xi'``."""
        ...

    def initial_state(self, s, model) -> ca.SX:
        """``xi`` at the start, from the measured state."""
        ...

    def description(self) -> dict:
        """``{name: value}`` of what the output bakes into the generated C."""
        ...

    def cache_key(self) -> str:
        """Text equal for equal outputs."""
        ...


def _heading_vector(s, model):
    theta = model.heading(s)
    return ca.vertcat(ca.cos(theta), ca.sin(theta))


@dataclass(frozen=True)
class AxleOutput:
    """The axle's centre ``(x, y)``: the paper's output (no state of its own)."""

    name: ClassVar[str] = "axle"
    state_names: ClassVar[tuple[str, ...]] = ()

    def rows(self, model) -> np.ndarray:
        """``[P; Q]`` with ``P = (1, 1, 1)``, ``Q = (-1, 1, 0) / d``."""
        return np.vstack([np.array(P_ROW), np.array(Q_ROW) / model.half_track])

    def position(self, s, xi, model):
        return s[0:2]

    def velocity(self, s, xi, model):
        return model.kinematics(s)[0:2]

    def state_rate(self, s, xi, model):
        return ca.SX(0, 1)

    def initial_state(self, s, model):
        return ca.SX(0, 1)

    def description(self) -> dict:
        return {"output": self.name}

    def cache_key(self) -> str:
        return self.name


@dataclass(frozen=True)
class BodyPointOutput:
    """A filtered point on the swinging body (see the module docstring).

    Attributes
    ----------
    rho : distance of the point from the axle along the body's axis [m].
    nu : swing damping of the filter's speed [m/s].
    kappa : rate at which the filter ``xi`` is pulled onto the body point [1/s].

    Raises
    ------
    OutputError
        When a value is not a finite number, ``rho`` is negative, or ``nu``, ``kappa`` are
        not positive.
    """

    rho: float
    nu: float
    kappa: float
    name: ClassVar[str] = "body_point"
    state_names: ClassVar[tuple[str, ...]] = ("xi1", "xi2")

    def __post_init__(self) -> None:
        for key, rule in (("rho", "non-negative"), ("nu", "positive"), ("kappa", "positive")):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise OutputError(f"{key}: must be a number, got {value!r}")
            if not (abs(value) < 1e308 and math.isfinite(value)):
                raise OutputError(f"{key}: must be finite, got {value!r}")
            if (rule == "positive" and not value > 0) or not value >= 0:
                raise OutputError(f"{key}: must be {rule}, got {value!r}")
            object.__setattr__(self, key, float(value))

    def rows(self, model) -> np.ndarray:
        """``[T1; Q]`` with ``T1 = P - rho e3^T / R``."""
        axle = AxleOutput().rows(model)
        t1 = axle[0] - self.rho * np.array([0.0, 0.0, 1.0 / model.wheel_radius])
        return np.vstack([t1, axle[1]])

    def point(self, s, model):
        """``P^ = (x, y) - rho alpha e`` [m]."""
        return s[0:2] - self.rho * s[4] * _heading_vector(s, model)

    def speed(self, s, model):
        """``sig = T1 eta - nu sin(alpha)`` [m/s]."""
        t1 = self.rows(model)[0]
        return sum(float(t1[i]) * s[5 + i] for i in range(3)) - self.nu * ca.sin(s[4])

    def position(self, s, xi, model):
        return xi

    def velocity(self, s, xi, model):
        return self.speed(s, model) * _heading_vector(s, model) + self.kappa * (
            self.point(s, model) - xi)

    def state_rate(self, s, xi, model):
        return self.velocity(s, xi, model)

    def initial_state(self, s, model):
        return self.point(s, model)

    def determinant(self, s, model):
        """``det D = sig - kappa rho alpha`` [m/s], the closed form the checks compare."""
        return self.speed(s, model) - self.kappa * self.rho * s[4]

    def description(self) -> dict:
        return {"output": self.name, "rho": self.rho, "nu": self.nu, "kappa": self.kappa}

    def cache_key(self) -> str:
        return f"{self.name}:{json.dumps(self.description(), sort_keys=True)}"


AXLE = AxleOutput()


def state_size(output: Output) -> int:
    """Entries of the controller's state: ``q`` and the output's own."""
    return 1 + len(output.state_names)

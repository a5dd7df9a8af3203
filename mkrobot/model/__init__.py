"""Models of the MK robot: the paper's printed equations of motion (``paper``) and those
derived from a physical description (``mechanics``).

:class:`RobotModel` is what the derivation, the checks and the emission need of a model;
:class:`MKModel` and :class:`mechanics.DerivedModel` provide it.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

from mkrobot.model.paper import STATE_NAMES, STATE_SIZE, MKModel


@runtime_checkable
class RobotModel(Protocol):
    """A model of the MK robot's kind: ``M(alpha) eta' + N(alpha, eta) = B u`` with the
    paper's kinematics (eq. 1). Arguments and results are CasADi SX (or numbers).

    ``half_track`` (d) and ``wheel_radius`` (R) are in m; energies are in the equations'
    scaling (the paper's: kg m^4/s^2), so that ``d/dt energy = eta^T B u - friction_power``.
    """

    @property
    def half_track(self) -> float: ...

    @property
    def wheel_radius(self) -> float: ...

    def inertia(self, alpha): ...

    def coriolis(self, alpha, eta): ...

    def input_matrix(self): ...

    def heading(self, s): ...

    def kinematics(self, s): ...

    def dynamics(self, s, u): ...

    def energy(self, s): ...

    def potential(self, s): ...

    def friction_power(self, s): ...

    def frictionless(self) -> "RobotModel": ...

    def description(self) -> dict:
        """``{name: value}`` of what the model bakes in (the generated C's banner)."""
        ...

    def cache_key(self) -> str:
        """Text equal for equal models (keys the cache of generated C)."""
        ...


__all__ = ["MKModel", "RobotModel", "STATE_NAMES", "STATE_SIZE"]

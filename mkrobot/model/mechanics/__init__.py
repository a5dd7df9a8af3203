"""Equations of motion from a robot's physical description (bodies, wheels, motors).

``load_robot(F.toml)`` -> :class:`RobotDescription`; ``DerivedModel(description)`` has the
interface of :class:`mkrobot.model.MKModel`, with M, N, B derived by CasADi from the kinetic
and potential energy (``derived``, ``lagrange``, ``placement``).
"""
from mkrobot.model.mechanics.bodies import RigidBody
from mkrobot.model.mechanics.derived import DerivedModel, derive_equations
from mkrobot.model.mechanics.description import (DescriptionError, Motors, RobotDescription,
                                                 Wheels, load_robot)

__all__ = ["DerivedModel", "DescriptionError", "Motors", "RigidBody", "RobotDescription",
           "Wheels", "derive_equations", "load_robot"]

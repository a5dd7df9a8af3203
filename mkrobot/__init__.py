"""mkrobot: dynamic linearization of the MK robot, from symbolic model to embedded C.

The public API, importable from the top level (``from mkrobot import simulate``):

* parameters: `RobotParams`, `Gains`, `Damping`, `load_params`;
* models: `MKModel` (the paper's printed M, N, B and kinematics as CasADi SX); a robot's
  description, `load_robot` (TOML) or `RobotDescription`, and `DerivedModel`, its equations
  of motion derived from the bodies (docs/mechanics.md);
* derivation: `derive`, `derive_expressions` (g, D, h, the input map), `run_checks`;
* C: `generate` (the C API into a folder), `load_controller`, `CompiledController` (the
  generated C through ctypes);
* simulation: `SimulationOptions`, `SimulationResult`, `simulate`;
* trajectories: `Trajectory`, `get_trajectory`, `TRAJECTORIES`;
* figures: `plot_run` (one run as ``simulate --plot`` draws it), `write_animation` with
  `AnimationOptions` (a GIF or MP4 as ``mkrobot animate``).

``examples/library/`` of the repository uses them end to end, without the command line.

``import mkrobot`` is light: a name's submodule (CasADi, numpy) is imported when the name is
first used. The mathematics, the C API contract and the architecture are described in
``docs/design.md`` of the repository.

Example
-------
>>> from mkrobot import SimulationOptions, simulate
>>> result = simulate(SimulationOptions("narrow_ellipse", "robust", t_end=1.0))
>>> result.completed
True
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: Each public name and the submodule that defines it.
_EXPORTS = {
    "RobotParams": "mkrobot.params",
    "Gains": "mkrobot.params",
    "Damping": "mkrobot.params",
    "load_params": "mkrobot.params",
    "MKModel": "mkrobot.model.paper",
    "load_robot": "mkrobot.model.mechanics.description",
    "RobotDescription": "mkrobot.model.mechanics.description",
    "DerivedModel": "mkrobot.model.mechanics.derived",
    "derive": "mkrobot.derivation.decoupling",
    "derive_expressions": "mkrobot.derivation.decoupling",
    "run_checks": "mkrobot.derivation.checks",
    "generate": "mkrobot.emission.generate",
    "load_controller": "mkrobot.runtime.compiled",
    "CompiledController": "mkrobot.runtime.compiled",
    "SimulationOptions": "mkrobot.simulation.simulate",
    "SimulationResult": "mkrobot.simulation.simulate",
    "simulate": "mkrobot.simulation.simulate",
    "Trajectory": "mkrobot.control.trajectories",
    "get_trajectory": "mkrobot.control.trajectories",
    "TRAJECTORIES": "mkrobot.control.trajectories",
    "plot_run": "mkrobot.reports.plots",
    "write_animation": "mkrobot.reports.animate",
    "AnimationOptions": "mkrobot.reports.animate",
}

__all__ = list(_EXPORTS)

if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load lazily
    from mkrobot.control.trajectories import TRAJECTORIES, Trajectory, get_trajectory
    from mkrobot.derivation.checks import run_checks
    from mkrobot.derivation.decoupling import derive, derive_expressions
    from mkrobot.emission.generate import generate
    from mkrobot.model.mechanics.derived import DerivedModel
    from mkrobot.model.mechanics.description import RobotDescription, load_robot
    from mkrobot.model.paper import MKModel
    from mkrobot.reports.animate import AnimationOptions, write_animation
    from mkrobot.reports.plots import plot_run
    from mkrobot.params import Damping, Gains, RobotParams, load_params
    from mkrobot.runtime.compiled import CompiledController, load_controller
    from mkrobot.simulation.simulate import SimulationOptions, SimulationResult, simulate


def __getattr__(name: str):
    """Import the submodule of a public name on first use (PEP 562)."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'mkrobot' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

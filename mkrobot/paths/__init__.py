"""Paths of the user's own: a piecewise-polynomial reference (PATH.toml, docs/paths.md),
planned from waypoints within the robot's limits, and emitted as C for the MCU.

- :mod:`~mkrobot.paths.polynomial`: :class:`PolynomialPath`, a
  :class:`~mkrobot.control.trajectories.Trajectory`;
- :mod:`~mkrobot.paths.format`: reading and writing PATH.toml;
- :mod:`~mkrobot.paths.waypoints`: waypoints from CSV or TOML;
- :mod:`~mkrobot.paths.spline`: the minimum-snap spline through them (SciPy);
- :mod:`~mkrobot.paths.limits` and :mod:`~mkrobot.paths.planner`: time scaling into the
  limits;
- :mod:`~mkrobot.paths.start`: the robot's state at a path's start;
- :mod:`~mkrobot.paths.c_reference`: ``mk_reference_f32/_f64`` and the path's table in C.
"""
from mkrobot.paths.format import FORMAT, load_path, path_from_dict, path_to_dict, path_toml
from mkrobot.paths.polynomial import PathError, PolynomialPath, make_path
from mkrobot.paths.start import start_state

__all__ = ["FORMAT", "PathError", "PolynomialPath", "load_path", "make_path",
           "path_from_dict", "path_to_dict", "path_toml", "start_state"]

"""The controller's configuration: the tracked output, its parameters and the regulator's
gains, with defaults computed per robot and the ``[controller]`` table of a TOML file.

Defaults (docs/outputs.md):

* the paper's printed model (``--params``): the axle with the paper's gains (its figures);
* a robot's description (``--robot``): the body point, designed from the robot's own swing
  coefficients (``internal.swing_coefficients``: the axle's zero-dynamics rate ``lambda``,
  ``m_z(rho)``, ``k_z``, ``c_sigma``), by one time scale ``p = lambda / 3``:

  - the regulator's poles at ``p (1, 7/6, 4/3)`` (distinct, real: ``e''' + k2 e'' + k1 e' +
    k0 e = 0`` with ``k`` from their product);
  - the zero dynamics' swing at ``omega = 4 p``, four times the regulator's slowest pole:
    ``m_z(rho) = k_z / omega^2`` sets ``rho`` (at least 0);
  - that swing damped to ``zeta = 1/2``: ``nu = 2 zeta omega m_z / c_sigma``;
  - the filter's own pole ``kappa = p / 2``.

  These ratios were chosen with the robustness screen (``screen``) on the paper's robot and
  checked on the others of ``examples/robots``; ``check`` screens any choice.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mkrobot.outputs.internal import swing_coefficients
from mkrobot.outputs.tracked import (AXLE, OUTPUT_NAMES, AxleOutput, BodyPointOutput, Output,
                                     OutputError)
from mkrobot.params import Gains

#: The regulator's poles as multiples of the design's time scale ``p``.
POLE_RATIOS = (1.0, 7.0 / 6.0, 4.0 / 3.0)
#: ``p`` as a fraction of the axle output's zero-dynamics rate.
SCALE_OF_RATE = 1.0 / 3.0
#: The zero dynamics' swing frequency as a multiple of ``p``.
SWING_OF_SCALE = 4.0
#: Its damping ratio.
SWING_DAMPING = 0.5
#: ``kappa`` as a multiple of ``p``.
FILTER_OF_SCALE = 0.5
#: Keys of a ``[controller]`` table.
CONTROLLER_KEYS = ("output", "rho", "nu", "kappa", "gains")


@dataclass(frozen=True)
class ControllerDesign:
    """The tracked output and the regulator's gains."""

    output: Output
    gains: Gains

    def as_dict(self) -> dict:
        """The ``[controller]`` table of this design."""
        return {**self.output.description(), "gains": list(self.gains.as_tuple())}


def gains_of_poles(poles) -> Gains:
    """The gains whose error polynomial has the roots ``-p`` for ``p`` in ``poles`` (both
    axes)."""
    c = np.poly(-np.asarray(poles, dtype=float)).real   # 1, k2, k1, k0
    k = (float(c[3]), float(c[2]), float(c[1]))
    return Gains(*k, *k)


def body_point_design(model) -> ControllerDesign:
    """The body point's design for ``model`` by the rule of the module docstring."""
    c = swing_coefficients(model)
    if not (c.stiffness != 0 and c.inertia_slope != 0 and math.isfinite(c.axle_rate)
            and c.axle_rate > 0):
        raise OutputError("body_point: the robot's swing has no restoring stiffness (a body "
                          "on the axle, or not below it): no default; give rho, nu, kappa")
    p = SCALE_OF_RATE * c.axle_rate
    omega = SWING_OF_SCALE * p
    inertia = c.stiffness / omega**2
    rho = max((inertia - c.inertia_axle) / c.inertia_slope, 0.0)
    inertia = c.inertia(rho)
    omega = math.sqrt(c.stiffness / inertia)
    nu = 2 * SWING_DAMPING * omega * inertia / c.speed_inertia
    output = BodyPointOutput(_round(rho), _round(nu), _round(FILTER_OF_SCALE * p))
    return ControllerDesign(output, gains_of_poles([_round(p * r) for r in POLE_RATIOS]))


def _round(x: float) -> float:
    """``x`` to 4 significant digits: a default that reads well in a file and a banner."""
    return float(f"{x:.4g}")


def default_design(model, output_name: str | None = None) -> ControllerDesign:
    """The default configuration of ``model``: ``output_name`` (``axle``, ``body_point``) or,
    when None, the model's default (the axle for the paper's printed model, the body point
    for a model derived from a description)."""
    from mkrobot.model import MKModel

    name = output_name or ("axle" if isinstance(model, MKModel) else "body_point")
    if name not in OUTPUT_NAMES:
        raise OutputError(f"output: unknown {name!r} (valid: {', '.join(OUTPUT_NAMES)})")
    if name == "axle":
        return ControllerDesign(AXLE, Gains())
    return body_point_design(model)


def design_from_mapping(model, table: dict, output_name: str | None = None) -> ControllerDesign:
    """A design from a ``[controller]`` table (keys :data:`CONTROLLER_KEYS`; missing ones
    take the defaults of :func:`default_design`); ``output_name`` (``--output``) overrides
    the table's ``output``.

    Raises
    ------
    OutputError
        For an unknown key, a value that breaks its rule, or body-point keys with the axle.
    """
    unknown = sorted(set(table) - set(CONTROLLER_KEYS))
    if unknown:
        raise OutputError(f"{unknown[0]}: unknown key of [controller] (known: "
                          f"{' '.join(CONTROLLER_KEYS)})")
    name = output_name or table.get("output")
    if name is not None and (not isinstance(name, str) or name not in OUTPUT_NAMES):
        raise OutputError(f"output: unknown {name!r} (valid: {', '.join(OUTPUT_NAMES)})")
    base = default_design(model, name)
    output = base.output
    point_keys = {k: table[k] for k in ("rho", "nu", "kappa") if k in table}
    if isinstance(output, AxleOutput):
        if point_keys and output_name is None:
            raise OutputError(f"{next(iter(point_keys))}: a key of the body point, but the "
                              "output is axle")
    elif point_keys:
        values = {"rho": output.rho, "nu": output.nu, "kappa": output.kappa, **point_keys}
        output = BodyPointOutput(**values)
    gains = base.gains
    if "gains" in table:
        value = table["gains"]
        if not isinstance(value, list) or len(value) != 6:
            raise OutputError(f"gains: must be 6 numbers (k10 k11 k12 k20 k21 k22), got "
                              f"{value!r}")
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise OutputError(f"gains: must be finite numbers, got {value!r}")
        gains = Gains(*map(float, value))
    return ControllerDesign(output, gains)


def require_stable_point(model, output: Output) -> None:
    """OutputError when the body point's ``rho`` is not above the robot's ``rho_min`` (its
    held swing would be an inverted pendulum)."""
    if isinstance(output, BodyPointOutput):
        c = swing_coefficients(model)
        if c.inertia(output.rho) * c.stiffness <= 0:
            raise OutputError(f"rho: {output.rho:g} m is not above rho_min = {c.rho_min:.4g} m "
                              "for this robot: the held swing would be an inverted pendulum")


__all__ = ["ControllerDesign", "CONTROLLER_KEYS", "body_point_design", "default_design",
           "design_from_mapping", "gains_of_poles", "require_stable_point"]


def controller_table(path) -> dict:
    """The ``[controller]`` table of a description or parameter file (``{}`` when absent).

    Raises
    ------
    OutputError
        For a file that cannot be read or parsed, or a ``controller`` that is not a table.
    """
    import tomllib
    from pathlib import Path

    path = Path(path)
    try:
        values = tomllib.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise OutputError(f"{path}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise OutputError(f"{path}: malformed TOML ({exc})") from None
    table = values.get("controller", {})
    if not isinstance(table, dict):
        raise OutputError(f"{path}: controller: must be a table ([controller])")
    return table

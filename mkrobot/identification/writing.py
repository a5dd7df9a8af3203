"""What ``mkrobot identify`` writes: the identified robot, its uncertainty as a study, the
numbers as JSON.

* :func:`description_toml`: a robot description (docs/mechanics.md) with the identified
  quantities in place of the described ones (``check``, ``generate``, ``simulate`` and
  ``study`` take it with ``--robot``); :func:`params_toml`: the paper's printed model's
  parameters (``--params``).
* :func:`study_toml`: a study spec (docs/robustness.md) whose controller is the identified
  robot and whose plants draw each determined quantity from ``value x U(1 - h, 1 + h)``,
  ``h`` the half-width of its 95 % interval relative to the value.
* :func:`report`: the JSON of one identification (``base_parameters``: expression, value,
  stderr, interval; the condition number; the validation).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from scipy import stats

from mkrobot.identification.estimate import CONFIDENCE
from mkrobot.model.mechanics.description import (RobotDescription, description_from_dict,
                                                 description_from_mapping)

#: Quantity name prefix of each dimension (``placement._DIM_PREFIX`` inverted).
_DIMENSION = {"r": "radius", "L": "length", "sx": "size_x", "sy": "size_y", "sz": "size_z",
              "Ixx": "Ixx", "Iyy": "Iyy", "Izz": "Izz", "Ixy": "Ixy", "Ixz": "Ixz",
              "Iyz": "Iyz"}
#: The TOML keys of each body shape's dimensions besides name, shape, mass, com, swing.
_SHAPE_KEYS = {"ring": ("radius",), "disc": ("radius",), "thin_rod": ("length",),
               "thin_tube": ("radius", "length"), "solid_cylinder": ("radius", "length"),
               "box": (), "explicit": (), "point": ()}


def _float(value: float) -> str:
    """A float as TOML (shortest exact repr)."""
    text = repr(float(value))
    return text if any(c in text for c in ".eEn") else text + ".0"


def _string(text: str) -> str:
    return json.dumps(text)


def description_with(robot: RobotDescription, values: dict) -> RobotDescription:
    """``robot`` with its quantities (``R``, ``d``, ``m_w``, ``m_<part>``, ``z_<part>``,
    ``r_<part>``, ``k1`` ... as ``mkrobot derive`` prints them) at ``values`` [SI].

    Raises
    ------
    ValueError
        For a name that is not a quantity of ``robot``.
    """
    data = robot.as_dict()
    wheels, motors = data["wheels"], data["motors"]
    bodies = {b["name"]: b for b in data["bodies"]}
    simple = {"R": (wheels, "radius"), "d": (wheels, "half_track"), "m_w": (wheels, "mass"),
              "g": (data, "gravity"), "I_r": (motors, "rotor_inertia"),
              "n": (motors, "gear_ratio")}
    for name, value in values.items():
        value = float(value)
        if name in simple:
            table, key = simple[name]
            table[key] = value
        elif name in ("k1", "k2"):
            motors["friction"][int(name[1]) - 1] = value
        elif name in ("Ia_w", "Id_w"):
            wheels["inertia"][0 if name == "Ia_w" else 1] = value
        else:
            prefix, _, part = name.partition("_")
            body = bodies.get(part)
            if body is None:
                raise ValueError(f"{name}: not a quantity of {robot.name!r}")
            if prefix == "m":
                body["mass"] = value
            elif prefix in ("x", "y", "z"):
                body["com"]["xyz".index(prefix)] = value
            elif _DIMENSION.get(prefix) in body["dims"]:
                body["dims"][_DIMENSION[prefix]] = value
            else:
                raise ValueError(f"{name}: not a quantity of {robot.name!r}")
    return description_from_dict(data)


def _comment(text: str) -> list[str]:
    return [f"# {line}" if line else "#" for line in text.splitlines()]


def description_toml(robot: RobotDescription, comment: str = "", aliases: dict | None = None
                     ) -> str:
    """``robot`` as a description file (docs/mechanics.md), read back to the same values
    (checked here)."""
    w, m = robot.wheels, robot.motors
    lines = _comment(comment) + [f"name = {_string(robot.name)}",
                                 f"gravity = {_float(robot.gravity)}", "", "[wheels]",
                                 f"radius = {_float(w.radius)}",
                                 f"half_track = {_float(w.half_track)}",
                                 f"mass = {_float(w.mass)}", f"shape = {_string(w.shape)}"]
    if w.inertia is not None:
        lines.append(f"inertia = [{', '.join(_float(v) for v in w.inertia)}]")
    lines += ["", "[motors]", f"friction = [{', '.join(_float(v) for v in m.friction)}]",
              f"rotor_inertia = {_float(m.rotor_inertia)}",
              f"gear_ratio = {_float(m.gear_ratio)}"]
    for body in robot.bodies:
        dims = dict(body.dims)
        lines += ["", "[[bodies]]", f"name = {_string(body.name)}",
                  f"shape = {_string(body.shape)}", f"mass = {_float(body.mass)}",
                  f"com = [{', '.join(_float(c) for c in body.com)}]"]
        lines += [f"{key} = {_float(dims[key])}" for key in _SHAPE_KEYS[body.shape]]
        if body.shape == "box":
            lines.append("size = [" + ", ".join(_float(dims[k]) for k in
                                                ("size_x", "size_y", "size_z")) + "]")
        if body.shape == "explicit":
            t = [[dims["Ixx"], dims["Ixy"], dims["Ixz"]], [dims["Ixy"], dims["Iyy"], dims["Iyz"]],
                 [dims["Ixz"], dims["Iyz"], dims["Izz"]]]
            lines.append("inertia = [" + ", ".join(
                "[" + ", ".join(_float(v) for v in row) + "]" for row in t) + "]")
        if body.shape not in ("box", "explicit", "point"):
            lines.append(f"axis = {_string(body.axis)}")
        if body.swing != 1:
            lines.append(f"swing = {body.swing}")
    if aliases:
        lines += ["", "[aliases]"] + [f"{k} = {_string(v)}" for k, v in aliases.items()]
    text = "\n".join(lines) + "\n"
    import tomllib

    back = description_from_mapping({k: v for k, v in tomllib.loads(text).items()
                                     if k != "aliases"})
    if back.key() != robot.key():   # pragma: no cover - a writer's bug, not the user's
        raise AssertionError("description_toml: the file does not read back to the robot")
    return text


def params_toml(values: dict, comment: str = "") -> str:
    """A parameter file of the paper's printed model (``--params``): ``key = value``."""
    lines = _comment(comment) + [f"{k} = {_float(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def relative_half_widths(identification) -> dict[str, float]:
    """Each determined quantity's 95 % interval half-width relative to its value (the
    physical fit's covariance, Student's t with the estimate's degrees of freedom)."""
    fit, est = identification.fit, identification.estimate
    q = est.quantile
    values = fit.value_map
    out = {}
    for name in fit.determined:
        value = values[name]
        if value != 0:
            out[name] = float(q * fit.standard_error(name) / abs(value))
    return out


def study_toml(identification, controller: str, is_robot: bool, runs: int = 1000,
               comment: str = "") -> str:
    """The study spec of the module docstring; ``controller`` is the path of the identified
    file as the spec names it (relative to the spec's folder)."""
    spreads = relative_half_widths(identification)
    lines = _comment(comment) + [
        f"title = {_string('Monte Carlo over the identified intervals (95 %)')}",
        f"{'robot' if is_robot else 'params'} = {_string(controller)}",
        f"runs = {int(runs)}", "seed = 1", "survival_max_error = 0.1", "survival_after = 10.0",
        "", "[scenario]", 'trajectory = "narrow_ellipse"', 'law = "robust"',
        "eps = [0.01, 0.01]", "sample_time = 0.001", "", "[plant.relative_uniform]"]
    lines += [f"{name} = {_float(h)}" for name, h in spreads.items()]
    lines += ["", "[[cases]]", 'name = "identified"']
    return "\n".join(lines) + "\n"


def relative_path(target: str | Path, start: str | Path) -> str:
    """``target`` as seen from the folder ``start`` (POSIX separators)."""
    return Path(os.path.relpath(Path(target).resolve(), Path(start).resolve())).as_posix()


def _finite(value: float):
    value = float(value)
    return value if math.isfinite(value) else None


def report(identification) -> dict:
    """The JSON-ready numbers of one identification (see the module docstring)."""
    est, fit, val = identification.estimate, identification.fit, identification.validation
    base = identification.base
    intervals = est.intervals
    values = fit.value_map
    nominal = dict(zip(fit.names, (float(v) for v in fit.nominal)))
    quantities = []
    for name in fit.names:
        entry = {"name": name, "value": values[name], "nominal": nominal[name],
                 "determined": name in fit.determined}
        if name in fit.determined:
            se = fit.standard_error(name)
            entry.update(stderr=se, interval=[values[name] - est.quantile * se,
                                              values[name] + est.quantile * se])
        quantities.append(entry)

    def check(c):
        return {"prediction_error": _finite(c.prediction_error), "alpha_rms": _finite(c.alpha_rms),
                "eta_rms": [_finite(v) for v in c.eta_rms]}

    log = identification.log
    return {
        "log": {"source": log.source, "samples": int(len(log.t)), "duration": log.duration,
                "estimation_until": identification.split},
        "estimator": "weighted least squares on the windowed equations of motion",
        "confidence": CONFIDENCE,
        "condition_number": _finite(est.condition),
        "windows": int(est.windows), "dof": int(est.dof),
        "base_parameters": [
            {"expression": expr, "unit": unit, "value": float(v), "stderr": float(se),
             "interval": [float(lo), float(hi)], "nominal": float(nom)}
            for expr, unit, v, se, (lo, hi), nom in zip(
                base.combinations(), base.units(), est.values, est.standard_errors, intervals,
                base.nominal())],
        "quantities": quantities,
        "fit": {"chi_square": fit.distance, "active": list(fit.active),
                "p_value": _finite(stats.chi2.sf(fit.distance, max(1, base.rank
                                                                  - len(fit.determined))))
                if base.rank > len(fit.determined) else None},
        "validation": {"start": val.start, "end": val.end, "segments": int(val.segments),
                       "identified": check(val.identified), "nominal": check(val.nominal),
                       "signal_alpha_rms": _finite(val.signal_alpha_rms),
                       "signal_eta_rms": [_finite(v) for v in val.signal_eta_rms]},
    }


def report_json(identification) -> str:
    """:func:`report` as indented JSON."""
    return json.dumps(report(identification), indent=2) + "\n"


__all__ = ["description_toml", "description_with", "params_toml", "relative_half_widths",
           "relative_path", "report", "report_json", "study_toml"]

"""Robot parameters, regulator gains and damping, with TOML loading and validation.

All quantities are SI: lengths in m, masses in kg, viscous friction in kg m^2/s,
gravity in m/s^2.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path


class ParamsError(ValueError):
    """A parameter file or value that breaks a rule; the message names the key and the rule."""


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the MK robot (paper section 5; g = 9.81 m/s^2).

    Attributes
    ----------
    R : wheel radius [m].
    d : half the axle length [m].
    l : offset of the body axis from the axle [m].
    lc : half the body length [m].
    rc : body radius [m].
    mc, mo, mk : body, axle and wheel mass [kg].
    k1, k2 : viscous friction of wheel 1 and 2 [kg m^2/s].
    gravity : gravitational acceleration [m/s^2].
    """

    R: float = 0.254
    d: float = 0.225
    l: float = 0.12
    lc: float = 0.165
    rc: float = 0.035
    mc: float = 7.0
    mo: float = 0.5
    mk: float = 2.0
    k1: float = 0.05
    k2: float = 0.05
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f"{field.name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ParamsError(f"{field.name}: must be finite, got {value!r}")
            rule = _RULES[field.name]
            if rule == "positive" and not value > 0:
                raise ParamsError(f"{field.name}: must be positive, got {value!r}")
            if rule == "non-negative" and not value >= 0:
                raise ParamsError(f"{field.name}: must be non-negative, got {value!r}")
            object.__setattr__(self, field.name, float(value))

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain ``{key: value}`` dictionary."""
        return dataclasses.asdict(self)


_RULES = {
    "R": "positive", "d": "positive", "l": "positive", "lc": "positive", "rc": "positive",
    "mc": "positive", "mo": "positive", "mk": "positive",
    "k1": "non-negative", "k2": "non-negative", "gravity": "non-negative",
}

PARAM_KEYS = tuple(f.name for f in dataclasses.fields(RobotParams))


@dataclass(frozen=True)
class Gains:
    """Regulator gains of ``e''' + k_i2 e'' + k_i1 e' + k_i0 e = 0`` (units 1/s^3, 1/s^2, 1/s)."""

    k10: float = 7.0
    k11: float = 20.0
    k12: float = 20.0
    k20: float = 7.0
    k21: float = 20.0
    k22: float = 20.0

    def as_tuple(self) -> tuple[float, ...]:
        """Return ``(k10, k11, k12, k20, k21, k22)``, the C API's ``gains`` layout."""
        return dataclasses.astuple(self)


@dataclass(frozen=True)
class Damping:
    """Damping ``(eps1, eps2)`` of the singularity-robust inverse; ``(0, 0)`` is the original law."""

    eps1: float = 0.01
    eps2: float = 0.01

    def __post_init__(self) -> None:
        for name in ("eps1", "eps2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParamsError(f"{name}: must be a finite non-negative number, got {value!r}")
        if (self.eps1 == 0) != (self.eps2 == 0):
            raise ParamsError("eps: both zero (original law) or both positive (robust law)")

    def as_tuple(self) -> tuple[float, float]:
        """Return ``(eps1, eps2)``, the C API's ``eps`` layout."""
        return (self.eps1, self.eps2)


ORIGINAL = Damping(0.0, 0.0)


def params_from_mapping(values: dict) -> RobotParams:
    """Build parameters from a mapping; missing keys keep the paper's values.

    Raises
    ------
    ParamsError
        For an unknown key or a value that breaks its rule.
    """
    unknown = sorted(set(values) - set(PARAM_KEYS))
    if unknown:
        raise ParamsError(f"{unknown[0]}: unknown key (known keys: {' '.join(PARAM_KEYS)})")
    return RobotParams(**values)


def load_params(path: str | Path) -> RobotParams:
    """Load robot parameters from a TOML file of top-level ``key = number`` entries.

    Raises
    ------
    ParamsError
        For a missing or malformed file, an unknown key, or a value that breaks its rule.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ParamsError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        values = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{path}: malformed TOML ({exc})") from None
    try:
        return params_from_mapping(values)
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None

"""Robot parameters, regulator gains and damping, with TOML loading and validation.

All quantities are SI: lengths in m, masses in kg, viscous friction in kg m^2/s,
gravity in m/s^2. Every :class:`RobotParams` is validated when it is made
(:func:`validate`): besides signs, the bounds that let the model be derived and emitted,
which follow from float32's range and rounding (every coefficient and M's pivots within
[2^-31, 2^31], M's scaled condition number at most 1e-3 / 2^-24), so ``check``, ``generate``
and ``simulate`` accept exactly the same robots.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mkrobot.files import read_toml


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

    Raises
    ------
    ParamsError
        When a value breaks a rule of :func:`validate` (one line naming the key(s), the
        value and the rule).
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
            object.__setattr__(self, field.name, _checked_value(field.name,
                                                                getattr(self, field.name)))
        validate(self)

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain ``{key: value}`` dictionary."""
        return dataclasses.asdict(self)


_RULES = {
    "R": "positive", "d": "positive", "l": "positive", "lc": "positive", "rc": "positive",
    "mc": "positive", "mo": "positive", "mk": "positive",
    "k1": "non-negative", "k2": "non-negative", "gravity": "non-negative",
}

#: float32's smallest normal number (2^-126) and its largest finite one.
FLOAT32_TINY = 2.0 ** -126
FLOAT32_MAX = (2.0 - 2.0 ** -23) * 2.0 ** 127
#: float32's unit roundoff, 2^-24.
FLOAT32_ROUNDOFF = 2.0 ** -24
#: Range of every coefficient of MODEL_COEFFICIENTS and of M's diagonal entries and block
#: pivots: float32's normal range [2^-126, 2^128) shrunk to its fourth root, less a factor 2
#: each side, so that a product of four of them (the f32 controller's solve multiplies
#: four of M's, the emission folds coefficients together) lies within [2^-124, 2^124].
FLOAT32_FOURTH_ROOT_RANGE = (2.0 ** -31, 2.0 ** 31)
#: Accuracy the f32 C API is held to: each output within this fraction of its largest
#: magnitude (relative to the f64 code; tests/test_generated.py, docs/performance.md).
F32_ACCURACY = 1e-3
#: Largest condition number allowed for M(alpha) scaled to a unit diagonal: the first-order
#: error bound of a float32 solve with M, condition * 2^-24, must stay within F32_ACCURACY
#: (condition <= 1e-3 / 2^-24 = 16777).
INERTIA_CONDITION_MAX = F32_ACCURACY / FLOAT32_ROUNDOFF
#: The grid of alpha over which M is examined: every 0.5 degrees of a turn.
ALPHA_GRID_POINTS = 721


def _describe(value) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _checked_value(name: str, value) -> float:
    """``value`` as a float after the per-key rules: a number, finite, sign, float32 range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{name}: must be a number, got {_describe(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ParamsError(f"{name}: must fit a float (|x| < 1.8e308), got "
                          f"{_describe(value)}") from None
    if not math.isfinite(number):
        raise ParamsError(f"{name}: must be finite, got {value!r}")
    rule = _RULES[name]
    if rule == "positive" and not number > 0:
        raise ParamsError(f"{name}: must be positive, got {value!r}")
    if rule == "non-negative" and not number >= 0:
        raise ParamsError(f"{name}: must be non-negative, got {value!r}")
    if number != 0 and not FLOAT32_TINY <= number <= FLOAT32_MAX:
        raise ParamsError(f"{name}: {number:.3g} is outside float32's normal range "
                          f"[{FLOAT32_TINY:.3g}, {FLOAT32_MAX:.3g}] (the f32 controller would "
                          "compute with 0 or inf)")
    return number


def _power(x: float, n: int) -> float:
    try:
        return x ** n
    except OverflowError:
        return math.inf


#: Every coefficient the model (``model/paper.py``) forms from the parameters before any
#: state enters, and those the emission adds: (formula, keys, value). Each is, or is folded
#: into, a constant of the generated C.
MODEL_COEFFICIENTS = (
    ("d^2", ("d",), lambda p: _power(p.d, 2)),
    ("R^2", ("R",), lambda p: _power(p.R, 2)),
    ("l^2", ("l",), lambda p: _power(p.l, 2)),
    ("lc^2/3", ("lc",), lambda p: _power(p.lc, 2) / 3),
    ("rc^2/2", ("rc",), lambda p: _power(p.rc, 2) / 2),
    ("mc + mo + 4 mk", ("mc", "mo", "mk"), lambda p: p.mc + p.mo + 4 * p.mk),
    ("(mc + 4 mo/3 + 8 mk) d^2", ("mc", "mo", "mk", "d"),
     lambda p: (p.mc + 4 * p.mo / 3 + 8 * p.mk) * _power(p.d, 2)),
    ("(mc + 2 mo/3) d^2", ("mc", "mo", "d"), lambda p: (p.mc + 2 * p.mo / 3) * _power(p.d, 2)),
    ("mk R^2", ("mk", "R"), lambda p: p.mk * _power(p.R, 2)),
    ("mc l", ("mc", "l"), lambda p: p.mc * p.l),
    ("2 mc l / R", ("mc", "l", "R"), lambda p: 2 * p.mc * p.l / p.R),
    ("2 mc l^2 / R", ("mc", "l", "R"), lambda p: 2 * p.mc * _power(p.l, 2) / p.R),
    ("mc (l^2 + rc^2/2) / R^2", ("mc", "l", "rc", "R"),
     lambda p: p.mc / _power(p.R, 2) * (_power(p.l, 2) + _power(p.rc, 2) / 2)),
    ("mc l d^2", ("mc", "l", "d"), lambda p: p.mc * _power(p.d, 2) * p.l),
    ("mc l d^2 / R^2", ("mc", "l", "d", "R"),
     lambda p: p.mc * p.l * _power(p.d, 2) / _power(p.R, 2)),
    ("4 d^2 k1 / R^2", ("d", "k1", "R"), lambda p: 4 * _power(p.d, 2) * p.k1 / _power(p.R, 2)),
    ("4 d^2 k2 / R^2", ("d", "k2", "R"), lambda p: 4 * _power(p.d, 2) * p.k2 / _power(p.R, 2)),
    ("mc gravity l d^2", ("mc", "gravity", "l", "d"),
     lambda p: p.mc * p.gravity * p.l * _power(p.d, 2)),
    ("mc gravity l d^2 / R", ("mc", "gravity", "l", "d", "R"),
     lambda p: p.mc * p.gravity * p.l * _power(p.d, 2) / p.R),
    ("2 d^2 / R", ("d", "R"), lambda p: 2 * _power(p.d, 2) / p.R),
    ("R / (2 d^2)", ("R", "d"), lambda p: p.R / (2 * _power(p.d, 2))),
    ("R / (2 d)", ("R", "d"), lambda p: p.R / (2 * p.d)),
    ("2 / R", ("R",), lambda p: 2 / p.R),
    ("d / 2", ("d",), lambda p: p.d / 2),
)


@dataclass(frozen=True)
class InertiaBlocks:
    """``M(alpha) = [[a, b, c], [b, a, c], [c, c, e]]`` on the alpha grid, by blocks.

    In the basis ``(e1 + e2, e1 - e2, e3)`` M splits into the scalar ``a - b`` and the 2x2
    block ``[[a + b, c], [c, e]]`` (up to the basis' scaling). Every difference is written
    as a sum of positive terms, so each array is accurate however ill-conditioned M is:
    ``a - b = (2 mo/3 + 8 mk) d^2 + 2 mk R^2 + 2 J``, ``a + b = 2 m d^2``,
    ``(a + b) e - 2 c^2 = 2 d^4 mc / R^2 ((mo + 4 mk) l^2 + mc l^2 sin^2 alpha + m rc^2/2)``,
    ``e = d^2 (mo + 4 mk + mc ((1 + l cos/R)^2 + (l sin/R)^2 + rc^2 / (2 R^2)))``
    with ``m = mc + mo + 4 mk`` and ``J`` the body's inertia (model/paper.py). Units kg m^2.
    """

    alpha: np.ndarray
    a: np.ndarray
    e: np.ndarray
    difference: np.ndarray   #: a - b
    total: np.ndarray        #: a + b
    block_det: np.ndarray    #: (a + b) e - 2 c^2

    @classmethod
    def of(cls, p) -> "InertiaBlocks":
        alpha = np.linspace(-np.pi, np.pi, ALPHA_GRID_POINTS)
        sn, cs = np.sin(alpha), np.cos(alpha)
        rest = p.mo + 4 * p.mk                      # m - mc
        d2, lr, rr = p.d**2, p.l / p.R, p.rc / p.R
        J = p.mc * (p.l**2 * sn**2 + p.lc**2 / 3 + p.rc**2 / 2)
        difference = (2 * p.mo / 3 + 8 * p.mk) * d2 + 2 * p.mk * p.R**2 + 2 * J
        a = (p.mc + 4 * p.mo / 3 + 8 * p.mk) * d2 + p.mk * p.R**2 + J
        total = np.full_like(alpha, 2 * (p.mc + rest) * d2)
        e = d2 * (rest + p.mc * ((1 + lr * cs) ** 2 + lr**2 * sn**2 + rr**2 / 2))
        block_det = 2 * d2 * d2 * p.mc * (rest * lr**2 + p.mc * lr**2 * sn**2
                                          + (p.mc + rest) * rr**2 / 2)
        return cls(alpha, a, e, difference, total, block_det)

    def pivots(self) -> dict[str, np.ndarray]:
        """The diagonal entries and block pivots the f32 solve divides by or multiplies."""
        return {"a": self.a, "e": self.e, "a - b": self.difference, "a + b": self.total,
                "e - 2 c^2 / (a + b)": self.block_det / self.total}

    def condition(self) -> np.ndarray:
        """Condition number of ``diag(a, a, e)^(-1/2) M diag(a, a, e)^(-1/2)`` per alpha [-].

        Its eigenvalues: ``(a - b) / a`` along ``(1, -1, 0)``, and those of the 2x2 block
        with trace ``(a + b) / a + 1`` and determinant ``((a + b) e - 2 c^2) / (a e)``.
        """
        trace = self.total / self.a + 1
        det = self.block_det / (self.a * self.e)
        upper = trace / 2 + np.sqrt(np.maximum(trace**2 / 4 - det, 0))
        lower = det / upper
        anti = self.difference / self.a
        smallest = np.minimum(lower, anti)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(smallest > 0, np.maximum(upper, anti) / smallest, np.inf)


def inertia_condition(p) -> tuple[float, float]:
    """Largest condition number of ``M(alpha)`` scaled to a unit diagonal over the alpha
    grid [-], and the alpha where it is reached [rad].

    The scaling removes the choice of units; what remains is the cancellation a solve with
    M suffers (``InertiaBlocks.condition``).
    """
    blocks = InertiaBlocks.of(p)
    condition = blocks.condition()
    worst = int(np.argmax(condition))
    return float(condition[worst]), float(blocks.alpha[worst])


_INERTIA_KEYS = ("R", "d", "l", "lc", "rc", "mc", "mo", "mk")


@dataclass(frozen=True)
class _Unchecked:
    """The fields of RobotParams without validation (for the sensitivity of a bound)."""

    R: float
    d: float
    l: float
    lc: float
    rc: float
    mc: float
    mo: float
    mk: float
    k1: float
    k2: float
    gravity: float


def _condition_hint(p) -> str:
    """The two parameters the condition number is most sensitive to, and which way helps."""
    base = math.log(inertia_condition(p)[0])
    slopes = []
    for key in _INERTIA_KEYS:
        probe = _Unchecked(**{**dataclasses.asdict(p), key: getattr(p, key) * 1.01})
        slopes.append(((math.log(inertia_condition(probe)[0]) - base) / math.log(1.01), key))
    slopes.sort(key=lambda t: -abs(t[0]))
    return ", ".join(f"{'raising' if s < 0 else 'lowering'} {k} lowers it" for s, k in slopes[:2])


def _range_text(bounds: tuple[float, float]) -> str:
    return f"[2^{math.log2(bounds[0]):.0f}, 2^{math.log2(bounds[1]):.0f}]"


def validate(p) -> None:
    """Check the rules that make ``p`` a robot the toolkit can derive, check and emit.

    1. Each value is a finite number that fits a float; ``R d l lc rc mc mo mk`` are
       positive, ``k1 k2 gravity`` non-negative; each non-zero value is a normal float32
       number, as the f32 controller computes with it.
    2. Each coefficient of :data:`MODEL_COEFFICIENTS` is zero or within
       :data:`FLOAT32_FOURTH_ROOT_RANGE` = [2^-31, 2^31], and so are ``M(alpha)``'s
       diagonal entries and block pivots for every alpha: products of up to four of them,
       which the f32 controller forms, are normal float32 numbers, and so is every constant
       of the f32 C. (For the paper's proportions: lengths from about 0.5 mm to 400 m,
       masses from about 1e-7 kg to 1e9 kg; a friction or gravity whose coefficient would
       fall below 2^-31 is written as 0.)
    3. ``M(alpha)`` scaled to a unit diagonal has a condition number at most
       :data:`INERTIA_CONDITION_MAX` = 1e-3 / 2^-24 = 16777 for every alpha: the f32
       controller's first-order error bound for its solve with M stays within the 1e-3
       accuracy its outputs are held to. It implies M positive definite.

    Lengths, masses, friction and gravity may otherwise take any value: the bounds follow
    from float32's range and rounding, not from caps.

    Raises
    ------
    ParamsError
        For the first rule broken, naming the keys, the value and the rule.
    """
    low, high = FLOAT32_FOURTH_ROOT_RANGE
    rule = (f"{_range_text(FLOAT32_FOURTH_ROOT_RANGE)} = [{low:.3g}, {high:.3g}] (rule: the f32 "
            "controller multiplies up to four such numbers, which must stay normal float32 "
            "numbers")
    for formula, keys, value_of in MODEL_COEFFICIENTS:
        value = value_of(p)
        if not (value == 0 or low <= abs(value) <= high):
            raise ParamsError(f"{', '.join(keys)}: the model's coefficient {formula} = "
                              f"{value:.3g} is outside {rule}; a coefficient that should "
                              "vanish can be 0)")
    blocks = InertiaBlocks.of(p)
    for name, values in blocks.pivots().items():
        worst = int(np.argmax(np.abs(np.log2(values / math.sqrt(low * high)))))
        if not low <= values[worst] <= high:
            raise ParamsError(
                f"{', '.join(_INERTIA_KEYS)}: M(alpha)'s {name} = {values[worst]:.3g} kg m^2 at "
                f"alpha = {blocks.alpha[worst]:.3g} rad is outside {rule}; describe a robot "
                "this small or large in other units)")
    condition = blocks.condition()
    worst = int(np.argmax(condition))
    if not condition[worst] <= INERTIA_CONDITION_MAX:
        raise ParamsError(
            f"{', '.join(_INERTIA_KEYS)}: M(alpha) scaled to a unit diagonal has condition "
            f"number {condition[worst]:.3g} at alpha = {blocks.alpha[worst]:.3g} rad, above "
            f"{INERTIA_CONDITION_MAX:.0f} = 1e-3 / 2^-24 (the f32 controller's error bound "
            f"would exceed the 1e-3 its outputs are held to); {_condition_hint(p)}")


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
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not (abs(value) < 1e308 and math.isfinite(value) and value >= 0)):
                raise ParamsError(f"{name}: must be a finite non-negative number, got {value!r}")
        if (self.eps1 == 0) != (self.eps2 == 0):
            raise ParamsError("eps: both zero (original law) or both positive (robust law)")

    def as_tuple(self) -> tuple[float, float]:
        """Return ``(eps1, eps2)``, the C API's ``eps`` layout."""
        return (self.eps1, self.eps2)


ORIGINAL = Damping(0.0, 0.0)


#: A table of the controller's configuration in a parameter file (``mkrobot.outputs.design``),
#: not a parameter.
CONTROLLER_TABLE = "controller"


def params_from_mapping(values: dict) -> RobotParams:
    """Build parameters from a mapping; missing keys keep the paper's values (a
    ``[controller]`` table, the controller's configuration, is not a parameter: skipped).

    Raises
    ------
    ParamsError
        For an unknown key or a value that breaks its rule.
    """
    values = {k: v for k, v in values.items() if k != CONTROLLER_TABLE}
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
    values = read_toml(path, ParamsError)
    try:
        return params_from_mapping(values)
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None

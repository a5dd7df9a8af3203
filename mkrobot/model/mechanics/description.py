"""A robot's physical description (wheels, motors, the parts of its body) and its TOML file.

The file format is documented in ``docs/mechanics.md``; ``examples/robots/paper.toml`` is the
paper's robot as its section 2 describes it. Loading validates everything up front: an
unknown key, a missing one, a wrong type or a non-physical value raises
:class:`DescriptionError` with one line naming the file, the key and the rule.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mkrobot.model.mechanics.bodies import AXES, SHAPES, BodyError, RigidBody
from mkrobot.params import ParamsError

WHEEL_SHAPES = ("ring", "disc", "explicit")


class DescriptionError(ParamsError):
    """A robot description that breaks a rule; the message names the key and the rule."""


def _number(label: str, value, rule: str = "any") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DescriptionError(f"{label}: must be a number, got {value!r}")
    if not math.isfinite(value):
        raise DescriptionError(f"{label}: must be finite, got {value!r}")
    if rule == "positive" and not value > 0:
        raise DescriptionError(f"{label}: must be positive, got {value!r}")
    if rule == "non-negative" and not value >= 0:
        raise DescriptionError(f"{label}: must be non-negative, got {value!r}")
    if rule == "non-zero" and value == 0:
        raise DescriptionError(f"{label}: must be non-zero, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Wheels:
    """Two equal wheels on the axle, wheel 1 at ``y = +d`` (left), wheel 2 at ``y = -d``.

    Attributes
    ----------
    radius : R [m], also the radius of a ring or disc wheel.
    half_track : d, half the distance between the wheels' mid-planes [m].
    mass : of each wheel [kg].
    shape : ``"ring"``, ``"disc"`` or ``"explicit"``.
    inertia : ``(axial, diametral)`` about the wheel's centre [kg m^2], for ``explicit``.
    """

    radius: float = 0.254
    half_track: float = 0.225
    mass: float = 2.0
    shape: str = "ring"
    inertia: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _number("wheels: radius", self.radius, "positive")
        _number("wheels: half_track", self.half_track, "positive")
        _number("wheels: mass", self.mass, "positive")
        if self.shape not in WHEEL_SHAPES:
            raise DescriptionError(f"wheels: shape: must be one of {', '.join(WHEEL_SHAPES)}, "
                                   f"got {self.shape!r}")
        if (self.shape == "explicit") != (self.inertia is not None):
            raise DescriptionError("wheels: inertia: [axial, diametral] is given exactly when "
                                   "shape = \"explicit\"")
        if self.inertia is not None:
            if len(self.inertia) != 2:
                raise DescriptionError("wheels: inertia: needs [axial, diametral] [kg m^2]")
            axial, diametral = (_number(f"wheels: inertia {k}", v, "non-negative")
                                for k, v in zip(("axial", "diametral"), self.inertia))
            if axial > 2 * diametral + 1e-12 * max(1.0, axial):
                raise DescriptionError(f"wheels: inertia: axial {axial:.6g} above twice the "
                                       f"diametral {diametral:.6g} (no mass distribution has it)")


@dataclass(frozen=True)
class Motors:
    """The drives between the body and each wheel.

    Attributes
    ----------
    friction : ``(k1, k2)``, viscous friction at each wheel joint [N m s/rad = kg m^2/s].
    rotor_inertia : each rotor's moment about its spin axis, parallel to the axle [kg m^2];
        the rotor's mass and other moments belong to the body's parts.
    gear_ratio : rotor speed over wheel speed, both relative to the body (negative:
        reversing gear). The inputs u are the torques at the wheels, after the gear [N m].
    """

    friction: tuple[float, float] = (0.05, 0.05)
    rotor_inertia: float = 0.0
    gear_ratio: float = 1.0

    def __post_init__(self) -> None:
        if len(self.friction) != 2:
            raise DescriptionError("motors: friction: needs [k1, k2] [kg m^2/s]")
        for i, k in enumerate(self.friction, start=1):
            _number(f"motors: friction k{i}", k, "non-negative")
        _number("motors: rotor_inertia", self.rotor_inertia, "non-negative")
        _number("motors: gear_ratio", self.gear_ratio, "non-zero")


@dataclass(frozen=True)
class RobotDescription:
    """A two-wheeled robot whose body swings on the wheel axle.

    Attributes
    ----------
    name : a label for reports.
    wheels, motors : see :class:`Wheels`, :class:`Motors`.
    bodies : the parts of the swinging body, placed in the body frame: origin at the axle's
        centre, x forward, y along the axle toward wheel 1, z up at alpha = 0.
    gravity : [m/s^2], acting along -z of the ground.
    """

    name: str = "robot"
    wheels: Wheels = field(default_factory=Wheels)
    motors: Motors = field(default_factory=Motors)
    bodies: tuple[RigidBody, ...] = ()
    gravity: float = 9.81

    def __post_init__(self) -> None:
        _number("gravity", self.gravity, "non-negative")
        if not self.name.isprintable() or "*/" in self.name:
            raise DescriptionError(f"name: {self.name!r}: printable text without '*/' is "
                                   "needed (it goes into the generated C's banner)")
        if not self.bodies:
            raise DescriptionError("bodies: at least one part of the body is needed")
        names = [b.name for b in self.bodies]
        for name in names:
            if names.count(name) > 1:
                raise DescriptionError(f"bodies: name {name!r} used twice")
            if not name.isidentifier():
                raise DescriptionError(f"bodies: name {name!r}: must be a word "
                                       "(letters, digits, _), it names printed quantities")
        for index, body in enumerate(self.bodies):
            if body.com[2] < -self.wheels.radius:
                raise DescriptionError(
                    f"bodies[{index}] ({body.name}): com: {-body.com[2]:g} m below the axle, "
                    f"more than the wheels' radius {self.wheels.radius:g} m: at rest "
                    "(alpha = 0) it would be below the ground")

    def as_dict(self) -> dict:
        """Every value of the description as plain JSON-ready data."""
        return {
            "name": self.name, "gravity": self.gravity,
            "wheels": {"radius": self.wheels.radius, "half_track": self.wheels.half_track,
                       "mass": self.wheels.mass, "shape": self.wheels.shape,
                       "inertia": list(self.wheels.inertia) if self.wheels.inertia else None},
            "motors": {"friction": list(self.motors.friction),
                       "rotor_inertia": self.motors.rotor_inertia,
                       "gear_ratio": self.motors.gear_ratio},
            "bodies": [{"name": b.name, "mass": b.mass, "com": list(b.com), "shape": b.shape,
                        "dims": dict(b.dims), "axis": b.axis, "swing": b.swing}
                       for b in self.bodies],
        }

    def key(self) -> str:
        """Canonical JSON of every value: equal descriptions have equal keys."""
        return json.dumps(self.as_dict(), sort_keys=True)


_TOP_KEYS = ("name", "gravity", "wheels", "motors", "bodies", "controller", "aliases")
#: A table of the controller's configuration (``mkrobot.outputs.design``), not of the robot.
CONTROLLER_TABLE = "controller"
_WHEEL_KEYS = ("radius", "half_track", "mass", "shape", "inertia")
_MOTOR_KEYS = ("friction", "rotor_inertia", "gear_ratio")
_BODY_KEYS = {"name", "shape", "mass", "com", "axis", "swing", "radius", "length", "size",
              "inertia"}
#: The TOML keys of each body shape, besides name, shape, mass, com, swing.
_SHAPE_KEYS = {
    "ring": ("radius", "axis"), "disc": ("radius", "axis"), "thin_rod": ("length", "axis"),
    "thin_tube": ("radius", "length", "axis"), "solid_cylinder": ("radius", "length", "axis"),
    "box": ("size",), "explicit": ("inertia",), "point": (),
}


def _table(label: str, value, known) -> dict:
    if not isinstance(value, dict):
        raise DescriptionError(f"{label}: must be a table")
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise DescriptionError(f"{label + ': ' if label else ''}{unknown[0]}: unknown key "
                               f"(known keys: {' '.join(sorted(known))})")
    return value


def _vector(label: str, value, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise DescriptionError(f"{label}: needs a list of {n} numbers, got {value!r}")
    return tuple(_number(f"{label}[{i}]", v) for i, v in enumerate(value))


def _body(index: int, raw) -> RigidBody:
    label = f"bodies[{index}]"
    raw = _table(label, raw, _BODY_KEYS)
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise DescriptionError(f"{label}: name: a non-empty string is needed")
    label = f"bodies[{index}] ({name})"
    shape = raw.get("shape")
    if shape not in _SHAPE_KEYS:
        raise DescriptionError(f"{label}: shape: must be one of {', '.join(_SHAPE_KEYS)}, "
                               f"got {shape!r}")
    allowed = {"name", "shape", "mass", "com", "swing", *_SHAPE_KEYS[shape]}
    extra = sorted(set(raw) - allowed)
    if extra:
        raise DescriptionError(f"{label}: {extra[0]}: not a key of shape {shape} "
                               f"(its keys: {' '.join(sorted(allowed))})")
    needed = [k for k in ("mass", *_SHAPE_KEYS[shape]) if k != "axis" and k not in raw]
    if needed:
        raise DescriptionError(f"{label}: {needed[0]}: missing (shape {shape} needs it)")
    mass = _number(f"{label}: mass", raw["mass"])
    com = _vector(f"{label}: com", raw.get("com", [0.0, 0.0, 0.0]), 3)
    axis = raw.get("axis", "y")
    if axis not in AXES:
        raise DescriptionError(f"{label}: axis: must be one of x, y, z, got {axis!r}")
    swing = raw.get("swing", 1)
    if isinstance(swing, bool) or swing not in (1, -1):
        raise DescriptionError(f"{label}: swing: must be 1 or -1, got {swing!r}")
    if shape == "box":
        dims = _vector(f"{label}: size", raw["size"], 3)
    elif shape == "explicit":
        rows = raw["inertia"]
        if not (isinstance(rows, list) and len(rows) == 3):
            raise DescriptionError(f"{label}: inertia: needs a 3x3 tensor [kg m^2]")
        t = [_vector(f"{label}: inertia[{i}]", row, 3) for i, row in enumerate(rows)]
        if any(t[i][j] != t[j][i] for i in range(3) for j in range(3)):
            raise DescriptionError(f"{label}: inertia: must be symmetric")
        dims = (t[0][0], t[1][1], t[2][2], t[0][1], t[0][2], t[1][2])
    else:
        dims = tuple(_number(f"{label}: {k}", raw[k]) for k in SHAPES[shape])
    try:
        return RigidBody(name, mass, com, shape, tuple(zip(SHAPES[shape], dims)), axis, swing)
    except BodyError as exc:
        raise DescriptionError(str(exc).replace(f"body {name!r}", label, 1)) from None


def description_from_mapping(values: dict) -> RobotDescription:
    """Build a description from parsed TOML; see ``docs/mechanics.md`` for the keys.

    Raises
    ------
    DescriptionError
        For an unknown or missing key, a wrong type or a non-physical value.
    """
    values = _table("", values, _TOP_KEYS)
    if "bodies" not in values:
        raise DescriptionError("bodies: missing ([[bodies]] tables, one per part of the body)")
    wheels_raw = _table("wheels", values.get("wheels", {}), _WHEEL_KEYS)
    wheels_args = {k: wheels_raw[k] for k in ("radius", "half_track", "mass", "shape")
                   if k in wheels_raw}
    missing = [k for k in ("radius", "half_track", "mass") if k not in wheels_args]
    if missing:
        raise DescriptionError(f"wheels: {missing[0]}: missing")
    for k in ("radius", "half_track", "mass"):
        wheels_args[k] = _number(f"wheels: {k}", wheels_args[k])
    if "inertia" in wheels_raw:
        wheels_args["inertia"] = _vector("wheels: inertia", wheels_raw["inertia"], 2)
    motors_raw = _table("motors", values.get("motors", {}), _MOTOR_KEYS)
    motors_args = {}
    if "friction" in motors_raw:
        motors_args["friction"] = _vector("motors: friction", motors_raw["friction"], 2)
    for k in ("rotor_inertia", "gear_ratio"):
        if k in motors_raw:
            motors_args[k] = _number(f"motors: {k}", motors_raw[k])
    bodies = values["bodies"]
    if not isinstance(bodies, list):
        raise DescriptionError("bodies: must be an array of tables ([[bodies]])")
    name = values.get("name", "robot")
    if not isinstance(name, str):
        raise DescriptionError(f"name: must be a string, got {name!r}")
    return RobotDescription(
        name=name, wheels=Wheels(**wheels_args), motors=Motors(**motors_args),
        bodies=tuple(_body(i, b) for i, b in enumerate(bodies)),
        gravity=_number("gravity", values.get("gravity", 9.81)))


def description_from_dict(data: dict) -> RobotDescription:
    """The inverse of :meth:`RobotDescription.as_dict` (a study's manifest keeps its robot
    this way).

    Raises
    ------
    DescriptionError
        For values that break a rule, as :func:`description_from_mapping`.
    """
    w, m = data["wheels"], data["motors"]
    inertia = tuple(w["inertia"]) if w.get("inertia") is not None else None
    return RobotDescription(
        name=data["name"], gravity=data["gravity"],
        wheels=Wheels(w["radius"], w["half_track"], w["mass"], w["shape"], inertia),
        motors=Motors(tuple(m["friction"]), m["rotor_inertia"], m["gear_ratio"]),
        bodies=tuple(RigidBody(b["name"], b["mass"], tuple(b["com"]), b["shape"],
                               tuple((k, _dim(b["dims"][k])) for k in SHAPES[b["shape"]]),
                               b["axis"], b["swing"])
                     for b in data["bodies"]))


def _dim(value):
    """A dimension from JSON: a number, or a tensor (lists of lists) as nested tuples."""
    return tuple(_dim(v) for v in value) if isinstance(value, list) else value


def load_aliases(path: str | Path) -> dict[str, str]:
    """The ``[aliases]`` table of a description file: other names of its quantities for
    relative changes (a study's ``plant_scale`` and factor draws; e.g. the paper's ``mc`` for
    ``m_body``, ``l`` for ``z_body``), ``{}`` when absent. The quantities are checked where
    they are used (``studies.spec``).

    Raises
    ------
    DescriptionError
        For a table that is not ``name = "quantity"`` entries of identifiers.
    """
    path = Path(path)
    try:
        values = tomllib.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise DescriptionError(f"{path}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"{path}: malformed TOML ({exc})") from None
    table = values.get("aliases", {})
    if not isinstance(table, dict):
        raise DescriptionError(f"{path}: aliases: must be a table of name = \"quantity\"")
    for name, quantity in table.items():
        if not name.isidentifier() or not isinstance(quantity, str) or not quantity.isidentifier():
            raise DescriptionError(f"{path}: aliases: {name}: must be name = \"quantity\" "
                                   f"(identifiers), got {quantity!r}")
    return dict(table)


def load_robot(path: str | Path) -> RobotDescription:
    """Load and validate a robot description (TOML).

    Raises
    ------
    DescriptionError
        For a missing or malformed file, any key or value that breaks its rule, or sizes
        whose equations of motion leave the range of a double; the message starts with the
        file's name.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise DescriptionError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        values = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"{path}: malformed TOML ({exc})") from None
    except RecursionError:
        raise DescriptionError(f"{path}: malformed TOML (nested too deeply)") from None
    try:
        robot = description_from_mapping(values)
        from mkrobot.model.mechanics.derived import check_range

        check_range(robot)
        return robot
    except DescriptionError as exc:
        raise DescriptionError(f"{path}: {exc}") from None

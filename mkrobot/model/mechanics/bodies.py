"""Rigid bodies: mass, centre of mass and inertia tensor, with helpers for common shapes.

A body's axes are those of the frame it is attached to (for the MK robot: x forward, y along
the axle toward wheel 1, z up, at alpha = 0). A shape's *axis* is its symmetry axis among
them: ``"x"``, ``"y"`` or ``"z"``. Every formula is written so that it evaluates on floats
and on CasADi symbols alike, which is how ``mkrobot derive`` prints M, N, B in the
description's own quantities.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

AXES = ("x", "y", "z")

#: Shape name -> the dimensions it needs, in order.
SHAPES = {
    "ring": ("radius",),
    "disc": ("radius",),
    "thin_rod": ("length",),
    "thin_tube": ("radius", "length"),
    "solid_cylinder": ("radius", "length"),
    "box": ("size_x", "size_y", "size_z"),
    "explicit": ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"),
    "point": (),
}


class BodyError(ValueError):
    """A body that breaks a rule; the message names the quantity and the rule."""


def _axial_transverse(shape: str, mass, dims: dict):
    """``(I about the symmetry axis, I about a transverse axis through the CoM)`` [kg m^2]."""
    if shape == "ring":
        r = dims["radius"]
        return mass * r**2, mass * r**2 / 2
    if shape == "disc":
        r = dims["radius"]
        return mass * r**2 / 2, mass * r**2 / 4
    if shape == "thin_rod":
        return 0 * mass, mass * dims["length"] ** 2 / 12
    if shape == "thin_tube":
        r, length = dims["radius"], dims["length"]
        return mass * r**2, mass * r**2 / 2 + mass * length**2 / 12
    if shape == "solid_cylinder":
        r, length = dims["radius"], dims["length"]
        return mass * r**2 / 2, mass * r**2 / 4 + mass * length**2 / 12
    raise BodyError(f"shape {shape!r} has no symmetry axis")


def inertia_entries(shape: str, mass, dims: dict, axis: str = "y") -> tuple:
    """Inertia tensor about the CoM as ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` [kg m^2].

    Parameters
    ----------
    shape : one of :data:`SHAPES`.
    mass : [kg] (float or CasADi symbol).
    dims : the shape's dimensions [m] (or, for ``explicit``, the six entries [kg m^2]).
    axis : the symmetry axis for ring, disc, thin_rod, thin_tube, solid_cylinder.
    """
    zero = 0 * mass
    if shape == "explicit":
        return tuple(dims[k] for k in SHAPES["explicit"])
    if shape == "point":
        return (zero,) * 6
    if shape == "box":
        a, b, c = dims["size_x"], dims["size_y"], dims["size_z"]
        return (mass * (b**2 + c**2) / 12, mass * (a**2 + c**2) / 12,
                mass * (a**2 + b**2) / 12, zero, zero, zero)
    axial, transverse = _axial_transverse(shape, mass, dims)
    diagonal = tuple(axial if name == axis else transverse for name in AXES)
    return diagonal + (zero, zero, zero)


@dataclass(frozen=True)
class RigidBody:
    """A rigid body in its carrier's axes.

    Attributes
    ----------
    name : what the body is; names the quantities in printed equations (``m_<name>``).
    mass : [kg], positive (``explicit`` and ``point`` bodies may be massless: a rotor).
    com : centre of mass (x, y, z) in the carrier's frame [m].
    shape : one of :data:`SHAPES`.
    dims : ``((name, value), ...)`` in the order of ``SHAPES[shape]``: lengths [m], or the
        six tensor entries about the CoM [kg m^2] for ``explicit``.
    axis : symmetry axis (``"x"``, ``"y"``, ``"z"``) of a ring, disc, rod, tube or cylinder.
    swing : +1 when the body is rigid with its carrier; -1 when it turns by minus the
        carrier's swing angle (not a rigid part: reproduces the paper's printed model only).
    """

    name: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shape: str = "point"
    dims: tuple[tuple[str, float], ...] = ()
    axis: str = "y"
    swing: int = 1

    def __post_init__(self) -> None:
        label = f"body {self.name!r}"
        if self.shape not in SHAPES:
            raise BodyError(f"{label}: shape: unknown {self.shape!r} "
                            f"(known: {', '.join(SHAPES)})")
        if [k for k, _ in self.dims] != list(SHAPES[self.shape]):
            raise BodyError(f"{label}: {self.shape} needs {', '.join(SHAPES[self.shape])}")
        _finite(f"{label}: mass", self.mass)
        massless_ok = self.shape in ("explicit", "point")
        if not (self.mass > 0 or (massless_ok and self.mass == 0)):
            raise BodyError(f"{label}: mass: must be positive, got {self.mass!r}")
        if len(self.com) != 3:
            raise BodyError(f"{label}: com: needs 3 numbers (x, y, z) [m]")
        for k, value in zip(AXES, self.com):
            _finite(f"{label}: com {k}", value)
        for key, value in self.dims:
            _finite(f"{label}: {key}", value)
            if self.shape != "explicit" and not value > 0:
                raise BodyError(f"{label}: {key}: must be positive, got {value!r}")
        if self.axis not in AXES:
            raise BodyError(f"{label}: axis: must be one of x, y, z, got {self.axis!r}")
        if self.swing not in (1, -1):
            raise BodyError(f"{label}: swing: must be 1 or -1, got {self.swing!r}")
        if self.shape == "explicit":
            _check_tensor(label, self.inertia)

    @property
    def dimensions(self) -> dict[str, float]:
        return dict(self.dims)

    @property
    def inertia(self) -> tuple[tuple[float, float, float], ...]:
        """The 3x3 inertia tensor about the CoM [kg m^2]."""
        xx, yy, zz, xy, xz, yz = inertia_entries(self.shape, self.mass, self.dimensions,
                                                 self.axis)
        return ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))


def _finite(label: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BodyError(f"{label}: must be a number, got {value!r}")
    if not math.isfinite(value):
        raise BodyError(f"{label}: must be finite, got {value!r}")


def _check_tensor(label: str, tensor) -> None:
    """An inertia tensor: symmetric positive semi-definite with the triangle inequality."""
    import numpy as np

    t = np.array(tensor, dtype=float)
    principal = np.linalg.eigvalsh(t)
    scale = max(1.0, float(np.abs(principal).max()))
    if principal.min() < -1e-12 * scale:
        raise BodyError(f"{label}: inertia: must be positive semi-definite "
                        f"(principal moments {', '.join(f'{p:.6g}' for p in principal)})")
    a, b, c = sorted(principal)
    if a + b < c - 1e-12 * scale:
        raise BodyError(f"{label}: inertia: principal moments {a:.6g}, {b:.6g}, {c:.6g} break "
                        "the triangle inequality (no mass distribution has them)")


def _body(name, mass, shape, dims, axis="y", com=(0.0, 0.0, 0.0)) -> RigidBody:
    return RigidBody(name, float(mass), tuple(float(c) for c in com), shape,
                     tuple((k, float(v)) for k, v in zip(SHAPES[shape], dims)), axis)


def ring(name: str, mass: float, radius: float, axis: str = "y", com=(0.0, 0.0, 0.0)):
    """A thin ring (hoop): ``m r^2`` about its axis, ``m r^2 / 2`` about a diameter."""
    return _body(name, mass, "ring", (radius,), axis, com)


def disc(name: str, mass: float, radius: float, axis: str = "y", com=(0.0, 0.0, 0.0)):
    """A thin uniform disc: ``m r^2 / 2`` about its axis, ``m r^2 / 4`` about a diameter."""
    return _body(name, mass, "disc", (radius,), axis, com)


def thin_rod(name: str, mass: float, length: float, axis: str = "y", com=(0.0, 0.0, 0.0)):
    """A thin rod: 0 about its axis, ``m L^2 / 12`` about a transverse axis."""
    return _body(name, mass, "thin_rod", (length,), axis, com)


def thin_tube(name: str, mass: float, radius: float, length: float, axis: str = "y",
              com=(0.0, 0.0, 0.0)):
    """A thin-walled tube: ``m r^2`` about its axis, ``m (r^2/2 + L^2/12)`` transverse."""
    return _body(name, mass, "thin_tube", (radius, length), axis, com)


def solid_cylinder(name: str, mass: float, radius: float, length: float, axis: str = "y",
                   com=(0.0, 0.0, 0.0)):
    """A uniform solid cylinder: ``m r^2 / 2`` about its axis, ``m (r^2/4 + L^2/12)``
    transverse."""
    return _body(name, mass, "solid_cylinder", (radius, length), axis, com)


def box(name: str, mass: float, size: tuple[float, float, float], com=(0.0, 0.0, 0.0)):
    """A uniform box with edges ``size = (x, y, z)`` [m]: ``Ixx = m (y^2 + z^2) / 12`` etc."""
    return _body(name, mass, "box", size, "y", com)


def explicit(name: str, mass: float, tensor, com=(0.0, 0.0, 0.0)):
    """A body given by its 3x3 inertia tensor about the CoM [kg m^2]."""
    t = [[float(v) for v in row] for row in tensor]
    if len(t) != 3 or any(len(row) != 3 for row in t):
        raise BodyError(f"body {name!r}: inertia: needs a 3x3 tensor")
    if any(t[i][j] != t[j][i] for i in range(3) for j in range(3)):
        raise BodyError(f"body {name!r}: inertia: must be symmetric")
    entries = (t[0][0], t[1][1], t[2][2], t[0][1], t[0][2], t[1][2])
    return _body(name, mass, "explicit", entries, "y", com)

"""Descriptions of the paper's robot (the same as ``examples/robots/*.toml``; a test keeps
them equal).

* :func:`paper_robot`: as the paper's section 2 describes it (ring wheels, a thin-wire axle
  of length 2d, a uniform solid cylinder body with its axis parallel to the axle, l below it);
* :func:`paper_printed_robot`: the choices that reproduce the printed M and N exactly: the
  body's transverse moment ``mc (rc^2/2 + lc^2/3)`` as an explicit tensor, and the body
  swinging by minus alpha (``docs/mechanics.md`` says why no rigid body can do the latter).
"""
from __future__ import annotations

from mkrobot.model.mechanics.bodies import RigidBody, explicit, solid_cylinder, thin_rod
from mkrobot.model.mechanics.description import Motors, RobotDescription, Wheels
from mkrobot.params import RobotParams


def _wheels_and_axle(p: RobotParams):
    wheels = Wheels(radius=p.R, half_track=p.d, mass=p.mk, shape="ring")
    axle = thin_rod("axle", p.mo, 2 * p.d, axis="y")
    return wheels, Motors(friction=(p.k1, p.k2)), axle


def paper_robot(p: RobotParams = RobotParams()) -> RobotDescription:
    """The paper's robot as its text describes it."""
    wheels, motors, axle = _wheels_and_axle(p)
    body = solid_cylinder("body", p.mc, p.rc, 2 * p.lc, axis="y", com=(0.0, 0.0, -p.l))
    return RobotDescription("MK robot (paper, section 2)", wheels, motors, (axle, body),
                            p.gravity)


def paper_printed_robot(p: RobotParams = RobotParams()) -> RobotDescription:
    """The description whose derived M, N, B are the paper's printed ones."""
    wheels, motors, axle = _wheels_and_axle(p)
    transverse = p.mc * (p.rc**2 / 2 + p.lc**2 / 3)
    tensor = ((transverse, 0.0, 0.0), (0.0, p.mc * p.rc**2 / 2, 0.0), (0.0, 0.0, transverse))
    body = explicit("body", p.mc, tensor, com=(0.0, 0.0, -p.l))
    body = RigidBody(body.name, body.mass, body.com, body.shape, body.dims, body.axis, swing=-1)
    return RobotDescription("MK robot (the paper's printed model)", wheels, motors,
                            (axle, body), p.gravity)

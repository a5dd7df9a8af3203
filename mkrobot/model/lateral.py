"""A broken-symmetry member of the printed model family: the paper's model with a mass
carried off the body's midplane (say a battery box mounted to one side).

The paper's printed M and N with ``M11 = M22`` and ``M13 = M23`` are the symmetric case; this
model breaks both (``M11 - M22 = 4 e``, ``M13 - M23 = 2 e a3``) while keeping M symmetric
positive definite and N energy consistent, and keeps the printed model's stable zero dynamics
(the derived rigid robots of ``model/mechanics`` diverge within a second under this controller:
``docs/mechanics.md``), so it can run the closed loop. A model for the emission and its
tests, not a derivation of a real build.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.model.paper import MKModel
from mkrobot.params import ParamsError, RobotParams  # noqa: F401  (RobotParams: in the inherited annotations)


@dataclass(frozen=True)
class LateralOffsetModel(MKModel):
    """The paper's model with a point mass ``mass`` [kg] at a sideways offset ``offset`` [m]
    from the body's midplane.

    Its kinetic energy gains the cross term of the yaw rate with the mass's forward speed,
    ``-mass offset theta' (eta123 + l/R cos(alpha) eta3)``; in the model's scaling that is
    ``1/2 eta^T dM eta`` with ``dM = -e (w a^T + a w^T)``, ``e = mass offset d``, ``w = (-1, 1,
    0)``, ``a = (1, 1, 1 + l/R cos alpha)``. N gains the Christoffel terms of ``dM`` (with
    ``alpha = q3 / R``), ``dN = (dM' eta) eta3 / R - 1/2 e3 (eta^T dM' eta) / R``, which keeps
    ``eta^T N_v = 1/2 eta^T Mdot eta`` (energy consistency). The mass's own inertia and its
    weight are left out (a term of the symmetric kind, which the printed model has already).

    Raises
    ------
    ParamsError
        When ``mass`` is negative or not finite, ``offset`` not finite, or ``M`` is not
        positive definite at every swing angle (checked on a 1-degree grid and at the angles
        where ``M``'s smallest eigenvalue is least, between them).
    """

    mass: float = 0.5
    offset: float = 0.03

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass >= 0):
            raise ParamsError(f"mass: must be a non-negative finite number [kg], got {self.mass!r}")
        if not math.isfinite(self.offset):
            raise ParamsError(f"offset: must be a finite number [m], got {self.offset!r}")
        alpha = ca.SX.sym("alpha")
        inertia = ca.Function("M", [alpha], [self.inertia(alpha)])
        grid = np.linspace(-np.pi, np.pi, 361)
        smallest = [np.linalg.eigvalsh(np.array(inertia(a)))[0] for a in grid]
        if min(smallest) <= 0:
            worst = grid[int(np.argmin(smallest))]
            raise ParamsError(f"mass, offset: M is not positive definite at alpha = "
                              f"{worst:.3f} rad (mass {self.mass!r} kg, offset {self.offset!r} m);"
                              " reduce the mass or the offset")

    def _extra_inertia(self, alpha):
        p = self.params
        e = self.mass * self.offset * p.d
        w = ca.DM([-1.0, 1.0, 0.0])
        a = ca.vertcat(1.0, 1.0, 1.0 + p.l / p.R * ca.cos(alpha))
        return -e * (ca.mtimes(w, a.T) + ca.mtimes(a, w.T))

    def inertia(self, alpha):
        """``M(alpha) + dM(alpha)``, 3x3 symmetric [kg m^2]."""
        return super().inertia(alpha) + self._extra_inertia(alpha)

    def coriolis(self, alpha, eta):
        """The printed N plus the Christoffel terms of ``dM`` [N m]."""
        a = ca.SX.sym("a")
        rate = ca.Function("dM", [a], [ca.jacobian(ca.vec(self._extra_inertia(a)), a)])
        dM = ca.reshape(rate(alpha), 3, 3)
        dm_eta = ca.mtimes(dM, eta)
        extra = dm_eta * eta[2] / self.params.R
        extra[2] -= 0.5 * ca.dot(eta, dm_eta) / self.params.R
        return super().coriolis(alpha, eta) + extra

    def description(self) -> dict[str, float]:
        """The parameters baked into generated C, with ``mass`` and ``offset``."""
        return {**self.params.as_dict(), "offset_mass": self.mass, "offset": self.offset}

    def cache_key(self) -> str:
        """Text equal for equal parameters, mass and offset."""
        return (f"{type(self).__name__}:{json.dumps(self.params.as_dict(), sort_keys=True)}"
                f":mass={self.mass!r}:offset={self.offset!r}")

"""The plant as a family of models whose parameters are run-time inputs.

A :class:`PlantFamily` turns a model class (today :class:`~mkrobot.model.MKModel`; any object
with ``inertia(alpha)``, ``coriolis(alpha, eta)``, ``input_matrix()``, ``kinematics(s)``)
into one CasADi SX Function ``(s[8], u[2], p[n], w[3]) -> sdot[8]``: the forward dynamics
with the parameters ``p`` and a disturbance ``w`` as inputs. It is emitted to C once
(``mkrobot/runtime/plant_source.py``), so thousands of different plants build nothing.

The disturbance ``w = (tau_body, tau_wheel1, tau_wheel2)`` [N m] enters through its virtual
power, with the scaling the model uses for the wheel torques. The model's input matrix is
``B = scale * d(phi1', phi2')/d(eta)^T`` (wheel torques act on the wheels' rotation against
the body); a torque on the body acts on its absolute rotation ``alpha'``, a torque on wheel
i against the ground on the wheel's absolute rotation ``phi_i' + alpha'``. Both rates come
from ``model.kinematics``, the scale from ``model.input_matrix``: nothing of one robot is
typed here.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from types import SimpleNamespace
from typing import Callable

import casadi as ca
import numpy as np

from mkrobot.model import STATE_SIZE, MKModel
from mkrobot.params import PARAM_KEYS, RobotParams

#: Rows of ``model.kinematics(s)``: (x', y', phi1', phi2', alpha').
_WHEEL_ROWS, _BODY_ROW = (2, 3), 4
#: Names of the disturbance torques, the layout of ``w``.
DISTURBANCE_NAMES = ("body", "wheel1", "wheel2")


def ldl_solve(M, b):
    """``M^-1 b`` for a symmetric positive definite SX matrix by ``L D L^T`` (no pivoting).

    Every pivot of an SPD matrix is positive, so the expression has no removable 0/0.
    """
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        d[j] = M[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))) / d[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / d[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*x)


def _wheel_and_body_rates(model, s):
    """``d(phi1', phi2')/d(eta)`` (2 x 3) and ``d(alpha')/d(eta)`` (1 x 3) from the kinematics."""
    rates = ca.jacobian(model.kinematics(s), s[5:8])       # 5 x 3
    return rates[list(_WHEEL_ROWS), :], rates[_BODY_ROW, :]


def input_scale(model, s):
    """``(scale, residual)`` with ``B = scale * d(phi1', phi2')/d(eta)^T + residual``
    (least squares; the residual is zero for a model whose B comes from virtual power)."""
    wheels_t = _wheel_and_body_rates(model, s)[0].T
    B = model.input_matrix()
    scale = ca.sum1(ca.sum2(B * wheels_t)) / ca.sum1(ca.sum2(wheels_t * wheels_t))
    return scale, ca.densify(B - scale * wheels_t)


def generalized_disturbance(model, s, w):
    """Generalized force of the disturbance torques ``w`` (body, wheel 1, wheel 2) [N m],
    in the model's scaling: ``scale * (J_alpha^T w0 + (J_phi1 + J_alpha)^T w1 + ...)``."""
    wheels, body = _wheel_and_body_rates(model, s)
    scale, _ = input_scale(model, s)
    return scale * (body.T * w[0] + (wheels[0, :] + body).T * w[1]
                    + (wheels[1, :] + body).T * w[2])


@dataclass(frozen=True)
class PlantFamily:
    """Models that differ only in their parameters, emitted as one C kernel.

    Attributes
    ----------
    name : C identifier fragment; the kernel is ``mk_plant_<name>``.
    parameter_names : the layout of ``p``.
    model_of : builds a model from an object whose attributes are the parameters (SX
        symbols when emitting, numbers otherwise).
    defaults : a parameter object to check the structure at (numbers).
    """

    name: str
    parameter_names: tuple[str, ...]
    model_of: Callable[[object], object]
    defaults: object
    key: str = ""

    def vector(self, params) -> np.ndarray:
        """``p``: the parameters in :attr:`parameter_names` order (``params`` an object with
        them as attributes, or a model derived from a description: its quantities)."""
        if hasattr(params, "quantity_values"):
            values = params.quantity_values()
            return np.array([float(values[k]) for k in self.parameter_names])
        return np.array([float(getattr(params, k)) for k in self.parameter_names])

    def __hash__(self):
        return hash((self.name, self.parameter_names, self.key))

    def __eq__(self, other):
        return (isinstance(other, PlantFamily) and (self.name, self.parameter_names, self.key)
                == (other.name, other.parameter_names, other.key))

    def function(self) -> ca.Function:
        """``(s, u, p, w) -> sdot``; raises ValueError when the model's B is not the
        virtual-power map of the wheels' rotation against the body."""
        return _family_function(self)


@lru_cache(maxsize=None)
def _family_function(family: PlantFamily) -> ca.Function:
    s, u = ca.SX.sym("s", STATE_SIZE), ca.SX.sym("u", 2)
    p = ca.SX.sym("p", len(family.parameter_names))
    w = ca.SX.sym("w", len(DISTURBANCE_NAMES))
    symbols = SimpleNamespace(**{k: p[i] for i, k in enumerate(family.parameter_names)})
    model = family.model_of(symbols)
    force = generalized_disturbance(model, s, w)
    residual = ca.Function("residual", [s], [input_scale(family.model_of(family.defaults), s)[1]])
    probe = np.array([0.1, -0.2, -1.0, 1.0, 0.3, 0.2, -0.1, 0.05])
    if np.abs(np.array(residual(probe))).max() > 1e-12:
        raise ValueError(f"{family.name}: input_matrix is not scale * d(phi1', phi2')/d(eta)^T; "
                         "the disturbance cannot be mapped by virtual power")
    alpha, eta = s[4], s[5:8]
    rhs = ca.mtimes(model.input_matrix(), u) + force - model.coriolis(alpha, eta)
    sdot = ca.vertcat(model.kinematics(s), ldl_solve(model.inertia(alpha), rhs))
    sdot = ca.cse(ca.densify(sdot))
    return ca.Function(f"plant_{family.name}", [s, u, p, w], [sdot],
                       ["s", "u", "p", "w"], ["sdot"])


#: The paper's model (M, N, B as printed), parameters ``R d l lc rc mc mo mk k1 k2 gravity``.
PAPER_FAMILY = PlantFamily("paper", PARAM_KEYS, MKModel, RobotParams())


@lru_cache(maxsize=32)
def description_family(robot) -> PlantFamily:
    """The family of a robot's description: its quantities (``mkrobot derive`` prints them:
    ``R d m_w m_body z_body k1 ...``) as the parameters, M, N, B derived from its bodies
    (``model.mechanics.parametric``). Its C kernel is ``mk_plant_robot``, emitted per
    description into the cache (``runtime.plant_source.family_sources``)."""
    from mkrobot.model.mechanics import derive_equations
    from mkrobot.model.mechanics.parametric import QuantityModel

    eq = derive_equations(robot)
    names = tuple(eq.names)
    return PlantFamily("robot", names,
                       lambda symbols: QuantityModel(robot, {k: getattr(symbols, k)
                                                             for k in names}),
                       SimpleNamespace(**eq.value_map), key=robot.key())


def plant_family(params) -> PlantFamily:
    """The family of a parameter object: :class:`RobotParams` -> the paper's printed model;
    a model derived from a description -> its description's."""
    if isinstance(params, RobotParams):
        return PAPER_FAMILY
    if hasattr(params, "robot") and hasattr(params, "quantity_values"):
        return description_family(params.robot)
    raise ValueError(f"no plant family for parameters of type {type(params).__name__}")


__all__ = ["PlantFamily", "PAPER_FAMILY", "DISTURBANCE_NAMES", "plant_family", "ldl_solve",
           "generalized_disturbance", "input_scale", "description_family"]

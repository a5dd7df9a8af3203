"""Where the input map is singular, and the tolerance of the C wrappers' guard there.

The input map ``G = (T M^-1 B)^-1`` divides by ``den = w_B^T M w_T`` [kg m^3]
(``general.py``: ``w_B = b1 x b2``, ``w_T = P x Q``): its ``q`` column always does (unless
proven constant), its ``v2`` column unless ``Omega``'s is proven constant (for a model with
the paper's symmetry it is). Near a root ``alpha*`` of ``den``, the computed ``den`` carries
an absolute rounding error of at most ``u E(alpha)`` (first order, ``codegen.rounding``; ``u``
the unit roundoff), so its relative error, and with it the relative error of every term that
the divided columns contribute to u and g, is up to ``u E / |den|``. The guard refuses
``|den| < sqrt(u) E*`` (with ``q != 0`` when only the ``q`` column divides), with ``E*`` the
largest ``E`` near the roots: outside it that relative error is at most ``sqrt(u)``, so the
torque keeps at least half of the precision's significant digits; inside, it may keep fewer,
down to none at the root.

Roots are searched over one period of the swing angle, ``[-pi, pi]`` (``M`` depends on alpha
through ``cos alpha`` and ``sin alpha``): sign changes of ``den`` on a grid, each refined by
bisection to adjacent doubles, and local minima of ``|den|`` that are zero within its own
rounding bound (roots without a sign change).
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from codegen.rounding import RoundingModel, error_bound
from mkrobot.emission.general import general_terms, input_map_denominator
from mkrobot.model import RobotModel
from mkrobot.outputs.tracked import AXLE, Output

#: The rounding of the guard's denominator: one ulp for cos, one rounding per literal.
ROUNDING = RoundingModel(libm_ulps=1.0, constant=1.0)
#: Grid of the root search over [-pi, pi].
SAMPLES = 4096
_UNIT_ROUNDOFF_F64 = float(np.finfo(np.float64).eps / 2)


@lru_cache(maxsize=None)
def denominator_function(model: RobotModel, output: Output = AXLE) -> ca.Function:
    """``alpha -> den`` [kg m^3] as an SX Function: the expression the kernels compute."""
    alpha = ca.SX.sym("alpha")
    return ca.Function("input_map_denominator", [alpha],
                       [input_map_denominator(model, alpha, output=output)], ["alpha"], ["den"])


def refuses_q_zero(model: RobotModel, output: Output = AXLE) -> bool:
    """Whether the guard refuses also with ``q = 0``: True when the input map's ``v2`` column
    divides by ``den`` too (a model without the paper's symmetry)."""
    return general_terms(model, output=output).singular[1]


def divided_columns(model: RobotModel, output: Output = AXLE) -> tuple[str, ...]:
    """The columns of the input map, of ``("q", "v2")``, that divide by ``den``."""
    return tuple(name for name, s in zip(("q", "v2"),
                                         general_terms(model, output=output).singular) if s)


def _values(den: ca.Function, alpha) -> np.ndarray:
    return np.array(den(np.reshape(np.asarray(alpha, dtype=float), (1, -1)))).ravel()


def _bisect_sign(den: ca.Function, lo: float, hi: float) -> float:
    sign_lo = np.sign(float(den(lo)))
    while sign_lo and (mid := 0.5 * (lo + hi)) not in (lo, hi):
        if np.sign(float(den(mid))) == sign_lo:
            lo = mid
        else:
            hi = mid
    return lo if abs(float(den(lo))) <= abs(float(den(hi))) else hi


def _golden_minimum(f, lo: float, hi: float) -> float:
    """The minimiser of a unimodal ``f`` on ``[lo, hi]`` to adjacent doubles."""
    ratio = (np.sqrt(5.0) - 1) / 2
    a, b = lo, hi
    for _ in range(200):
        c, d = b - ratio * (b - a), a + ratio * (b - a)
        if f(c) <= f(d):
            b = d
        else:
            a = c
        if b - a <= 4 * np.spacing(max(abs(a), abs(b), 1.0)):
            break
    return 0.5 * (a + b)


@lru_cache(maxsize=None)
def singular_angles(model: RobotModel, samples: int = SAMPLES,
                    output: Output = AXLE) -> tuple[float, ...]:
    """The swing angles in ``[-pi, pi]`` where ``den`` vanishes [rad] (module docstring);
    empty when the input map is regular at every angle."""
    den = denominator_function(model, output)
    grid = np.linspace(-np.pi, np.pi, samples + 1)
    values = _values(den, grid)
    roots = [_bisect_sign(den, float(grid[k]), float(grid[k + 1]))
             for k in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0)]
    size = np.abs(values)
    for k in range(1, samples):
        if size[k] <= size[k - 1] and size[k] <= size[k + 1] and values[k - 1] * values[k + 1] > 0:
            at = _golden_minimum(lambda a: abs(float(den(a))), float(grid[k - 1]),
                                 float(grid[k + 1]))
            bound = float(error_bound(den, [np.array([at])], _UNIT_ROUNDOFF_F64, ROUNDING)[0][0, 0])
            if abs(float(den(at))) <= bound:
                roots.append(at)
    return tuple(sorted(set(float(r) for r in roots)))


def _slope(model: RobotModel, output: Output = AXLE) -> ca.Function:
    """``alpha -> d den / d alpha`` [kg m^3/rad]."""
    alpha = ca.SX.sym("alpha")
    return ca.Function("slope", [alpha],
                       [ca.jacobian(denominator_function(model, output)(alpha), alpha)])


@lru_cache(maxsize=None)
def input_map_tolerance(model: RobotModel, unit_roundoff: float,
                        rounding: RoundingModel = ROUNDING, samples: int = 257,
                        output: Output = AXLE) -> float:
    """``sqrt(u) E*`` [kg m^3]: the guard refuses ``|den|`` below it (module docstring).

    ``E*`` is the largest first-order error bound of the computed ``den`` (in units of ``u``)
    on windows around each singular angle that contain the whole guarded band, with the
    emitted code's ``rounding`` (default: one ulp for cos); 0 when there is no singular angle.
    """
    den, slope = denominator_function(model, output), _slope(model, output)
    grid = np.linspace(-np.pi, np.pi, SAMPLES + 1)
    worst = float(error_bound(den, [grid], 1.0, rounding)[0].max())
    reach = np.sqrt(unit_roundoff) * worst      # no |den| above this is ever refused
    largest = 0.0
    for root in singular_angles(model, output=output):
        steep = abs(float(slope(root)))
        if steep <= reach:            # a flat root: the window is the whole period
            window = grid
        else:
            half_width = 4 * reach / steep
            window = np.linspace(root - half_width, root + half_width, samples)
        largest = max(largest, float(error_bound(den, [window], 1.0, rounding)[0].max()))
    return float(np.sqrt(unit_roundoff) * largest)


def _edge(den: ca.Function, root: float, tolerance: float, direction: float) -> float:
    """The distance from ``root`` to where ``|den|`` first reaches ``tolerance`` going in
    ``direction`` (bisection on a bracket found by doubling steps) [rad]."""
    step = max(np.spacing(abs(root)) * 4, 1e-300)
    while abs(float(den(root + direction * step))) < tolerance and step < 2 * np.pi:
        step *= 2
    inside, outside = step / 2, step
    while outside - inside > 1e-3 * outside:
        mid = 0.5 * (inside + outside)
        if abs(float(den(root + direction * mid))) < tolerance:
            inside = mid
        else:
            outside = mid
    return outside


def band_half_width(model: RobotModel, tolerance: float, output: Output = AXLE) -> float:
    """The largest distance from a singular angle to the edge of the guarded band ``|den| <
    tolerance`` about it [rad] (about ``tolerance / |d den/d alpha|`` at a simple root); 0
    without a singular angle or with a zero tolerance."""
    if tolerance <= 0:
        return 0.0
    den = denominator_function(model, output)
    return float(max((_edge(den, root, tolerance, side)
                      for root in singular_angles(model, output=output)
                      for side in (-1.0, 1.0)), default=0.0))

"""Where the input map is singular, and the tolerance of the C wrappers' guard there.

The torque's common part is ``u1 + u2 = q sym_det / (beta den)`` with ``den = M33 - M13``
(``structured.input_map_denominator``). Near a root ``alpha*`` of ``den``, the computed
``den`` carries an absolute rounding error of at most ``u E(alpha)`` (first order,
``codegen.rounding``; ``u`` the unit roundoff), so its relative error, and with it the relative
error of every term that ``q`` contributes to u and g, is up to ``u E / |den|``. The guard
refuses (``q != 0`` and) ``|den| < sqrt(u) E*``, with ``E*`` the largest ``E`` near the roots:
outside it that relative error is at most ``sqrt(u)``, so the torque keeps at least half of the
precision's significant digits; inside, it may keep fewer, down to none at the root.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from codegen.rounding import RoundingModel, error_bound
from mkrobot.emission.structured import input_map_denominator
from mkrobot.model import MKModel

#: The rounding of the guard's denominator: one ulp for cos, one rounding per literal.
ROUNDING = RoundingModel(libm_ulps=1.0, constant=1.0)


def denominator_function(model: MKModel) -> ca.Function:
    """``alpha -> M33 - M13`` [kg m^2] as an SX Function."""
    alpha = ca.SX.sym("alpha")
    return ca.Function("input_map_denominator", [alpha], [input_map_denominator(model, alpha)],
                       ["alpha"], ["den"])


@lru_cache(maxsize=None)
def singular_angles(model: MKModel, samples: int = 4096) -> tuple[float, ...]:
    """The swing angles in ``[-pi, pi]`` where ``M33 - M13`` changes sign [rad], each by
    bisection to adjacent doubles; empty when the input map is regular at every angle."""
    den = denominator_function(model)
    grid = np.linspace(-np.pi, np.pi, samples + 1)
    values = np.array(den(grid.reshape(1, -1))).ravel()
    roots = []
    for k in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0):
        lo, hi, sign_lo = float(grid[k]), float(grid[k + 1]), np.sign(values[k])
        while sign_lo and (mid := 0.5 * (lo + hi)) not in (lo, hi):
            if np.sign(float(den(mid))) == sign_lo:
                lo = mid
            else:
                hi = mid
        roots.append(lo if abs(float(den(lo))) <= abs(float(den(hi))) else hi)
    return tuple(sorted(set(roots)))


def _slope(model: MKModel) -> ca.Function:
    """``alpha -> d(M33 - M13)/d alpha`` [kg m^2/rad]."""
    alpha = ca.SX.sym("alpha")
    return ca.Function("slope", [alpha], [ca.jacobian(denominator_function(model)(alpha), alpha)])


@lru_cache(maxsize=None)
def input_map_tolerance(model: MKModel, unit_roundoff: float,
                        rounding: RoundingModel = ROUNDING, samples: int = 257) -> float:
    """``sqrt(u) E*`` [kg m^2]: the guard refuses ``|M33 - M13|`` below it (module docstring).

    ``E*`` is the largest first-order error bound of the computed ``M33 - M13`` (in units of
    ``u``) on windows around each singular angle that contain the whole guarded band, with
    the emitted code's ``rounding`` (default: one ulp for cos); 0 when there is no singular
    angle.
    """
    den, slope = denominator_function(model), _slope(model)
    grid = np.linspace(-np.pi, np.pi, 4097)
    worst = float(error_bound(den, [grid], 1.0, rounding)[0].max())
    reach = np.sqrt(unit_roundoff) * worst      # no |den| above this is ever refused
    largest = 0.0
    for root in singular_angles(model):
        steep = abs(float(slope(root)))
        if steep <= reach:            # a flat root: the window is the whole period
            window = grid
        else:
            half_width = 4 * reach / steep
            window = np.linspace(root - half_width, root + half_width, samples)
        largest = max(largest, float(error_bound(den, [window], 1.0, rounding)[0].max()))
    return float(np.sqrt(unit_roundoff) * largest)


def band_half_width(model: MKModel, tolerance: float) -> float:
    """``tolerance / min |d(M33 - M13)/d alpha|`` over the singular angles [rad]: the guard
    refuses ``|alpha - alpha*|`` below about this; 0 without a singular angle."""
    slope = _slope(model)
    slopes = [abs(float(slope(root))) for root in singular_angles(model)]
    return tolerance / min(slopes) if slopes else 0.0

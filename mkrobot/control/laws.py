"""Control laws of dynamic linearization (docs/design.md, control laws), generic in D and g.

Works on CasADi SX (for emission) and on numbers alike.
"""
from __future__ import annotations

import casadi as ca

#: ``ref = (x_d, y_d, x_d', y_d', x_d'', y_d'', x_d''', y_d''')``.
REF_SIZE = 8
#: ``gains = (k10, k11, k12, k20, k21, k22)``.
GAINS_SIZE = 6


def regulator(y, output_velocity, output_acceleration, ref, gains):
    """``w_i = y_id''' - k_i2 (y_i'' - y_id'') - k_i1 (y_i' - y_id') - k_i0 (y_i - y_id)``."""
    w = []
    for i in range(2):
        k0, k1, k2 = gains[3 * i], gains[3 * i + 1], gains[3 * i + 2]
        w.append(ref[6 + i] - k2 * (output_acceleration[i] - ref[4 + i])
                 - k1 * (output_velocity[i] - ref[2 + i]) - k0 * (y[i] - ref[i]))
    return ca.vertcat(*w)


def original_law(D, g, w, det=None):
    """Eq. 6: ``v = D^-1 (w - g)`` by the 2x2 adjugate; ``det`` defaults to ``det D``."""
    det = D[0, 0] * D[1, 1] - D[0, 1] * D[1, 0] if det is None else det
    r = w - g
    inv_det = 1 / det
    return ca.vertcat((D[1, 1] * r[0] - D[0, 1] * r[1]) * inv_det,
                      (D[0, 0] * r[1] - D[1, 0] * r[0]) * inv_det)


def robust_law(D, g, w, eps):
    """Eq. 9: ``v = D^T (D D^T + diag(eps1, eps2))^-1 (w - g)``."""
    r = w - g
    a11 = D[0, 0] ** 2 + D[0, 1] ** 2 + eps[0]
    a22 = D[1, 0] ** 2 + D[1, 1] ** 2 + eps[1]
    a12 = D[0, 0] * D[1, 0] + D[0, 1] * D[1, 1]
    inv_det = 1 / (a11 * a22 - a12 * a12)
    z0 = (a22 * r[0] - a12 * r[1]) * inv_det
    z1 = (a11 * r[1] - a12 * r[0]) * inv_det
    return ca.vertcat(D[0, 0] * z0 + D[1, 0] * z1, D[0, 1] * z0 + D[1, 1] * z1)

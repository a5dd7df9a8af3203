"""The rows' noise: measured from a log, propagated into its windowed equations, and the
precision it allows, predicted before a log is taken.

A window's rows are ``int (psi Q(z) - psi' P(z)) dt`` of the measured ``z = (alpha, eta)``
(``windows.py``). White noise of standard deviation ``s_l`` on each ``z_l`` moves row ``i``
of window ``k``, to first order, by ``sum_j sum_l A_kijl n_jl`` with

    A_kijl = w psi_j dQ_i/dz_l (z_j) - w psi'_j dP_i/dz_l (z_j)

(``Q`` and ``P`` at the model's parameters: ``Regressor.sensitivity``), so the rows of a
window have the covariance ``V_k = sum_jl s_l^2 A_kjl A_kjl^T`` and windows are independent.
The estimate whitens each window by ``V_k`` (``estimate.py``); before a log exists, the
generalized least-squares covariance ``(sum_k X_k^T V_k^-1 X_k)^-1`` is the precision the
experiment design (``design.py``) maximizes.

The noise levels come from the log itself (:func:`noise_levels`): a smooth signal's fourth
difference over the sampling interval is negligible, white noise's has the variance ``70
s^2``, so ``s = MAD(diff^4) / (0.6745 sqrt(70))`` (the median absolute deviation, robust to
the few large differences of the motion's own kinks).
"""
from __future__ import annotations

import numpy as np

from mkrobot.identification.base import BaseParameters
from mkrobot.identification.windows import WindowedEquations

#: Relative floor of a window's noise covariance (keeps it invertible).
COVARIANCE_FLOOR = 1e-12
#: ``sqrt(sum of the squared binomial coefficients of the fourth difference)``.
_FOURTH = np.sqrt(70.0)
#: The median absolute deviation of a standard normal.
_MAD_NORMAL = 0.6744897501960817


def noise_levels(measured: np.ndarray) -> np.ndarray:
    """``(s_alpha, s_eta1, s_eta2, s_eta3)``: the white noise of the measured swing [rad] and
    velocities [m/s] of a log's rows ``(n, 8)`` (the module docstring)."""
    z = np.asarray(measured, dtype=float)[:, 4:8]
    if len(z) < 5:
        return np.zeros(4)
    fourth = np.diff(z, n=4, axis=0)
    deviation = np.median(np.abs(fourth - np.median(fourth, axis=0)), axis=0)
    return deviation / (_MAD_NORMAL * _FOURTH)


def row_covariances(equations: WindowedEquations, standard: np.ndarray,
                    spread: np.ndarray) -> np.ndarray:
    """``(K, r, r)``: each window's rows' covariance ``V_k`` under white noise of ``spread``
    ``(s_alpha, s_eta1, s_eta2, s_eta3)`` at standard parameters ``standard``."""
    dQ, dP = equations.regressor.sensitivity(equations.alpha, equations.eta, standard)
    spread = np.asarray(spread, dtype=float)
    dQ, dP = dQ * spread, dP * spread
    out = []
    for s in equations.starts:
        e = s + equations.samples + 1
        A = (np.einsum("fj,jil->fijl", equations.wpsi, dQ[s:e])
             - np.einsum("fj,jil->fijl", equations.wdpsi, dP[s:e]))
        A = A.reshape(A.shape[0] * A.shape[1], -1)
        out.append(np.einsum("ab,cb->ac", A, A))     # not BLAS: no threads to contend
    return np.array(out)


def whitening(covariances: np.ndarray) -> np.ndarray | None:
    """``(K, r, r)``: ``L_k^-1`` with ``L_k L_k^T = V_k`` (floored at
    :data:`COVARIANCE_FLOOR` of its mean diagonal); None when every ``V_k`` is zero (a
    noise-free log: rows are then taken as they are)."""
    scale = np.mean(np.trace(covariances, axis1=1, axis2=2)) / covariances.shape[1]
    if not scale > 0:
        return None
    eye = np.eye(covariances.shape[1])
    out = []
    for V in covariances:
        L = np.linalg.cholesky(V + COVARIANCE_FLOOR * scale * eye)
        out.append(np.linalg.solve(L, eye))
    return np.array(out)


def predicted_covariance(equations: WindowedEquations, base: BaseParameters,
                         standard: np.ndarray, spread) -> np.ndarray:
    """The base parameters' covariance that logging ``equations``' motion with white noise
    of ``spread`` ``(s_alpha, s_eta1, s_eta2, s_eta3)`` would give (the module docstring),
    at standard parameters ``standard``.

    Raises
    ------
    ValueError
        When every noise level is zero (the precision is then unbounded).
    """
    spread = np.asarray(spread, dtype=float)
    if not np.any(spread > 0):
        raise ValueError("a prediction needs sensor noise (some level above 0)")
    V = row_covariances(equations, standard, spread)
    W = whitening(V)
    X = np.einsum("kij,kjb->kib", W, base.columns(equations.rows(standard).regressor))
    return np.linalg.inv(np.einsum("kia,kib->ab", X, X))


def relative_errors(covariance: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Standard errors relative to ``values``."""
    return np.sqrt(np.diag(covariance)) / np.abs(values)


__all__ = ["noise_levels", "predicted_covariance", "relative_errors", "row_covariances",
           "whitening"]

"""Generalized least squares of the base parameters on windowed equations, with honest
errors.

The rows of one window share its samples' noise, and mostly along one direction (the
velocities' noise enters every equation through the same inertia matrix), so the rows are
whitened per window by the covariance the sensors' noise gives them (``precision.py``,
the noise levels measured from the log itself): ``W_k = L_k^-1`` with ``L_k L_k^T = V_k``.
The estimate is the least-squares solution of the whitened rows.

Its covariance does not trust that noise model: windows do not overlap, so their residuals
are independent, and the cluster-robust sandwich ``A^-1 S A^-1`` (``A = X^T W^T W X``,
each window a cluster) with the bias-reduced residuals of Bell and McCaffrey (CR2) holds
whatever the rows' errors are (another noise, a model error). Intervals use Student's t
with the windows' degrees of freedom.

The excitation is measured by the condition number of the whitened base regressor with
each column scaled to unit length (units do not enter it): a log whose condition number is
above :data:`MAX_CONDITION` is refused, as is one with fewer than
:data:`WINDOWS_PER_PARAMETER` windows per base parameter.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from mkrobot.identification.base import BaseParameters
from mkrobot.identification.windows import WindowedRows

#: Largest condition number of the scaled base regressor a log may have.
MAX_CONDITION = 1000.0
#: Fewest estimation windows per base parameter.
WINDOWS_PER_PARAMETER = 5
#: The intervals' coverage.
CONFIDENCE = 0.95
#: Floor of the eigenvalues of ``I - H_kk`` in the bias-reduced residuals: a window that
#: alone determines a direction (leverage 1) has no residual there to learn its spread from.
LEVERAGE_FLOOR = 1e-3


class ExcitationError(ValueError):
    """A log too short or not exciting enough; one line with the numbers."""


@dataclass(frozen=True)
class Estimate:
    """Base parameters from one stretch of a log.

    Attributes
    ----------
    base : the base parameters estimated.
    values : their estimates [their units].
    covariance : their covariance (CR2 sandwich).
    dof : degrees of freedom (windows minus parameters).
    condition : the condition number of the whitened, column-scaled base regressor.
    residual_rms : the RMS residual of each equation (wheel 1, wheel 2, swing) over its
        rows, unwhitened [the rows' units].
    rhs_rms : the RMS of each equation's right side.
    windows : the windows used.
    """

    base: BaseParameters
    values: np.ndarray
    covariance: np.ndarray
    dof: int
    condition: float
    residual_rms: np.ndarray
    rhs_rms: np.ndarray
    windows: int

    @property
    def standard_errors(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def quantile(self) -> float:
        """Student's t quantile of the intervals."""
        return float(stats.t.ppf(0.5 + CONFIDENCE / 2, self.dof))

    @property
    def intervals(self) -> np.ndarray:
        """``(b, 2)``: the :data:`CONFIDENCE` intervals."""
        half = self.quantile * self.standard_errors
        return np.column_stack([self.values - half, self.values + half])


def whitened(rows: WindowedRows, base: BaseParameters,
             whitening: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(W X, W y)``: the base regressor ``(K, r, b)`` and right side ``(K, r)`` of the
    windows, whitened by ``whitening`` ``(K, r, r)`` (None: as they are)."""
    X, y = base.columns(rows.regressor), rows.rhs
    if whitening is None:
        return X, y
    return np.einsum("kij,kjb->kib", whitening, X), np.einsum("kij,kj->ki", whitening, y)


def condition_number(X: np.ndarray) -> float:
    """The condition number of the rows ``X`` (K, r, b), columns scaled to unit length."""
    flat = X.reshape(-1, X.shape[-1])
    norms = np.linalg.norm(flat, axis=0)
    if not np.all(norms > 0):
        return float("inf")
    s = np.linalg.svd(flat / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _adjusted_scores(Xw: np.ndarray, residual: np.ndarray, A_inv: np.ndarray) -> np.ndarray:
    """``S = sum_k X_k^T r~_k r~_k^T X_k`` with the bias-reduced residuals ``r~_k = (I -
    H_kk)^-1/2 r_k`` of Bell and McCaffrey (CR2): each window a cluster of its rows,
    ``H_kk = X_k A^-1 X_k^T`` its leverage. The plain sandwich (``r~ = r``) is biased low by
    the windows' leverage, which is large for the few windows that carry a direction (the
    start from rest); CR2 removes that bias for independent windows."""
    S = np.zeros_like(A_inv)
    for X_k, r_k in zip(Xw, residual):   # X_k (r, b), r_k (r,)
        H = X_k @ A_inv @ X_k.T
        values, vectors = np.linalg.eigh(np.eye(len(H)) - (H + H.T) / 2)
        values = np.maximum(values, LEVERAGE_FLOOR)
        adjusted = vectors @ ((vectors.T @ r_k) / np.sqrt(values))
        g = X_k.T @ adjusted
        S += np.outer(g, g)
    return S


def require_excitation(rows: WindowedRows, base: BaseParameters,
                       whitening: np.ndarray | None = None,
                       max_condition: float = MAX_CONDITION) -> float:
    """The condition number of the rows; ExcitationError for too few windows or a
    condition number above ``max_condition``."""
    X, _ = whitened(rows, base, whitening)
    condition = condition_number(X)
    needed = WINDOWS_PER_PARAMETER * base.rank
    if rows.count < needed:
        raise ExcitationError(
            f"too short: {rows.count} windows of {rows.length:g} s "
            f"({rows.count * rows.length:.3g} s) for {base.rank} base parameters, at least "
            f"{needed} windows needed (condition number {condition:.3g})")
    if not condition <= max_condition:
        raise ExcitationError(
            f"not exciting enough: the base regressor's condition number is {condition:.3g}, "
            f"above {max_condition:g}; log a designed experiment (mkrobot identify design)")
    return condition


def estimate(rows: WindowedRows, base: BaseParameters, whitening: np.ndarray | None = None,
             max_condition: float = MAX_CONDITION) -> Estimate:
    """The least-squares estimate of the module docstring.

    Raises
    ------
    ExcitationError
        For too few windows or a condition number above ``max_condition``.
    """
    condition = require_excitation(rows, base, whitening, max_condition)
    Xw, yw = whitened(rows, base, whitening)
    flat_X, flat_y = Xw.reshape(-1, base.rank), yw.reshape(-1)
    norms = np.linalg.norm(flat_X, axis=0)
    beta = np.linalg.lstsq(flat_X / norms, flat_y, rcond=None)[0] / norms
    residual = yw - np.einsum("kib,b->ki", Xw, beta)
    A_inv = np.linalg.inv(np.einsum("kia,kib->ab", Xw, Xw))
    covariance = A_inv @ _adjusted_scores(Xw, residual, A_inv) @ A_inv
    covariance = (covariance + covariance.T) / 2
    X, y = base.columns(rows.regressor), rows.rhs
    raw = y - np.einsum("kib,b->ki", X, beta)
    equation = rows.equation
    rms = [float(np.sqrt(np.mean(raw[:, equation == i] ** 2))) for i in range(3)]
    rhs = [float(np.sqrt(np.mean(y[:, equation == i] ** 2))) for i in range(3)]
    return Estimate(base, beta, covariance, rows.count - base.rank, condition,
                    np.array(rms), np.array(rhs), rows.count)


__all__ = [
    "CONFIDENCE",
    "MAX_CONDITION",
    "WINDOWS_PER_PARAMETER",
    "Estimate",
    "ExcitationError",
    "condition_number",
    "estimate",
    "require_excitation",
    "whitened",
]

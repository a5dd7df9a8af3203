"""The identifiable base parameters: which combinations of the standard parameters the
equations of motion determine.

Some standard parameters enter the equations only together (the printed model's three
masses, for instance, only as two sums): their regressor columns are linearly dependent at
every state. :func:`base_parameters` finds the dependence numerically, at random states
(``alpha`` over a full turn, ``eta`` and ``eta'`` standard normal): going through the
columns in the regressor's order (fewer factors first), a column is kept when it raises the
rank of those kept, else it is written as their combination, ``Y_D = Y_I K``. The base
parameters are then ``beta = pi_I + K pi_D``: every motion gives ``Y pi = Y_I beta``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mkrobot.identification.regressor import Regressor, RegressorError

#: Random states of the rank test.
RANK_SAMPLES = 200
#: A column adds to the rank when the smallest singular value of the kept columns with it,
#: each scaled to unit length, is above this.
RANK_TOLERANCE = 1e-8
#: Coefficients of K below this (relative to the largest in its row) are exactly zero.
ZERO_COEFFICIENT = 1e-11


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of one regressor.

    Attributes
    ----------
    regressor : the standard parameters' regressor.
    independent : standard indices of the columns kept; base parameter ``i`` is led by
        ``independent[i]``.
    dependent : the other standard indices.
    coefficients : ``K``, ``(len(independent), len(dependent))``: ``Y_D = Y_I K``.
    """

    regressor: Regressor
    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    coefficients: np.ndarray

    @property
    def rank(self) -> int:
        """The number of base parameters."""
        return len(self.independent)

    @property
    def matrix(self) -> np.ndarray:
        """``C``, ``(rank, p)``: ``beta = C pi``."""
        C = np.zeros((self.rank, len(self.regressor.standard)))
        C[np.arange(self.rank), list(self.independent)] = 1.0
        if self.dependent:
            C[:, list(self.dependent)] = self.coefficients
        return C

    def values(self, standard: np.ndarray) -> np.ndarray:
        """``beta = C pi`` for standard parameters ``pi``."""
        return self.matrix @ np.asarray(standard, dtype=float)

    def nominal(self) -> np.ndarray:
        """The base parameters of the model's own values."""
        return self.values(self.regressor.standard_values())

    def columns(self, standard_regressor: np.ndarray) -> np.ndarray:
        """The base regressor ``Y_I`` of a standard regressor (columns = standard)."""
        return standard_regressor[..., list(self.independent)]

    @property
    def names(self) -> tuple[str, ...]:
        """Each base parameter named by its leading standard parameter."""
        names = self.regressor.names
        return tuple(names[i] for i in self.independent)

    def combinations(self) -> tuple[str, ...]:
        """Each base parameter as its combination: ``mc - 11.82*mk``."""
        names = self.regressor.names
        out = []
        for row, lead in enumerate(self.independent):
            text = names[lead]
            for col, index in enumerate(self.dependent):
                c = float(self.coefficients[row, col]) if self.dependent else 0.0
                if c == 0.0:
                    continue
                sign = "-" if c < 0 else "+"
                factor = "" if abs(c) == 1.0 else f"{abs(c):.6g}*"
                text += f" {sign} {factor}{names[index]}"
            out.append(text)
        return tuple(out)

    def units(self) -> tuple[str, ...]:
        """The SI unit of each base parameter (that of its leading standard parameter)."""
        return tuple(standard_unit(self.regressor.standard[i]) for i in self.independent)


def standard_unit(monomial) -> str:
    """The SI unit of a monomial of quantities: masses kg, lengths m, friction kg m^2/s,
    moments kg m^2."""
    kg = m = s = 0
    for name, e in monomial:
        if name in ("k1", "k2"):
            kg, m, s = kg + e, m + 2 * e, s - e
        elif name.startswith(("m_", "mc", "mo", "mk")) or name in ("mc", "mo", "mk"):
            kg += e
        elif name.startswith(("I", "Ia_", "Id_")):
            kg, m = kg + e, m + 2 * e
        else:
            m += e
    parts = []
    for unit, power in (("kg", kg), ("m", m), ("s", s)):
        if power:
            parts.append(unit if power == 1 else f"{unit}^{power}")
    return " ".join(parts) or "1"


def random_states(samples: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(alpha, eta, eta')`` at ``samples`` random states (seeded)."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, samples), rng.standard_normal((samples, 3)),
            rng.standard_normal((samples, 3)))


def _smallest_singular(columns: np.ndarray) -> float:
    unit = columns / np.linalg.norm(columns, axis=0)
    return float(np.linalg.svd(unit, compute_uv=False)[-1])


def base_parameters(regressor: Regressor, samples: int = RANK_SAMPLES,
                    seed: int = 0) -> BaseParameters:
    """The base parameters of ``regressor`` by the rank test of the module docstring.

    Raises
    ------
    RegressorError
        When a standard parameter's column is zero at every state (it is not in the
        equations), or a dependence is not exact (the rank test is ambiguous).
    """
    Y, _ = regressor.pointwise(*random_states(samples, seed))
    norms = np.linalg.norm(Y, axis=0)
    names = regressor.names
    for j, norm in enumerate(norms):
        if not norm > 0:
            raise RegressorError(f"{names[j]}: not in the equations of motion")
    kept: list[int] = []
    for j in range(Y.shape[1]):
        if _smallest_singular(Y[:, kept + [j]]) > RANK_TOLERANCE:
            kept.append(j)
    dependent = [j for j in range(Y.shape[1]) if j not in kept]
    if dependent:
        K, *_ = np.linalg.lstsq(Y[:, kept], Y[:, dependent], rcond=None)
        residual = np.linalg.norm(Y[:, kept] @ K - Y[:, dependent], axis=0) / norms[dependent]
        if residual.max() > 1e-9:
            worst = dependent[int(np.argmax(residual))]
            raise RegressorError(f"{names[worst]}: neither independent nor an exact "
                                 f"combination (residual {residual.max():.2g})")
        scale = np.abs(K).max(axis=0, keepdims=True)
        K = np.where(np.abs(K) <= ZERO_COEFFICIENT * np.maximum(scale, 1e-300), 0.0, K)
        K = _tidy(K)
    else:
        K = np.zeros((len(kept), 0))
    return BaseParameters(regressor, tuple(kept), tuple(dependent), K)


def _tidy(K: np.ndarray) -> np.ndarray:
    """Coefficients within 1e-12 (relative) of a small integer or fraction of a small
    denominator are that number (they come from a least-squares solve)."""
    out = K.copy()
    for index, value in np.ndenumerate(K):
        for denominator in range(1, 13):
            near = round(value * denominator) / denominator
            if abs(value - near) <= 1e-12 * max(1.0, abs(value)):
                out[index] = near
                break
    return out


__all__ = [
    "RANK_SAMPLES",
    "BaseParameters",
    "base_parameters",
    "random_states",
    "standard_unit",
]

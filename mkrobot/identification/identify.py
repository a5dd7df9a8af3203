"""The identification of one log: its steps in order, as one function.

1. the regressor of the model (``regressor.py``) and its base parameters (``base.py``);
2. the log split in time: the first part estimates, the last (``holdout``) validates;
3. the windowed equations of the estimation part (``windows.py``), whitened by the noise
   the log's own noise levels give them (``precision.py``), their least squares with
   honest errors (``estimate.py``), twice: the second pass corrects the windows'
   quadrature at the torque's steps, and whitens, with the first pass's parameters;
4. the physical values by the constrained fit (``physical.py``);
5. the validation on the held-out part (``validation.py``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mkrobot.identification.base import BaseParameters, base_parameters
from mkrobot.identification.estimate import (
    MAX_CONDITION,
    Estimate,
    ExcitationError,
    estimate,
)
from mkrobot.identification.log import ExperimentLog
from mkrobot.identification.physical import PhysicalFit, physical_fit
from mkrobot.identification.precision import noise_levels, row_covariances, whitening
from mkrobot.identification.regressor import Regressor, regressor_of
from mkrobot.identification.validation import Validation, validate
from mkrobot.identification.windows import HARMONICS, WindowedEquations, WindowError
from mkrobot.progress import report

#: Default window length [s].
WINDOW = 1.0
#: Default held-out fraction of the log, at its end.
HOLDOUT = 0.25


@dataclass(frozen=True)
class IdentifyOptions:
    """How a log is identified.

    Attributes
    ----------
    window : the windows' length [s] (``windows.py``).
    harmonics : the harmonics of each window's functions (``windows.py``).
    holdout : the fraction of the log, at its end, kept for validation (0 < holdout < 1).
    max_condition : a log whose scaled base regressor's condition number is above it is
        refused.
    unknown : the parameters identified; None: all but the calibrated ones (``R``, ``d``,
        gravity, a gear ratio: ``regressor.CALIBRATED``).
    """

    window: float = WINDOW
    harmonics: int = HARMONICS
    holdout: float = HOLDOUT
    max_condition: float = MAX_CONDITION
    unknown: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.window, (int, float)) and self.window > 0):
            raise ValueError(f"window: must be positive, got {self.window!r}")
        if isinstance(self.harmonics, bool) or not isinstance(self.harmonics, int) \
                or not 0 <= self.harmonics <= 20:
            raise ValueError(f"harmonics: must be an integer from 0 to 20, got "
                             f"{self.harmonics!r}")
        if not (isinstance(self.holdout, (int, float)) and 0 < self.holdout < 1):
            raise ValueError(f"holdout: must be between 0 and 1, got {self.holdout!r}")
        if not (isinstance(self.max_condition, (int, float)) and self.max_condition > 1):
            raise ValueError(f"max_condition: must be above 1, got {self.max_condition!r}")
        if self.unknown is not None:
            object.__setattr__(self, "unknown", tuple(self.unknown))


@dataclass(frozen=True)
class Identification:
    """Everything one identification found (see the module docstring)."""

    options: IdentifyOptions
    log: ExperimentLog
    model: object
    regressor: Regressor
    base: BaseParameters
    estimate: Estimate
    fit: PhysicalFit
    identified_model: object
    validation: Validation
    split: float

    @property
    def nominal_base(self) -> np.ndarray:
        """The base parameters of the model as described."""
        return self.base.nominal()

    def true_base(self, values: dict) -> np.ndarray:
        """The base parameters of quantities ``values`` (name -> value; others the model's)."""
        return self.base.values(self.regressor.standard_values(values))


def identified_model(model, values: dict):
    """``model`` with the quantities (or printed parameters) of ``values``."""
    if hasattr(model, "with_quantities"):
        return model.with_quantities(values)
    from mkrobot.params import RobotParams

    params = {**model.params.as_dict(), **values}
    return dataclasses.replace(model, params=RobotParams(**params))


def _standard_of_base(base: BaseParameters, values: np.ndarray) -> np.ndarray:
    """Standard parameters with these base parameters (the dependent ones zero): the same
    equations of motion, so the same inertia."""
    out = np.zeros(len(base.regressor.standard))
    out[list(base.independent)] = values
    return out


def estimation_rows(regressor, base, log: ExperimentLog, window: float,
                    max_condition: float = MAX_CONDITION,
                    harmonics: int = HARMONICS) -> tuple[Estimate, WindowedEquations]:
    """Step 3 of the module docstring on ``log``: ``(estimate, equations)``. Each pass
    whitens the windows by the noise the log's own noise levels give them
    (``precision.py``), at the pass's parameters.

    Raises
    ------
    ExcitationError
        For a log too short or not exciting enough.
    """
    m = log.measured
    try:
        equations = WindowedEquations(regressor, log.t, m[:, 4], m[:, 5:8], log.u, window,
                                      harmonics)
    except WindowError as exc:
        raise ExcitationError(f"too short: {exc}") from None
    spread = noise_levels(m)
    standard = regressor.standard_values()
    for _ in range(2):
        W = whitening(row_covariances(equations, standard, spread))
        result = estimate(equations.rows(standard), base, W, max_condition)
        standard = _standard_of_base(base, result.values)
    return result, equations


def identify(log: ExperimentLog, model, options: IdentifyOptions = IdentifyOptions()
             ) -> Identification:
    """Identify ``model``'s parameters from ``log`` (the module docstring's steps).

    Raises
    ------
    ExcitationError
        For a log too short or not exciting enough (with the numbers).
    RegressorError, FitError
        For a model or choice of unknowns that cannot be identified, a fit that fails.
    """
    report("deriving the regressor and its base parameters")
    regressor = regressor_of(model, options.unknown)
    base = base_parameters(regressor)
    split = float(log.t[0] + (1 - options.holdout) * log.duration)
    estimation, held_out = log.part(log.t[0], split), log.part(split, log.t[-1])
    report(f"estimating {base.rank} base parameters from {estimation.duration:.3g} s")
    est, _ = estimation_rows(regressor, base, estimation, options.window, options.max_condition,
                             options.harmonics)
    report("fitting the physical values (IPOPT)")
    fit = physical_fit(base, est.values, est.covariance)
    ident = identified_model(model, fit.value_map)
    report(f"validating on the last {held_out.duration:.3g} s")
    m = held_out.measured
    try:
        rows = WindowedEquations(regressor, held_out.t, m[:, 4], m[:, 5:8], held_out.u,
                                 options.window, options.harmonics).rows(
                                     _standard_of_base(base, fit.base_values))
    except WindowError as exc:
        raise ExcitationError(f"too short to validate: the held-out part: {exc}") from None
    validation = validate(held_out, rows, base, ident, fit.base_values, model, base.nominal())
    return Identification(options, log, model, regressor, base, est, fit, ident, validation,
                          split)


__all__ = ["HOLDOUT", "WINDOW", "Identification", "IdentifyOptions", "estimation_rows",
           "identified_model", "identify"]

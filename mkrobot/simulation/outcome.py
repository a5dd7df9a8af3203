"""How a run ended and what it measured: the failure codes of the loop, and the metrics
(from the C loop's accumulators, or from rows for the Python reference loop)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mkrobot.emission import capi

#: Failures of the loop itself (beside the controller's MK_ERR_* codes): name, value, meaning.
SIM_ERRORS = (
    ("MK_SIM_DIVERGED", 100, "the state diverged (non-finite, or |s_i| or |q| above the limit)"),
    ("MK_SIM_LOST_TRACK", 101, "the tracking error passed the error limit"),
    ("MK_SIM_PLANT_NONFINITE", 102, "the plant's rate is not finite"),
)
DIVERGED, LOST_TRACK, PLANT_NONFINITE = (value for _, value, _ in SIM_ERRORS)
_CODES = {value: name for name, value, _ in (*capi.ERRORS, *SIM_ERRORS)}
_WHY = {name: doc for name, _, doc in (*capi.ERRORS, *SIM_ERRORS)}
def failure_kind(code: int) -> str | None:
    """The name of a failure code (``MK_ERR_SINGULAR``, ``MK_SIM_DIVERGED`` ...), None for 0."""
    return None if code == 0 else _CODES.get(code, f"code {code}")


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended and what it measured (over every step, or sample, of the run).

    Errors are ``|(x, y) - (x_d, y_d)|`` of the true state [m]; ``*_after`` over the rows with
    t > ``metrics_after`` (None when the run ended before); torques [N m] as applied;
    ``max_abs_alpha`` [rad], ``min_abs_eta123`` [m/s]; ``t_end`` [s] the time of the last row,
    ``t_fail`` the same for a failed run (None when completed).
    """

    failure_code: int
    t_end: float
    final_error: float
    max_error: float
    max_error_after: float | None
    rms_error_after: float | None
    peak_torque: float
    max_abs_alpha: float
    min_abs_eta123: float
    sim_wall_s: float
    rms_torque: float | None = None

    @property
    def completed(self) -> bool:
        return self.failure_code == 0

    @property
    def failure_kind(self) -> str | None:
        return failure_kind(self.failure_code)

    @property
    def t_fail(self) -> float | None:
        return None if self.completed else self.t_end

    @property
    def failure(self) -> str | None:
        """What stopped the run and when, or None."""
        if self.completed:
            return None
        name = self.failure_kind
        return f"{name}: {_WHY.get(name, 'error')} at t = {self.t_end:.4f} s"

    def metrics(self) -> dict:
        """The outcome as JSON-ready fields."""
        return {"completed": self.completed, "t_end": self.t_end, "failure": self.failure,
                "failure_kind": self.failure_kind, "t_fail": self.t_fail,
                "final_error": self.final_error, "max_error": self.max_error,
                "max_error_after": self.max_error_after, "rms_error_after": self.rms_error_after,
                "peak_torque": self.peak_torque, "rms_torque": self.rms_torque,
                "max_abs_alpha": self.max_abs_alpha,
                "min_abs_eta123": self.min_abs_eta123, "sim_wall_s": self.sim_wall_s}



def outcome_from_rows(code: int, t: np.ndarray, states: np.ndarray, u: np.ndarray,
                      ref: np.ndarray, metrics_after: float, wall: float) -> RunOutcome:
    """The outcome computed from every row of a run (the reference for the C loop's)."""
    error = np.hypot(states[:, 0] - ref[:, 0], states[:, 1] - ref[:, 1])
    after = error[t > metrics_after]
    return RunOutcome(
        failure_code=int(code), t_end=float(t[-1]), final_error=float(error[-1]),
        max_error=float(error.max()),
        max_error_after=float(after.max()) if after.size else None,
        rms_error_after=float(np.sqrt(np.mean(after**2))) if after.size else None,
        peak_torque=float(np.abs(u).max()), max_abs_alpha=float(np.abs(states[:, 4]).max()),
        min_abs_eta123=float(np.abs(states[:, 5:8].sum(axis=1)).min()), sim_wall_s=wall,
        rms_torque=float(np.sqrt(np.mean(u**2))))


__all__ = ["RunOutcome", "SIM_ERRORS", "failure_kind", "outcome_from_rows", "DIVERGED",
           "LOST_TRACK", "PLANT_NONFINITE"]

"""Quantities of a run that the simulation does not log, recomputed exactly at its rows.

* ``v1 = q'`` [m/s^3]: the ``qdot`` output of the generated C controller (the run's
  precision, the run's robot) called again at the logged ``(s, q, ref)`` -- the same
  function at the same inputs as in the run (at the stage that produced the logged ``u``).
* ``v2 = Q M(alpha)^-1 B u`` [1/s^2]: eq. 4's definition applied to the logged torque. It is
  not ``theta''``, which is ``v2 - Q M^-1 N``.
* ``D`` at the logged ``(s, q)`` from the generated ``mk_decoupling``; its smallest singular
  value ``sigma_min`` is what the damping ``eps`` of the robust law is compared with
  (``D^T (D D^T + eps I)^-1`` damps the directions where ``sigma^2 < eps``), while
  ``|det D| = |eta123|`` is the paper's measure of the singularity.
* ``P M^-1 B u``, which equals ``q`` wherever the logged ``u`` was computed (eq. 4): a check
  that the rows line up.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mkrobot.derivation.decoupling import P_ROW, Q_ROW
from mkrobot.model import MKModel
from mkrobot.params import RobotParams
from mkrobot.runtime.compiled import generated_for, load_controller
from mkrobot.simulation.simulate import SimulationResult


@dataclass(frozen=True)
class RunSignals:
    """Signals at a subset of a run's rows (NaN where the controller returned an error).

    Attributes
    ----------
    rows : indices of the rows into the run's arrays.
    t : time [s].
    eta123 : ``det D`` [m/s]: ``eta1 + eta2 + eta3`` for the axle output (NaN where the
        controller refused, for another output).
    sigma_min : smallest singular value of ``D`` [m/s at rest; see module docstring].
    v1 : ``q'`` [m/s^3].
    v2 : ``Q M^-1 B u`` [1/s^2].
    q_from_u : ``P M^-1 B u`` [m/s^2] (equals the logged q).
    codes : the controller's return code at each row (0 = MK_OK).
    """

    rows: np.ndarray
    t: np.ndarray
    eta123: np.ndarray
    sigma_min: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    q_from_u: np.ndarray
    codes: np.ndarray


def plot_rows(n: int, max_points: int) -> np.ndarray:
    """At most ``max_points`` evenly spaced row indices of ``n`` rows, first and last included."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.r_[np.linspace(0, n - 1, max_points).round().astype(int), n - 1])


def input_projections(model, alphas: np.ndarray, output=None) -> np.ndarray:
    """``T M(alpha)^-1 B`` per alpha for ``model`` (a RobotModel, or the RobotParams of the
    paper's model) and the output's rows ``T`` (the axle's ``[P; Q]`` by default), shape
    ``(n, 2, 2)``; rows map u to (q, v2)."""
    model = MKModel(model) if isinstance(model, RobotParams) else model
    alpha = ca.SX.sym("alpha")
    rows = (ca.vertcat(ca.DM(P_ROW).T, ca.DM(Q_ROW).T / model.half_track) if output is None
            else ca.DM(output.rows(model)))
    fn = ca.Function("pq_inv_m_b", [alpha],
                     [ca.mtimes(rows, ca.solve(model.inertia(alpha), model.input_matrix()))])
    values = np.array(fn.map(alphas.size)(alphas.reshape(1, -1)))  # (2, 2 n), column blocks
    return values.reshape(2, alphas.size, 2).transpose(1, 0, 2)


def run_signals(result: SimulationResult, max_points: int = 2500) -> RunSignals:
    """The signals of ``result`` at up to ``max_points`` rows, from its controller model
    evaluated at the logged (true) states."""
    model = result.model
    options = result.options
    rows = plot_rows(len(result.t), max_points)
    s, q, u, ref = result.states[rows], result.q[rows], result.u[rows], result.ref[rows]
    controller = load_controller(generated_for(model, options.output), options.precision)
    gains, eps = np.array(options.gains.as_tuple()), np.array(options.damping)
    state = result.controller_states[rows]
    if controller.states == 1:
        state = state[:, 0]
    v1 = np.full(rows.size, np.nan)
    sigma = np.full(rows.size, np.nan)
    own = controller.states > 1
    det = np.full(rows.size, np.nan) if own else s[:, 5:8].sum(axis=1)
    codes = np.zeros(rows.size, dtype=int)
    for i in range(rows.size):
        code, out = controller.control(s[i], state[i], ref[i], gains, eps)
        codes[i] = code
        if code == 0:
            v1[i] = out["qdot"] if controller.states == 1 else out["rate"][0]
        code, out = controller.decoupling(s[i], state[i])
        if code == 0:
            sigma[i] = np.linalg.svd(out["D"].astype(float), compute_uv=False)[-1]
            if own:
                det[i] = np.linalg.det(out["D"].astype(float))
    projected = np.einsum("nij,nj->ni", input_projections(
        model, s[:, 4], options.output if own else None), u)
    v2 = np.where(codes == 0, projected[:, 1], np.nan)
    return RunSignals(rows, result.t[rows], det, sigma, v1, v2,
                      np.where(codes == 0, projected[:, 0], np.nan), codes)


__all__ = ["RunSignals", "run_signals", "input_projections", "plot_rows"]

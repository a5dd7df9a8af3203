"""Closed-loop simulation: plant + controller + ``q' = v1``, through the generated C or CasADi.

Backend ``c`` runs the whole integration loop in C (``csrc/mk_sim.c``) against the compiled
``generated/`` API; backend ``casadi`` runs the same loop in Python with the CasADi Functions
of the plain derivation, as the reference. Both use classical RK4 with a fixed step.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from codegen.load import Arg, CFunction
from mkrobot.emission import capi
from mkrobot.emission.exports import reference_functions
from mkrobot.model import STATE_NAMES, MKModel
from mkrobot.params import ORIGINAL, Damping, Gains, RobotParams
from mkrobot.runtime.compiled import generated_for, load_controller
from mkrobot.control.trajectories import Trajectory, get_trajectory, initial_state

LAWS = ("original", "robust")
BACKENDS = ("c", "casadi")
PRECISIONS = ("f64", "f32")
DIVERGED = 100
_CODES = {value: name for name, value, _ in capi.ERRORS}
_CODES[DIVERGED] = "MK_SIM_DIVERGED"
_WHY = {name: doc for name, _, doc in capi.ERRORS}
_WHY["MK_SIM_DIVERGED"] = "the state diverged (non-finite, or |s_i| or |q| above the limit)"


@dataclass(frozen=True)
class SimulationOptions:
    """One closed-loop run.

    Attributes
    ----------
    trajectory : name of a built-in trajectory, or a :class:`Trajectory`.
    law : ``"original"`` or ``"robust"``.
    eps : damping of the robust law (ignored by, and must be default for, the original).
    initial_state : s(0); None takes the paper's for the trajectory.
    q0 : q(0) [m/s^2].
    t_end : duration [s].
    step : RK4 step [s].
    sample_time : None for the controller inside every RK4 stage; else the controller period
        [s] (zero-order hold on u, q advanced by Euler once per sample).
    backend : ``"c"`` or ``"casadi"``.
    precision : controller precision, ``"f64"`` or ``"f32"`` (f32 needs backend c).
    divergence_limit : a run stops when any |s_i| or |q| exceeds it.
    """

    trajectory: str | Trajectory = "wide_ellipse"
    law: str = "robust"
    eps: Damping = field(default_factory=Damping)
    initial_state: tuple[float, ...] | None = None
    q0: float = 0.0
    t_end: float = 25.0
    step: float = 1e-3
    sample_time: float | None = None
    backend: str = "c"
    precision: str = "f64"
    gains: Gains = field(default_factory=Gains)
    divergence_limit: float = 1e6

    def __post_init__(self) -> None:
        get_trajectory(self.trajectory)
        for name, value, valid in (("law", self.law, LAWS), ("backend", self.backend, BACKENDS),
                                   ("precision", self.precision, PRECISIONS)):
            if value not in valid:
                raise ValueError(f"unknown {name} {value!r} (valid: {', '.join(valid)})")
        if self.law == "robust" and self.eps == ORIGINAL:
            raise ValueError("eps: the robust law needs eps1, eps2 > 0 (eps = 0 is --law original)")
        if self.backend == "casadi" and self.precision == "f32":
            raise ValueError("precision f32 needs backend c (CasADi evaluates in double)")
        if self.initial_state is not None:
            if len(self.initial_state) != 8 or not all(map(math.isfinite, self.initial_state)):
                raise ValueError("initial state: needs 8 finite numbers "
                                 f"({' '.join(STATE_NAMES)})")
        for name in ("t_end", "step"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}: must be a positive number")
        if self.sample_time is not None and not (math.isfinite(self.sample_time)
                                                 and self.sample_time > 0):
            raise ValueError("sample time: must be a positive number of seconds")

    @property
    def damping(self) -> tuple[float, float]:
        """The ``eps`` passed to the controller: (0, 0) for the original law."""
        return ORIGINAL.as_tuple() if self.law == "original" else self.eps.as_tuple()

    @property
    def start(self) -> np.ndarray:
        """s(0)."""
        return np.array(self.initial_state or initial_state(self.trajectory), dtype=float)

    def grid(self) -> tuple[int, float, int]:
        """``(rows - 1, h, substeps)``: steps (or samples), RK4 step and RK4 steps per sample."""
        if self.sample_time is None:
            return max(1, round(self.t_end / self.step)), self.step, 1
        substeps = max(1, math.ceil(self.sample_time / self.step - 1e-9))
        return (max(1, round(self.t_end / self.sample_time)), self.sample_time / substeps,
                substeps)


@dataclass(frozen=True)
class SimulationResult:
    """Rows at each step (or sample): t, s, q, u, reference; how the run ended."""

    options: SimulationOptions
    t: np.ndarray
    states: np.ndarray
    q: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    failure_code: int
    sim_wall_s: float

    @property
    def completed(self) -> bool:
        return self.failure_code == 0

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``|(x, y) - (x_d, y_d)|`` [m] per row."""
        return np.hypot(self.states[:, 0] - self.ref[:, 0], self.states[:, 1] - self.ref[:, 1])

    @property
    def failure(self) -> str | None:
        """What stopped the run and when, or None."""
        if self.completed:
            return None
        name = _CODES.get(self.failure_code, f"code {self.failure_code}")
        return f"{name}: {_WHY.get(name, 'error')} at t = {self.t[-1]:.4f} s"

    def summary(self) -> dict:
        """The JSON summary: outcome, errors and the run's settings."""
        o = self.options
        return {
            "trajectory": get_trajectory(o.trajectory).name, "law": o.law, "eps": list(o.damping),
            "backend": o.backend, "precision": o.precision, "step": o.step,
            "sample_time": o.sample_time, "completed": self.completed,
            "t_end": float(self.t[-1]), "failure": self.failure,
            "final_error": float(self.error[-1]), "max_error": float(self.error.max()),
            "max_abs_u": float(np.abs(self.u).max()), "sim_wall_s": self.sim_wall_s,
        }

    def csv(self) -> str:
        """Rows as CSV: ``t, x, y, phi1, phi2, alpha, eta1, eta2, eta3, q, u1, u2, x_d, y_d``."""
        header = "t," + ",".join(STATE_NAMES) + ",q,u1,u2,x_d,y_d"
        table = np.column_stack([self.t, self.states, self.q, self.u, self.ref[:, :2]])
        lines = [header] + [",".join(f"{v:.10g}" for v in row) for row in table]
        return "\n".join(lines) + "\n"


def _reference_table(options: SimulationOptions) -> np.ndarray:
    n, h, substeps = options.grid()
    traj = get_trajectory(options.trajectory)
    if options.sample_time is None:
        return traj.sample(np.arange(2 * n + 1) * (h / 2))
    return traj.sample(np.arange(n + 1) * (h * substeps))


def _run_c(options: SimulationOptions, table: np.ndarray, generated) -> tuple:
    controller = load_controller("f64", generated)
    fn = CFunction(
        controller.library, "mk_sim_run",
        [Arg("use_f32", "scalar", (), "int32"), Arg("sampled", "scalar", (), "int32"),
         Arg("ref", "in", table.shape), Arg("n", "scalar", (), "int32"), Arg("h", "scalar"),
         Arg("substeps", "scalar", (), "int32"), Arg("s0", "in", (8,)), Arg("q0", "scalar"),
         Arg("gains", "in", (6,)), Arg("eps", "in", (2,)), Arg("limit", "scalar"),
         Arg("s", "out", (options.grid()[0] + 1, 8)), Arg("q", "out", (options.grid()[0] + 1,)),
         Arg("u", "out", (options.grid()[0] + 1, 2)),
         Arg("fail", "out_scalar", (), "int32")])
    n, h, substeps = options.grid()
    start = time.perf_counter()
    rows, out = fn(int(options.precision == "f32"), int(options.sample_time is not None), table,
                   n, h, substeps, options.start, options.q0,
                   np.array(options.gains.as_tuple()), np.array(options.damping),
                   options.divergence_limit)
    wall = time.perf_counter() - start
    return rows, out["s"], out["q"], out["u"], int(out["fail"]), wall


def closed_loop_function(model: MKModel, law: str, fns: dict | None = None) -> ca.Function:
    """``(s, q, ref, gains, eps) -> (sdot, qdot, u)`` from the plain derivation (reference)."""
    fns = reference_functions(model) if fns is None else fns
    s, q = ca.SX.sym("s", 8), ca.SX.sym("q")
    ref, gains, eps = ca.SX.sym("ref", 8), ca.SX.sym("gains", 6), ca.SX.sym("eps", 2)
    if law == "original":
        u, qdot = fns["control_original"](s, q, ref, gains)
    else:
        u, qdot = fns["control_robust"](s, q, ref, gains, eps)
    return ca.Function("closed_loop", [s, q, ref, gains, eps], [fns["dynamics"](s, u), qdot, u])


class _CasadiLoop:
    """The loop of ``csrc/mk_sim.c``, in Python with CasADi Functions (the reference backend)."""

    def __init__(self, options: SimulationOptions, model: MKModel):
        fns = reference_functions(model)
        self.options = options
        self.closed_loop = closed_loop_function(model, options.law, fns)
        self.plant = fns["dynamics"]
        self.gains = np.array(options.gains.as_tuple())
        self.eps = np.array(options.damping)
        self.tol = capi.SINGULAR_TOL["f64"]

    def control(self, z, ref):
        """``(dz with the controller, u, qdot, code)``; code as the C API's."""
        if self.options.law == "original" and abs(z[5:8].sum()) <= self.tol:
            return None, np.zeros(2), 0.0, 2
        sdot, qdot, u = self.closed_loop(z[:8], z[8], ref, self.gains, self.eps)
        dz = np.r_[np.array(sdot).ravel(), float(qdot)]
        if not np.all(np.isfinite(dz)):
            return None, np.zeros(2), 0.0, 4
        return dz, np.array(u).ravel(), float(qdot), 0

    def held(self, z, u):
        """``dz`` with ``u`` held and q frozen."""
        return np.r_[np.array(self.plant(z[:8], u)).ravel(), 0.0]

    def rk4(self, z, refs, h, u_held=None):
        """One RK4 step; ``(z_next, u at the start, code)``."""
        stages, u0 = [], np.zeros(2)
        offsets = (0.0, 0.5, 0.5, 1.0)
        for i, (offset, ref) in enumerate(zip(offsets, refs)):
            zi = z if i == 0 else z + offset * h * stages[-1]
            if u_held is None:
                dz, u, _, code = self.control(zi, ref)
                if code:
                    return None, u0, code
                u0 = u if i == 0 else u0
            else:
                dz = self.held(zi, u_held)
            stages.append(dz)
        k1, k2, k3, k4 = stages
        return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), u0, 0


def _run_casadi(options: SimulationOptions, table: np.ndarray, model: MKModel) -> tuple:
    loop = _CasadiLoop(options, model)
    n, h, substeps = options.grid()
    z = np.r_[options.start, options.q0]
    S, Q, U = np.zeros((n + 1, 8)), np.zeros(n + 1), np.zeros((n + 1, 2))
    start = time.perf_counter()
    code, rows = 0, n + 1
    for k in range(n):
        S[k], Q[k] = z[:8], z[8]
        if options.sample_time is None:
            refs = (table[2 * k], table[2 * k + 1], table[2 * k + 1], table[2 * k + 2])
            z_next, U[k], code = loop.rk4(z, refs, h)
        else:
            _, U[k], qdot, code = loop.control(z, table[k])
            z_next = z
            for _ in range(substeps if not code else 0):
                z_next, _, code = loop.rk4(z_next, (table[k],) * 4, h, U[k])
            if not code:
                z_next = z_next + np.r_[np.zeros(8), h * substeps * qdot]
        if code:
            rows = k + 1
            break
        z = z_next
        if not np.all(np.abs(z) <= options.divergence_limit):
            code, rows = DIVERGED, k + 1
            break
    else:
        S[n], Q[n] = z[:8], z[8]
        _, U[n], _, code = loop.control(z, table[2 * n] if options.sample_time is None else table[n])
    wall = time.perf_counter() - start
    return rows, S, Q, U, code, wall


def simulate(options: SimulationOptions, params: RobotParams | None = None, *,
             model=None) -> SimulationResult:
    """Run one closed loop for ``params`` (default: the paper's), or for ``model`` (e.g. a
    :class:`~mkrobot.model.mechanics.DerivedModel`) as plant and controller; never returns
    NaN rows (a failing run stops at the last good row). Backend c uses the C generated for
    the model."""
    model = MKModel(params or RobotParams()) if model is None else model
    table = _reference_table(options)
    if options.backend == "c":
        rows, S, Q, U, code, wall = _run_c(options, table, generated_for(model))
    else:
        rows, S, Q, U, code, wall = _run_casadi(options, table, model)
    n, h, substeps = options.grid()
    t = np.arange(n + 1) * h * substeps
    ref = table[::2] if options.sample_time is None else table
    return SimulationResult(options, t[:rows], S[:rows], Q[:rows], U[:rows], ref[:rows], code, wall)


__all__ = ["SimulationOptions", "SimulationResult", "simulate", "closed_loop_function"]

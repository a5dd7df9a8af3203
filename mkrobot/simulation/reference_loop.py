"""The closed loop of ``runtime/csrc/mk_sim.c`` written again in Python with CasADi Functions
of the plain derivation (backend ``casadi``): the reference that the C loop, its plant kernel
and its conditions are tested against. Slow (tens of microseconds per stage); short runs only.
"""
from __future__ import annotations

import math
import sys
import time

import casadi as ca
import numpy as np

from mkrobot.emission import capi
from mkrobot.emission import extended
from mkrobot.emission.singularity import denominator_function, refuses_q_zero
from mkrobot.emission import exports
from mkrobot.emission.exports import reference_functions
from mkrobot.model import MKModel
from mkrobot.progress import bar
from mkrobot.simulation.observer_sizing import observer_bandwidths
from mkrobot.simulation.options import plant_model
from mkrobot.simulation.outcome import DIVERGED, LOST_TRACK, PLANT_NONFINITE, outcome_from_rows
from mkrobot.simulation.plant import generalized_disturbance

_MASK = (1 << 64) - 1
#: Measurement noise group of each state component: position, angle, speed.
_NOISE_GROUP = (0, 0, 1, 1, 1, 2, 2, 2)


def closed_loop_function(model: MKModel, law: str, fns: dict | None = None,
                         output=None) -> ca.Function:
    """``(s, c, ref, gains, eps) -> (sdot, cdot, u)`` from the plain derivation (reference):
    ``c`` the controller's state, ``q`` (and the output's own states, for an ``output`` that
    has them)."""
    output = output if output is not None else exports.AXLE
    fns = reference_functions(model, output) if fns is None else fns
    k = len(output.state_names)
    s, c = ca.SX.sym("s", 8), ca.SX.sym("c", 1 + k)
    ref, gains, eps = ca.SX.sym("ref", 8), ca.SX.sym("gains", 6), ca.SX.sym("eps", 2)
    head = (s, c[1:], c[0]) if k else (s, c[0])
    if law == "original":
        u, *rate = fns["control_original"](*head, ref, gains)
    else:
        u, *rate = fns["control_robust"](*head, ref, gains, eps)
    return ca.Function("closed_loop", [s, c, ref, gains, eps],
                       [fns["dynamics"](s, u), ca.vertcat(*rate), u])


def _det(D_row_major):
    """``det D`` of the row-major ``D[4]``."""
    return D_row_major[0] * D_row_major[3] - D_row_major[1] * D_row_major[2]


class Xoshiro:
    """xoshiro256** seeded by splitmix64 with Gaussian deviates by the polar method: the
    stream of ``csrc/mk_random.c``, in Python integers."""

    def __init__(self, seed: int):
        x, self.s = seed & _MASK, []
        for _ in range(4):
            x = (x + 0x9E3779B97F4A7C15) & _MASK
            z = x
            z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
            z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
            self.s.append(z ^ (z >> 31))
        self.spare = None

    @staticmethod
    def _rotl(x: int, k: int) -> int:
        return ((x << k) | (x >> (64 - k))) & _MASK

    def next(self) -> int:
        s = self.s
        result = (self._rotl((s[1] * 5) & _MASK, 7) * 9) & _MASK
        t = (s[1] << 17) & _MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = self._rotl(s[3], 45)
        return result

    def uniform(self) -> float:
        return (self.next() >> 11) * 2.0**-53

    def normal(self) -> float:
        if self.spare is not None:
            value, self.spare = self.spare, None
            return value
        while True:
            u, v = 2.0 * self.uniform() - 1.0, 2.0 * self.uniform() - 1.0
            r2 = u * u + v * v
            if 0.0 < r2 < 1.0:
                break
        f = math.sqrt(-2.0 * math.log(r2) / r2)
        self.spare = v * f
        return u * f


class _Loop:
    """Controller, actuator, sensor and plant of one run, each a small method."""

    def __init__(self, options, model):
        from mkrobot.simulation.options import resolved

        options = resolved(options, model)
        self.o, self.c = options, options.conditions
        output = options.tracked
        self.own = len(output.state_names)
        fns = reference_functions(model, output)
        self.input_map_denominator = denominator_function(model, output)
        self.input_map_tol = capi.input_map_tolerances(model, output)["f64"]
        self.refuses_q_zero = refuses_q_zero(model, output)
        self.law = fns["control_original" if options.law == "original" else "control_robust"]
        self.gains, self.eps = np.array(options.gains.as_tuple()), np.array(options.damping)
        if self.own:
            self.start = exports.initial_function(model, output)
            self.decoupling = fns["decoupling"]
        if options.extended:
            ext = extended.reference_functions(model, output)
            self.ext_init, self.ext_control = ext["ext_init"], ext["ext_control"]
            limit = sys.float_info.max if self.c.torque_limit is None else self.c.torque_limit
            self.ext_args = (np.array(options.extended_gains), self.eps,
                             np.array(observer_bandwidths(options, model)),
                             np.array([limit, options.antiwindup_residual,
                                       float(self.c.delay_samples > 0),
                                       float(options.sample_time is not None)]))
        s, u, w = ca.SX.sym("s", 8), ca.SX.sym("u", 2), ca.SX.sym("w", 3)
        if options.plant is None and not self.c.disturbed:
            self.plant = lambda z, u_, t: np.array(fns["dynamics"](z[:8], u_)).ravel()
        else:
            model = plant_model(options.plant) if options.plant is not None else model
            force = generalized_disturbance(model, s, w)
            extra = ca.vertcat(ca.DM.zeros(5), ca.solve(model.inertia(s[4]), force))
            fn = ca.Function("plant", [s, u, w], [model.dynamics(s, u) + extra])
            dist = np.array(self.c.disturbance)
            self.plant = lambda z, u_, t: np.array(
                fn(z[:8], u_, dist if t >= self.c.disturbance_start else np.zeros(3))).ravel()
        self.limit = math.inf if self.c.torque_limit is None else self.c.torque_limit
        self.rng = Xoshiro(self.c.noise_seed)
        self.fifo = [np.zeros(2) for _ in range(self.c.delay_samples)]
        self.u_prev = np.zeros(2)

    def initial_controller_state(self, s0, q0) -> np.ndarray:
        """q0 (and the output's own states, mk_controller_init_f64), or the extended law's
        state from mk_ext_init_f64."""
        if not self.o.extended:
            if self.own:
                return np.array(self.start(s0, q0)).ravel()
            return np.array([q0])
        return np.array(self.ext_init(s0, q0)).ravel()

    def controller(self, meas, xc, ref, ts=0.0):
        """``(u, rate of xc, xc after ts, code)`` as mk_control_f64 (mk_controller_rate_f64
        for an output with states of its own), or mk_ext_rate_f64 and mk_ext_step_f64 for
        the extended law."""
        if not self.o.extended:
            u, rate, code = self.control(meas, xc, ref)
            return u, rate, xc + ts * rate, code
        zero = np.zeros(len(xc))
        code = self.refusal(meas, xc)
        if code:
            return np.zeros(2), zero, xc, code
        u, rate, nxt = (np.array(x).ravel() for x in self.ext_control(meas, xc, ref,
                                                                        *self.ext_args, ts))
        if not all(np.all(np.isfinite(x)) for x in (u, rate, nxt)):
            return np.zeros(2), zero, xc, 4
        return u, rate, nxt, 0

    def refusal(self, meas, xc) -> int:
        """The code with which the C API refuses (D or the input map singular), else 0;
        ``xc`` the controller's state (q first; or q alone, a number)."""
        xc = np.atleast_1d(np.asarray(xc, dtype=float))
        q = xc[0]
        if self.o.law == "original":
            det = (_det(np.array(self.decoupling(meas, xc[1:1 + self.own], q)[1]).ravel())
                   if self.own else meas[5:8].sum())
            if abs(det) <= capi.SINGULAR_TOL["f64"]:
                return 2
        if ((q != 0 or self.refuses_q_zero)
                and abs(float(self.input_map_denominator(meas[4]))) < self.input_map_tol):
            return 6
        return 0

    def control(self, meas, xc, ref):
        """``(u, rate of xc, code)`` as the C API's mk_control_f64 (``rate = (qdot,)``) or
        mk_controller_rate_f64 (``rate = (qdot, xidot)``); ``xc`` may be q alone, a number."""
        xc = np.atleast_1d(np.asarray(xc, dtype=float))
        code = self.refusal(meas, xc)
        zero = np.zeros(len(xc))
        if code:
            return np.zeros(2), zero, code
        head = (meas, xc[1:], xc[0]) if self.own else (meas, xc[0])
        args = head + (ref, self.gains) + ((self.eps,) if self.o.law == "robust" else ())
        u, qdot, *xidot = self.law(*args)
        u = np.array(u).ravel()
        rate = np.r_[float(qdot), *(np.array(x).ravel() for x in xidot)]
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(rate))):
            return np.zeros(2), zero, 4
        return u, rate, 0

    def clip(self, u):
        return np.minimum(np.maximum(u, -self.limit), self.limit)

    def measure(self, s):
        meas = s.copy()
        for i in range(8):
            std = self.c.noise_std[_NOISE_GROUP[i]]
            if std > 0:
                meas[i] += std * self.rng.normal()
        if self.c.encoder_counts:
            count = 2 * math.pi / self.c.encoder_counts
            meas[2:4] = np.floor(meas[2:4] / count + 0.5) * count
        return meas

    def actuate(self, cmd, sample_time):
        out = cmd
        if self.fifo:
            out = self.fifo.pop(0)
            self.fifo.append(cmd)
        if self.c.torque_rate_limit is not None:
            step = self.c.torque_rate_limit * sample_time
            out = self.u_prev + np.clip(out - self.u_prev, -step, step)
        out = self.clip(out)
        self.u_prev = out
        return out

    def rate(self, z, t, ref, u_held=None):
        """``(dz, u applied, code)``; z is s and the controller's state."""
        dxc = np.zeros(len(z) - 8)
        if u_held is None:
            u, dxc, _, code = self.controller(z[:8], z[8:], ref)
            if code:
                return None, u, code
            u = self.clip(u)
        else:
            u = u_held
        sdot = self.plant(z, u, t)
        if not np.all(np.isfinite(sdot)):
            return None, u, PLANT_NONFINITE
        return np.r_[sdot, dxc], u, 0

    def rk4(self, z, t, h, refs, u_held=None):
        """One RK4 step: ``(z_next, u of the first stage, code)``."""
        stages, u0 = [], None
        for offset, ref in zip((0.0, 0.5, 0.5, 1.0), refs):
            zi = z if not stages else z + offset * h * stages[-1]
            dz, u, code = self.rate(zi, t + offset * h, ref, u_held)
            u0 = u if u0 is None else u0
            if code:
                return None, u0, code
            stages.append(dz)
        k1, k2, k3, k4 = stages
        return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), u0, 0

    def sample_torque(self, z, ref, sample_time):
        """``(u applied, controller state after the sample, code)``."""
        cmd, _, nxt, code = self.controller(self.measure(z[:8]), z[8:], ref, sample_time)
        if code:
            return np.zeros(2), z[8:], code
        return self.actuate(cmd, sample_time), nxt, 0


def run_reference(options, model, table: np.ndarray):
    """Run ``options`` in Python with the controller for ``model`` (a RobotModel):
    ``(k, states, q, u, outcome, xi)`` of the recorded rows (``xi``: the output's own
    controller states)."""
    loop = _Loop(options, model)
    options = loop.o
    n, h, substeps = options.grid()
    sampled, ts = options.sample_time is not None, h * substeps
    z = np.r_[options.start, loop.initial_controller_state(options.start, options.q0)]
    S, Q, U = np.zeros((n + 1, 8)), np.zeros(n + 1), np.zeros((n + 1, 2))
    own = slice(9 + (12 if options.extended else 0), 9 + (12 if options.extended else 0) + loop.own)
    X = np.zeros((n + 1, loop.own))
    refs = table if sampled else table[::2]
    start = time.perf_counter()
    code, rows = 0, n + 1
    for k in bar(range(n), desc="casadi backend", unit="step"):
        S[k], Q[k], X[k] = z[:8], z[8], z[own]
        t = k * h * substeps
        if sampled:
            U[k], xc_next, code = loop.sample_torque(z, table[k], ts)
            z_next = z
            for j in range(substeps if not code else 0):
                z_next, _, code = loop.rk4(z_next, t + j * h, h, (table[k],) * 4, U[k])
                if code:
                    break
            if not code:
                z_next = np.r_[z_next[:8], xc_next]
        else:
            refs4 = (table[2 * k], table[2 * k + 1], table[2 * k + 1], table[2 * k + 2])
            z_next, U[k], code = loop.rk4(z, t, h, refs4)
        error = math.hypot(z[0] - refs[k][0], z[1] - refs[k][1])
        if not code and not error <= options.error_limit:
            code = LOST_TRACK
        if not code and not np.all(np.abs(z_next) <= options.divergence_limit):
            code = DIVERGED
        if code:
            rows = k + 1
            break
        z = z_next
    else:
        S[n], Q[n], X[n] = z[:8], z[8], z[own]
        if sampled:
            U[n], _, code = loop.sample_torque(z, table[n], ts)
        else:
            u, _, _, code = loop.controller(z[:8], z[8:], table[2 * n])
            U[n] = loop.clip(u)
        if not code and not math.hypot(z[0] - refs[n][0], z[1] - refs[n][1]) <= options.error_limit:
            code = LOST_TRACK
    wall = time.perf_counter() - start
    k = np.arange(rows)
    outcome = outcome_from_rows(code, k * h * substeps, S[:rows], U[:rows], refs[:rows],
                                options.metrics_after, wall)
    keep = (k % options.record_every == 0) | (k == rows - 1)
    return k[keep], S[:rows][keep], Q[:rows][keep], U[:rows][keep], outcome, X[:rows][keep]


__all__ = ["closed_loop_function", "run_reference", "Xoshiro"]

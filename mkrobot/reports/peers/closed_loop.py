"""The closed-loop peer, as an expert CasADi user would write it: one RK4 step of plant +
controller (the controller in every stage) as an SX Function, ``mapaccum`` over the run,
CasADi's C code generation with ``cse``, gcc -O2, loaded back with ``casadi.external``.

It runs the same closed loop as ``mkrobot simulate`` (backend c, controller in every RK4
stage): same reference samples (t0 + k h/2), same initial state, gains and damping.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.build import BuildOptions, build_shared_library
from mkrobot.control.trajectories import get_trajectory
from mkrobot.model import MKModel
from mkrobot.simulation.simulate import SimulationOptions, closed_loop_function, simulate


def rk4_step(model: MKModel, law: str, h: float) -> ca.Function:
    """``(z[9], refs[24], gains[6], eps[2]) -> (z_next[9], u[2])``: one RK4 step of
    ``z = (s, q)`` with the controller in every stage; ``refs`` = ref at t, t + h/2, t + h;
    ``u`` is the torque at the step's start."""
    rate = closed_loop_function(model, law)
    z, refs = ca.SX.sym("z", 9), ca.SX.sym("refs", 24)
    gains, eps = ca.SX.sym("gains", 6), ca.SX.sym("eps", 2)

    def f(zi, ref):
        sdot, qdot, u = rate(zi[:8], zi[8], ref, gains, eps)
        return ca.vertcat(sdot, qdot), u

    k1, u0 = f(z, refs[0:8])
    k2, _ = f(z + h / 2 * k1, refs[8:16])
    k3, _ = f(z + h / 2 * k2, refs[8:16])
    k4, _ = f(z + h * k3, refs[16:24])
    z_next = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_step", [z, refs, gains, eps], [z_next, u0],
                       ["z", "refs", "gains", "eps"], ["z_next", "u"], {"cse": True})


def stage_references(options: SimulationOptions) -> np.ndarray:
    """``refs`` of every step as columns, shape (24, n): ref at t_k, t_k + h/2, t_k + h."""
    n, h, _ = options.grid()
    table = get_trajectory(options.trajectory).sample(np.arange(2 * n + 1) * (h / 2))
    return np.hstack([table[0:-1:2], table[1::2], table[2::2]]).T


@dataclass(frozen=True)
class ClosedLoopComparison:
    """The peer against mkrobot's C loop on the same run.

    ``max_state_difference`` is max |z_peer - z_mkrobot| over every step and component of
    (s, q); times are medians over ``repeats`` runs of the whole loop [s].
    """

    steps: int
    max_state_difference: float
    peer_s: float
    mkrobot_s: float
    repeats: int

    @property
    def ratio(self) -> float:
        """How many times faster mkrobot's loop is."""
        return self.peer_s / self.mkrobot_s


def build_peer(model: MKModel, options: SimulationOptions, folder: Path) -> ca.Function:
    """The generated, compiled and loaded ``mapaccum`` run of ``options``."""
    n, h, _ = options.grid()
    run = rk4_step(model, options.law, h).mapaccum("mk_peer_run", n)
    gen = ca.CodeGenerator("mk_peer_run.c")
    gen.add(run)
    gen.generate(str(folder) + "/")
    library = build_shared_library([Path(folder) / "mk_peer_run.c"], Path(folder) / "mk_peer_run.so",
                                   BuildOptions(flags=("-O2",)))
    return ca.external("mk_peer_run", str(library))


def compare(folder: Path, options: SimulationOptions | None = None, repeats: int = 5,
            model: MKModel | None = None) -> ClosedLoopComparison:
    """Build the peer, run both loops ``repeats`` times (alternating), compare the states."""
    options = options or SimulationOptions("wide_ellipse", "robust")
    if options.backend != "c" or options.sample_time is not None:
        raise ValueError("the closed-loop peer mirrors backend c with the controller in every stage")
    model = model or MKModel()
    peer = build_peer(model, options, Path(folder))
    refs = stage_references(options)
    args = [ca.DM(a) for a in (np.r_[options.start, options.q0], refs,
                               np.array(options.gains.as_tuple()), np.array(options.damping))]
    peer_times, ours_times = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        z, _ = peer(*args)
        peer_times.append(time.perf_counter() - start)
        ours = simulate(options)
        ours_times.append(ours.sim_wall_s)
    if not ours.completed:
        raise RuntimeError(f"mkrobot's loop did not complete: {ours.failure}")
    z = np.array(z).T
    mine = np.column_stack([ours.states, ours.q])[1:]
    return ClosedLoopComparison(len(z), float(np.abs(z - mine).max()),
                                statistics.median(peer_times), statistics.median(ours_times),
                                repeats)

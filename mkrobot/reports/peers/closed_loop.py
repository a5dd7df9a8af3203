"""The closed-loop peer, as an expert CasADi user would write it: one RK4 step of plant +
controller (the controller in every stage) as an SX Function, ``mapaccum`` over the run,
CasADi's C code generation with ``cse``, gcc -O2, loaded back with ``casadi.external``.

It runs the same closed loop as ``mkrobot simulate`` (backend c, controller in every RK4
stage): same reference samples (t0 + k h/2), same initial state, gains and damping.

Both are timed by the same C driver (``csrc/closed_loop_count.c``: every buffer allocated and
touched before, no Python in the timed part, CPU time of the thread, so that other jobs on a
shared machine do not count), mkrobot's loop as ``mkrobot simulate`` runs it (every row
recorded, metrics computed in C), in alternating rounds, median; and, when valgrind is
installed, both counted in instructions per RK4 step (callgrind, one whole run each, the same
driver). (Called from Python through ``casadi.external`` with DM arguments, the peer takes
about 1.7 times as long for the same instructions: the call converts and copies its 11 n
outputs and repeats the per-step gains and damping; that is not the peer's code.)
"""
from __future__ import annotations

import re
import shutil
import statistics
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.build import BuildOptions, build_executable, build_shared_library
from mkrobot.control.trajectories import get_trajectory
from mkrobot.emission.capi import SOURCES
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.model import MKModel
from mkrobot.runtime.compiled import CSRC_DIR, SIMULATION_SOURCES, generated_for
from mkrobot.runtime.loop import loop_for
from mkrobot.simulation.simulate import (SimulationOptions, closed_loop_function, loop_config,
                                         reference_table)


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
    (s, q); times are medians over the runs of the whole loop in the C driver, CPU time [s]
    (``repeats`` rounds);
    instructions per RK4 step by callgrind (None without valgrind).
    """

    steps: int
    max_state_difference: float
    peer_s: float
    mkrobot_s: float
    repeats: int
    peer_instructions: float | None = None
    mkrobot_instructions: float | None = None
    #: The peer called from Python through ``casadi.external`` with DM arguments, median CPU
    #: time of ``repeats`` calls [s] (the call's conversions and copies included).
    peer_python_s: float | None = None

    @property
    def ratio(self) -> float:
        """How many times faster mkrobot's loop is (CPU time)."""
        return self.peer_s / self.mkrobot_s

    @property
    def instruction_ratio(self) -> float | None:
        """How many times more instructions the peer executes per step."""
        if self.peer_instructions is None or self.mkrobot_instructions is None:
            return None
        return self.peer_instructions / self.mkrobot_instructions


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


def _ours(options: SimulationOptions, model: MKModel):
    """A run of mkrobot's C loop as ``mkrobot simulate`` makes it, the reference computed
    beforehand: ``(rows, CPU seconds of the call)``."""
    loop = loop_for(generated_for(model))
    config = loop_config(options, model)
    table = reference_table(options)
    chunk = lambda k0, count: table[2 * k0:2 * (k0 + count) + 1]  # noqa: E731
    start = time.thread_time()
    metrics, rows, _ = loop.run(config, chunk, options.recorded_rows())
    seconds = time.thread_time() - start
    if metrics.fail_code != 0:
        raise RuntimeError(f"mkrobot's loop did not complete: code {metrics.fail_code}")
    return rows, seconds


def compare(folder: Path, options: SimulationOptions | None = None, repeats: int = 5,
            model: MKModel | None = None, count: bool = True) -> ClosedLoopComparison:
    """Build the peer, compare its states with mkrobot's loop's, time both (:func:`cpu_times`,
    ``repeats`` rounds of 3 runs each); ``count``: also their instructions per step
    (callgrind, when installed)."""
    options = options or SimulationOptions("wide_ellipse", "robust")
    if options.backend != "c" or options.sample_time is not None:
        raise ValueError("the closed-loop peer mirrors backend c with the controller in every stage")
    model = model or MKModel()
    folder = Path(folder)
    peer = build_peer(model, options, folder)
    refs = stage_references(options)
    args = [ca.DM(a) for a in (np.r_[options.start, options.q0], refs,
                               np.array(options.effective_gains.as_tuple()), np.array(options.damping))]
    z, _ = peer(*args)
    python_s = []
    for _ in range(repeats):
        start = time.thread_time()
        peer(*args)
        python_s.append(time.thread_time() - start)
    rows, _ = _ours(options, model)
    z = np.array(z).T
    mine = np.column_stack([rows.s, rows.q])[1:]
    peer_s, mkrobot_s = cpu_times(folder, options, model, rounds=repeats)
    counts = instructions(folder, options, model) if count else (None, None)
    return ClosedLoopComparison(len(z), float(np.abs(z - mine).max()), peer_s, mkrobot_s,
                                repeats, *counts, statistics.median(python_s))


def _count(exe: Path, data: Path, symbol: str) -> int:
    out = data.with_suffix(".callgrind")
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    f"--toggle-collect={symbol}", str(exe), str(data)], capture_output=True,
                   check=True, timeout=900)
    return int(re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.MULTILINE).group(1))


def drivers(folder: Path, options: SimulationOptions, model: MKModel):
    """``((peer exe, its input), (mkrobot exe, its input))``: ``csrc/closed_loop_count.c``
    built around the peer's generated C (needs :func:`build_peer`'s source in ``folder``)
    and around mkrobot's loop, and their input files."""
    folder = Path(folder)
    n, h, _ = options.grid()
    generated = generated_for(model)
    driver = CSRC_DIR / "closed_loop_count.c"
    flags = BuildOptions(flags=("-std=c99", "-O2"), include_dirs=(generated, CSRC_DIR))
    ours = build_executable([driver, *SIMULATION_SOURCES,
                             *[generated / s for s in (*SOURCES, FUSED_SOURCE)]],
                            folder / "count_mkrobot", flags)
    theirs = build_executable([driver, folder / "mk_peer_run.c"], folder / "count_peer",
                              BuildOptions(flags=("-std=c99", "-O2", "-DMK_PEER")))
    config = loop_config(options, model)
    head = [n, h, config.divergence_limit, config.error_limit, config.metrics_after,
            config.torque_limit, *options.start, options.q0, *options.effective_gains.as_tuple(),
            *options.damping]
    ours_data, peer_data = folder / "mkrobot.bin", folder / "peer.bin"
    np.r_[np.array(head, dtype=float), reference_table(options).ravel()].tofile(ours_data)
    np.r_[np.array([n, *options.start, options.q0, *options.effective_gains.as_tuple(), *options.damping],
                   dtype=float), stage_references(options).T.ravel()].tofile(peer_data)
    return (theirs, peer_data), (ours, ours_data)


def instructions(folder: Path, options: SimulationOptions, model: MKModel
                 ) -> tuple[float | None, float | None]:
    """Instructions per RK4 step of the peer and of mkrobot's loop, one whole run of each
    under callgrind; (None, None) without valgrind. Needs :func:`build_peer`'s source in
    ``folder``."""
    if shutil.which("valgrind") is None:
        return None, None
    n = options.grid()[0]
    (theirs, peer_data), (ours, ours_data) = drivers(folder, options, model)
    return (_count(theirs, peer_data, "mk_peer_run") / n,
            _count(ours, ours_data, "mk_sim_advance") / n)


def cpu_times(folder: Path, options: SimulationOptions, model: MKModel, rounds: int = 5,
              repeats: int = 3) -> tuple[float, float]:
    """Median CPU time [s] of a whole run of the peer and of mkrobot's loop, both called from
    the same C driver with every buffer allocated and touched beforehand (no Python in the
    timed part): ``rounds`` alternating rounds of ``repeats`` runs each."""
    (theirs, peer_data), (ours, ours_data) = drivers(folder, options, model)
    times: dict[Path, list[float]] = {theirs: [], ours: []}
    for _ in range(rounds):
        for exe, data in ((theirs, peer_data), (ours, ours_data)):
            out = subprocess.run([str(exe), str(data), str(repeats)], capture_output=True,
                                 text=True, check=True, timeout=900).stdout
            times[exe] += [float(v) for v in out.split()]
    return statistics.median(times[theirs]), statistics.median(times[ours])

"""Study throughput for ``mkrobot bench``: a study of 1000 runs of 25 s at a 1 ms RK4 step (the
Monte Carlo spec's robust law on mismatched plants), with 1 worker and with 2, and the Python
time per run around the C loop. Targets: <= 40 s with 1 worker, <= 25 s with 2, <= 1 ms."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable

from codegen.build import BuildOptions, build_executable
from mkrobot.emission.capi import SOURCES
from mkrobot.emission.fused import SOURCE as FUSED_SOURCE
from mkrobot.runtime.compiled import CSRC_DIR, DEFAULT_GENERATED, SIMULATION_SOURCES

from mkrobot.studies.execute import run_row
from mkrobot.studies.run import run_study
from mkrobot.studies.spec import spec_from_toml

#: Wall-time targets [s] of the 1000-run study, by number of workers.
TARGETS = {1: 40.0, 2: 25.0}
#: Target of the Python time per run beyond the C loop [s].
OVERHEAD_TARGET = 1e-3


def throughput_spec(runs: int = 1000, t_end: float = 25.0) -> dict:
    """The bench study as TOML data: narrow ellipse, robust law, plant parameters x U(0.9, 1.1)
    and a perturbed start (the Monte Carlo spec of docs/robustness.md, one law)."""
    spread = {k: 0.1 for k in ("mc", "mo", "mk", "l", "lc", "rc", "k1", "k2")}
    return {"title": "bench: study throughput", "runs": runs, "seed": 1,
            "survival_max_error": 0.1, "survival_after": 10.0,
            "scenario": {"trajectory": "narrow_ellipse", "law": "robust", "eps": [0.01, 0.01],
                         "t_end": t_end, "step": 1e-3},
            "plant": {"relative_uniform": spread},
            "initial_state": {"additive_uniform": {"x": 0.05, "y": 0.05, "phi1": 0.2,
                                                   "phi2": 0.2, "alpha": 0.1, "eta1": 0.05,
                                                   "eta2": 0.05, "eta3": 0.02}}}


def loop_instructions(steps: int = 2000) -> dict | None:
    """Instructions per RK4 step of the C loop (callgrind; None without valgrind), with the
    controller's own dynamics as the plant and with the plant kernel (parameters as inputs).
    Deterministic, unlike the wall times on a shared machine."""
    if shutil.which("valgrind") is None:
        return None
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_executable(
            [CSRC_DIR / "bench_loop.c", *SIMULATION_SOURCES,
             *[DEFAULT_GENERATED / s for s in (*SOURCES, FUSED_SOURCE)]], Path(tmp) / "bench_loop",
            BuildOptions(flags=("-std=c99", "-O2"), include_dirs=(DEFAULT_GENERATED, CSRC_DIR)))
        for plant, name in ((0, "controller_model"), (1, "plant_kernel")):
            counts = []
            for n in (steps, 2 * steps):      # the difference removes start-up and set-up
                out = Path(tmp) / f"cg.{plant}.{n}"
                subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                                "--toggle-collect=mk_sim_advance", str(exe), str(plant), str(n)],
                               capture_output=True, check=True, timeout=600)
                counts.append(int(re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(),
                                            re.MULTILINE).group(1)))
            result[name] = (counts[1] - counts[0]) / steps
    result["per_25_s_run_plant_kernel"] = result["plant_kernel"] * 25000
    return result


def _cpu() -> float:
    """CPU seconds of this process and its reaped children (user + system)."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def python_overhead(runs: int = 200, t_end: float = 25.0) -> dict:
    """Seconds per run of a study's worker in this process, all on the wall clock of the C
    loop's own timer (``time.perf_counter``), so that each part lies inside the whole.

    The Python around the C loop comes from runs of two steps (the same spec, draws and calls;
    the Python work does not depend on the run's length): their time less their C loops'.
    The C loop and the whole run come from runs of ``t_end``, measured directly, so the C loop
    is never larger than the whole run it is part of."""
    short = spec_from_toml(throughput_spec(runs, 0.002))
    whole = spec_from_toml(throughput_spec(runs, t_end))
    run_row(short, 0), run_row(whole, 0)             # build, load, fill the caches
    start = time.perf_counter()
    loop_s = sum(run_row(short, i)["sim_wall_s"] for i in range(runs))
    overhead = (time.perf_counter() - start - loop_s) / runs
    count = max(1, runs // 10)
    start = time.perf_counter()
    whole_loop_s = sum(run_row(whole, i)["sim_wall_s"] for i in range(count))
    per_run = (time.perf_counter() - start) / count
    return {"runs": runs, "whole_s_per_run": per_run, "c_loop_s_per_run": whole_loop_s / count,
            "overhead_s_per_run": overhead, "overhead_target_s": OVERHEAD_TARGET,
            "overhead_met": overhead <= OVERHEAD_TARGET}


def study_throughput(workers: tuple[int, ...] = (1, 2), runs: int = 1000, t_end: float = 25.0,
                     progress: Callable[[str], None] = lambda _: None) -> dict:
    """Wall time of the whole study (spec to summary, no plots) with each worker count."""
    spec = spec_from_toml(throughput_spec(runs, t_end))
    result = {"runs": runs, "t_end": t_end, "step": 1e-3, "by_workers": {}}
    for n in workers:
        progress(f"bench: study of {runs} runs with {n} worker{'s' if n > 1 else ''}")
        with tempfile.TemporaryDirectory() as tmp:
            start, cpu = time.perf_counter(), _cpu()
            report = run_study(spec, Path(tmp) / "study", n, plots=False)
            wall, cpu = time.perf_counter() - start, _cpu() - cpu
        target = TARGETS.get(n) if runs == 1000 and t_end == 25.0 else None
        result["by_workers"][str(n)] = {
            "wall_s": wall, "runs_per_s": runs / wall, "cpu_s": cpu, "target_s": target,
            "met": None if target is None else wall <= target,
            "survival": report.summary["groups"][0]["survival"]}
    return result


def run(progress: Callable[[str], None] = lambda _: None, runs: int = 1000,
        t_end: float = 25.0) -> dict:
    """The study section of ``mkrobot bench``."""
    progress("bench: instructions per step of the C loop (callgrind)")
    instructions = loop_instructions()
    progress("bench: Python time per run around the C loop")
    overhead = python_overhead(min(200, runs), t_end)
    throughput = study_throughput((1, 2), runs, t_end, progress)
    return {"per_run": overhead, "throughput": throughput, "loop_instructions": instructions}


def format_lines(result: dict) -> list[str]:
    """The printed lines of the section."""
    per, thr = result["per_run"], result["throughput"]
    lines = [f"study: {thr['runs']} runs of {thr['t_end']:g} s at a {thr['step'] * 1e3:g} ms "
             "RK4 step (robust law, mismatched plants)"]
    for n, r in thr["by_workers"].items():
        target = (f" (target {r['target_s']:g} s: {'met' if r['met'] else 'MISSED'})"
                  if r["target_s"] else "")
        lines.append(f"  {n} worker{'s' if n != '1' else ''}: {r['wall_s']:.1f} s, "
                     f"{r['runs_per_s']:.1f} runs/s, {r['cpu_s']:.1f} CPU s{target}")
    lines.append(f"  per run (wall clock): C loop {per['c_loop_s_per_run'] * 1e3:.2f} ms, Python around it "
                 f"{per['overhead_s_per_run'] * 1e3:.3f} ms (target "
                 f"{per['overhead_target_s'] * 1e3:g} ms: "
                 f"{'met' if per['overhead_met'] else 'MISSED'})")
    ins = result.get("loop_instructions")
    if ins:
        lines.append(f"  C loop instructions per RK4 step: {ins['controller_model']:.0f} (plant = "
                     f"controller's model), {ins['plant_kernel']:.0f} (plant kernel); a 25 s "
                     f"run {ins['per_25_s_run_plant_kernel'] / 1e6:.0f} M")
    return lines


__all__ = ["run", "format_lines", "study_throughput", "python_overhead", "throughput_spec",
           "TARGETS"]

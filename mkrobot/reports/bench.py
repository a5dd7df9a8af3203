"""``mkrobot bench``: the generated C against its peers, measured in one run on one machine;
ratios are the figures to quote.

Sections (each adds keys to one JSON-ready dictionary; extend :data:`SECTIONS`):

* ``peers`` — decoupling, robust control step and dynamics (and the original law for
  mkrobot and CasADi), f64 and f32: CasADi's ``CodeGenerator`` (``cse``) of the plain
  derivation (``exports.reference_functions``); wrenfold and SymForce (C++, default settings)
  each from the derivation written in its own symbols (``peers.natural``) and from the plain
  derivation replayed (``peers.bridge``); the hand-written control step (``peers.hand``, the
  floor); against mkrobot's API (checks included) and its kernels; every entry checked at 100
  states before it is timed; instructions by callgrind (x86-64, gcc/g++ -O2, sin/cos
  included) and ns per call.
* ``operations`` — operation counts of the emitted kernels and of the CasADi peer.
* ``closed_loop`` — the 25 s wide-ellipse run: mkrobot's C loop (its fused kernel) against
  CasADi's ``mapaccum`` peer, same result to 1e-9, both timed by the same C driver (CPU
  time, median of 27 runs in 9 alternating rounds), and instructions per RK4 step of both
  (callgrind).
* ``python``, ``process_s`` — a CasADi Function called from Python; whole CLI processes.
* ``firmware_report``, ``sincos_m4f`` — Cortex-M4F footprint, instructions per control step
  (worst of 20, and worst of 1000 random inputs on every path: robust, original, each error),
  and instruction counts of ``codegen/sincos.py`` against newlib's sinf + cosf, under QEMU.
* ``misra`` — cppcheck's MISRA C:2012 addon and ``--enable=all`` on ``generated/``.
* ``docs`` — the numbers of ``docs/results.md`` and the figure of ``docs/mechanics.md`` that
  need the long CVODES closed loops and the instruction tables of ``docs/performance.md``,
  recomputed against the pages (``doc_checks``).
* ``broken_symmetry`` — a model without the paper's symmetry (``LateralOffsetModel``: M11 !=
  M22) through the same emission, its API and kernels against the paper's, and the control
  step's ratio against the 1.3x target (``bench_symmetry``).
* ``outputs`` — the body point on the rigid robot against the paper's axle: operations, the
  M4F control step against the 1.5x target, time per run, the rigid Monte Carlo
  (``bench_outputs``).
"""
from __future__ import annotations

import functools
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path
from typing import Callable

import numpy as np

from codegen.emit import count_operations
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.model import MKModel
from mkrobot.progress import bar
from mkrobot.reports import misra
from mkrobot.reports.peers import PRECISIONS, casadi as casadi_peer, closed_loop
from mkrobot.reports.peers import cortex_m4f, generated as ours, hand, harness, symforce, wrenfold
from mkrobot.reports.m4f import firmware_report, sincos_report, timing_rows
from mkrobot.runtime.compiled import DEFAULT_GENERATED

PEERS = ("casadi", "wrenfold", "wrenfold_replay", "symforce", "symforce_replay",
         "symforce_sympy")
#: Not a peer (no generator): the hand-written control step, the floor of the table.
FLOOR = hand.NAME
#: Optional peers: name -> module with ``available()`` (None or why not) and ``write_sources``.
OPTIONAL = {"wrenfold": wrenfold, "symforce": symforce}

Progress = Callable[[str], None]


def contender_sources(model: MKModel, folder: Path, generated: Path = DEFAULT_GENERATED,
                      symforce_sympy: bool = False):
    """Sources of every contender whose package is installed, and why the others are skipped;
    ``symforce_sympy`` adds SymForce on its sympy backend (slow to generate)."""
    reference = reference_functions(model)
    sources = [ours.write_sources(model, folder, generated),
               casadi_peer.write_sources(reference, folder), hand.write_sources(model, folder)]
    skipped = {}
    for name, module in OPTIONAL.items():
        reason = module.available()
        if reason:
            skipped[name] = reason
        else:
            sources.append(module.write_sources(reference, folder, model=model))
            sources.append(module.write_sources(reference, folder, model=model,
                                                name=module.REPLAY))
    if symforce_sympy and "symforce" not in skipped:
        sources.append(symforce.write_sources(reference, folder, name=symforce.SYMPY_NAME))
    return sources, skipped


def peers_section(model: MKModel, result: dict, progress: Progress, calls: int = 20000,
                  symforce_sympy: bool = False) -> None:
    """Build, check, time and count every contender (``result["peers"]``)."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        progress("bench: writing the peers (CasADi, wrenfold, SymForce) and building the harness")
        sources, skipped = contender_sources(model, folder, symforce_sympy=symforce_sympy)
        exe, entries = harness.build(folder, sources, DEFAULT_GENERATED)
        rows = harness.input_rows()
        rows_file = harness.write_rows(rows, folder / "rows.txt")
        progress("bench: checking every entry against the plain derivation at 100 states")
        agreements = harness.check(exe, rows_file, entries,
                                   harness.reference_outputs(reference_functions(model), rows))
        good = [a.entry.symbol for a in agreements if a.agrees]
        progress("bench: timing calls")
        ns = harness.time_per_call(exe, rows_file, good, calls)
        progress("bench: counting instructions with callgrind")
        ins = harness.callgrind_instructions(exe, rows_file, good)
        m4f = {"skipped": cortex_m4f.missing()}
        if m4f["skipped"] is None:
            progress("bench: the f32 entries on the Cortex-M4F (QEMU)")
            (folder / "m4f").mkdir()
            m4f = cortex_m4f.report(cortex_m4f.counts(sources, DEFAULT_GENERATED,
                                                      reference_functions(model), folder / "m4f"),
                                    PEERS, ours.API, ours.KERNEL, FLOOR)
    table = []
    for precision in PRECISIONS:
        for function in harness.KINDS:
            row = {"function": function, "precision": precision}
            for e in entries:
                if e.function == function and e.precision == precision:
                    row[e.contender] = {"instructions": ins.get(e.symbol), "ns": ns.get(e.symbol)}
            table.append(row)
    for row in table:
        _add_ratios(row)
    result["peers"] = {
        "skipped": skipped,
        "symforce_api": symforce.symbolic_api() if "symforce" not in skipped else None,
        "disagreeing": {a.entry.symbol: a.relative_error for a in agreements if not a.agrees},
        "relative_error": {a.entry.symbol: a.relative_error for a in agreements},
        "table": table,
        "m4f": m4f,
    }


def _add_ratios(row: dict) -> None:
    """Best peer by instructions and mkrobot's ratios to it (API and kernel)."""
    counted = {p: row[p]["instructions"] for p in PEERS if row.get(p, {}).get("instructions")}
    if not counted:
        return
    best = min(counted, key=counted.get)
    row["best_peer"] = best
    floor = row.get(FLOOR, {}).get("instructions")
    for ours_name in (ours.API, ours.KERNEL):
        mine = row.get(ours_name, {})
        if mine.get("instructions"):
            row[f"{ours_name}/best instructions"] = mine["instructions"] / counted[best]
            if floor:
                row[f"{ours_name}/floor instructions"] = mine["instructions"] / floor
        if mine.get("ns") and row[best].get("ns"):
            row[f"{ours_name}/best time"] = mine["ns"] / row[best]["ns"]


def operations_section(model: MKModel, result: dict, progress: Progress) -> None:
    """Operation counts of the emitted kernels and of CasADi's cse'd plain derivation."""
    kernels = {k.name: k.function for k in exported_kernels(model)}
    reference = reference_functions(model)
    result["operations"] = {
        **{f"mkrobot {name}": count_operations(fn) for name, fn in kernels.items()},
        **{f"casadi {name}": count_operations(casadi_peer.peer_function(reference[name]),
                                              as_emitted=False) for name in kernels},
    }


def closed_loop_section(model: MKModel, result: dict, progress: Progress) -> None:
    """The 25 s wide-ellipse run: mkrobot's C loop against the CasADi ``mapaccum`` peer."""
    progress("bench: closed loop, mkrobot's C loop against CasADi mapaccum (generated, -O2)")
    with tempfile.TemporaryDirectory() as tmp:
        c = closed_loop.compare(Path(tmp), repeats=9, model=model)
    result["closed_loop"] = {
        "steps": c.steps, "repeats": c.repeats, "max_state_difference": c.max_state_difference,
        "mkrobot_c_cpu_s": c.mkrobot_s, "casadi_mapaccum_cpu_s": c.peer_s,
        "mapaccum/mkrobot": c.ratio, "mkrobot_instructions_per_step": c.mkrobot_instructions,
        "mapaccum_instructions_per_step": c.peer_instructions,
        "mapaccum/mkrobot instructions": c.instruction_ratio,
        "casadi_mapaccum_from_python_cpu_s": c.peer_python_s,
    }


def python_section(model: MKModel, result: dict, progress: Progress, repeats: int = 2000) -> None:
    """Median ns per call of the CasADi control Function from Python with numpy arguments."""
    progress("bench: CasADi Function called from Python")
    fn = casadi_peer.peer_function(reference_functions(model)["control_robust"])
    args = (np.array([0.1, 0.2, -1, 1, 0.3, 0.2, 0.07, 0.02]), 0.3, np.zeros(8),
            np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.01]))
    times = timeit.repeat(lambda: fn(*args), number=repeats // 10, repeat=10)
    result["python"] = {"casadi_function_ns": float(np.median(times) / (repeats // 10) * 1e9)}


def process_seconds(args: list[str]) -> float:
    """Wall time [s] of a whole ``python -m mkrobot ARGS`` process (imports included)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True, check=True,
                   timeout=600)
    return time.perf_counter() - start


def process_section(model: MKModel, result: dict, progress: Progress) -> None:
    progress("bench: whole processes (mkrobot simulate, mkrobot check)")
    result["process_s"] = {
        "mkrobot simulate --trajectory wide_ellipse --law robust": process_seconds(
            ["simulate", "--trajectory", "wide_ellipse", "--law", "robust"]),
        "mkrobot check": process_seconds(["check"]),
    }


def firmware_section(model: MKModel, result: dict, progress: Progress) -> None:
    progress("bench: firmware footprint, and sincos against newlib on the Cortex-M4F (QEMU)")
    with tempfile.TemporaryDirectory() as tmp:
        result["firmware_report"] = firmware_report(Path(tmp) / "firmware")
        result["m4f_timing"] = timing_rows(result["firmware_report"])
        result["sincos_m4f"] = sincos_report(Path(tmp) / "sincos")


def misra_section(model: MKModel, result: dict, progress: Progress) -> None:
    progress("bench: cppcheck (MISRA C:2012 addon, --enable=all) on generated/")
    result["misra"] = misra.report(DEFAULT_GENERATED)


def broken_symmetry_section(model: MKModel, result: dict, progress: Progress) -> None:
    from mkrobot.reports import bench_symmetry

    result["broken_symmetry"] = bench_symmetry.run(progress)


def docs_section(model: MKModel, result: dict, progress: Progress) -> None:
    """The numbers and figure of the docs that need long runs (``doc_checks``)."""
    from mkrobot.reports import doc_checks

    result["docs"] = doc_checks.check_long_runs(progress)
    if "peers" in result:
        result["docs"]["performance_differences"] = doc_checks.performance_differences(
            result["peers"])


def study_section(model: MKModel, result: dict, progress: Progress) -> None:
    from mkrobot.reports import bench_study

    result["study"] = bench_study.run(progress)


def outputs_section(model: MKModel, result: dict, progress: Progress) -> None:
    from mkrobot.reports import bench_outputs

    result["outputs"] = bench_outputs.run(progress)


SECTIONS: tuple[Callable[[MKModel, dict, Progress], None], ...] = (
    operations_section, peers_section, broken_symmetry_section, python_section,
    closed_loop_section, process_section, study_section, outputs_section, firmware_section,
    misra_section, docs_section)


def run_bench(progress: Progress = lambda _: None, sections=SECTIONS,
              symforce_sympy: bool = False) -> dict:
    """Every measurement, as a JSON-ready dictionary; ``symforce_sympy`` adds SymForce on its
    sympy backend to the peers (about 35 s more)."""
    if symforce_sympy:
        sections = tuple(functools.partial(peers_section, symforce_sympy=True)
                         if s is peers_section else s for s in sections)
    model = MKModel()
    result: dict = {}
    for section in bar(sections, desc="bench", unit="section"):
        section(model, result, progress)
    return result


def _fmt(value, spec: str) -> str:
    return format(value, spec) if value is not None else "-"


def format_peers(peers: dict) -> list[str]:
    present = {c for row in peers["table"] for c in row if isinstance(row[c], dict)}
    contenders = [c for c in (ours.API, ours.KERNEL, *PEERS, FLOOR) if c in present]
    lines = ["instructions per call (callgrind, x86-64, -O2, sin/cos included); "
             "ratio = mkrobot / best peer; hand: the hand-written floor",
             f"{'function':<18}{'prec':<6}" + "".join(f"{c:>16}" for c in contenders)
             + f"{'best peer':>16}{'api/best':>10}{'kernel/best':>12}{'kernel/hand':>12}"]
    for row in peers["table"]:
        cells = "".join(f"{_fmt(row.get(c, {}).get('instructions'), '.0f'):>16}" for c in contenders)
        lines.append(f"{row['function']:<18}{row['precision']:<6}{cells}"
                     f"{row.get('best_peer', '-'):>16}"
                     f"{_fmt(row.get(f'{ours.API}/best instructions'), '.3f'):>10}"
                     f"{_fmt(row.get(f'{ours.KERNEL}/best instructions'), '.3f'):>12}"
                     f"{_fmt(row.get(f'{ours.KERNEL}/floor instructions'), '.3f'):>12}")
    lines += ["", "ns per call (median of 15 runs); ratio = mkrobot / best peer by instructions",
              f"{'function':<18}{'prec':<6}" + "".join(f"{c:>16}" for c in contenders)
              + f"{'api/best':>10}{'kernel/best':>12}"]
    for row in peers["table"]:
        cells = "".join(f"{_fmt(row.get(c, {}).get('ns'), '.1f'):>16}" for c in contenders)
        lines.append(f"{row['function']:<18}{row['precision']:<6}{cells}"
                     f"{_fmt(row.get(f'{ours.API}/best time'), '.3f'):>10}"
                     f"{_fmt(row.get(f'{ours.KERNEL}/best time'), '.3f'):>12}")
    if "m4f" in peers:
        lines += [""] + cortex_m4f.format_lines(peers["m4f"], contenders, ours.API, ours.KERNEL)
    lines += [f"skipped: {name}: {why}" for name, why in peers["skipped"].items()]
    lines += [f"DISAGREES with the reference (not timed): {name}: relative error {err:.3g}"
              for name, err in peers["disagreeing"].items()]
    return lines


def format_table(result: dict) -> str:
    """The printed report."""
    lines: list[str] = []
    if "peers" in result:
        lines += format_peers(result["peers"]) + [""]
    if "broken_symmetry" in result:
        from mkrobot.reports import bench_symmetry

        lines += bench_symmetry.format_lines(result["broken_symmetry"]) + [""]
    if "operations" in result:
        kinds = ("add", "mul", "div", "sqrt", "sin/cos")
        lines += [f"{'operations':<34}" + "".join(f"{k:>9}" for k in kinds)]
        lines += [f"{name:<34}" + "".join(f"{counts[k]:>9}" for k in kinds)
                  for name, counts in result["operations"].items()] + [""]
    if "closed_loop" in result:
        c = result["closed_loop"]
        lines += [f"closed loop 25 s wide ellipse, robust ({c['steps']} RK4 steps, one C driver, "
                  f"CPU time, median of {3 * c['repeats']}): mkrobot C loop "
                  f"{c['mkrobot_c_cpu_s'] * 1e3:.1f} "
                  f"ms, CasADi mapaccum {c['casadi_mapaccum_cpu_s'] * 1e3:.1f} ms, ratio "
                  f"{c['mapaccum/mkrobot']:.2f}; max state difference "
                  f"{c['max_state_difference']:.2e}"]
        if c.get("casadi_mapaccum_from_python_cpu_s"):
            lines += [f"  the peer called from Python (casadi.external, DM arguments): "
                      f"{c['casadi_mapaccum_from_python_cpu_s'] * 1e3:.1f} ms, "
                      f"{c['casadi_mapaccum_from_python_cpu_s'] / c['casadi_mapaccum_cpu_s']:.2f}"
                      " times its time from C"]
        if c.get("mkrobot_instructions_per_step"):
            lines += [f"  instructions per RK4 step (callgrind): mkrobot "
                      f"{c['mkrobot_instructions_per_step']:.0f}, mapaccum "
                      f"{c['mapaccum_instructions_per_step']:.0f}, ratio "
                      f"{c['mapaccum/mkrobot instructions']:.2f}"]
        lines += [""]
    if "python" in result:
        lines += [f"CasADi Function from Python: {result['python']['casadi_function_ns']:.0f} ns "
                  "per call"]
    lines += [f"whole process, {k}: {v:.2f} s" for k, v in result.get("process_s", {}).items()]
    if "misra" in result:
        lines += ["", *misra.format_report(result["misra"])]
    if result.get("sincos_m4f"):
        lines += ["", "sincos on the Cortex-M4F (QEMU, instructions per call, worst of the "
                      "arguments):", result["sincos_m4f"].rstrip()]
    if result.get("study"):
        from mkrobot.reports import bench_study

        lines += [""] + bench_study.format_lines(result["study"])
    if result.get("outputs"):
        from mkrobot.reports import bench_outputs

        lines += [""] + bench_outputs.format_lines(result["outputs"])
    if result.get("firmware_report"):
        lines += ["", "firmware (Cortex-M4F):", result["firmware_report"].rstrip()]
    if result.get("docs"):
        from mkrobot.reports import doc_checks

        lines += [""] + doc_checks.format_lines(result["docs"])
    return "\n".join(lines)

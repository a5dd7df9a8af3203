"""``mkrobot bench``: the generated controller against CasADi's own code generation (the peer),
measured in one run on one machine; ratios are the figures to quote.

The peer is the plain derivation (``exports.reference_functions``: ``decoupling`` +
``control``) as one CasADi Function with ``cse`` on, written by CasADi's ``CodeGenerator``
with default options (``casadi_real`` float for the f32 peer).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import timeit
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from codegen.build import BuildOptions, build_executable
from codegen.emit import count_operations
from mkrobot.emission.capi import SOURCES
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.model import MKModel
from mkrobot.runtime.compiled import CSRC_DIR, DEFAULT_GENERATED, PACKAGE_DIR
from mkrobot.simulation.simulate import SimulationOptions, simulate

HARNESS = CSRC_DIR / "bench_harness.c"
TIMED = ("mk_control_f64", "mk_control_f64_original", "mk_control_f32", "mk_decoupling_f64",
         "mk_dynamics_f64", "peer_control_robust_f64", "peer_control_original_f64",
         "peer_control_robust_f32")
FIRMWARE = PACKAGE_DIR.parent / "examples" / "firmware"


def peer_functions(model: MKModel) -> dict[str, ca.Function]:
    """The peer's Functions: the plain derivation with CasADi's cse, by law."""
    fns = reference_functions(model)
    peers = {}
    for law in ("robust", "original"):
        fn = fns[f"control_{law}"]
        args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        peers[law] = ca.Function(f"peer_control_{law}", args, fn(*args),
                                 fn.name_in(), fn.name_out(), {"cse": True})
    return peers


def write_peer_sources(model: MKModel, folder: Path) -> list[Path]:
    """CasADi-generated C of the peer, f64 (both laws) and f32 (robust)."""
    peers = peer_functions(model)
    paths = []
    for precision, laws, options in (("f64", ("robust", "original"), {}),
                                     ("f32", ("robust",), {"casadi_real": "float"})):
        gen = ca.CodeGenerator(f"peer_{precision}.c", options)
        for law in laws:
            fn = peers[law]
            args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
            gen.add(ca.Function(f"peer_control_{law}_{precision}", args, fn(*args),
                                {"cse": True}))
        gen.generate(str(folder) + "/")
        paths.append(folder / f"peer_{precision}.c")
    return paths


def build_harness(folder: Path, model: MKModel, generated: Path = DEFAULT_GENERATED) -> Path:
    """The timing/counting harness linked with generated/ and the peer, at -O2."""
    sources = [HARNESS, *[generated / s for s in SOURCES], *write_peer_sources(model, folder)]
    return build_executable(sources, folder / "bench_harness",
                            BuildOptions(flags=("-std=c99", "-O2", "-g"),
                                         include_dirs=(generated,)))


def time_per_call(harness: Path, calls: int = 20000) -> dict[str, float]:
    """Median ns per call of each harness entry."""
    out = subprocess.run([str(harness), "time", str(calls)], capture_output=True, text=True,
                         check=True, timeout=600).stdout
    return {name: float(value) for name, value in (line.split() for line in out.splitlines())}


def callgrind_instructions(harness: Path, name: str, calls: int = 2000) -> float | None:
    """Instructions executed per call inside ``name`` (inclusive), by callgrind; None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    function = "mk_control_f64" if name == "mk_control_f64_original" else name
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        f"--toggle-collect={function}", str(harness), "count", name, str(calls)],
                       capture_output=True, text=True, check=True, timeout=600)
        match = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.MULTILINE)
    return int(match.group(1)) / calls if match else None


def python_call_time(model: MKModel, repeats: int = 2000) -> float:
    """Median ns per call of the peer's CasADi Function from Python with numpy arguments."""
    fn = peer_functions(model)["robust"]
    args = (np.array([0.1, 0.2, -1, 1, 0.3, 0.2, 0.07, 0.02]), 0.3, np.zeros(8),
            np.array([7.0, 20, 20, 7, 20, 20]), np.array([0.01, 0.01]))
    times = timeit.repeat(lambda: fn(*args), number=repeats // 10, repeat=10)
    return float(np.median(times) / (repeats // 10) * 1e9)


def firmware_report(build: Path) -> str | None:
    """``make -C examples/firmware report`` output, when the ARM toolchain and QEMU exist."""
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        return None
    proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", "report"],
                          capture_output=True, text=True, timeout=600)
    return proc.stdout if proc.returncode == 0 else f"make report failed: {proc.stderr.strip()}"


def process_seconds(args: list[str]) -> float:
    """Wall time [s] of a whole ``python -m mkrobot ARGS`` process (imports included)."""
    import sys
    import time

    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mkrobot", *args], capture_output=True, check=True,
                   timeout=600)
    return time.perf_counter() - start


def run_bench(progress: Callable[[str], None] = lambda _: None) -> dict:
    """Every measurement, as a JSON-ready dictionary."""
    model = MKModel()
    result: dict = {}
    kernels = {k.name: k.function for k in exported_kernels(model)}
    peers = peer_functions(model)
    result["operations"] = {
        **{f"mk_{name}": count_operations(fn) for name, fn in kernels.items()},
        **{f"peer_control_{law}": count_operations(fn, as_emitted=False)
           for law, fn in peers.items()},
    }
    with tempfile.TemporaryDirectory() as tmp:
        progress("bench: building the harness (generated/ and the CasADi peer)")
        harness = build_harness(Path(tmp), model)
        progress("bench: timing calls")
        result["ns_per_call"] = time_per_call(harness)
        progress("bench: counting instructions with callgrind")
        result["instructions_per_call"] = {name: callgrind_instructions(harness, name)
                                           for name in TIMED}
        progress("bench: firmware footprint (make -C examples/firmware report)")
        result["firmware_report"] = firmware_report(Path(tmp) / "firmware")
    progress("bench: CasADi Function called from Python")
    result["ns_per_call"]["casadi_function_from_python"] = python_call_time(model)
    progress("bench: closed loop, 25 s, backend c and backend casadi")
    runs = {}
    for backend in ("c", "casadi"):
        r = simulate(SimulationOptions("wide_ellipse", "robust", backend=backend))
        runs[backend] = {"sim_wall_s": r.sim_wall_s, "final_error": float(r.error[-1])}
    result["closed_loop"] = runs
    progress("bench: whole processes (mkrobot simulate, mkrobot check)")
    result["process_s"] = {
        "mkrobot simulate --trajectory wide_ellipse --law robust": process_seconds(
            ["simulate", "--trajectory", "wide_ellipse", "--law", "robust"]),
        "mkrobot check": process_seconds(["check"]),
    }
    result["ratios"] = _ratios(result)
    from mkrobot.reports import bench_study

    result["study"] = bench_study.run(progress)
    return result


def _ratios(result: dict) -> dict:
    ins, ns = result["instructions_per_call"], result["ns_per_call"]
    ratios = {}
    for ours, peer in (("mk_control_f64", "peer_control_robust_f64"),
                       ("mk_control_f64_original", "peer_control_original_f64"),
                       ("mk_control_f32", "peer_control_robust_f32")):
        if ins.get(ours) and ins.get(peer):
            ratios[f"instructions {ours} / {peer}"] = ins[ours] / ins[peer]
        ratios[f"time {ours} / {peer}"] = ns[ours] / ns[peer]
    ratios["time casadi_function_from_python / mk_control_f64"] = (
        ns["casadi_function_from_python"] / ns["mk_control_f64"])
    loop = result["closed_loop"]
    ratios["closed loop sim_wall_s casadi / c"] = loop["casadi"]["sim_wall_s"] / loop["c"]["sim_wall_s"]
    return ratios


def format_table(result: dict) -> str:
    """The printed report."""
    lines = [f"{'function':<30}{'ns/call':>10}{'instructions':>14}"]
    for name in (*TIMED, "casadi_function_from_python"):
        ins = result["instructions_per_call"].get(name)
        lines.append(f"{name:<30}{result['ns_per_call'][name]:>10.1f}"
                     f"{(f'{ins:.0f}' if ins else '-'):>14}")
    lines += ["", f"{'operations':<30}" + "".join(f"{k:>9}" for k in
                                                  ("add", "mul", "div", "sqrt", "sin/cos"))]
    for name, counts in result["operations"].items():
        lines.append(f"{name:<30}" + "".join(f"{counts[k]:>9}" for k in
                                             ("add", "mul", "div", "sqrt", "sin/cos")))
    loop = result["closed_loop"]
    lines += ["", f"closed loop 25 s: backend c {loop['c']['sim_wall_s'] * 1e3:.1f} ms, "
                  f"backend casadi {loop['casadi']['sim_wall_s']:.2f} s"]
    lines += [f"whole process, {k}: {v:.2f} s" for k, v in result["process_s"].items()]
    lines += ["", "ratios:"]
    lines += [f"  {k}: {v:.3f}" for k, v in result["ratios"].items()]
    if result.get("study"):
        from mkrobot.reports import bench_study

        lines += [""] + bench_study.format_lines(result["study"])
    if result.get("firmware_report"):
        lines += ["", "firmware (Cortex-M4F):", result["firmware_report"].rstrip()]
    return "\n".join(lines)

"""Build the benchmark harness from the contenders' sources; evaluate, time and count entries.

Every contender is checked against the plain derivation at the same input rows before it is
timed: an entry whose outputs disagree is reported, never timed.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.build import BuildOptions, build_executable, compile_object
from mkrobot.emission.capi import SOURCES
from mkrobot.reports.peers import Entry, Sources
from mkrobot.runtime.compiled import CSRC_DIR

HARNESS = CSRC_DIR / "bench_harness.c"
KINDS = ("decoupling", "control_original", "control_robust", "dynamics")
#: Relative agreement with the reference required of an entry, per precision: the largest
#: error of each output over the rows, over that output's largest magnitude.
TOLERANCE = {"f64": 1e-9, "f32": 1e-3}
ROW_WIDTH = 27  # s[8] q ref[8] gains[6] eps[2] u[2]


def input_rows(n: int = 100, seed: int = 14) -> np.ndarray:
    """``n`` rows ``s, q, ref, gains, eps, u`` (27 numbers) drawn like the tests' states,
    with ``|eta1 + eta2 + eta3| >= 0.05`` so the original law is well defined."""
    rng = np.random.default_rng(seed)
    gains = np.array([7.0, 20, 20, 7, 20, 20])
    rows = []
    while len(rows) < n:
        s = np.r_[rng.uniform(-5, 5, 4), rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5, 3)]
        if abs(s[5:8].sum()) < 0.05:
            continue
        rows.append(np.r_[s, rng.uniform(-5, 5), rng.uniform(-1, 1, 8),
                          gains * rng.uniform(0.5, 1.5, 6), rng.uniform(1e-3, 0.1, 2),
                          rng.uniform(-2, 2, 2)])
    return np.array(rows)


def arguments(row: np.ndarray, function: str) -> list[np.ndarray]:
    """The reference Function's arguments of ``function`` from one input row."""
    s, q, ref, gains, eps, u = row[:8], row[8], row[9:17], row[17:23], row[23:25], row[25:27]
    return {"decoupling": [s, q], "control_original": [s, q, ref, gains],
            "control_robust": [s, q, ref, gains, eps], "dynamics": [s, u]}[function]


def reference_outputs(reference: dict[str, ca.Function], rows: np.ndarray) -> dict[str, np.ndarray]:
    """The plain derivation's outputs (all outputs concatenated) at each row, per function."""
    return {function: np.array([np.concatenate([np.ravel(np.array(o)) for o in
                                                reference[function].call(arguments(r, function))])
                                for r in rows])
            for function in KINDS}


def write_rows(rows: np.ndarray, path: Path) -> Path:
    """The harness's input file."""
    lines = [str(len(rows))] + [" ".join(f"{v:.17g}" for v in row) for row in rows]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def _entries_source(entries: list[Entry]) -> str:
    lines = ['#include "bench_harness.h"', ""]
    lines += [f"void {e.symbol}(const void *const *in, void *const *out);" for e in entries]
    lines += ["", "const struct bench_entry BENCH_ENTRIES[] = {"]
    lines += [f'  {{"{e.symbol}", {KINDS.index(e.function)}, {int(e.precision == "f32")}, '
              f"{e.symbol}}}," for e in entries]
    lines += ["};", f"const int BENCH_N_ENTRIES = {len(entries)};", ""]
    return "\n".join(lines)


C_FLAGS = ("-std=c99", "-O2", "-g")
CXX_FLAGS = ("-std=c++17", "-O2", "-g")


def build(folder: Path, contenders: list[Sources], generated: Path) -> tuple[Path, list[Entry]]:
    """Compile the harness, ``generated``'s API and every contender (gcc/g++ -O2) into one
    executable; returns it and the entries it holds."""
    folder = Path(folder)
    entries = [e for c in contenders for e in c.entries]
    table = folder / "bench_entries.c"
    table.write_text(_entries_source(entries))
    objects = []
    common = (f"-I{CSRC_DIR}", f"-I{generated}")
    jobs = [(src, "gcc", C_FLAGS, ()) for src in (HARNESS, table, *[Path(generated) / s for s in SOURCES])]
    for c in contenders:
        dirs = tuple(f"-I{d}" for d in c.include_dirs)
        jobs += [(src, "gcc", C_FLAGS, dirs) for src in c.c]
        jobs += [(src, "g++", CXX_FLAGS, dirs) for src in c.cxx]
    for k, (src, compiler, flags, dirs) in enumerate(jobs):
        objects.append(compile_object(src, folder / f"{k:02d}_{Path(src).stem}.o",
                                      [*flags, *common, *dirs], compiler))
    linker = "g++" if any(c.cxx for c in contenders) else "gcc"
    exe = build_executable(objects, folder / "bench_harness",
                           BuildOptions(compiler=linker, flags=("-O2",)))
    return exe, entries


@dataclass(frozen=True)
class Agreement:
    """How far an entry's outputs are from the reference (worst output, relative)."""

    entry: Entry
    relative_error: float

    @property
    def agrees(self) -> bool:
        return bool(self.relative_error <= TOLERANCE[self.entry.precision])


def evaluate(harness: Path, rows_file: Path) -> dict[str, np.ndarray]:
    """Every entry's outputs at every row, by symbol."""
    out = subprocess.run([str(harness), "eval", str(rows_file)], capture_output=True,
                         text=True, check=True, timeout=600).stdout
    values: dict[str, list] = {}
    for line in out.splitlines():
        name, _, *numbers = line.split()
        values.setdefault(name, []).append([float(v) for v in numbers])
    return {k: np.array(v) for k, v in values.items()}


def check(harness: Path, rows_file: Path, entries: list[Entry],
          expected: dict[str, np.ndarray]) -> list[Agreement]:
    """Each entry against ``expected`` (per function): worst |got - want| of each output
    column over the rows, divided by that column's largest |want|."""
    got = evaluate(harness, rows_file)
    result = []
    for e in entries:
        want = expected[e.function]
        have = got.get(e.symbol)
        if have is None or have.shape != want.shape or not np.all(np.isfinite(have)):
            result.append(Agreement(e, float("inf")))
            continue
        scale = np.maximum(np.abs(want).max(axis=0), np.finfo(float).tiny)
        result.append(Agreement(e, float((np.abs(have - want).max(axis=0) / scale).max())))
    return result


def time_per_call(harness: Path, rows_file: Path, names: list[str], calls: int = 20000) -> dict[str, float]:
    """Median ns per call of each named entry (one harness run, entries one after another)."""
    if not names:
        return {}
    out = subprocess.run([str(harness), "time", str(rows_file), str(calls), *names],
                         capture_output=True, text=True, check=True, timeout=600).stdout
    return {name: float(value) for name, value in (line.split() for line in out.splitlines())}


_INCLUSIVE = re.compile(r"^\s*([\d,]+)\s.*?[:\s](bench_\w+)(?:\s|$)", re.MULTILINE)


def callgrind_instructions(harness: Path, rows_file: Path, names: list[str],
                           calls: int = 1000) -> dict[str, float | None]:
    """Instructions per call of each named entry, inclusive of what it calls (sin, cos, ...),
    by one callgrind run and ``callgrind_annotate --inclusive=yes``; None without valgrind.

    Symbols are bound at load (``LD_BIND_NOW``), so no entry pays the dynamic linker.
    """
    if not names or shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return {name: None for name in names}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        str(harness), "count", str(rows_file), str(calls), *names],
                       capture_output=True, text=True, check=True, timeout=600,
                       env={**os.environ, "LD_BIND_NOW": "1"})
        text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100",
                               str(out)], capture_output=True, text=True, check=True,
                              timeout=600).stdout
    totals = {name: int(count.replace(",", "")) for count, name in _INCLUSIVE.findall(text)}
    return {name: (totals[name] / calls if name in totals else None) for name in names}

"""The peers' float code where float code runs: every f32 entry of ``mkrobot bench`` (the same
generated sources as on the host) built for the Cortex-M4F (arm-none-eabi-gcc/g++ -O2,
hard-float single-precision FPU, newlib's libm for the peers' ``sinf``/``cosf``) and run
under QEMU (mps2-an386), each call between marker functions, its instructions counted from
QEMU's per-instruction trace (``-singlestep -d exec``). Each entry's outputs are checked on
the target against the plain derivation (in double on the host, at the same float inputs)
before its count is reported.
"""
from __future__ import annotations

import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mkrobot.reports.m4f import CPU, FIRMWARE, QEMU, count_between, toolchain_missing
from mkrobot.reports.peers import Entry, Sources
from mkrobot.reports.peers.harness import KINDS, TOLERANCE, input_rows, reference_outputs

#: Input rows per entry (the worst and the mean over them are reported).
ROWS = 10
ARM_GXX = "arm-none-eabi-g++"


def missing() -> str | None:
    """Why the M4F table is skipped, or None: the ARM toolchain, QEMU, and newlib's C++
    library (Debian: libstdc++-arm-none-eabi-newlib), tried by compiling ``<cmath>``."""
    import shutil

    reason = toolchain_missing() or (None if shutil.which(ARM_GXX) else f"{ARM_GXX} not installed")
    if reason:
        return reason
    proc = subprocess.run([ARM_GXX, *CPU, "-x", "c++", "-fsyntax-only", "-"],
                          input="#include <cmath>\n", capture_output=True, text=True, timeout=120)
    return None if proc.returncode == 0 else ("the C++ library for arm-none-eabi is missing "
                                              "(apt-get install libstdc++-arm-none-eabi-newlib)")


@dataclass(frozen=True)
class M4FCount:
    """One entry on the M4F: instructions per call (worst and mean over the rows) and its
    worst relative error against the reference (per output, over its largest magnitude)."""

    entry: Entry
    worst: int
    mean: float
    relative_error: float

    @property
    def agrees(self) -> bool:
        return bool(self.relative_error <= TOLERANCE["f32"])


def _floats(values) -> str:
    return ", ".join(f"{float(np.float32(v))!r}f" for v in np.ravel(values))


def driver_source(entries: list[Entry], rows: np.ndarray, expected: dict[str, np.ndarray],
                  sizes: dict[str, tuple[list[int], list[int]]]) -> str:
    """The M4F program: every entry at every row, between ``mk_marker_begin`` and
    ``mk_marker_end``, then ``NAME worst-relative-error`` per entry on semihosting stdout."""
    lines = ["/* mkrobot bench: the f32 entries on the Cortex-M4F (generated). */",
             "#include <stdio.h>", "#include <string.h>", "",
             "void mk_marker_begin(void);", "void mk_marker_end(void);",
             '__attribute__((noinline)) void mk_marker_begin(void) { __asm__ volatile("" ::: "memory"); }',
             '__attribute__((noinline)) void mk_marker_end(void) { __asm__ volatile("" ::: "memory"); }',
             "typedef void (*entry_fn)(const void *const *in, void *const *out);"]
    lines += [f"void {e.symbol}(const void *const *in, void *const *out);" for e in entries]
    lines += [f"static const float ROWS[{len(rows)}][{rows.shape[1]}] = {{"]
    lines += [f"  {{{_floats(r)}}}," for r in rows] + ["};"]
    for function, (ins, outs) in sizes.items():
        want = expected[function]
        scale = np.maximum(np.abs(want).max(axis=0), np.finfo(float).tiny)
        lines += [f"static const float WANT_{function}[{len(rows)}][8] = {{"]
        lines += [f"  {{{_floats(np.r_[w, np.zeros(8 - len(w))])}}}," for w in want] + ["};"]
        lines += [f"static const float SCALE_{function}[{want.shape[1]}] = {{{_floats(scale)}}};"]
    lines += ["static float in_buf[6][8] __attribute__((aligned(16)));",
              "static float out_buf[3][8] __attribute__((aligned(16)));",
              "static const int OFFSET[6] = {0, 8, 9, 17, 23, 25};",   # s q ref gains eps u
              "static const int SIZE[6] = {8, 1, 8, 6, 2, 2};",
              "", "static float run(entry_fn fn, const int *args, int n_args, const int *outs, "
              "int n_outs, const float (*want)[8], const float *scale)",
              "{", "  const void *in[6];", "  void *out[3];", "  float worst = 0.0f;",
              "  int r, i, j, k;",
              f"  for (r = 0; r < {len(rows)}; ++r) {{",
              "    for (i = 0; i < n_args; ++i) {",
              "      memcpy(in_buf[i], &ROWS[r][OFFSET[args[i]]], sizeof(float) * (unsigned)SIZE[args[i]]);",
              "      in[i] = in_buf[i];", "    }",
              "    for (j = 0; j < n_outs; ++j) {", "      out[j] = out_buf[j];", "    }",
              "    mk_marker_begin();", "    fn(in, out);", "    mk_marker_end();",
              "    k = 0;", "    for (j = 0; j < n_outs; ++j) {",
              "      for (i = 0; i < outs[j]; ++i, ++k) {",
              "        float e = (out_buf[j][i] - want[r][k]) / scale[k];",
              "        e = e < 0.0f ? -e : e;",
              "        if (!(e <= worst)) {", "          worst = e;", "        }",
              "      }", "    }", "  }", "  return worst;", "}", ""]
    arg_index = {"decoupling": [0, 1], "control_original": [0, 1, 2, 3],
                 "control_robust": [0, 1, 2, 3, 4], "dynamics": [0, 5]}
    lines += ["int main(void)", "{"]
    for function, (ins, outs) in sizes.items():
        lines += [f"  static const int ARGS_{function}[] = {{{', '.join(map(str, arg_index[function]))}}};",
                  f"  static const int OUTS_{function}[] = {{{', '.join(map(str, outs))}}};"]
    for e in entries:
        f = e.function
        lines.append(f'  printf("{e.symbol} %.9g\\n", (double)run({e.symbol}, ARGS_{f}, '
                     f"{len(arg_index[f])}, OUTS_{f}, {len(sizes[f][1])}, WANT_{f}, SCALE_{f}));")
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines)


def _compile(source: Path, output: Path, include_dirs, cxx: bool) -> Path:
    flags = ([ARM_GXX, "-std=c++17", "-fno-exceptions", "-fno-rtti"] if cxx
             else ["arm-none-eabi-gcc", "-std=c99"])
    subprocess.run([*flags, *CPU, "-O2", "-ffunction-sections", "-fdata-sections",
                    *[f"-I{d}" for d in include_dirs], "-c", str(source), "-o", str(output)],
                   check=True, capture_output=True, text=True, timeout=900)
    return output


def counts(sources: list[Sources], generated: Path, reference, folder: Path | None = None,
           n_rows: int = ROWS) -> list[M4FCount]:
    """Build every f32 entry of ``sources`` for the M4F, run it under QEMU, count and check."""
    from mkrobot.emission.capi import SOURCES
    from mkrobot.runtime.compiled import CSRC_DIR

    with tempfile.TemporaryDirectory() as tmp:
        build = Path(folder or tmp)
        entries = [e for s in sources for e in s.entries if e.precision == "f32"]
        rows = input_rows(n_rows, seed=22).astype(np.float32).astype(np.float64)
        expected = reference_outputs(reference, rows)
        used = sorted({e.function for e in entries}, key=KINDS.index)
        sizes = {f: ([reference[f].nnz_in(i) for i in range(reference[f].n_in())],
                     [reference[f].nnz_out(i) for i in range(reference[f].n_out())]) for f in used}
        driver = build / "m4f_driver.c"
        driver.write_text(driver_source(entries, rows, expected, sizes))
        common = [Path(generated), CSRC_DIR]
        objects = [_compile(driver, build / "driver.o", common, False),
                   _compile(FIRMWARE / "startup.c", build / "startup.o", common, False)]
        objects += [_compile(Path(generated) / name, build / f"gen_{k}.o", common, False)
                    for k, name in enumerate(SOURCES)]
        for k, s in enumerate(sources):
            dirs = [*common, *s.include_dirs]
            objects += [_compile(c, build / f"c{k}_{c.stem}.o", dirs, False) for c in s.c]
            objects += [_compile(c, build / f"x{k}_{c.stem}.o", dirs, True) for c in s.cxx]
        elf = build / "peers.elf"
        subprocess.run([ARM_GXX, *CPU, "-T", str(FIRMWARE / "mps2_an386.ld"), "--specs=nano.specs",
                        "--specs=rdimon.specs", "-u", "_printf_float", "-Wl,--gc-sections", *map(str, objects), "-o",
                        str(elf), "-lm"], check=True, capture_output=True, text=True, timeout=900)
        log = build / "exec.log"
        proc = subprocess.run(["timeout", "600", *QEMU, "-singlestep", "-d", "exec,nochain", "-D",
                               str(log), "-kernel", str(elf)], capture_output=True, text=True,
                              timeout=900)
        if proc.returncode != 0:
            raise RuntimeError(f"the M4F peers program failed: {proc.stdout[-500:]}{proc.stderr[-500:]}")
        symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True,
                                 check=True).stdout
        addresses = {name: address for address, _, name in
                     (line.split() for line in symbols.splitlines() if len(line.split()) == 3)}
        calls = count_between(log.read_text(), addresses, "mk_marker_begin", "mk_marker_end")
        log.unlink()
    errors = dict(line.split() for line in proc.stdout.splitlines() if line.startswith("bench_"))
    if len(calls) != len(entries) * n_rows:
        raise RuntimeError(f"M4F trace: {len(calls)} calls, expected {len(entries) * n_rows}")
    result = []
    for k, e in enumerate(entries):
        mine = calls[k * n_rows:(k + 1) * n_rows]
        result.append(M4FCount(e, max(mine), sum(mine) / len(mine), float(errors[e.symbol])))
    return result


def report(results: list[M4FCount], peers, api: str, kernel: str, floor: str) -> dict:
    """JSON-ready rows per function: every contender's worst and mean, the best of ``peers``
    by worst count, and the ratios of ``api`` and ``kernel`` to it and of ``kernel`` to the
    ``floor``; disagreeing entries are listed and left out."""
    rows = []
    for function in KINDS:
        mine = [r for r in results if r.entry.function == function and r.agrees]
        if not mine:
            continue
        row = {"function": function, "precision": "f32",
               **{r.entry.contender: {"worst": r.worst, "mean": r.mean} for r in mine}}
        counted = {p: row[p]["worst"] for p in peers if p in row}
        if counted:
            best = min(counted, key=counted.get)
            row["best_peer"] = best
            for name in (api, kernel):
                if name in row:
                    row[f"{name}/best"] = row[name]["worst"] / counted[best]
        if floor in row and kernel in row:
            row[f"{kernel}/floor"] = row[kernel]["worst"] / row[floor]["worst"]
        rows.append(row)
    return {"rows": ROWS, "table": rows,
            "disagreeing": {r.entry.symbol: r.relative_error for r in results if not r.agrees}}


def format_lines(m4f: dict, contenders, api: str, kernel: str) -> list[str]:
    """The printed M4F table (or why it was skipped)."""
    if "table" not in m4f:
        return [f"Cortex-M4F table skipped: {m4f.get('skipped')}"]
    present = [c for c in contenders if any(c in row for row in m4f["table"])]
    lines = [f"Cortex-M4F (QEMU mps2-an386, arm-none-eabi -O2, newlib), f32, instructions per "
             f"call, worst of {m4f['rows']} inputs; ratio = mkrobot / best peer",
             f"{'function':<18}" + "".join(f"{c:>16}" for c in present)
             + f"{'best peer':>16}{'api/best':>10}{'kernel/best':>12}{'kernel/hand':>12}"]
    for row in m4f["table"]:
        cells = "".join(f"{row[c]['worst'] if c in row else '-':>16}" for c in present)
        ratios = [row.get(f"{api}/best"), row.get(f"{kernel}/best"), row.get(f"{kernel}/floor")]
        lines.append(f"{row['function']:<18}{cells}{row.get('best_peer', '-'):>16}"
                     + "".join(f"{('-' if r is None else format(r, '.3f')):>{w}}"
                               for r, w in zip(ratios, (10, 12, 12))))
    lines += [f"DISAGREES on the M4F (not counted): {name}: relative error {err:.3g}"
              for name, err in m4f["disagreeing"].items()]
    return lines


__all__ = ["M4FCount", "ROWS", "counts", "driver_source", "format_lines", "missing", "report"]

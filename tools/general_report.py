"""Counts of the emitted kernels (``exports.exported_kernels``: the general path of
``mkrobot.emission.general``) for the paper's model and a model whose symmetry is broken
(``mkrobot.model.lateral.LateralOffsetModel``), and what each of the path's passes buys.

    XDG_CACHE_HOME=... .venv/bin/python tools/general_report.py [--json F] [--ablation]

Prints operation counts (``codegen.emit.count_operations``), callgrind instructions per call
of each kernel alone (gcc -O2, x86-64; inclusive of sin/cos) and of the C API in the harness of
``mkrobot bench`` (``reports/bench_symmetry.py``), and the largest error against
``exports.reference_functions`` evaluated in long double at 1000 states.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from codegen.build import BuildOptions, build_executable  # noqa: E402
from codegen.emit import count_operations, emit_function  # noqa: E402
from codegen.interpret import evaluate  # noqa: E402
from codegen.options import EmitOptions  # noqa: E402
from mkrobot.emission.exports import KERNEL_NAMES, exported_kernels, reference_functions  # noqa: E402
from codegen.passes.simplify import SimplifyOptions  # noqa: E402
from mkrobot.emission.general import GeneralOptions  # noqa: E402
from mkrobot.model import MKModel  # noqa: E402
from mkrobot.model.lateral import LateralOffsetModel  # noqa: E402
from tests.test_emission_general import sample_arguments  # noqa: E402

#: argument lists of the kernels: (inputs, outputs) as C array names of the driver
_SIGNATURE = {
    "decoupling": (("S[i]", "&Q[i]"), ("out_a", "out_b", "out_c")),
    "control_original": (("S[i]", "&Q[i]", "REF[i]", "GAINS"), ("out_a", "out_b", "out_c")),
    "control_robust": (("S[i]", "&Q[i]", "REF[i]", "GAINS", "EPS"), ("out_a", "out_b", "out_c")),
    "dynamics": (("S[i]", "U[i]"), ("out_a",)),
}

_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#define N 64
typedef %(T)s real;
%(prototypes)s
static real S[N][8], Q[N], REF[N][8], U[N][2];
static const real GAINS[6] = {7, 20, 20, 7, 20, 20}, EPS[2] = {0.01, 0.01};
static volatile double sink;
int main(int argc, char **argv)
{
  unsigned long long x = 42u;
  int i, j, k, calls;
  real out_a[8], out_b[8], out_c[8];
  for (i = 0; i < N; ++i) {
    for (j = 0; j < 8; ++j) {
      x = x * 6364136223846793005ull + 1442695040888963407ull;
      S[i][j] = (real)(((double)(x >> 11) / 9007199254740992.0 - 0.5) * 2.0);
      REF[i][j] = S[i][j] * (real)0.5;
    }
    S[i][5] = (real)0.2 + (real)0.1 * S[i][5];
    Q[i] = S[i][0];
    U[i][0] = (real)0.1 * S[i][1];
    U[i][1] = (real)-0.2 * S[i][2];
  }
  if (argc != 3) return 2;
  calls = atoi(argv[2]);
%(dispatch)s
  fprintf(stderr, "unknown function %%s\n", argv[1]);
  return 2;
}
"""


def _driver(names: list[tuple[str, str]], precision: str) -> str:
    T = "double" if precision == "f64" else "float"
    protos, dispatch = [], []
    for symbol, kernel in names:
        ins, outs = _SIGNATURE[kernel]
        params = [f"const {T} *" for _ in ins] + [f"{T} *" for _ in outs]
        protos.append(f"void {symbol}({', '.join(params)});")
        call = f"{symbol}({', '.join(ins + outs)})"
        dispatch.append(f'  if (strcmp(argv[1], "{symbol}") == 0) {{\n'
                        f"    for (k = 0; k < calls; ++k) {{ i = k % N; {call}; "
                        f"sink += (double)out_a[0]; }}\n    return 0;\n  }}")
    return _DRIVER % {"T": T, "prototypes": "\n".join(protos), "dispatch": "\n".join(dispatch)}


def callgrind(executable: Path, symbol: str, calls: int = 2000) -> float | None:
    """Instructions per call inside ``symbol`` (inclusive), or None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        f"--toggle-collect={symbol}", str(executable), symbol, str(calls)],
                       capture_output=True, text=True, check=True, timeout=600)
        match = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.MULTILINE)
    return int(match.group(1)) / calls if match else None


def instructions(kernel_sets: dict[str, dict], folder: Path) -> dict[str, dict[str, dict]]:
    """Callgrind instructions per call of every kernel of every set, f64 and f32."""
    result: dict = {}
    for precision in ("f64", "f32"):
        names, sources = [], ["#include <math.h>\n"]
        for tag, kernels in kernel_sets.items():
            for name, fn in kernels.items():
                symbol = f"{tag}_{name}_{precision}"
                names.append((symbol, name))
                sources.append(emit_function(fn, symbol, EmitOptions(precision, static=False)))
        kernels_c = folder / f"kernels_{precision}.c"
        kernels_c.write_text("\n".join(sources))
        driver_c = folder / f"driver_{precision}.c"
        driver_c.write_text(_driver(names, precision))
        exe = build_executable([driver_c, kernels_c], folder / f"driver_{precision}",
                               BuildOptions(flags=("-std=c99", "-O2", "-g")))
        for symbol, name in names:
            tag = symbol[: -len(f"_{name}_{precision}")]
            result.setdefault(tag, {}).setdefault(name, {})[precision] = callgrind(exe, symbol)
    return result


def api_instructions(model: MKModel) -> dict[str, float | None]:
    """Callgrind instructions per call of the C API (``mk_*``, checks included) and of the
    kernels in the harness of ``mkrobot bench``, ``generated/`` written for ``model``."""
    from mkrobot.emission.generate import generate
    from mkrobot.reports.bench_symmetry import _counts
    with tempfile.TemporaryDirectory() as tmp:
        generate(model, Path(tmp) / "generated")
        (Path(tmp) / "h").mkdir()
        counts, bad = _counts(model, Path(tmp) / "generated", Path(tmp) / "h")
    if bad:
        raise RuntimeError(f"entries disagree with the reference: {bad}")
    return counts


def agreement(kernels: dict, model: MKModel, n: int = 1000) -> dict[str, float]:
    """Per kernel: max |kernel - reference| / (1 + max |reference|) over outputs, the kernel
    evaluated by CasADi in double, the reference (plain derivation) in long double."""
    ref = reference_functions(model)
    out = {}
    for name, fn in kernels.items():
        args = sample_arguments(name, n, seed=5)
        want = evaluate(ref[name], args, np.longdouble)
        got = evaluate(fn, args, np.float64)
        out[name] = max(float(np.max(np.abs(np.asarray(g, float) - np.asarray(w, float)))
                              / (1 + np.max(np.abs(np.asarray(w, float)))))
                        for g, w in zip(got, want))
    return out


def report() -> dict:
    models = {"paper": MKModel(), "lateral_offset": LateralOffsetModel()}
    sets, result = {}, {"operations": {}, "build_s": {}, "agreement": {}}
    for label, model in models.items():
        start = time.process_time()
        sets[label] = {k.name: k.function for k in exported_kernels(model)}
        result["build_s"][label] = time.process_time() - start
        result["agreement"][label] = agreement(sets[label], model)
    for tag, kernels in sets.items():
        result["operations"][tag] = {n: count_operations(f) for n, f in kernels.items()}
    with tempfile.TemporaryDirectory() as tmp:
        result["instructions"] = instructions(sets, Path(tmp))
    result["api"] = {label: api_instructions(model) for label, model in models.items()}
    return result


#: variants of the general path, each without one pass (what the pass buys)
ABLATIONS = {
    "all passes": GeneralOptions(),
    "no Pythagorean collection": GeneralOptions(simplify=SimplifyOptions(pythagorean=False)),
    "no known divisors": GeneralOptions(simplify=SimplifyOptions(known_divisors=False)),
    "no regrouping": GeneralOptions(simplify=SimplifyOptions(regroup=False)),
    "no passes (stages cse'd only)": GeneralOptions(passes=False),
    "no adapted basis (one 3x3 block)": GeneralOptions(adapted_basis=False),
    "no dF/deta = L T (y3 in full)": GeneralOptions(through_t=False),
    "one shared division": GeneralOptions(shared_division=True),
    "no L D L^T (dense blocks by adjugate)": GeneralOptions(ldl_from=None),
    "no exact collection of values linear in K": GeneralOptions(collect_linear=False),
}


def ablation() -> dict:
    """Per variant and model: ops and instructions of control_robust, and its agreement."""
    models = {"paper": MKModel(), "lateral_offset": LateralOffsetModel()}
    sets, out = {}, {}
    for k, (label, options) in enumerate(ABLATIONS.items()):
        for mlabel, model in models.items():
            fn = {x.name: x.function for x in exported_kernels(model, options)}["control_robust"]
            sets[f"v{k}_{mlabel}"] = {"control_robust": fn}
            out[(label, mlabel)] = {
                "ops": count_operations(fn),
                "agreement": agreement({"control_robust": fn}, model, n=200)["control_robust"]}
    with tempfile.TemporaryDirectory() as tmp:
        counts = instructions(sets, Path(tmp))
    for k, label in enumerate(ABLATIONS):
        for mlabel in models:
            out[(label, mlabel)]["instructions"] = counts[f"v{k}_{mlabel}"]["control_robust"]
    return out


def format_ablation(result: dict) -> str:
    lines = [f"{'control_robust, general path':<36}{'model':<16}{'add/mul/div':>14}"
             f"{'instr f64':>11}{'instr f32':>11}{'max rel err':>13}"]
    for (label, mlabel), r in result.items():
        c, ins = r["ops"], r["instructions"]
        lines.append(f"{label:<36}{mlabel:<16}{c['add']:>6}/{c['mul']}/{c['div']:<3}"
                     f"{ins['f64'] or 0:>11.0f}{ins['f32'] or 0:>11.0f}{r['agreement']:>13.1e}")
    return "\n".join(lines)


def format_report(result: dict) -> str:
    lines = [f"{'kernel':<18}{'set':<28}{'ops add/mul/div/sin+cos':>26}"
             f"{'instr f64':>11}{'instr f32':>11}"]
    for name in KERNEL_NAMES:
        for tag, ops in result["operations"].items():
            if isinstance(ops, str):
                continue
            c = ops[name]
            ins = result["instructions"].get(tag, {}).get(name, {})
            fmt = lambda v: f"{v:.0f}" if v else "-"
            lines.append(f"{name:<18}{tag:<28}"
                         f"{c['add']:>8}/{c['mul']}/{c['div']}/{c['sin/cos']:<8}"
                         f"{fmt(ins.get('f64')):>11}{fmt(ins.get('f32')):>11}")
    for tag, ops in result["operations"].items():
        if isinstance(ops, str):
            lines.append(f"{tag}: {ops}")
    lines.append("")
    for tag, errs in result["agreement"].items():
        lines.append(f"agreement {tag} (1000 states, vs long double reference): "
                     + ", ".join(f"{k} {v:.2e}" for k, v in errs.items()))
    labels = list(result["api"])
    lines += ["", f"{'bench harness (API: checks included)':<40}"
                  + "".join(f"{k:>16}" for k in labels) + f"{'ratio':>8}"]
    for name in sorted(result["api"][labels[0]]):
        values = [result["api"][k].get(name) or 0 for k in labels]
        ratio = values[-1] / values[0] if values[0] else 0
        lines.append(f"{name:<40}" + "".join(f"{v:>16.0f}" for v in values) + f"{ratio:>8.3f}")
    for tag, secs in result["build_s"].items():
        lines.append(f"build time {tag}: {secs:.1f} s CPU")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the numbers to this file")
    parser.add_argument("--ablation", action="store_true",
                        help="instead: the robust control kernel without each pass in turn")
    args = parser.parse_args()
    if args.ablation:
        result = ablation()
        print(format_ablation(result))
        if args.json:
            Path(args.json).write_text(json.dumps({f"{a} | {b}": r for (a, b), r in
                                                   result.items()}, indent=2))
        return
    result = report()
    print(format_report(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

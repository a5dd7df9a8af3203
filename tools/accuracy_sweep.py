"""The generated C's accuracy check over many seeds (``tests/test_generated.py::accuracy``).

    .venv/bin/python tools/accuracy_sweep.py --seeds 1-40 --states 20000

For each seed, precision and law: the worst ``|C - long double reference| / rounding bound``
per output (it must stay at or below 1), and, for comparison, the worst of the fixed-tolerance
criterion the test used before (``err / (1e-12 |y| + 1e-12 max |y|)`` in f64,
``err / (1e-3 max |y|)`` in f32, above 1 means it failed). Exit 1 if any ratio exceeds 1.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_generated import accuracy, sample  # noqa: E402

from mkrobot.emission.exports import exported_kernels, reference_functions  # noqa: E402
from mkrobot.model import MKModel  # noqa: E402
from mkrobot.runtime.compiled import load_controller  # noqa: E402


def seeds(text: str) -> list[int]:
    """``"1-40"`` or ``"3,5,7"``."""
    if "-" in text:
        lo, hi = (int(x) for x in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",")]


def fixed_criterion(err, want, precision):
    scale = np.abs(want).max(axis=0)
    if precision == "f64":
        return float((err / (1e-12 * np.abs(want) + 1e-12 * scale.max())).max())
    return float((err / (1e-3 * scale)).max())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=seeds, default=seeds("1-40"))
    parser.add_argument("--states", type=int, default=20000)
    parser.add_argument("--precisions", default="f64,f32")
    args = parser.parse_args()
    model = MKModel()
    reference = reference_functions(model)
    kernels = {k.name: k.function for k in exported_kernels(model)}
    worst_all, failed = {}, False
    start = time.perf_counter()
    print("seed precision law refused worst_ratio(output) fixed_criterion")
    for seed in args.seeds:
        for precision in args.precisions.split(","):
            controller = load_controller(precision=precision)
            rows = sample(args.states, seed=seed, precision=precision)
            for law in ("original", "robust"):
                ratios, refused, errors = accuracy(controller, reference, kernels, law, rows)
                name, worst = max(((k, float(r.max())) for k, r in ratios.items()),
                                  key=lambda kv: kv[1])
                fixed = max(fixed_criterion(e, w, precision) for e, w in errors.values())
                key = (precision, law)
                if worst > worst_all.get(key, (0.0, None, None))[0]:
                    worst_all[key] = (worst, name, seed)
                failed |= worst > 1.0
                print(f"{seed} {precision} {law} {refused} {worst:.4f}({name}) {fixed:.3f}",
                      flush=True)
    print(f"\n{len(args.seeds)} seeds x {args.states} states, {time.perf_counter() - start:.0f} s")
    for (precision, law), (worst, name, seed) in sorted(worst_all.items()):
        print(f"worst {precision} {law}: {worst:.4f} ({name}, seed {seed})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

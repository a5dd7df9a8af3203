"""``mkrobot compare``: hand-derived terms against the symbolic ones."""
from __future__ import annotations

import argparse
import math
import sys

from mkrobot.cli.common import UsageError, add_model_options, input_path, model_of

#: Same as mkrobot.derivation.compare.MAX_SAMPLES (kept here so that --help needs no CasADi).
MAX_SAMPLES = 100_000


def sample_count(text: str) -> int:
    """argparse type: a whole number of states from 1 to MAX_SAMPLES."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number from 1 to {MAX_SAMPLES}, "
                                         f"got {text!r}") from None
    if not 1 <= value <= MAX_SAMPLES:
        raise argparse.ArgumentTypeError(f"must be from 1 to {MAX_SAMPLES}, got {text}")
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="compare hand-derived terms with the symbolic ones")
    p.add_argument("--hand", metavar="FILE.py", help="module of hand-derived terms "
                   "(default: the built-in one; with --robot the general closed forms, and a "
                   "file's functions get the model's numbers as p); format: "
                   "docs/guide/hand-derived.md")
    add_model_options(p)
    p.add_argument("--samples", type=sample_count, default=1000,
                   help=f"random states (default 1000, at most {MAX_SAMPLES})")
    p.set_defaults(run=run)


def number(x: float) -> str:
    """``1.234e-05``; NaN as ``NaN``, infinities as ``inf`` / ``-inf``."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.3e}"


def run(args) -> int:
    from mkrobot.derivation.closed_forms import closed_form_side
    from mkrobot.derivation.compare import CompareError, compare_terms, hand_terms, load_hand_module
    from mkrobot.progress import bar

    model = model_of(args)
    try:
        hand = load_hand_module(input_path(args.hand)) if args.hand else hand_terms(
            closed_form_side(model)[0], "built-in closed forms")
    except CompareError as exc:
        raise UsageError(str(exc)) from None
    for name, close in hand.unknown if args.hand else ():
        hint = f" (closest terms: {', '.join(close)})" if close else ""
        print(f"mkrobot: warning: {hand.label}: {name} is not a term, not compared{hint}",
              file=sys.stderr)
    with bar(total=args.samples * len(hand.functions), desc="compare", unit="call") as progress:
        try:
            results = compare_terms(model, hand, samples=args.samples, progress=progress.update)
        except CompareError as exc:
            raise UsageError(str(exc)) from None
    print(f"{'term':<22}{'max abs error':>15}{'max rel error':>15}  result")
    for r in results:
        print(f"{r.name:<22}{number(r.max_abs_error):>15}{number(r.max_rel_error):>15}  "
              f"{'ok' if r.passed else 'MISMATCH'}")
        if not r.passed:
            state = ", ".join(f"{x:.6g}" for x in r.worst_state)
            q = f", q = {r.worst_q:.6g}" if r.worst_q is not None else ""
            print(f"    worst entry {r.entry_label} at s = ({state}){q}: hand "
                  f"{number(r.hand)}, symbolic {number(r.symbolic)}")
    return 0 if all(r.passed for r in results) else 1

"""``mkrobot compare``: hand-derived terms against the symbolic ones."""
from __future__ import annotations

from mkrobot.cli.common import UsageError, add_model_options, model_of


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="compare hand-derived terms with the symbolic ones")
    p.add_argument("--hand", metavar="FILE.py", help="module of hand-derived terms "
                   "(default: the built-in one; with --robot the general closed forms, and a "
                   "file's functions get the model's numbers as p)")
    add_model_options(p)
    p.add_argument("--samples", type=int, default=1000, help="random states (default 1000)")
    p.set_defaults(run=run)


def run(args) -> int:
    from mkrobot.derivation.compare import CompareError, compare_terms, load_hand_module

    try:
        hand = load_hand_module(args.hand) if args.hand else None
        results = compare_terms(model_of(args), hand, samples=args.samples)
    except CompareError as exc:
        raise UsageError(str(exc)) from None
    print(f"{'term':<22}{'max abs error':>15}{'max rel error':>15}  result")
    for r in results:
        print(f"{r.name:<22}{r.max_abs_error:>15.3e}{r.max_rel_error:>15.3e}  "
              f"{'ok' if r.passed else 'MISMATCH'}")
        if not r.passed:
            state = ", ".join(f"{x:.6g}" for x in r.worst_state)
            print(f"    worst at s = ({state}), q = {r.worst_q:.6g}")
    return 0 if all(r.passed for r in results) else 1

"""The floor of the table: the robust control step of the paper's printed model written by
hand in C from its closed forms (``hand_control.h``: the structure of M, the closed forms of
pi = P M^-1 N, its gradient, h, g and D, one reciprocal per division the mathematics needs),
without checks, as an expert would write the kernel. Its sines and cosines are the same
emitted sincos as mkrobot's kernels (``codegen.sincos``, both angles in one call), so that the
floor measures the arithmetic, not the libm. The robot's parameters are compiled in as
constants; only :class:`~mkrobot.model.MKModel` (the printed model) has these closed forms.
"""
from __future__ import annotations

from pathlib import Path

from codegen.options import F32, F64
from codegen.sincos import source_for
from mkrobot.model import MKModel
from mkrobot.reports.peers import C_TYPES, PRECISIONS, Sources, entries, wrapper_head

NAME = "hand"
FUNCTIONS = ("control_robust",)
TEMPLATE = Path(__file__).resolve().parent / "hand_control.h"
_PARAMS = {"R": "R", "D": "d", "L": "l", "LC": "lc", "RC": "rc", "MC": "mc", "MO": "mo",
           "MK": "mk", "K1": "k1", "K2": "k2", "G": "gravity"}


def source(model: MKModel, precision: str) -> str:
    """The C file of one precision: the parameters, the template, the harness wrapper."""
    p = model.params
    T = C_TYPES[precision]
    lines = ["/* The hand-written robust control step (hand_control.h) and its harness wrapper. */",
             "#include <math.h>", "#include <stdint.h>", "",
             source_for(F64 if precision == "f64" else F32, f"mk_hand_sincos_{precision}",
                        pair=f"mk_hand_sincos2_{precision}"),
             *[f"#define MK_HAND_{macro} {getattr(p, key)!r}" for macro, key in _PARAMS.items()],
             f"#define MK_HAND_REAL {T}", f"#define MK_HAND(name) name##_{precision}",
             f"#define MK_HAND_SINCOS2 mk_hand_sincos2_{precision}",
             "void mk_hand_control_robust_" + precision + f"(const {T} *s, const {T} *q, "
             f"const {T} *ref, const {T} *k, const {T} *eps, {T} *u, {T} *qdot);",
             f'#include "{TEMPLATE.name}"', "",
             f"void bench_{NAME}_control_robust_{precision}(const void *const *in, void *const *out);",
             wrapper_head(f"bench_{NAME}_control_robust_{precision}", precision)
             + f"  mk_hand_control_robust_{precision}(x[0], x[1], x[2], x[3], x[4], y[0], y[1]);\n}}\n"]
    return "\n".join(lines)


def write_sources(model: MKModel, folder: Path) -> Sources:
    """Both precisions' files (the paper's model family only)."""
    if not isinstance(model, MKModel):
        raise ValueError("the hand-written step has the printed model's closed forms only")
    files = []
    for precision in PRECISIONS:
        path = Path(folder) / f"hand_{precision}.c"
        path.write_text(source(model, precision))
        files.append(path)
    return Sources(c=tuple(files), include_dirs=(TEMPLATE.parent,),
                   entries=entries(NAME, FUNCTIONS))


__all__ = ["FUNCTIONS", "NAME", "source", "write_sources"]

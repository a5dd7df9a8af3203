"""The benchmark's contenders: the generated C (API and kernels) and peer code generators.

Each contender module writes C or C++ sources into a folder and names its *entries*: one
wrapper per (function, precision) with the harness's uniform signature

    void SYMBOL(const void *const *in, void *const *out)

where ``in``/``out`` point to the dense column-major arguments of the reference Function
(``exports.reference_functions``: ``decoupling``, ``control_original``, ``control_robust``,
``dynamics``), as ``double`` or ``float``. The harness (``runtime/csrc/bench_harness.c``)
times, counts and evaluates entries through that signature only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: Functions every contender provides, in report order; the original law is extra.
FUNCTIONS = ("decoupling", "control_robust", "dynamics")
ALL_FUNCTIONS = ("decoupling", "control_original", "control_robust", "dynamics")
PRECISIONS = ("f64", "f32")
C_TYPES = {"f64": "double", "f32": "float"}


@dataclass(frozen=True)
class Entry:
    """One timed wrapper: ``symbol`` computes ``function`` in ``precision`` for ``contender``."""

    symbol: str
    contender: str
    function: str
    precision: str


@dataclass(frozen=True)
class Sources:
    """What a contender contributes to the harness build.

    Attributes
    ----------
    c : C99 files (compiled with gcc).
    cxx : C++17 files (compiled with g++).
    include_dirs : extra include folders for its files.
    entries : its wrappers.
    """

    c: tuple[Path, ...] = ()
    cxx: tuple[Path, ...] = ()
    include_dirs: tuple[Path, ...] = ()
    entries: tuple[Entry, ...] = field(default_factory=tuple)


def symbol(contender: str, function: str, precision: str) -> str:
    """The wrapper name of an entry, e.g. ``bench_wrenfold_dynamics_f32``."""
    return f"bench_{contender}_{function}_{precision}"


def entries(contender: str, functions=FUNCTIONS, precisions=PRECISIONS) -> tuple[Entry, ...]:
    """The entries of ``contender`` for every function and precision."""
    return tuple(Entry(symbol(contender, f, p), contender, f, p)
                 for p in precisions for f in functions)


def wrapper_head(name: str, precision: str) -> str:
    """``void NAME(const void *const *in, void *const *out)`` opening, with typed views
    ``x[i]`` of the inputs and ``y[i]`` of the outputs."""
    T = C_TYPES[precision]
    return (f"void {name}(const void *const *in, void *const *out)\n{{\n"
            f"  const {T} *const *x = (const {T} *const *)in;\n"
            f"  {T} *const *y = ({T} *const *)out;\n")

"""wrenfold's C++ of the derivation, with its default optimization (``OptimizationParams()``:
factorization passes, binarized operations) and ``CppGenerator()`` defaults (spans over the
caller's arrays), in two formulations, each a contender:

* ``wrenfold``: as a wrenfold user writes it (:mod:`.natural`: the model typed into
  ``wrenfold.sym``, its own Jacobians and substitutions, the adjugate inverse);
* ``wrenfold_replay``: CasADi's plain derivation replayed instruction by instruction on
  wrenfold's symbols (:mod:`.bridge`), so that wrenfold simplifies that expression graph.

The table's best peer is the better of the two (and of the other peers), function by function.
"""
from __future__ import annotations

from importlib import metadata
from pathlib import Path

import casadi as ca

from mkrobot.model import MKModel, RobotModel
from mkrobot.reports.peers import C_TYPES, FUNCTIONS, PRECISIONS, Sources, entries, symbol
from mkrobot.reports.peers.bridge import SymbolicOps, translate
from mkrobot.reports.peers.natural import Algebra, derive_function

NAME = "wrenfold"
REPLAY = "wrenfold_replay"


def available() -> str | None:
    """None when wrenfold is installed, else why it is skipped."""
    try:
        import wrenfold  # noqa: F401
    except ImportError:
        return "wrenfold not installed (pip install -e '.[bench]')"
    return None


def algebra() -> Algebra:
    """``wrenfold.sym`` for :mod:`.natural`."""
    from wrenfold import sym

    def constant(value: float):
        return sym.integer(int(value)) if float(value).is_integer() else sym.float_constant(value)

    return Algebra(SymbolicOps(constant=constant, sin=sym.sin, cos=sym.cos, sqrt=sym.sqrt),
                   symbols=lambda name, n: [sym.symbol(f"{name}{i}") for i in range(n)],
                   jacobian=lambda exprs, variables: sym.jacobian(sym.vector(*exprs),
                                                                  list(variables)).to_list(),
                   subs=lambda expr, pairs: sym.subs(expr, pairs))


def generate(fn: ca.Function, name: str, model: RobotModel, function: str,
             replay: bool = False) -> str:
    """The C++ template ``name`` of reference function ``function`` (``fn``: its inputs'
    and outputs' names and sizes) derived in wrenfold, or ``fn`` replayed (``replay``):
    column vectors as spans."""
    from wrenfold import code_generation as cg, sym, type_info

    description = cg.FunctionDescription(name)
    inputs = []
    for i in range(fn.n_in()):
        arg = description.add_input_argument(fn.name_in(i), type_info.MatrixType(fn.nnz_in(i), 1))
        inputs.append([arg[j] for j in range(fn.nnz_in(i))])
    outputs = (translate(fn, inputs, algebra().ops) if replay
               else derive_function(model, algebra(), function, inputs))
    for i, values in enumerate(outputs):
        description.add_output_argument(fn.name_out(i), False, sym.vector(*values))
    return cg.CppGenerator().generate(cg.transpile(description))


def include_dir() -> Path:
    """The folder holding ``wrenfold/span.h`` (installed with the Python package)."""
    for file in metadata.files("wrenfold") or ():
        if file.name == "span.h" and file.parent.name == "wrenfold":
            return Path(file.locate()).resolve().parent.parent
    raise FileNotFoundError("wrenfold/span.h not found among the wrenfold package's files")


def _wrapper(fn: ca.Function, name: str, precision: str) -> str:
    T = C_TYPES[precision]
    spans = [f"in_span<{fn.nnz_in(i)}>(static_cast<const {T} *>(in[{i}]))" for i in range(fn.n_in())]
    spans += [f"out_span<{fn.nnz_out(i)}>(static_cast<{T} *>(out[{i}]))" for i in range(fn.n_out())]
    return (f'extern "C" void bench_{name}(const void *const *in, void *const *out)\n{{\n'
            f"  {name.rsplit('_', 1)[0]}<{T}>({', '.join(spans)});\n}}\n")


_PRELUDE = """// wrenfold-generated templates of the derivation, and the harness wrappers.
#include <cmath>
#include <cstddef>
#include <wrenfold/span.h>

template <std::size_t N, typename T>
static auto in_span(const T *p)
{
  return wf::make_span(p, wf::make_constant_value_pack<N, 1>(), wf::make_constant_value_pack<1, N>());
}

template <std::size_t N, typename T>
static auto out_span(T *p)
{
  return wf::make_span(p, wf::make_constant_value_pack<N, 1>(), wf::make_constant_value_pack<1, N>());
}
"""


def write_sources(reference: dict[str, ca.Function], folder: Path, functions=FUNCTIONS,
                  model: RobotModel | None = None, name: str = NAME) -> Sources:
    """One C++ file: a template per function, instantiated in both precisions by wrappers
    (``model``: the one ``reference`` is of, default the paper's; ``name`` :data:`REPLAY`:
    the replayed formulation)."""
    model = model or MKModel()
    parts = [_PRELUDE]
    for function in functions:
        parts.append(generate(reference[function], f"{name}_{function}", model, function,
                              replay=name == REPLAY))
    for precision in PRECISIONS:
        for function in functions:
            wrapper = symbol(name, function, precision).removeprefix("bench_")
            parts.append(_wrapper(reference[function], wrapper, precision))
    path = Path(folder) / f"{name}_peer.cpp"
    path.write_text("\n".join(parts))
    return Sources(cxx=(path,), include_dirs=(include_dir(),), entries=entries(name, functions))

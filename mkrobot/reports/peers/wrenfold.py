"""wrenfold's C++ generation of the plain derivation, with its default optimization
(``OptimizationParams()``: factorization passes, binarized operations)."""
from __future__ import annotations

from importlib import metadata
from pathlib import Path

import casadi as ca

from mkrobot.reports.peers import C_TYPES, FUNCTIONS, PRECISIONS, Sources, entries, symbol
from mkrobot.reports.peers.bridge import SymbolicOps, translate

NAME = "wrenfold"


def available() -> str | None:
    """None when wrenfold is installed, else why it is skipped."""
    try:
        import wrenfold  # noqa: F401
    except ImportError:
        return "wrenfold not installed (pip install -e '.[bench]')"
    return None


def _ops():
    from wrenfold import sym

    def constant(value: float):
        return sym.integer(int(value)) if float(value).is_integer() else sym.float_constant(value)

    return SymbolicOps(constant=constant, sin=sym.sin, cos=sym.cos, sqrt=sym.sqrt)


def generate(fn: ca.Function, name: str) -> str:
    """The C++ template ``name`` of ``fn``: inputs and outputs as column vectors (spans)."""
    from wrenfold import code_generation as cg, sym, type_info

    description = cg.FunctionDescription(name)
    inputs = []
    for i in range(fn.n_in()):
        arg = description.add_input_argument(fn.name_in(i), type_info.MatrixType(fn.nnz_in(i), 1))
        inputs.append([arg[j] for j in range(fn.nnz_in(i))])
    for i, values in enumerate(translate(fn, inputs, _ops())):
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


_PRELUDE = """// wrenfold-generated templates of the plain derivation, and the harness wrappers.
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


def write_sources(reference: dict[str, ca.Function], folder: Path,
                  functions=FUNCTIONS) -> Sources:
    """One C++ file: a template per function, instantiated in both precisions by wrappers."""
    parts = [_PRELUDE]
    for function in functions:
        parts.append(generate(reference[function], f"{NAME}_{function}"))
    for precision in PRECISIONS:
        for function in functions:
            name = symbol(NAME, function, precision).removeprefix("bench_")
            parts.append(_wrapper(reference[function], name, precision))
    path = Path(folder) / "wrenfold_peer.cpp"
    path.write_text("\n".join(parts))
    return Sources(cxx=(path,), include_dirs=(include_dir(),), entries=entries(NAME, functions))

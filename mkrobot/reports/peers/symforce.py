"""SymForce's C++ of the derivation with its default settings (``CppConfig()``, the symengine
backend that the PyPI wheel ships and selects), in two formulations, each a contender:

* ``symforce``: as a SymForce user writes it (:mod:`.natural`: the model typed into
  ``symforce.symbolic``, its own ``jacobian`` and ``subs``, the adjugate inverse; its default
  ``Matrix.inv()`` (LU) nests divisions, and the symengine backend has no other);
* ``symforce_replay``: CasADi's plain derivation replayed instruction by instruction on
  SymForce's symbols (:mod:`.bridge`).

Optionally (``mkrobot bench --symforce-sympy``) also the natural formulation on SymForce's
sympy backend (contender ``symforce_sympy``, generated in a subprocess with
``SYMFORCE_SYMBOLIC_API=sympy``). The table's best peer is the best of all, function by
function.

Inputs and outputs are ``Eigen::Matrix<Scalar, n, 1>`` column vectors, as SymForce writes
them; the harness hands over its 32-byte aligned argument arrays as such matrices (their
storage is the plain array), so no copy is timed.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca

from mkrobot.model import MKModel, RobotModel
from mkrobot.reports.peers import C_TYPES, FUNCTIONS, PRECISIONS, Sources, entries, symbol
from mkrobot.reports.peers.bridge import SymbolicOps, translate
from mkrobot.reports.peers.natural import Algebra, derive_function

NAME = "symforce"
REPLAY = "symforce_replay"
SYMPY_NAME = "symforce_sympy"


def available() -> str | None:
    """None when SymForce is installed, else why it is skipped."""
    try:
        _import()
    except ImportError:
        return "symforce not installed (pip install -e '.[bench]')"
    return None


def _import():
    # SymForce warns once, at import, that its default epsilon is 0; that is the default
    # under test, so the warning is silenced rather than the setting changed.
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        logging.getLogger("symforce").setLevel(logging.ERROR)
        import symforce.symbolic as sf
        from symforce import codegen
        from symforce.values import Values
    return sf, codegen, Values


def algebra(sf) -> Algebra:
    """``symforce.symbolic`` for :mod:`.natural`."""
    def constant(value: float):
        return sf.Integer(int(value)) if float(value).is_integer() else sf.Float(value)

    def jacobian(exprs, variables):
        J = sf.Matrix(list(exprs)).jacobian(sf.Matrix(list(variables)))
        return [[J[i, j] for j in range(len(variables))] for i in range(len(exprs))]

    return Algebra(SymbolicOps(constant=constant, sin=sf.sin, cos=sf.cos, sqrt=sf.sqrt),
                   symbols=lambda name, n: [sf.Symbol(f"{name}{i}") for i in range(n)],
                   jacobian=jacobian, subs=lambda expr, pairs: expr.subs(dict(pairs)))


def camel(name: str) -> str:
    """SymForce's C++ function name for a snake_case ``name``."""
    return "".join(part.capitalize() for part in name.split("_"))


def generate(fn: ca.Function, name: str, folder: Path, model: RobotModel, function: str,
             replay: bool = False) -> Path:
    """Write SymForce's header of reference function ``function`` (``fn``: its inputs' and
    outputs' names and sizes), derived in SymForce or ``fn`` replayed (``replay``), into
    ``folder``; returns its path."""
    sf, codegen, Values = _import()
    inputs = [sf.Matrix(fn.nnz_in(i), 1).symbolic(fn.name_in(i)) for i in range(fn.n_in())]
    symbols = [list(m) for m in inputs]
    outputs = (translate(fn, symbols, algebra(sf).ops) if replay
               else derive_function(model, algebra(sf), function, symbols))
    spec = codegen.Codegen(
        inputs=Values(**{fn.name_in(i): inputs[i] for i in range(fn.n_in())}),
        outputs=Values(**{fn.name_out(i): sf.Matrix(outputs[i]) for i in range(fn.n_out())}),
        config=codegen.CppConfig(), name=name)
    with contextlib.redirect_stdout(io.StringIO()):
        spec.generate_function(output_dir=str(folder), skip_directory_nesting=True)
    return Path(folder) / f"{name}.h"


def symbolic_api() -> str:
    """The backend SymForce uses in this process (``symengine`` or ``sympy``)."""
    import symforce

    _import()
    return symforce.get_symbolic_api()


def _wrapper(fn: ca.Function, function: str, precision: str, name: str = NAME) -> str:
    T = C_TYPES[precision]
    args = [f"*static_cast<const Eigen::Matrix<{T}, {fn.nnz_in(i)}, 1> *>(in[{i}])"
            for i in range(fn.n_in())]
    args += [f"static_cast<Eigen::Matrix<{T}, {fn.nnz_out(i)}, 1> *>(out[{i}])"
             for i in range(fn.n_out())]
    return (f'extern "C" void {symbol(name, function, precision)}'
            f"(const void *const *in, void *const *out)\n{{\n"
            f"  sym::{camel(f'{name}_{function}')}<{T}>({', '.join(args)});\n}}\n")


def eigen_include_dir() -> Path:
    """Eigen's headers: Debian's libeigen3-dev, else the copy inside the casadi package."""
    system = Path("/usr/include/eigen3")
    if (system / "Eigen" / "Core").is_file():
        return system
    bundled = Path(ca.__file__).resolve().parent / "include" / "eigen3"
    if (bundled / "Eigen" / "Core").is_file():
        return bundled
    raise FileNotFoundError("Eigen headers not found (apt-get install libeigen3-dev)")


def write_sources(reference: dict[str, ca.Function], folder: Path,
                  functions=FUNCTIONS, name: str = NAME, model: RobotModel | None = None) -> Sources:
    """SymForce headers of ``functions`` and one C++ file of wrappers for both precisions;
    ``name`` :data:`REPLAY` replays ``reference``, :data:`SYMPY_NAME` generates the headers on
    the sympy backend (subprocess, the paper's model only). ``model``: the one ``reference``
    is of, default the paper's."""
    folder = Path(folder)
    model = model or MKModel()
    if name == SYMPY_NAME:
        subprocess.run([sys.executable, "-m", __name__, str(folder), *functions], check=True,
                       capture_output=True, timeout=1800,
                       env={**os.environ, "SYMFORCE_SYMBOLIC_API": "sympy"})
        headers = [folder / f"{name}_{f}.h" for f in functions]
    else:
        headers = [generate(reference[f], f"{name}_{f}", folder, model, f, replay=name == REPLAY)
                   for f in functions]
    parts = ["// Harness wrappers of SymForce's generated functions.", "#include <Eigen/Core>"]
    parts += [f'#include "{h.name}"' for h in headers]
    parts += [_wrapper(reference[f], f, p, name) for p in PRECISIONS for f in functions]
    path = folder / f"{name}_peer.cpp"
    path.write_text("\n".join(parts) + "\n")
    return Sources(cxx=(path,), include_dirs=(folder, eigen_include_dir()),
                   entries=entries(name, functions))


if __name__ == "__main__":  # python -m mkrobot.reports.peers.symforce FOLDER FUNCTION...
    from mkrobot.emission.exports import reference_functions

    _reference = reference_functions(MKModel())
    for _function in sys.argv[2:]:
        generate(_reference[_function], f"{SYMPY_NAME}_{_function}", Path(sys.argv[1]),
                 MKModel(), _function)

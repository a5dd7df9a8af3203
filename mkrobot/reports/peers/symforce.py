"""SymForce's C++ generation of the plain derivation, with its default settings
(``CppConfig()``, the symengine backend that the PyPI wheel ships and selects); optionally
also on SymForce's sympy backend (contender ``symforce_sympy``, generated in a subprocess with
``SYMFORCE_SYMBOLIC_API=sympy``: about 35 s), whose printer emits ``std::pow(det, -2)``.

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

from mkrobot.reports.peers import C_TYPES, FUNCTIONS, PRECISIONS, Sources, entries, symbol
from mkrobot.reports.peers.bridge import SymbolicOps, translate

NAME = "symforce"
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


def _ops(sf) -> SymbolicOps:
    def constant(value: float):
        return sf.Integer(int(value)) if float(value).is_integer() else sf.Float(value)

    return SymbolicOps(constant=constant, sin=sf.sin, cos=sf.cos, sqrt=sf.sqrt)


def camel(name: str) -> str:
    """SymForce's C++ function name for a snake_case ``name``."""
    return "".join(part.capitalize() for part in name.split("_"))


def generate(fn: ca.Function, name: str, folder: Path) -> Path:
    """Write SymForce's header for ``fn`` into ``folder``; returns its path."""
    sf, codegen, Values = _import()
    inputs = [sf.Matrix(fn.nnz_in(i), 1).symbolic(fn.name_in(i)) for i in range(fn.n_in())]
    outputs = translate(fn, [list(m) for m in inputs], _ops(sf))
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
                  functions=FUNCTIONS, name: str = NAME) -> Sources:
    """SymForce headers of ``functions`` and one C++ file of wrappers for both precisions;
    ``name`` :data:`SYMPY_NAME` generates the headers on the sympy backend (subprocess)."""
    folder = Path(folder)
    if name == SYMPY_NAME:
        subprocess.run([sys.executable, "-m", __name__, str(folder), *functions], check=True,
                       capture_output=True, timeout=1800,
                       env={**os.environ, "SYMFORCE_SYMBOLIC_API": "sympy"})
        headers = [folder / f"{name}_{f}.h" for f in functions]
    else:
        headers = [generate(reference[f], f"{name}_{f}", folder) for f in functions]
    parts = ["// Harness wrappers of SymForce's generated functions.", "#include <Eigen/Core>"]
    parts += [f'#include "{h.name}"' for h in headers]
    parts += [_wrapper(reference[f], f, p, name) for p in PRECISIONS for f in functions]
    path = folder / f"{name}_peer.cpp"
    path.write_text("\n".join(parts) + "\n")
    return Sources(cxx=(path,), include_dirs=(folder, eigen_include_dir()),
                   entries=entries(name, functions))


if __name__ == "__main__":  # python -m mkrobot.reports.peers.symforce FOLDER FUNCTION...
    from mkrobot.emission.exports import reference_functions
    from mkrobot.model import MKModel

    _reference = reference_functions(MKModel())
    for _function in sys.argv[2:]:
        generate(_reference[_function], f"{SYMPY_NAME}_{_function}", Path(sys.argv[1]))

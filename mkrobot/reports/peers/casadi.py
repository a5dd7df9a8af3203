"""CasADi's own code generation of the plain derivation: each reference Function rebuilt
with ``cse`` on and written by ``casadi.CodeGenerator`` with default options
(``casadi_real`` float for f32)."""
from __future__ import annotations

from pathlib import Path

import casadi as ca

from mkrobot.reports.peers import ALL_FUNCTIONS, C_TYPES, PRECISIONS, Sources, entries, wrapper_head

NAME = "casadi"


def peer_function(fn: ca.Function, name: str | None = None) -> ca.Function:
    """``fn`` rebuilt on fresh symbols with CasADi's common-subexpression elimination."""
    args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    return ca.Function(name or fn.name(), args, fn.call(args), fn.name_in(), fn.name_out(),
                       {"cse": True})


def _wrapper(fn: ca.Function, name: str, precision: str) -> str:
    T = C_TYPES[precision]
    lines = [f"int {name}(const {T} **arg, {T} **res, casadi_int *iw, {T} *w, int mem);",
             f"void bench_{name}(const void *const *in, void *const *out);",
             wrapper_head(f"bench_{name}", precision),
             f"  static casadi_int iw[{max(1, fn.sz_iw())}];",
             f"  static {T} w[{max(1, fn.sz_w())}];",
             f"  const {T} *arg[{max(1, fn.sz_arg())}];",
             f"  {T} *res[{max(1, fn.sz_res())}];"]
    lines += [f"  arg[{i}] = x[{i}];" for i in range(fn.n_in())]
    lines += [f"  res[{i}] = y[{i}];" for i in range(fn.n_out())]
    lines += [f"  (void){name}(arg, res, iw, w, 0);", "}", ""]
    return "\n".join(lines)


def write_sources(reference: dict[str, ca.Function], folder: Path,
                  functions=ALL_FUNCTIONS) -> Sources:
    """CasADi-generated C of ``functions`` in both precisions, and the harness wrappers."""
    folder = Path(folder)
    files, wrappers = [], ["/* Harness wrappers of CasADi's generated functions. */",
                           "typedef long long int casadi_int;", ""]
    for precision in PRECISIONS:
        options = {"casadi_real": "float"} if precision == "f32" else {}
        gen = ca.CodeGenerator(f"casadi_{precision}.c", options)
        for function in functions:
            name = f"{NAME}_{function}_{precision}"
            fn = peer_function(reference[function], name)
            gen.add(fn)
            wrappers.append(_wrapper(fn, name, precision))
        gen.generate(str(folder) + "/")
        files.append(folder / f"casadi_{precision}.c")
    (folder / "casadi_wrappers.c").write_text("\n".join(wrappers))
    return Sources(c=(*files, folder / "casadi_wrappers.c"),
                   entries=entries(NAME, functions))

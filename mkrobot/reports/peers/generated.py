"""The contender under test: the checked-in ``generated/`` C API (checks included) and its
kernels alone (the same emission, without the API's argument checks and error paths)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from codegen.emit import emit_kernels
from mkrobot.emission.capi import emit_options
from mkrobot.emission.exports import exported_kernels, reference_functions
from mkrobot.model import MKModel
from mkrobot.reports.peers import ALL_FUNCTIONS, PRECISIONS, Sources, entries, wrapper_head

API, KERNEL = "mkrobot_api", "mkrobot_kernel"

#: How each function is called through the C API (x: inputs, y: outputs).
_API_CALLS = {
    "decoupling": "mk_decoupling_{p}(x[0], x[1][0], y[0], y[1])",
    "control_original": "mk_control_{p}(x[0], x[1][0], x[2], x[3], ZERO, y[0], y[1])",
    "control_robust": "mk_control_{p}(x[0], x[1][0], x[2], x[3], x[4], y[0], y[1])",
    "dynamics": "mk_dynamics_{p}(x[0], x[1], y[0])",
}


def _source(model: MKModel, precision: str) -> str:
    kernels = exported_kernels(model)
    prefix = f"bench_kernel_{precision}_"
    T = "double" if precision == "f64" else "float"
    options = replace(emit_options(precision), prefix=prefix, static=False)
    parts = ["/* mkrobot's kernels (non-static copies of generated/) and API wrappers. */",
             *[f"#include {h}" for h in ("<math.h>", "<stdint.h>")], '#include "mk_controller.h"',
             "", f"static const {T} ZERO[2] = {{0, 0}};", "", emit_kernels(kernels, options)]
    reference = reference_functions(model)
    for k in kernels:
        fn = k.function
        # outputs past the reference's (the input-map guard's denominator) go to a scratch
        shared = reference[k.name].n_out()
        extra = "".join(f"  {T} extra{i}[{fn.nnz_out(i)}];\n" for i in range(shared, fn.n_out()))
        args = ([f"x[{i}]" for i in range(fn.n_in())] + [f"y[{i}]" for i in range(shared)]
                + [f"extra{i}" for i in range(shared, fn.n_out())])
        parts += [f"void bench_{API}_{k.name}_{precision}(const void *const *in, void *const *out);",
                  f"void bench_{KERNEL}_{k.name}_{precision}(const void *const *in, void *const *out);",
                  wrapper_head(f"bench_{API}_{k.name}_{precision}", precision)
                  + f"  (void){_API_CALLS[k.name].format(p=precision)};\n}}\n",
                  wrapper_head(f"bench_{KERNEL}_{k.name}_{precision}", precision)
                  + extra + f"  {prefix}{k.name}({', '.join(args)});\n}}\n"]
    return "\n".join(parts) + "\n"


def write_sources(model: MKModel, folder: Path, generated: Path) -> Sources:
    """Kernel copies and wrappers of both precisions, against the API in ``generated``."""
    files = []
    for precision in PRECISIONS:
        path = Path(folder) / f"mkrobot_{precision}.c"
        path.write_text(_source(model, precision))
        files.append(path)
    return Sources(c=tuple(files), include_dirs=(Path(generated),),
                   entries=entries(API, ALL_FUNCTIONS) + entries(KERNEL, ALL_FUNCTIONS))

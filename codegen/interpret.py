"""Evaluate an SX Function's algorithm in another numpy precision (e.g. ``np.longdouble``).

An independent reference for emitted code: the same expression graph, rounded more finely.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

_OPS = {
    ca.OP_ASSIGN: lambda a, b: a, ca.OP_ADD: np.add, ca.OP_SUB: np.subtract,
    ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide, ca.OP_NEG: lambda a, b: -a,
    ca.OP_SQ: lambda a, b: a * a, ca.OP_TWICE: lambda a, b: a + a,
    ca.OP_INV: lambda a, b: 1 / a, ca.OP_SQRT: lambda a, b: np.sqrt(a),
    ca.OP_SIN: lambda a, b: np.sin(a), ca.OP_COS: lambda a, b: np.cos(a),
    ca.OP_TAN: lambda a, b: np.tan(a), ca.OP_EXP: lambda a, b: np.exp(a),
    ca.OP_LOG: lambda a, b: np.log(a), ca.OP_FABS: lambda a, b: np.abs(a),
    ca.OP_POW: np.power, ca.OP_CONSTPOW: np.power, ca.OP_ATAN2: np.arctan2,
    ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax,
}


def evaluate(fn: ca.Function, args, dtype=np.longdouble) -> list[np.ndarray]:
    """Outputs of SX Function ``fn`` at a batch of points, every operation rounded to ``dtype``.

    ``args`` has one array per input, shaped ``(n, nnz)`` (or ``(n,)`` for scalars); the
    outputs are arrays ``(n, nnz_out)`` of the nonzeros in column-major order.
    """
    if not fn.is_a("SXFunction"):
        raise ValueError(f"{fn.name()}: only SX Functions can be interpreted")
    n = len(args[0])
    inputs = [np.asarray(a, dtype=dtype).reshape(n, -1) for a in args]
    for i, arr in enumerate(inputs):
        if arr.shape[1] != fn.nnz_in(i):
            raise ValueError(f"{fn.name()}: input {fn.name_in(i)} needs {fn.nnz_in(i)} values "
                             f"per point, got {arr.shape[1]}")
    work = [None] * fn.sz_w()
    outputs = [np.zeros((n, fn.nnz_out(i)), dtype=dtype) for i in range(fn.n_out())]
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        ins, outs = fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[outs[0]] = inputs[ins[0]][:, ins[1]]
        elif op == ca.OP_OUTPUT:
            outputs[outs[0]][:, outs[1]] = work[ins[0]]
        elif op == ca.OP_CONST:
            work[outs[0]] = np.full(n, fn.instruction_constant(k), dtype=dtype)
        elif op in _OPS:
            a = work[ins[0]]
            b = work[ins[1]] if len(ins) > 1 else None
            work[outs[0]] = _OPS[op](a, b)
        else:
            raise ValueError(f"{fn.name()}: SX operation {op} not supported by the interpreter")
    return outputs

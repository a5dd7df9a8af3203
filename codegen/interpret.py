"""Evaluate an SX Function's algorithm in another numpy precision (e.g. ``np.longdouble``).

An independent reference for emitted code: the same expression graph, rounded more finely.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from codegen.emit import Instruction, program
from codegen.passes.fold import OP_SELECT


def _select(condition, value):
    return np.where(condition != 0, value, np.zeros_like(value))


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
    ca.OP_LT: lambda a, b: (a < b).astype(a.dtype), ca.OP_LE: lambda a, b: (a <= b).astype(a.dtype),
    ca.OP_EQ: lambda a, b: (a == b).astype(a.dtype), ca.OP_NE: lambda a, b: (a != b).astype(a.dtype),
    ca.OP_NOT: lambda a, b: (a == 0).astype(a.dtype), ca.OP_IF_ELSE_ZERO: _select,
}


def run_program(name: str, instructions: list[Instruction], inputs: list[np.ndarray],
                n_out: list[int], dtype=np.longdouble, keep: bool = False):
    """Run ``instructions`` (from :func:`codegen.emit.program`) on a batch of points.

    ``inputs`` are arrays ``(n, nnz)`` already in ``dtype``; returns the outputs, arrays
    ``(n, n_out[i])``, and with ``keep`` also the result of every instruction (``None``
    for outputs), in program order.
    """
    n = len(inputs[0])
    work: dict[int, np.ndarray] = {}
    outputs = [np.zeros((n, size), dtype=dtype) for size in n_out]
    values = []
    with np.errstate(all="ignore"):
        for ins in instructions:
            op = ins.op
            if op == ca.OP_INPUT:
                result = inputs[ins.ins[0]][:, ins.ins[1]]
            elif op == ca.OP_OUTPUT:
                outputs[ins.outs[0]][:, ins.outs[1]] = work[ins.ins[0]]
                values.append(None)
                continue
            elif op == ca.OP_CONST:
                result = np.full(n, ins.constant, dtype=dtype)
            elif op == ca.OP_MUL and len(ins.ins) == 1:   # folded division by a constant
                result = work[ins.ins[0]] * dtype(ins.constant)
            elif op == OP_SELECT:
                result = np.where(work[ins.ins[0]] != 0, work[ins.ins[1]], work[ins.ins[2]])
            elif op in _OPS:
                a = work[ins.ins[0]]
                b = work[ins.ins[1]] if len(ins.ins) > 1 else None
                result = _OPS[op](a, b)
            else:
                raise ValueError(f"{name}: SX operation {op} not supported by the interpreter")
            work[ins.outs[0]] = result
            if keep:
                values.append(result)
    return (outputs, values) if keep else outputs


def as_inputs(fn: ca.Function, args, dtype) -> list[np.ndarray]:
    """``args`` (one array per input, ``(n, nnz)`` or ``(n,)``) as arrays ``(n, nnz)`` of ``dtype``."""
    n = len(args[0])
    inputs = [np.asarray(a, dtype=dtype).reshape(n, -1) for a in args]
    if len(inputs) != fn.n_in():
        raise ValueError(f"{fn.name()}: needs {fn.n_in()} inputs, got {len(inputs)}")
    for i, arr in enumerate(inputs):
        if arr.shape[1] != fn.nnz_in(i):
            raise ValueError(f"{fn.name()}: input {fn.name_in(i)} needs {fn.nnz_in(i)} values "
                             f"per point, got {arr.shape[1]}")
    return inputs


def evaluate(fn: ca.Function, args, dtype=np.longdouble, as_emitted: bool = False) -> list[np.ndarray]:
    """Outputs of SX Function ``fn`` at a batch of points, every operation rounded to ``dtype``.

    ``args`` has one array per input, shaped ``(n, nnz)`` (or ``(n,)`` for scalars); the
    outputs are arrays ``(n, nnz_out)`` of the nonzeros in column-major order. By default
    CasADi's own algorithm is run; ``as_emitted`` runs the program that ``codegen.emit``
    writes instead.
    """
    if not fn.is_a("SXFunction"):
        raise ValueError(f"{fn.name()}: only SX Functions can be interpreted")
    return run_program(fn.name(), program(fn, as_emitted), as_inputs(fn, args, dtype),
                       [fn.nnz_out(i) for i in range(fn.n_out())], dtype)

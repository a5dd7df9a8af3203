"""CasADi SX algorithm -> another symbolic library, one instruction at a time.

A peer code generator gets exactly the plain derivation: every instruction of the SX
Function (``instruction_id/input/output/constant``) is replayed on the peer's own symbolic
type, so the peer sees the same expression graph and applies its own simplification,
common-subexpression elimination and printing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import casadi as ca


class BridgeError(ValueError):
    """An SX operation that the bridge does not translate."""


@dataclass(frozen=True)
class SymbolicOps:
    """How a peer's symbolic library writes the scalar operations that occur in the derivation.

    ``constant(value)`` makes a literal; the other fields are the library's sin, cos, sqrt.
    Arithmetic (+, -, *, /, unary -) uses the library's operator overloads.
    """

    constant: Callable[[float], Any]
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]


_BINARY = {ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
           ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b}


def _unary(ops: SymbolicOps) -> dict[int, Callable[[Any], Any]]:
    two, one = ops.constant(2.0), ops.constant(1.0)
    return {ca.OP_ASSIGN: lambda a: a, ca.OP_NEG: lambda a: -a, ca.OP_SQ: lambda a: a * a,
            ca.OP_TWICE: lambda a: two * a, ca.OP_INV: lambda a: one / a,
            ca.OP_SIN: ops.sin, ca.OP_COS: ops.cos, ca.OP_SQRT: ops.sqrt}


def translate(fn: ca.Function, inputs: Sequence[Sequence[Any]], ops: SymbolicOps) -> list[list[Any]]:
    """Replay the SX algorithm of ``fn`` on the peer's symbols ``inputs`` (one sequence of
    ``fn.nnz_in(i)`` scalars per input, column-major); returns one list per output.

    Raises
    ------
    BridgeError
        if ``fn`` is not a dense SX Function or uses an operation outside +, -, *, /, sin,
        cos, sqrt and their CasADi variants (square, twice, negation, reciprocal, copy).
    """
    if not fn.is_a("SXFunction"):
        raise BridgeError(f"{fn.name()}: only SX Functions can be translated")
    for i in range(fn.n_out()):
        if not fn.sparsity_out(i).is_dense():
            raise BridgeError(f"{fn.name()}: output {fn.name_out(i)} is not dense")
    for i in range(fn.n_in()):
        if len(inputs[i]) != fn.nnz_in(i):
            raise BridgeError(f"{fn.name()}: input {fn.name_in(i)} needs {fn.nnz_in(i)} "
                              f"symbols, got {len(inputs[i])}")
    unary = _unary(ops)
    work: dict[int, Any] = {}
    outputs: list[list[Any]] = [[None] * fn.nnz_out(i) for i in range(fn.n_out())]
    for k in range(fn.n_instructions()):
        op, args, res = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[res[0]] = inputs[args[0]][args[1]]
        elif op == ca.OP_OUTPUT:
            outputs[res[0]][res[1]] = work[args[0]]
        elif op == ca.OP_CONST:
            work[res[0]] = ops.constant(fn.instruction_constant(k))
        elif op in _BINARY:
            work[res[0]] = _BINARY[op](work[args[0]], work[args[1]])
        elif op in unary:
            work[res[0]] = unary[op](work[args[0]])
        else:
            raise BridgeError(f"{fn.name()}: SX operation {op} has no translation")
    return outputs

"""Scheduling of a straight-line program in SSA form (:class:`codegen.fold.Node`): the
arguments of every sine and cosine computed first, so that the emitter can evaluate the
trigonometry of two arguments in one call (``codegen.sincos.pair_source``).

Only an argument whose computation needs no sine or cosine itself is moved; the order of
everything else is kept, so the program computes the same values in the same way.
"""
from __future__ import annotations

import casadi as ca

from codegen.fold import Node, _operands, _remap

_TRIG = (ca.OP_SIN, ca.OP_COS)


def hoist_trig_arguments(nodes: list[Node]) -> list[Node]:
    """``nodes`` with the computations of the trigonometric arguments moved to the front."""
    cone: dict[int, set[int]] = {}

    def below(k: int) -> set[int]:
        if k not in cone:
            found = {k}
            for a in _operands(nodes[k]):
                found |= below(a)
            cone[k] = found
        return cone[k]

    hoisted: set[int] = set()
    for node in nodes:
        if node.op in _TRIG:
            needed = below(node.args[0])
            if not any(nodes[k].op in _TRIG for k in needed):
                hoisted |= needed
    order = sorted(hoisted) + [k for k in range(len(nodes)) if k not in hoisted]
    index: dict[int, int] = {}
    result = []
    for k in order:
        index[k] = len(result)
        result.append(_remap(nodes[k], index))
    return result

"""Scheduling of a straight-line program in SSA form (:class:`codegen.fold.Node`) for the
emitted sincos: the sines and cosines are grouped by argument, the groups taken in order of
first use, and each second group's argument computed before its partner's first use, so
that the emitter can evaluate the trigonometry of two arguments in one call
(``codegen.sincos.pair_source``).

An argument's computation is moved only when none of the moved operations is a sine or a
cosine; every other operation keeps its order, so the program computes the same values in
the same way.
"""
from __future__ import annotations

import casadi as ca

from codegen.fold import Node, operands, remap

_TRIG = (ca.OP_SIN, ca.OP_COS)


def hoist_trig_arguments(nodes: list[Node]) -> list[Node]:
    """``nodes`` with the arguments of paired trigonometric groups computed in time."""
    cone: dict[int, frozenset[int]] = {}

    def below(k: int) -> frozenset[int]:
        if k not in cone:
            found = {k}
            for a in operands(nodes[k]):
                found |= below(a)
            cone[k] = frozenset(found)
        return cone[k]

    order = list(range(len(nodes)))
    groups: list[int] = []          # argument node of each group, in order of first use
    for node in nodes:
        if node.op in _TRIG and node.args[0] not in groups:
            groups.append(node.args[0])
    g = 0
    while g + 1 < len(groups):
        position = {k: i for i, k in enumerate(order)}
        first = min(position[k] for k, node in enumerate(nodes)
                    if node.op in _TRIG and node.args[0] == groups[g])
        moving = [k for k in below(groups[g + 1]) if position[k] >= first]
        if any(nodes[k].op in _TRIG for k in moving):
            g += 1
            continue
        moving.sort(key=position.get)
        moved = set(moving)
        order = order[:first] + moving + [k for k in order[first:] if k not in moved]
        g += 2
    index: dict[int, int] = {}
    result = []
    for k in order:
        index[k] = len(result)
        result.append(remap(nodes[k], index))
    return result

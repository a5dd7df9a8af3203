"""Scheduling of a straight-line program in SSA form (:class:`codegen.passes.fold.Node`) for the
emitted sincos: the sines and cosines are grouped by argument, the groups taken in order of
first use, and each second group's argument computed before its partner's first use, so
that the emitter can evaluate the trigonometry of two arguments in one call
(``codegen.sincos.pair_source``).

An argument's computation is moved only when none of the moved operations is a sine or a
cosine; every other operation keeps its order, so the program computes the same values in
the same way.

:func:`depth_first` then orders the program for fewer values live at once (the compiler
keeps the order of a straight-line program largely as written, so an order that computes
values long before their use costs register spills): depth first from the outputs, with the
trigonometric pairing kept. It too changes only the order.
"""
from __future__ import annotations

import casadi as ca

from codegen.passes.fold import Node, operands, remap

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
    return reordered(nodes, order)


def _trig_partners(nodes: list[Node]) -> dict[int, int]:
    """The argument node of each trigonometric group's partner, paired as the emitter pairs
    them (``codegen.emit._trig_calls``): groups in order of first use, a group with the next
    when the next one's argument is computed before the first's first use."""
    first: dict[int, int] = {}
    for k, node in enumerate(nodes):
        if node.op in _TRIG and node.args[0] not in first:
            first[node.args[0]] = k
    keys = sorted(first, key=first.get)
    partner: dict[int, int] = {}
    g = 0
    while g < len(keys):
        if g + 1 < len(keys) and keys[g + 1] < first[keys[g]]:
            partner[keys[g]], partner[keys[g + 1]] = keys[g + 1], keys[g]
            g += 2
        else:
            g += 1
    return partner


def depth_first(nodes: list[Node]) -> list[Node]:
    """``nodes`` in depth-first order from the outputs, so that fewer values are live at once
    (fewer register spills in the compiled code): each output in turn, each operation after
    its operands, the operand that needs more registers first (Sethi-Ullman numbers over the
    DAG), then in the given order. Sines and cosines keep their relative order, and each
    comes after its paired group's argument (so that :func:`hoist_trig_arguments`' pairing
    stands). Only the order changes: every operation computes what it did."""
    n = len(nodes)
    deps = [list(operands(node)) for node in nodes]
    partner = _trig_partners(nodes)
    previous_trig = None
    for k, node in enumerate(nodes):
        if node.op in _TRIG:
            extra = [partner.get(node.args[0], node.args[0])]
            if previous_trig is not None:
                extra.append(previous_trig)
            deps[k] = extra + deps[k]
            previous_trig = k
    need = [0] * n
    for k in range(n):
        below = sorted((need[a] for a in set(deps[k])), reverse=True)
        need[k] = max([1] + [d + i for i, d in enumerate(below)])
    done = [False] * n
    order: list[int] = []
    for root in [k for k in range(n) if nodes[k].op == ca.OP_OUTPUT] + list(range(n)):
        stack = [(root, False)]
        while stack:                      # iterative post-order (no recursion limit)
            k, expanded = stack.pop()
            if expanded:
                order.append(k)
                continue
            if done[k]:
                continue
            done[k] = True
            stack.append((k, True))
            for a in sorted(set(deps[k]), key=lambda a: (need[a], -a)):
                if not done[a]:
                    stack.append((a, False))
    return reordered(nodes, order)


def reordered(nodes: list[Node], order: list[int]) -> list[Node]:
    """``nodes`` in the order ``order`` (a topological order of all of them), operands renumbered."""
    index: dict[int, int] = {}
    result = []
    for k in order:
        index[k] = len(result)
        result.append(remap(nodes[k], index))
    return result

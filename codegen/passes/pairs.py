"""Sums of two products over a sum and a difference, ``x (a + b) + s y (a - b)`` (``s = +-1``),
written as ``a (x + s y) + b (x - s y)`` where several such sums share ``x`` and ``y``.

Each such sum costs its two factors ``a + b`` and ``a - b`` and two products; written over
``x + y`` and ``x - y`` it costs two products, and the two sums ``x +- y`` are computed once for
all the sums over the same pair. So ``n`` such sums over one pair cost ``2 n - 2`` operations
fewer (``a +- b`` read nowhere else). This is what a 2x2 change of basis does: a symmetric
system solved in the basis ``(e1 + e2, e1 - e2)`` and its solution combined again gives such
sums, one for each right-hand side (:mod:`codegen.passes.structure`'s pair basis).

A *candidate* is a term ``c p`` of a linear root's form (:mod:`codegen.passes.fold`: forms over the
tree's leaves) with ``p = x A`` read only there and ``A = +-(a +- b)`` read only by ``p``; two
candidates of one root with equal ``|c|``, the same ``a, b``, one over ``a + b`` and one over
``a - b``, are an *instance* over the pair ``{x, y}``. Instances are rewritten, pair by pair,
only when that takes fewer operations (counted exactly: the root's tree against its new form,
:func:`codegen.passes.fold._form_cost`). Exact in real arithmetic; the rounding differs as a
re-association's does, and :mod:`codegen.rounding` analyses the result.
"""
from __future__ import annotations

from collections import Counter
from fractions import Fraction

import casadi as ca

from codegen.passes.fold import Node, _emit_form, _form_cost, _live, _tree_cost, linear_roots, remap

_ONE = Fraction(1)
#: placeholders of the two new products in a root's new form (node indices are >= 0)
_AU, _BV = -1, -2


def collect_pairs(nodes: list[Node]) -> list[Node]:
    """``nodes`` with the instances (module docstring) of each pair rewritten where that saves
    operations; nodes no longer read are removed."""
    full, roots, inner, tree, readers = linear_roots(nodes)

    def split(k):
        """Each ``(x, a, b, sign, lead)`` with node ``k = x lead (a + sign b)``."""
        node = nodes[k]
        if node.op != ca.OP_MUL or node.folded or readers[k] != 1 or k in full:
            return []
        out = []
        for x, s in (node.args, node.args[::-1]):
            if readers[s] != 1 or s not in tree or x == s:
                continue
            c0, terms = tree[s]
            if c0 == 0 and len(terms) == 2 and all(abs(c) == 1 for _, c in terms):
                lead = terms[0][1]
                out.append((x, terms[0][0], terms[1][0], terms[1][1] / lead, lead))
        return out

    instances = []   # (root, p, q, x, y, a, b, s, c): c (x (a + b) + s y (a - b))
    for r in sorted(roots):
        if r not in tree:
            continue
        terms = dict(tree[r][1])
        cands = [(t, sp) for t in terms for sp in split(t)]
        used: set[int] = set()
        for i, (p, (x, a, b, sp, lp)) in enumerate(cands):
            for q, (y, a2, b2, sq, lq) in cands[i + 1:]:
                if (p in used or q in used or p == q or (a, b) != (a2, b2) or sp == sq
                        or abs(terms[p]) != abs(terms[q])):
                    continue
                if sp < 0:   # p = x (a - b), q = y (a + b)
                    p, q, x, y, lp, lq = q, p, y, x, lq, lp
                c = terms[p] * lp
                instances.append((r, p, q, x, y, a, b, terms[q] * lq / c, c))
                used |= {p, q}
    per_root = Counter(inst[0] for inst in instances)
    groups: dict[tuple[int, int], list] = {}
    for inst in instances:
        if per_root[inst[0]] == 1:
            groups.setdefault((min(inst[3], inst[4]), max(inst[3], inst[4])), []).append(inst)
    chosen = {}
    for pair, insts in groups.items():
        if len(insts) < 2:
            continue
        saving = -2                       # x + y and x - y
        for (r, p, q, x, y, a, b, s, c) in insts:
            (_, cu), (_, cv) = _sums(pair, x, s)
            new = _form_cost(_new_form(tree[r], p, q, c, cu, cv)) + 2
            saving += _tree_cost(r, nodes, inner) + 4 - new     # p, q, a +- b
        if saving > 0:
            chosen.update({inst[0]: (pair, inst) for inst in insts})
    if not chosen:
        return nodes

    result: list[Node] = []
    index: dict[int, int] = {}
    sums: dict[tuple[int, int], tuple[int, int]] = {}

    def emit(node: Node) -> int:
        result.append(node)
        return len(result) - 1

    for k, node in enumerate(nodes):
        if k not in chosen:
            index[k] = emit(remap(node, index))
            continue
        pair, (r, p, q, x, y, a, b, s, c) = chosen[k]
        if pair not in sums:
            lo, hi = index[pair[0]], index[pair[1]]
            sums[pair] = (emit(Node(ca.OP_ADD, (lo, hi))), emit(Node(ca.OP_SUB, (lo, hi))))
        (u, cu), (v, cv) = _sums(pair, x, s)
        au = emit(Node(ca.OP_MUL, (index[a], sums[pair][u])))
        bv = emit(Node(ca.OP_MUL, (index[b], sums[pair][v])))
        index[k] = _emit_form(_new_form(tree[r], p, q, c, cu, cv),
                              {**index, _AU: au, _BV: bv}, emit)
    return _live(result)


def _sums(pair: tuple[int, int], x: int, s: Fraction):
    """``x + s y`` and ``x - s y`` as ``(which, coefficient)`` of the pair's sums (``which``
    0: ``lo + hi``, 1: ``lo - hi``)."""
    if x == pair[0]:
        return ((0, _ONE), (1, _ONE)) if s > 0 else ((1, _ONE), (0, _ONE))
    return ((0, _ONE), (1, -_ONE)) if s > 0 else ((1, -_ONE), (0, _ONE))


def _new_form(form, p: int, q: int, c: Fraction, cu: Fraction, cv: Fraction):
    """``form`` with ``c (x (a + b) + s y (a - b))`` (its terms ``p``, ``q``) replaced by
    ``c cu a u + c cv b v`` (placeholders ``_AU``, ``_BV``)."""
    c0, terms = form
    kept = [(t, v) for t, v in terms if t not in (p, q)]
    return c0, (*kept, (_AU, c * cu), (_BV, c * cv))

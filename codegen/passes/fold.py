"""Linear folding of a straight-line program: sums, differences and constant multiples
re-expressed from their exact linear forms, where that takes fewer operations.

Every value ``v`` computed by ``+ - neg twice`` and by multiplications with a constant is a
linear form ``c0 + sum_i c_i a_i`` over *atoms* ``a_i`` (inputs, products of two variables,
quotients, sin, ... : every other value), with coefficients computed exactly (fractions of
the program's constants). A *root* is a linear value that something other than a single
linear operation reads (a non-linear operation, an output, or two readers); its *tree* is
the single-use linear operations below it. Each root is emitted in the cheapest of three
ways: its tree as it is; its form over the tree's leaves; its form over atoms only (which
sees through other roots, e.g. ``(c1 + w) + (c2 - w) = c1 + c2``). A form is written with its
terms grouped by coefficient magnitude, ``c (a + b - d) + c' e + c0``. Coefficients that
cancel exactly vanish; constants are rounded once (to double; the emitter rounds to the
target precision).

The result computes the same mathematics with at most as many operations; its rounding
differs from the original's, and :mod:`codegen.rounding` analyses the folded program. NaN or
infinity may no longer propagate where a term cancels (``w - w``): :func:`codegen.emit.
non_finite_propagation` analyses the folded program too.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca

_FREE_OPS = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN}
#: ``SELECT(c, x, y)``: x where c != 0, else y (exactly; not a CasADi operation).
OP_SELECT = -1


@dataclass(frozen=True)
class Node:
    """One operation of a program in SSA form: ``args`` are node indices (for OP_INPUT and
    OP_OUTPUT the Function's argument and nonzero indices, as in the slot program)."""

    op: int
    args: tuple[int, ...]
    constant: float = 0.0
    folded: bool = False     #: an OP_MUL by ``constant`` with one argument


def to_ssa(program) -> list[Node]:
    """The slot program (:class:`codegen.emit.Instruction` list) as SSA nodes."""
    nodes: list[Node] = []
    defined: dict[int, int] = {}
    for ins in program:
        if ins.op == ca.OP_INPUT:
            nodes.append(Node(ins.op, ins.ins))
        elif ins.op == ca.OP_OUTPUT:
            nodes.append(Node(ins.op, (defined[ins.ins[0]], *ins.outs)))
            continue
        elif ins.op == ca.OP_CONST:
            nodes.append(Node(ins.op, (), ins.constant))
        else:
            folded = ins.op == ca.OP_MUL and len(ins.ins) == 1
            nodes.append(Node(ins.op, tuple(defined[s] for s in ins.ins), ins.constant, folded))
        defined[ins.outs[0]] = len(nodes) - 1
    return nodes


def operands(node: Node) -> tuple[int, ...]:
    """The nodes that ``node`` reads."""
    if node.op == ca.OP_INPUT or node.op == ca.OP_CONST:
        return ()
    if node.op == ca.OP_OUTPUT:
        return node.args[:1]
    return node.args


def from_ssa(nodes: list[Node], instruction) -> list:
    """Slot program of ``nodes`` (in their order), slots reused after a value's last read;
    ``instruction`` builds one (``codegen.emit.Instruction``)."""
    last = {}
    for k, node in enumerate(nodes):
        for a in operands(node):
            last[a] = k
    free: list[int] = []
    top = 0
    slot: dict[int, int] = {}
    program = []
    for k, node in enumerate(nodes):
        reads = operands(node)
        ins = tuple(slot[a] for a in reads)
        for a in set(reads):
            if last[a] == k:
                free.append(slot[a])
        if node.op == ca.OP_OUTPUT:
            program.append(instruction(node.op, ins, node.args[1:]))
            continue
        if k not in last:            # never read: dropped later; give it a slot of its own
            slot[k] = top
            top += 1
        elif free:
            slot[k] = min(free)
            free.remove(slot[k])
        else:
            slot[k] = top
            top += 1
        args = node.args if node.op == ca.OP_INPUT else ins
        program.append(instruction(node.op, args, (slot[k],), node.constant))
    return program


#: A linear form: (constant, ((atom, coefficient), ...)) with coefficients != 0.
Form = tuple[Fraction, tuple[tuple[int, Fraction], ...]]


def _add(a: Form, b: Form, sign: int = 1) -> Form:
    terms = dict(a[1])
    for atom, c in b[1]:
        terms[atom] = terms.get(atom, Fraction(0)) + sign * c
    return a[0] + sign * b[0], tuple(sorted((k, v) for k, v in terms.items() if v != 0))


def _scale(a: Form, c: Fraction) -> Form:
    if c == 0:
        return Fraction(0), ()
    return a[0] * c, tuple((k, v * c) for k, v in a[1])


def _atom(k: int) -> Form:
    return Fraction(0), ((k, Fraction(1)),)


def _forms(nodes: list[Node], leaf) -> dict[int, Form]:
    """Linear forms of the linear nodes; ``leaf(k)`` says whether a linear node ``k`` is
    read as an atom by the nodes above it (constants never are; non-linear nodes always)."""
    forms: dict[int, Form] = {}

    def of(k):
        if k in forms and (nodes[k].op == ca.OP_CONST or not leaf(k)):
            return forms[k]
        return _atom(k)

    for k, node in enumerate(nodes):
        op, args = node.op, node.args
        if op == ca.OP_CONST:
            forms[k] = (Fraction(node.constant), ())
        elif op == ca.OP_ADD:
            forms[k] = _add(of(args[0]), of(args[1]))
        elif op == ca.OP_SUB:
            forms[k] = _add(of(args[0]), of(args[1]), -1)
        elif op == ca.OP_NEG:
            forms[k] = _scale(of(args[0]), Fraction(-1))
        elif op == ca.OP_TWICE:
            forms[k] = _scale(of(args[0]), Fraction(2))
        elif op == ca.OP_ASSIGN:
            forms[k] = of(args[0])
        elif op == ca.OP_MUL and node.folded:
            forms[k] = _scale(of(args[0]), Fraction(node.constant))
        elif op == ca.OP_MUL:
            a, b = of(args[0]), of(args[1])
            if not a[1]:
                forms[k] = _scale(b, a[0])
            elif not b[1]:
                forms[k] = _scale(a, b[0])
        elif op == ca.OP_DIV:
            b = of(args[1])
            if not b[1] and b[0] != 0:
                forms[k] = _scale(of(args[0]), 1 / b[0])
    return forms


def _form_cost(form: Form) -> int:
    """Operations of :func:`_emit_form`'s text for ``form``."""
    c0, terms = form
    if not terms:
        return 0
    groups = Counter(abs(c) for _, c in terms)
    cost = sum(n - 1 for n in groups.values()) + sum(1 for c in groups if c != 1)
    cost += len(groups) - 1 + (c0 != 0)
    signs = [c for _, c in terms]
    if c0 == 0 and all(c < 0 for c in signs) and all(abs(c) == 1 for c in signs):
        cost += 1   # a negation
    return cost


def _tree_cost(k: int, nodes: list[Node], inner: set[int]) -> int:
    """Operations of the tree of root ``k``: itself and the ``inner`` (single-use, linear,
    not root) nodes below it."""
    cost = 0 if nodes[k].op in _FREE_OPS else 1
    return cost + sum(_tree_cost(a, nodes, inner) for a in operands(nodes[k]) if a in inner)


def linear_roots(nodes: list[Node]) -> tuple[dict[int, Form], set[int], set[int], dict[int, Form], Counter]:
    """The linear structure of ``nodes``: ``(full, roots, inner, tree, readers)``.

    ``full``: each linear node's exact form over the non-linear nodes; ``roots``: the linear
    nodes that must stay values (read by a non-linear node, or by other than exactly one
    node); ``inner``: the other linear nodes; ``tree``: each linear node's form over the
    roots and the non-linear nodes; ``readers``: how many nodes read each node."""
    full = _forms(nodes, lambda k: False)
    readers: Counter = Counter()
    nonlinear_read: set[int] = set()
    for k, node in enumerate(nodes):
        for a in operands(node):
            readers[a] += 1
            if k not in full:
                nonlinear_read.add(a)
    roots = {k for k in full if k in nonlinear_read or readers[k] != 1}
    inner = set(full) - roots
    tree = _forms(nodes, lambda k: k in roots)
    return full, roots, inner, tree, readers


def fold_linear(nodes: list[Node]) -> list[Node]:
    """``nodes`` with every root emitted in its cheapest form (module docstring), dead
    nodes removed."""
    full, roots, inner, tree, _ = linear_roots(nodes)
    result: list[Node] = []
    index: dict[int, int] = {}      # old node -> new node

    def emit(node: Node) -> int:
        result.append(node)
        return len(result) - 1

    for k, node in enumerate(nodes):
        if k in roots and node.op != ca.OP_CONST:
            own = _tree_cost(k, nodes, inner)
            forms = [f for f in (tree.get(k), full[k]) if f is not None]
            cost, form = min(((_form_cost(f), f) for f in forms), key=lambda c: c[0])
            if cost < own:
                index[k] = _emit_form(form, index, emit)
                continue
        index[k] = emit(remap(node, index))
    return _live(result)


def _live(nodes: list[Node]) -> list[Node]:
    """``nodes`` without those no output depends on (indices renumbered)."""
    keep = [False] * len(nodes)
    for k in range(len(nodes) - 1, -1, -1):
        if nodes[k].op == ca.OP_OUTPUT:
            keep[k] = True
        if keep[k]:
            for a in operands(nodes[k]):
                keep[a] = True
    index = {}
    result = []
    for k, node in enumerate(nodes):
        if keep[k]:
            index[k] = len(result)
            result.append(remap(node, index))
    return result


def remap(node: Node, index: dict[int, int]) -> Node:
    """``node`` reading ``index[k]`` for each node ``k`` it reads."""
    if node.op in (ca.OP_INPUT, ca.OP_CONST):
        return node
    if node.op == ca.OP_OUTPUT:
        return Node(node.op, (index[node.args[0]], *node.args[1:]))
    return Node(node.op, tuple(index[a] for a in node.args), node.constant, node.folded)


def _emit_form(form: Form, index: dict[int, int], emit) -> int:
    """Nodes computing ``c0 + sum c_i a_i``, terms grouped by |c| (in order of first atom)."""
    c0, terms = form
    if not terms:
        return emit(Node(ca.OP_CONST, (), float(c0)))
    groups: dict[Fraction, list[tuple[int, Fraction]]] = {}
    for atom, c in terms:
        groups.setdefault(abs(c), []).append((atom, c))
    parts = []   # (node, sign)
    for magnitude, members in groups.items():
        positive = [index[a] for a, c in members if c > 0]
        negative = [index[a] for a, c in members if c < 0]
        sign = 1
        if not positive:
            positive, negative, sign = negative, [], -1
        acc = positive[0]
        for a in positive[1:]:
            acc = emit(Node(ca.OP_ADD, (acc, a)))
        for a in negative:
            acc = emit(Node(ca.OP_SUB, (acc, a)))
        if magnitude != 1:
            scale = emit(Node(ca.OP_CONST, (), float(sign * magnitude)))
            acc, sign = emit(Node(ca.OP_MUL, (acc, scale))), 1
        parts.append((acc, sign))
    parts.sort(key=lambda p: -p[1])      # positive parts first
    acc, sign = parts[0]
    for node, s in parts[1:]:
        acc = emit(Node(ca.OP_ADD if s == sign else ca.OP_SUB, (acc, node)))
    if c0 != 0:
        constant = emit(Node(ca.OP_CONST, (), float(c0)))
        if sign < 0:           # -(acc) + c0 = c0 - acc
            return emit(Node(ca.OP_SUB, (constant, acc)))
        return emit(Node(ca.OP_ADD, (acc, constant)))
    if sign < 0:
        return emit(Node(ca.OP_NEG, (acc,)))
    return acc


def fuse_selects(nodes: list[Node]) -> list[Node]:
    """CasADi's ``if_else(c, x, y)``, ``if_else_zero(c, x) + if_else_zero(!c, y)``, as one
    ``SELECT(c, x, y)`` (equal up to the sign of a zero result: ``-0 + 0`` is +0); the
    nodes no longer read are removed."""
    result = list(nodes)

    def branch(k):
        node = nodes[k]
        if node.op != ca.OP_IF_ELSE_ZERO:
            return None
        cond = nodes[node.args[0]]
        if cond.op == ca.OP_NOT:
            return cond.args[0], False, node.args[1]
        return node.args[0], True, node.args[1]

    for k, node in enumerate(nodes):
        if node.op != ca.OP_ADD:
            continue
        a, b = branch(node.args[0]), branch(node.args[1])
        if a and b and a[0] == b[0] and a[1] != b[1]:
            x, y = (a[2], b[2]) if a[1] else (b[2], a[2])
            result[k] = Node(OP_SELECT, (a[0], x, y))
    return _live(result)



"""Values numbered by their exact forms: a value computed twice in different orders is
computed once.

CasADi's common-subexpression elimination shares a value only when it is built from the same
operations on the same operands in the same order. After simplification and linear folding
(:mod:`codegen.passes.fold`) a program often computes the same sum or product twice in another
order: ``(a + b) + c`` and ``(b + c) + a``, ``x y`` and ``y x``, ``(c x) y`` and ``c (x y)``.
:func:`share_equal_forms` gives each value a key and keeps only the first value of each key:

* a *linear* value (``+ - neg twice``, products and quotients with a constant) is keyed by its
  exact linear form over atoms (:func:`codegen.passes.fold` forms: rational coefficients of the
  program's constants), seen through every other linear value;
* a *product* ``x y`` (or ``x^2``) of non-constant values, and a linear value that is one term
  ``c a``, by its exact monomial ``c a1 a2 ... an``: the coefficient times the multiset of
  the atoms multiplied (a product's factors seen through nested products and constant
  multiples);
* every other value by its operation and operands (plain value numbering).

Atoms are the surviving representatives, so equal sub-values found earlier make later keys
equal. The result computes the same real function with fewer operations (never more: a node is
only ever dropped); its rounding differs from the original's as a reassociation's does, and
:mod:`codegen.rounding` and :func:`codegen.emit.non_finite_propagation` analyse the result.
"""
from __future__ import annotations

from fractions import Fraction

import casadi as ca

from codegen.passes.fold import Node, _add, _live, _scale, remap

#: A monomial: (coefficient, sorted atom indices with repetition).
Monomial = tuple[Fraction, tuple[int, ...]]
_LINEAR = {ca.OP_ADD, ca.OP_SUB, ca.OP_NEG, ca.OP_TWICE, ca.OP_ASSIGN}


def share_equal_forms(nodes: list[Node]) -> list[Node]:
    """``nodes`` with every value whose key (module docstring) an earlier value has read from
    that earlier value instead; nodes no longer read are removed."""
    result: list[Node] = []
    index: dict[int, int] = {}                 # old node -> representative new node
    consts: dict[int, Fraction] = {}           # new node -> its constant
    linear: dict[int, tuple] = {}              # new node -> (c0, ((atom, c), ...))
    mono: dict[int, Monomial] = {}             # new node -> its monomial (products)
    table: dict[tuple, int] = {}

    def form(k):
        if k in consts:
            return consts[k], ()
        return linear.get(k, (Fraction(0), ((k, Fraction(1)),)))

    def monomial(k) -> Monomial | None:
        if k in mono:
            return mono[k]
        c0, terms = form(k)
        if c0 != 0 or len(terms) != 1:
            return None
        return monomial_of_term(terms[0], mono)

    for k, node in enumerate(nodes):
        node = remap(node, index)
        op, args = node.op, node.args
        lin = prod = None
        if op == ca.OP_CONST:
            consts[len(result)] = Fraction(node.constant)
            index[k] = len(result)
            result.append(node)
            continue
        if op in _LINEAR:
            a = form(args[0])
            if op == ca.OP_ADD or op == ca.OP_SUB:
                lin = _add(a, form(args[1]), 1 if op == ca.OP_ADD else -1)
            else:
                lin = _scale(a, {ca.OP_NEG: -1, ca.OP_TWICE: 2, ca.OP_ASSIGN: 1}[op])
        elif op == ca.OP_MUL and node.folded:
            lin = _scale(form(args[0]), Fraction(node.constant))
        elif op == ca.OP_MUL or op == ca.OP_SQ:
            x, y = (args[0], args[1]) if op == ca.OP_MUL else (args[0], args[0])
            if x in consts or y in consts:
                lin = _scale(form(y if x in consts else x), consts.get(x, consts.get(y)))
            else:
                mx, my = monomial(x), monomial(y)
                mx = mx or (Fraction(1), (x,))
                my = my or (Fraction(1), (y,))
                prod = (mx[0] * my[0], tuple(sorted(mx[1] + my[1])))
        elif op == ca.OP_DIV and args[1] in consts and consts[args[1]] != 0:
            lin = _scale(form(args[0]), 1 / consts[args[1]])
        if lin is not None:
            c0, terms = lin
            if c0 == 0 and len(terms) == 1 and terms[0][1] == 1:
                index[k] = terms[0][0]            # the value is an earlier atom itself
                continue
            m = monomial_of_term(terms[0], mono) if c0 == 0 and len(terms) == 1 else None
            key = ("mono", *m) if m else ("lin", lin)
        elif prod is not None:
            key = ("mono", *prod)
        elif op == ca.OP_OUTPUT:
            key = None
        else:
            key = (op, args, node.constant, node.folded)
        if key is not None and key in table:
            index[k] = table[key]
            continue
        new = len(result)
        result.append(node)
        index[k] = new
        if lin is not None and lin[1]:
            linear[new] = lin
        elif lin is not None:
            consts[new] = lin[0]
        if prod is not None:
            mono[new] = prod
        if key is not None:
            table[key] = new
    return _live(result)


def monomial_of_term(term: tuple[int, Fraction], mono: dict[int, Monomial]) -> Monomial:
    """The monomial of the linear term ``c a``: ``c`` times ``a``'s monomial."""
    atom, c = term
    base = mono.get(atom, (Fraction(1), (atom,)))
    return c * base[0], base[1]

"""Algebraic simplification of CasADi SX expressions, independent of what they describe.

The passes work on the canonical form of :mod:`codegen.passes.canonical` (polynomials over atoms with
exact rational coefficients), not on SX directly, and rebuild SX from it.

Passes, all exact in real arithmetic:

1. *constant folding and collection*: coefficients are combined exactly, so ``a + b - a``,
   ``(x y) / y`` or ``n1 + n2`` of two sums with opposite terms lose those terms;
2. *common-factor extraction*: dividing by a sum divides by its content (the common monomial
   and the leading coefficient) and by its primitive part, so equal primitive parts cancel,
   also when an expanded sum meets the reciprocal of its own primitive part;
3. *Pythagorean collection*: ``c m sin(t)^2 + c m cos(t)^2`` becomes ``c m`` (equal
   coefficients only: with unequal ones a rewrite would keep two terms and can break a
   factorization shared with other sums);
4. *factorization*: each sum is rebuilt by greedy multivariate Horner steps (the atom or
   coefficient shared by most terms is factored out, recursively), by exact division ``D q +
   r`` by the sums ``D`` that the input multiplied or divided by where that costs less, and
   terms that share a factor (also a sum factor or a factored sub-sum) are grouped under it;
   signs are folded into subtractions and divisions grouped into one denominator per term.

Rounding: the rebuilt expression evaluates the same real function with another order of
operations. Coefficients are exact rationals rounded once to float (one within
``snap_ulps`` ulp of +-1 is written as +-1: a relative change of at most ``snap_ulps``
ulp); each reassociation or
distribution changes the result by a few units in the last place of the largest term it
touches, so the difference from the original is bounded by a small multiple of the unit
roundoff times the sum of absolute values of the expanded terms (not of the result: a sum
that cancels keeps its absolute error, not its relative one).

:func:`simplify` never returns more operations than it was given (``count_operations`` of the
emitted program): when a rewrite would cost more, the input is returned unchanged.
"""
from __future__ import annotations

from collections import Counter
from fractions import Fraction
from typing import Sequence

import casadi as ca

from codegen.passes.canonical import (_ONE, Algebra, Monomial, Poly, SimplifyError, SimplifyOptions,
                               _from_key, _key, _mono_mul, content)
from codegen.emit import count_operations

__all__ = ["Algebra", "SimplifyError", "SimplifyOptions", "Simplifier", "canonical", "content",
           "divide", "operations", "rebuild", "simplify"]


# --------------------------------------------------------------------------- factorization


def _snap(c: Fraction, ulps: int) -> Fraction:
    """``c``, or ``+-1`` when ``c`` is within ``ulps`` units in the last place of it."""
    if ulps and abs(abs(c) - 1) <= ulps * Fraction(2) ** -52:
        return Fraction(1 if c > 0 else -1)
    return c


# Trees: ("term", coef, mono, cost) | ("mul", coef, mono, child, cost) | ("add", children, cost)
# | ("prod", [tree, tree], cost);
# the cost is the number of operations that _Builder spends on the tree (atoms not counted).


def _product_cost(coef: Fraction, mono: Monomial, factors: int) -> int:
    num = sum(e for _, e in mono if e > 0) + (abs(coef) != 1) + factors
    den = sum(-e for _, e in mono if e < 0)
    return max(num - 1, 0) + den  # den - 1 products and one division


def _term(coef: Fraction, mono: Monomial):
    return ("term", coef, mono, _product_cost(coef, mono, 0))


def _mul_node(coef: Fraction, mono: Monomial, child):
    """``coef mono child``, flattened when ``child`` is itself a product."""
    if child[0] == "term":
        return _term(coef * child[1], _mono_mul(mono, child[2]))
    if child[0] == "mul":
        coef, mono, child = coef * child[1], _mono_mul(mono, child[2]), child[3]
    return ("mul", coef, mono, child, _product_cost(coef, mono, 1) + child[-1])


def _add_node(children: list):
    flat = []
    for c in children:
        flat.extend(c[1] if c[0] == "add" else [c])
    return ("add", flat, sum(c[-1] for c in flat) + len(flat) - 1)


def _without(node, factor: Monomial):
    """``node / factor`` for a product node whose monomial contains ``factor``."""
    mono = _mono_mul(node[2], factor, -1)
    if node[0] == "term":
        return _term(node[1], mono)
    if not mono and node[1] == 1:
        return node[3]
    return _mul_node(node[1], mono, node[3])


def _regroup(tree):
    """Common-factor extraction on a tree: children of a sum that share an atom power in
    their monomials (also sum factors that divisions introduced), or the same factored
    sub-sum, are grouped under it, repeatedly; grouping ``k`` children saves ``k - 1``
    products."""
    if tree[0] != "add":
        return tree
    children = list(tree[1])
    counts: Counter = Counter()
    subtrees = {}
    for c in children:
        if c[0] in ("term", "mul"):
            for a, e in c[2]:
                counts[("atom", a, 1 if e > 0 else -1)] += 1
        if c[0] == "mul":
            counts[("tree", id(c[3]))] += 1
            subtrees[id(c[3])] = c[3]
    shared = [k for k, n in counts.items() if n >= 2]
    if not shared:
        return tree
    best = max(shared, key=lambda k: (counts[k], k[0] == "atom", k[1:] if k[0] == "atom" else ()))
    if best[0] == "atom":
        factor = ((best[1], best[2]),)
        has = lambda c: c[0] in ("term", "mul") and any(
            a == best[1] and (e > 0) == (best[2] > 0) for a, e in c[2])
        inside = _regroup(_add_node([_without(c, factor) for c in children if has(c)]))
        grouped = _mul_node(Fraction(1), factor, inside)
    else:
        has = lambda c: c[0] == "mul" and id(c[3]) == best[1]
        inside = _regroup(_add_node([_term(c[1], c[2]) for c in children if has(c)]))
        sub = subtrees[best[1]]
        grouped = ("prod", [inside, sub], inside[-1] + sub[-1] + 1)
    rest = [c for c in children if not has(c)]
    return _regroup(_add_node([grouped] + rest)) if rest else grouped


def divide(p: Poly, d: Poly, first: int | None = None) -> tuple[Poly, Poly]:
    """Multivariate division ``p = d q + r`` (polynomials, nonnegative exponents) in the lex
    order of the atom ids, with atom ``first`` moved to the front; no term of ``r`` is
    divisible by the leading term of ``d``. ``r`` is empty when ``d`` divides ``p``."""
    order = sorted(set(a for m in list(p) + list(d) for a, _ in m))
    if first is not None:
        order.remove(first)
        order.insert(0, first)
    rank = {a: k for k, a in enumerate(order)}
    keys: dict[Monomial, tuple] = {}

    def key(m):  # smallest key: lex-largest
        if m not in keys:
            vec = [0] * len(order)
            for a, e in m:
                vec[rank[a]] = -e
            keys[m] = tuple(vec)
        return keys[m]

    lead = min(d, key=key)
    lead_c = d[lead]
    rem, q, r = dict(p), {}, {}
    while rem:
        top = min(rem, key=key)
        m = _mono_mul(top, lead, -1)
        if any(e < 0 for _, e in m):
            r[top] = rem.pop(top)
            continue
        c = rem[top] / lead_c
        q[m] = q.get(m, 0) + c
        for dm, dc in d.items():
            t = _mono_mul(m, dm)
            v = rem.get(t, 0) - c * dc
            if v:
                rem[t] = v
            else:
                rem.pop(t, None)
    return q, r


def _square_root(p: Poly) -> Poly | None:
    """``L`` (primitive, linear in atoms) with ``p = c L^2``, when ``p`` is a quadratic form
    of rank one (exact: its coefficient matrix is ``q_kk v v^T``), else None."""
    if len(p) < 3 or any(sum(e for _, e in m) != 2 or any(e < 0 for _, e in m) for m in p):
        return None
    atoms = sorted(set(a for m in p for a, _ in m))
    if len(atoms) > 6:
        return None
    index = {a: k for k, a in enumerate(atoms)}
    n = len(atoms)
    q = [[Fraction(0)] * n for _ in range(n)]
    for m, c in p.items():
        if len(m) == 1:
            k = index[m[0][0]]
            q[k][k] = c
        else:
            i, j = index[m[0][0]], index[m[1][0]]
            q[i][j] = q[j][i] = c / 2
    pivot = next((k for k in range(n) if q[k][k]), None)
    if pivot is None:
        return None
    v = [q[pivot][j] / q[pivot][pivot] for j in range(n)]
    if any(q[i][j] != q[pivot][pivot] * v[i] * v[j] for i in range(n) for j in range(n)):
        return None
    return content({((atoms[j], 1),): v[j] for j in range(n) if v[j]})[2]


def _divides(a: Monomial, b: Monomial) -> bool:
    """Whether monomial ``a`` divides ``b`` (nonnegative exponents)."""
    eb = dict(b)
    return all(eb.get(x, 0) >= e for x, e in a)


class _Factorizer:
    """Pass 4: each sum as a tree of Horner steps and known divisors.

    A Horner step factors out the atom power (or coefficient) shared by most terms — one
    choice, the same for similar sums, which keeps the factored forms of different sums
    alike and their pieces shared; a known divisor ``D`` (a sum that the input multiplied or
    divided by) replaces the step when ``D q + r`` costs less. Deterministic.
    """

    DIVISION_TERMS = 32   #: sums with more terms are not tried against the known divisors
    DIVISION_BUDGET = 4000  #: divisions tried per rebuild; then Horner steps only

    def __init__(self, algebra: Algebra):
        self.algebra = algebra
        self._memo: dict[tuple, tuple] = {}
        #: sum factors that the values being rebuilt compute anyway (free as divisors)
        self.materialized: set[int] = set()
        self.divisions_tried = 0

    def tree(self, p: Poly):
        """The factored tree of the nonempty sum ``p``."""
        key = _key(p)
        if key not in self._memo:
            tree = self._build(p)
            self._memo[key] = _regroup(tree) if self.algebra.options.regroup else tree
        return self._memo[key]

    def _build(self, p: Poly):
        if len(p) == 1:
            ((m, c),) = p.items()
            return _term(c, m)
        lead, gcd, prim = content(p)
        if len({abs(c) for c in p.values()}) > 1:  # keep coefficients; only gcd and sign
            lead = Fraction(1) if lead > 0 else Fraction(-1)
            prim = {_mono_mul(m, gcd, -1): c / lead for m, c in p.items()}
        if gcd or abs(lead) != 1 or lead < 0:
            return _mul_node(lead, gcd, self.tree(prim))
        options = [(self._split(p, choice), None) for choice in self._choices(p)]
        options += self._divisions(p)
        if not options:
            return _add_node([_term(c, m) for m, c in sorted(p.items())])
        tree, divisor = min(options, key=lambda o: o[0][-1] + o[1][2] if o[1] else o[0][-1])
        if divisor is not None:   # the divisor is now computed once, as a sum factor
            self.algebra.sums.setdefault(divisor[0], divisor[1])
            self.materialized.add(divisor[0])
        return tree

    def _choices(self, p: Poly) -> list[tuple]:
        """The factor shared by most terms (at least two), if any: ``("atom", id, sign)`` (an
        atom with exponents of that sign) or ``("coef", value)``; ties to atoms, then ids."""
        counts: Counter = Counter()
        for m, c in p.items():
            for a, e in m:
                counts[("atom", a, 1 if e > 0 else -1)] += 1
            if abs(c) != 1:
                counts[("coef", abs(c))] += 1
        shared = sorted((k for k, n in counts.items() if n >= 2),
                        key=lambda k: (-counts[k], k[0] == "coef", k[1:]))
        return shared[:1]

    def _split(self, p: Poly, choice):
        """``p = factor * inside + rest`` for one shared factor."""
        if choice[0] == "atom":
            _, atom, sign = choice
            has = lambda m: any(a == atom and (e > 0) == (sign > 0) for a, e in m)
            factor = ((atom, sign),)
            inside = {_mono_mul(m, factor, -1): c for m, c in p.items() if has(m)}
            node = _mul_node(Fraction(1), factor, self.tree(inside))
            rest = {m: c for m, c in p.items() if not has(m)}
        else:
            value = choice[1]
            inside = {m: c / value for m, c in p.items() if abs(c) == value}
            node = _mul_node(value, _ONE, self.tree(inside))
            rest = {m: c for m, c in p.items() if abs(c) != value}
        return _add_node([node, self.tree(rest)]) if rest else node

    def _divisions(self, p: Poly) -> list[tuple]:
        """``p = D q + r`` for known sums ``D`` (sum factors, and the sums that the input
        multiplied or divided by) that absorb at least two terms of ``p``, one lex order per
        atom of ``D``; ``D`` costs its own operations unless it is already a sum factor."""
        if (not self.algebra.options.known_divisors or len(p) > self.DIVISION_TERMS
                or self.divisions_tried > self.DIVISION_BUDGET
                or any(e < 0 for m in p for _, e in m)):
            return []
        atoms = set(a for m in p for a, _ in m)
        quadratic = {m: c for m, c in p.items() if sum(e for _, e in m) == 2}
        root = _square_root(quadratic)
        if root is not None:   # c L^2 in p: L is a divisor to try, whether or not it was written
            self.algebra.divisors.setdefault(_key(root), root)
        out = []
        for d_key, d in list(self.algebra.divisors.items()):
            d_atoms = sorted(set(a for m in d for a, _ in m))
            if len(d) > len(p) or not set(d_atoms) <= atoms:
                continue
            seen = set()
            for first in d_atoms:
                top = max(d, key=lambda m: (dict(m).get(first, 0), m))
                if sum(_divides(top, t) for t in p) < 2:
                    continue  # the division would absorb at most one term
                self.divisions_tried += 1
                q, r = divide(p, d, first)
                if not q or set(q) == {_ONE} or len(r) >= len(p) - 1 or _key(q) in seen:
                    continue  # not a divisor of enough terms, or p itself
                seen.add(_key(q))
                atom = self.algebra.atom(("sum", d_key))
                extra = 0 if atom in self.materialized else self.tree(d)[-1]
                node = _mul_node(Fraction(1), ((atom, 1),), self.tree(q))
                tree = _add_node([node, self.tree(r)]) if r else node
                out.append((tree, (atom, d, extra)))
        return out


class _Builder:
    """SX of canonical values, each atom built once."""

    def __init__(self, algebra: Algebra):
        self.algebra = algebra
        self.factorizer = _Factorizer(algebra)
        self._atoms: dict[int, ca.SX] = {}

    def atom(self, i: int) -> ca.SX:
        if i not in self._atoms:
            key = self.algebra.atoms[i]
            if key[0] == "input":
                self._atoms[i] = self.algebra.inputs[i]
            elif key[0] == "sum":
                self._atoms[i] = self.poly(self.algebra.sums.get(i) or _from_key(key[1]))
            else:
                args = [self.poly(a) for a in self.algebra.call_args(i)]
                self._atoms[i] = (ca.SX.unary(key[1], args[0]) if len(args) == 1
                                  else ca.SX.binary(key[1], args[0], args[1]))
        return self._atoms[i]

    def poly(self, p: Poly) -> ca.SX:
        if self.algebra.options.pythagorean:
            p = self.algebra.pythagorean(p)
        p = {m: _snap(c, self.algebra.options.snap_ulps) for m, c in p.items()}
        if not p:
            return ca.SX(0)
        value, negative = self._tree(self.factorizer.tree(p))
        if not negative:
            return value
        if value.op() == ca.OP_TWICE:
            return value.dep(0) * ca.SX(-2.0)
        if value.op() == ca.OP_MUL:  # fold the sign into a literal factor
            for i in (0, 1):
                if value.dep(i).is_constant():
                    return value.dep(1 - i) * ca.SX(-float(value.dep(i)))
        return -value

    def _mono(self, mono: Monomial) -> tuple[ca.SX | None, ca.SX | None]:
        """Numerator and denominator products of ``mono`` (None when empty)."""
        num = den = None
        for atom, e in mono:
            x = self.atom(atom)
            for _ in range(abs(e)):
                if e > 0:
                    num = x if num is None else num * x
                else:
                    den = x if den is None else den * x
        return num, den

    def _tree(self, tree) -> tuple[ca.SX, bool]:
        """``(sx, negative)``: the value is ``-sx`` when ``negative``."""
        if tree[0] == "prod":
            (a, na), (b, nb) = (self._tree(child) for child in tree[1])
            return a * b, na ^ nb
        if tree[0] == "add":
            parts = [self._tree(child) for child in tree[1]]
            positive = [x for x, neg in parts if not neg]
            negative = [x for x, neg in parts if neg]
            total = (positive or negative)[0]
            for x in (positive or negative)[1:]:
                total = total + x
            for x in (negative if positive else []):
                total = total - x
            return total, not positive
        coef, mono = tree[1], tree[2]
        num, den = self._mono(mono)
        negative = coef < 0
        if tree[0] == "mul":
            child, child_negative = self._tree(tree[3])
            num = child if num is None else num * child
            negative ^= child_negative
        if abs(coef) != 1:
            literal = ca.SX(float(abs(coef)))
            num = literal if num is None else num * literal
        if num is None:
            num = ca.SX(1)
        return (num if den is None else num / den), negative


# --------------------------------------------------------------------------- entry points


def canonical(exprs: Sequence[ca.SX], symbols: Sequence[ca.SX],
              options: SimplifyOptions = SimplifyOptions()) -> tuple[Algebra, list[list[Poly]]]:
    """A new algebra and the canonical values of every nonzero of ``exprs``."""
    algebra = Algebra(options)
    return algebra, algebra.convert(exprs, symbols)


def rebuild(algebra: Algebra, values: Sequence[Sequence[Poly]], shapes,
            builder: "_Builder | None" = None) -> list[ca.SX]:
    """SX matrices (of ``shapes``, column-major nonzeros) of canonical values, sharing atoms."""
    builder = _Builder(algebra) if builder is None else builder
    builder.factorizer.divisions_tried = 0
    builder.factorizer.materialized = {a for vals in values for v in vals for m in v
                                       for a, _ in m if algebra.atoms[a][0] == "sum"}
    out = []
    for vals, shape in zip(values, shapes):
        entries = [builder.poly(v) for v in vals]
        out.append(ca.reshape(ca.vertcat(*entries), *shape) if entries else ca.SX(*shape))
    return list(ca.cse(out)) if out else out


def operations(exprs: Sequence[ca.SX], symbols: Sequence[ca.SX]) -> int:
    """Arithmetic operations of ``exprs`` as emitted (``codegen.emit.count_operations``)."""
    fn = ca.Function("count", list(symbols), [ca.densify(e) for e in exprs])
    return sum(count_operations(fn).values())


class Simplifier:
    """Passes 1-4 with one algebra and one builder for many calls: values simplified in
    different calls share atoms, sum factors and their SX (one computation each)."""

    def __init__(self, options: SimplifyOptions = SimplifyOptions()):
        self.algebra = Algebra(options)
        self.builder = _Builder(self.algebra)

    def __call__(self, exprs: Sequence[ca.SX] | ca.SX, symbols: Sequence[ca.SX]):
        """``exprs`` rewritten in terms of ``symbols``, or unchanged (cse'd) if the rewrite
        would not have fewer operations; the same type and shapes as ``exprs``, densified."""
        single = isinstance(exprs, (ca.SX, ca.DM)) or not isinstance(exprs, Sequence)
        items = [ca.densify(ca.SX(exprs))] if single else [ca.densify(ca.SX(e)) for e in exprs]
        symbols = list(symbols)
        before = list(ca.cse(items))
        if operations(before, symbols) > self.algebra.options.max_operations:
            return before[0] if single else before
        values = self.algebra.convert(items, symbols)
        result = rebuild(self.algebra, values, [e.shape for e in items], self.builder)
        if operations(result, symbols) > operations(before, symbols):
            result = before
        return result[0] if single else result


def simplify(exprs: Sequence[ca.SX] | ca.SX, symbols: Sequence[ca.SX],
             options: SimplifyOptions = SimplifyOptions()) -> list[ca.SX] | ca.SX:
    """``exprs`` rewritten by passes 1-4 in terms of ``symbols``, or unchanged if the rewrite
    would not have fewer operations.

    Parameters
    ----------
    exprs : one SX matrix or a sequence of them.
    symbols : every free symbol of ``exprs`` (purely symbolic SX).
    options : limits of the canonical form.

    Returns
    -------
    The same type and shapes as ``exprs``, densified.
    """
    return Simplifier(options)(exprs, symbols)

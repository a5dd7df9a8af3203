"""Expand a CasADi SX expression into a sum of products, collected and exact.

A :class:`Poly` maps monomials to :class:`fractions.Fraction` coefficients. A monomial is a
sorted tuple of ``(atom, exponent)``: an atom is a symbol's name (any integer exponent, so
``1/R`` is ``R^-1``) or ``sin(x)`` / ``cos(x)`` of a symbol ``x``, with ``cos^2 = 1 - sin^2``
applied so that ``cos`` keeps exponent 0 or 1: every trigonometric polynomial has one form.
Float constants of the graph enter exactly (``Fraction(float)``); algebraic cancellations are
therefore exact. Expressions outside this class (a division by a sum, ``sqrt``) raise
:class:`NotPolynomial`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca

Monomial = tuple[tuple[str, int], ...]


class NotPolynomial(ValueError):
    """The expression is not a polynomial in symbols, their inverses, and sin/cos."""


def is_trig(atom: str) -> bool:
    return atom.startswith(("sin(", "cos("))


def _mul_monomials(a: Monomial, b: Monomial) -> Monomial:
    powers = dict(a)
    for atom, e in b:
        powers[atom] = powers.get(atom, 0) + e
    return tuple(sorted((k, e) for k, e in powers.items() if e != 0))


class Poly:
    """A collected sum of ``coefficient * monomial`` (see the module docstring)."""

    __slots__ = ("terms",)

    def __init__(self, terms: dict[Monomial, Fraction] | None = None):
        self.terms = {m: c for m, c in (terms or {}).items() if c != 0}

    @classmethod
    def constant(cls, value) -> "Poly":
        return cls({(): Fraction(value)})

    @classmethod
    def atom(cls, name: str) -> "Poly":
        return cls({((name, 1),): Fraction(1)})

    def __add__(self, other: "Poly") -> "Poly":
        terms = dict(self.terms)
        for m, c in other.terms.items():
            terms[m] = terms.get(m, 0) + c
        return Poly(terms)

    def __neg__(self) -> "Poly":
        return Poly({m: -c for m, c in self.terms.items()})

    def __sub__(self, other: "Poly") -> "Poly":
        return self + (-other)

    def __mul__(self, other: "Poly") -> "Poly":
        terms: dict[Monomial, Fraction] = {}
        for ma, ca_ in self.terms.items():
            for mb, cb in other.terms.items():
                m = _mul_monomials(ma, mb)
                terms[m] = terms.get(m, 0) + ca_ * cb
        return Poly(terms).reduced()

    def power(self, n: int) -> "Poly":
        if n < 0:
            return self.inverse().power(-n)
        out = Poly.constant(1)
        for _ in range(n):
            out = out * self
        return out

    def inverse(self) -> "Poly":
        """``1 / self`` for a single monomial without trigonometric atoms."""
        if len(self.terms) != 1:
            raise NotPolynomial("division by a sum")
        (m, c), = self.terms.items()
        if any(is_trig(a) for a, _ in m):
            raise NotPolynomial("division by sin or cos")
        return Poly({tuple((a, -e) for a, e in m): 1 / c})

    def reduced(self) -> "Poly":
        """Apply ``cos(x)^2 = 1 - sin(x)^2`` until every cos has exponent 0 or 1."""
        terms: dict[Monomial, Fraction] = {}
        work = list(self.terms.items())
        while work:
            m, c = work.pop()
            high = next(((a, e) for a, e in m if a.startswith("cos(") and e >= 2), None)
            if high is None:
                terms[m] = terms.get(m, 0) + c
                continue
            atom, e = high
            sin_atom = "sin(" + atom[4:]
            rest = tuple((a, x) for a, x in m if a != atom) + ((atom, e - 2),)
            rest = tuple(sorted((a, x) for a, x in rest if x != 0))
            work.append((rest, c))
            work.append((_mul_monomials(rest, ((sin_atom, 2),)), -c))
        return Poly(terms)

    def __eq__(self, other) -> bool:
        return isinstance(other, Poly) and self.terms == other.terms

    def __repr__(self) -> str:
        return f"Poly({self.terms!r})"

    def substitute(self, values: dict[str, float]) -> "Poly":
        """Replace the atoms named in ``values`` by those numbers (exactly, then collected)."""
        terms: dict[Monomial, Fraction] = {}
        for m, c in self.terms.items():
            keep = []
            factor = Fraction(c)
            for atom, e in m:
                if atom in values:
                    factor *= Fraction(values[atom]) ** e
                else:
                    keep.append((atom, e))
            key = tuple(keep)
            terms[key] = terms.get(key, 0) + factor
        return Poly(terms)

    def split(self, is_state) -> dict[Monomial, "Poly"]:
        """Group by the part of each monomial whose atoms satisfy ``is_state``: that part ->
        the polynomial of the other atoms."""
        groups: dict[Monomial, dict[Monomial, Fraction]] = {}
        for m, c in self.terms.items():
            state = tuple((a, e) for a, e in m if is_state(a))
            rest = tuple((a, e) for a, e in m if not is_state(a))
            groups.setdefault(state, {})[rest] = groups.get(state, {}).get(rest, 0) + c
        return {k: Poly(v) for k, v in groups.items()}


def _sin_cos(arg: Poly) -> tuple[Poly, Poly]:
    """``(sin(arg), cos(arg))`` for an integer combination of symbols."""
    sin, cos = Poly(), Poly.constant(1)
    for m, c in arg.terms.items():
        if len(m) != 1 or m[0][1] != 1 or is_trig(m[0][0]) or c.denominator != 1:
            raise NotPolynomial("sin/cos of something other than an integer combination of "
                                "symbols")
        name = m[0][0]
        s1, c1 = Poly.atom(f"sin({name})"), Poly.atom(f"cos({name})")
        if c < 0:
            s1 = -s1
        for _ in range(abs(int(c))):
            sin, cos = sin * c1 + cos * s1, cos * c1 - sin * s1
    return sin, cos


def _unary(op: int, a: Poly) -> Poly:
    if op == ca.OP_ASSIGN:
        return a
    if op == ca.OP_NEG:
        return -a
    if op == ca.OP_SQ:
        return a * a
    if op == ca.OP_TWICE:
        return a + a
    if op == ca.OP_INV:
        return a.inverse()
    if op == ca.OP_SIN:
        return _sin_cos(a)[0]
    if op == ca.OP_COS:
        return _sin_cos(a)[1]
    raise NotPolynomial(f"SX operation {op}")


def _binary(op: int, a: Poly, b: Poly) -> Poly:
    if op == ca.OP_ADD:
        return a + b
    if op == ca.OP_SUB:
        return a - b
    if op == ca.OP_MUL:
        return a * b
    if op == ca.OP_DIV:
        return a * b.inverse()
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        if set(b.terms) - {()} or b.terms.get((), Fraction(0)).denominator != 1:
            raise NotPolynomial("power with an exponent that is not an integer constant")
        return a.power(int(b.terms.get((), 0)))
    raise NotPolynomial(f"SX operation {op}")


def expand(expr: ca.SX) -> list[Poly]:
    """The nonzeros of ``expr`` (column-major) as collected polynomials."""
    expr = ca.SX(expr)
    symbols = ca.symvar(expr)
    fn = ca.Function("expand", symbols, [ca.densify(expr)])
    work: list[Poly | None] = [None] * fn.sz_w()
    out: list[Poly] = [Poly() for _ in range(fn.nnz_out(0))]
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        ins, outs = fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            work[outs[0]] = Poly.atom(symbols[ins[0]].name())
        elif op == ca.OP_OUTPUT:
            out[outs[1]] = work[ins[0]]
        elif op == ca.OP_CONST:
            work[outs[0]] = Poly.constant(fn.instruction_constant(k))
        elif len(ins) > 1:
            work[outs[0]] = _binary(op, work[ins[0]], work[ins[1]])
        else:
            work[outs[0]] = _unary(op, work[ins[0]])
    return out


def to_sx(poly: Poly, symbols: dict[str, ca.SX]) -> ca.SX:
    """Rebuild ``poly`` as SX over ``symbols`` (names -> SX; ``sin(x)`` from ``x``), in the
    greedily factored form of :func:`factor` (fewer operations than the flat sum)."""
    def atom(name: str) -> ca.SX:
        if name.startswith("sin("):
            return ca.sin(symbols[name[4:-1]])
        if name.startswith("cos("):
            return ca.cos(symbols[name[4:-1]])
        return symbols[name]

    def build(f: Factored) -> ca.SX:
        total = ca.SX(0)
        for c, m, inner in f.terms:
            term = ca.SX(float(c))
            for name, e in m:
                term = term * (atom(name) ** e if e != 1 else atom(name))
            if inner is not None:
                term = term * build(inner)
            total = total + term
        return total

    return build(factor(poly))


@dataclass(frozen=True)
class Factored:
    """``sum of (coefficient * monomial * inner)``; ``inner`` None means 1."""

    terms: tuple[tuple[Fraction, Monomial, "Factored | None"], ...]


def factor(poly: Poly) -> Factored:
    """Greedy factorization: the power of an atom shared by the most terms is taken out
    first, recursively (ties: the higher power, then the name)."""
    terms = list(poly.terms.items())
    return Factored(tuple(_factor(terms)))


def _factor(terms):
    if len(terms) <= 1:
        return [(c, m, None) for m, c in terms]
    counts: dict[tuple[str, int], int] = {}
    for m, _ in terms:
        for atom_power in m:
            counts[atom_power] = counts.get(atom_power, 0) + 1
    best = max(counts.items(), key=lambda kv: (kv[1], abs(kv[0][1]), kv[0][0]), default=None)
    if best is None or best[1] < 2:
        return [(c, m, None) for m, c in sorted(terms, key=_term_order)]
    (atom, power), _ = best
    inside = [(tuple(x for x in m if x != (atom, power)), c) for m, c in terms
              if (atom, power) in m]
    outside = [(m, c) for m, c in terms if (atom, power) not in m]
    inner = _factor(inside)
    if len(inner) == 1:
        c, m, sub = inner[0]
        merged = (c, tuple(sorted(m + ((atom, power),))), sub)
    else:
        content = integer_content([c for c, _, _ in inner])
        inner = [(c / content, m, sub) for c, m, sub in inner]
        merged = (content, ((atom, power),), Factored(tuple(inner)))
    return [merged] + _factor(outside)


def integer_content(coefficients) -> Fraction:
    """The integer (with the sign when all are negative) that divides every coefficient."""
    sign = -1 if all(c < 0 for c in coefficients) else 1
    common = 0
    for c in coefficients:
        common = math.gcd(common, c.numerator) if c.denominator == 1 else 1
    return Fraction(sign * max(common, 1))


def _term_order(term):
    m, c = term
    return (c < 0, -sum(abs(e) for _, e in m), m)

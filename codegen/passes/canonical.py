"""The canonical form of :mod:`codegen.passes.simplify`: SX values as polynomials over atoms.

Every value of an expression is a *polynomial over atoms* with exact rational coefficients
(:class:`fractions.Fraction`, the exact value of each float constant).

* An **atom** is an input element (an SX symbol, by identity), a call that is not a polynomial
  operation (``sin``, ``sqrt``, ``fmax``, comparisons, ... of canonical arguments), or a **sum
  factor**: a primitive polynomial (content removed, leading coefficient 1) kept whole,
  because it is a divisor or because expanding it would cost more than it can save.
* A **monomial** is a product of atoms with nonzero integer exponents (negative: a divisor).
* Sums and products of canonical values are expanded and like terms collected, with two
  limits that keep shared subexpressions shared: a product is expanded only while it has at
  most ``max_terms`` terms, and a value with more than ``share_terms`` terms that is read more
  than once becomes a sum factor.

Each step is an identity of real arithmetic (wherever the divisors are nonzero): two values
with the same canonical form are equal functions, and a zero canonical form (modulo
``sin^2 + cos^2 = 1``, :meth:`Algebra.is_zero`) proves an expression zero.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from fractions import Fraction
from typing import Sequence

import casadi as ca

Monomial = tuple  #: ((atom id, exponent), ...) sorted by atom id, exponents nonzero
Poly = dict       #: {Monomial: Fraction}, no zero coefficients

_ONE: Monomial = ()


class SimplifyError(ValueError):
    """An expression that the passes cannot represent (e.g. a non-finite constant)."""


@dataclass(frozen=True)
class SimplifyOptions:
    """Limits of the canonical form.

    Attributes
    ----------
    max_terms : a product of sums is expanded only if the result has at most this many terms.
    share_terms : a value read more than once with more terms than this becomes a sum factor
        (computed once), instead of being expanded into each reader.
    pythagorean : apply pass 3 before factorization.
    max_power : integer powers ``x**k`` with ``|k| <= max_power`` are products; others atoms.
    snap_ulps : a coefficient within this many units in the last place of +-1 is written as
        +-1 (a product of rounded constants that is 1 in exact arithmetic, such as
        ``(R / 2d) (2 / R) d``); a relative change of at most ``snap_ulps * 2**-52``.
    max_operations : larger inputs are returned as they are (cse'd): the canonical form of a
        big expression can take long to build, for little gain.
    known_divisors : pass 4 tries the sums that the input multiplied or divided by.
    regroup : pass 4 groups the terms of a factored sum that share a factor.
    """

    max_terms: int = 48
    share_terms: int = 12
    pythagorean: bool = True
    max_power: int = 4
    snap_ulps: int = 4
    max_operations: int = 2000
    known_divisors: bool = True
    regroup: bool = True

    def __post_init__(self) -> None:
        if self.snap_ulps < 0:
            raise ValueError(f"snap_ulps: must be at least 0, got {self.snap_ulps}")
        for name in ("max_terms", "share_terms", "max_power"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be at least 1, got {getattr(self, name)}")


# --------------------------------------------------------------------------- polynomials


def _mono_mul(a: Monomial, b: Monomial, power: int = 1) -> Monomial:
    """``a * b**power``."""
    if not b:
        return a
    exps = dict(a)
    for atom, e in b:
        v = exps.get(atom, 0) + power * e
        if v:
            exps[atom] = v
        else:
            exps.pop(atom, None)
    return tuple(sorted(exps.items()))


def add_scaled(p: dict, q: dict, scale: Fraction = Fraction(1)) -> dict:
    """``p + scale q`` for maps of exact coefficients (a polynomial's monomials, or any keys),
    zero coefficients dropped."""
    out = dict(p)
    for m, c in q.items():
        v = out.get(m, 0) + scale * c
        if v:
            out[m] = v
        else:
            out.pop(m, None)
    return out


def _scale(p: Poly, c: Fraction) -> Poly:
    return {m: v * c for m, v in p.items()} if c else {}


def _mul(p: Poly, q: Poly) -> Poly:
    out: Poly = {}
    for m1, c1 in p.items():
        for m2, c2 in q.items():
            m = _mono_mul(m1, m2)
            v = out.get(m, 0) + c1 * c2
            if v:
                out[m] = v
            else:
                out.pop(m, None)
    return out


def _constant(value: float | Fraction) -> Poly:
    value = Fraction(value)
    return {_ONE: value} if value else {}


def _key(p: Poly) -> tuple:
    """A hashable canonical key of ``p`` (coefficients as integer pairs: fast to hash)."""
    return tuple(sorted((m, c.numerator, c.denominator) for m, c in p.items()))


def _from_key(key: tuple) -> Poly:
    return {m: Fraction(n, d) for m, n, d in key}


def content(p: Poly) -> tuple[Fraction, Monomial, Poly]:
    """``p = c * m * primitive``: ``m`` the Laurent gcd of the monomials (smallest exponent
    of each atom, absent counting as 0), ``c`` the leading coefficient of ``p / m``, so that
    the primitive part has leading coefficient 1 and no common monomial factor."""
    if not p:
        return Fraction(0), _ONE, {}
    atoms = sorted(set(a for m in p for a, _ in m))
    gcd = []
    for atom in atoms:
        e = min(dict(m).get(atom, 0) for m in p)  # > 0 only if every term has the atom
        if e:
            gcd.append((atom, e))
    gcd = tuple(gcd)
    reduced = {_mono_mul(m, gcd, -1): c for m, c in p.items()}
    lead = reduced[min(reduced)]
    return lead, gcd, {m: c / lead for m, c in reduced.items()}


# --------------------------------------------------------------------------- the algebra


class Algebra:
    """Atoms and canonical values of one set of input symbols.

    One algebra can convert many expressions: an input atom is an SX symbol element (by
    identity), so values converted at different times share atoms and normal forms.

    Parameters
    ----------
    options : :class:`SimplifyOptions`.
    """

    #: sums of at most this many terms that the input multiplies by are divisors to try
    DIVISOR_TERMS = 6

    def __init__(self, options: SimplifyOptions = SimplifyOptions()):
        self.options = options
        self.inputs: dict[int, ca.SX] = {}  # atom id -> the SX symbol element
        self.atoms: list[tuple] = []        # ("input", hash) | ("call", op, arg keys) | ("sum", key)
        self.sums: dict[int, Poly] = {}     # atom id of a sum factor -> its primitive polynomial
        self._index: dict[tuple, int] = {}
        self._call_args: dict[int, tuple[Poly, ...]] = {}
        self.divisors: dict[tuple, Poly] = {}  # primitive sums the input multiplied or divided by

    def _note_divisor(self, p: Poly) -> None:
        if 2 <= len(p) <= self.DIVISOR_TERMS:
            prim = content(p)[2]
            self.divisors.setdefault(_key(prim), prim)

    # atoms ------------------------------------------------------------------
    def atom(self, key: tuple, args: tuple[Poly, ...] = ()) -> int:
        """The id of the atom ``key`` (created on first use)."""
        if key not in self._index:
            self._index[key] = len(self.atoms)
            self.atoms.append(key)
            if key[0] == "call":
                self._call_args[self._index[key]] = args
        return self._index[key]

    def input(self, element: ca.SX) -> Poly:
        """A scalar SX symbol as a canonical value."""
        atom = self.atom(("input", element.element_hash()))
        self.inputs.setdefault(atom, element)   # keeps the node (and its hash) alive
        return {((atom, 1),): Fraction(1)}

    def call(self, op: int, args: tuple[Poly, ...]) -> Poly:
        """A non-polynomial operation ``op`` of canonical ``args``, as an atom."""
        return {((self.atom(("call", op, tuple(_key(a) for a in args)), args), 1),): Fraction(1)}

    def call_args(self, atom_id: int) -> tuple[Poly, ...]:
        return self._call_args[atom_id]

    def as_factor(self, p: Poly) -> Poly:
        """``p`` as a single term ``c m S`` (``S`` a sum factor), for products and divisors."""
        if len(p) <= 1:
            return p
        c, m, prim = content(p)
        if len(prim) == 1:  # p was c m times one monomial
            (pm,) = prim
            return {_mono_mul(m, pm): c}
        s = self.atom(("sum", _key(prim)))
        self.sums.setdefault(s, prim)
        return {_mono_mul(m, ((s, 1),)): c}

    # arithmetic ---------------------------------------------------------------
    def mul(self, p: Poly, q: Poly) -> Poly:
        """``p q``, expanded within ``max_terms``, else as a product of sum factors."""
        if not p or not q:
            return {}
        self._note_divisor(p)
        self._note_divisor(q)
        p, q = self._as_known_factor(p, q), self._as_known_factor(q, p)
        if set(p) == {_ONE} or set(q) == {_ONE}:
            return _mul(p, q)
        if len(p) * len(q) > self.options.max_terms and len(p) > 1 and len(q) > 1:
            p, q = self.as_factor(p), self.as_factor(q)
        elif len(p) * len(q) > self.options.max_terms:
            big = p if len(p) > 1 else q
            small = q if big is p else p
            big = self.as_factor(big)
            p, q = big, small
        return _mul(p, q)

    def _as_known_factor(self, p: Poly, other: Poly) -> Poly:
        """``p`` as ``c m S`` when its primitive part is a sum factor ``S`` that ``other``
        divides by, so that ``S`` cancels (else ``p`` unchanged)."""
        if len(p) < 2:
            return p
        divisors = {a for m in other for a, e in m if e < 0 and self.atoms[a][0] == "sum"}
        if not divisors:
            return p
        c, m, prim = content(p)
        atom = self._index.get(("sum", _key(prim)))
        if atom in divisors:
            return {_mono_mul(m, ((atom, 1),)): c}
        return p

    def reciprocal(self, p: Poly) -> Poly:
        """``1 / p``: the inverse of the content times the inverse of the primitive part."""
        if not p:
            raise SimplifyError("division by a value that is identically zero")
        self._note_divisor(p)
        single = self.as_factor(p)
        ((m, c),) = single.items()
        return {_mono_mul(_ONE, m, -1): 1 / c}

    def power(self, p: Poly, k: int) -> Poly:
        result = _constant(1)
        base = p if k > 0 else self.reciprocal(p)
        for _ in range(abs(k)):
            result = self.mul(result, base)
        return result

    def is_zero(self, p: Poly) -> bool:
        """Whether ``p`` is zero: its canonical form reduced modulo ``sin(t)^2 + cos(t)^2 = 1``
        (every ``sin(t)^k``, ``k >= 2``, rewritten through ``1 - cos(t)^2``: a normal form,
        so identities like ``sin^4 = (1 - cos^2)^2`` are found)."""
        return not self.trig_normal_form(p)

    def trig_normal_form(self, p: Poly) -> Poly:
        """``p`` with ``sin(t)^k`` (``k >= 2``) replaced by ``sin(t)^(k-2) (1 - cos(t)^2)``
        until no such power is left, for each argument ``t`` with both calls."""
        for sin_id, cos_id in self._trig_pairs():
            while True:
                high = [m for m in p if dict(m).get(sin_id, 0) >= 2]
                if not high:
                    break
                for m in high:
                    c = p[m]
                    lower = _mono_mul(m, ((sin_id, 2),), -1)
                    p = add_scaled(p, {m: c}, Fraction(-1))
                    p = add_scaled(p, {lower: c, _mono_mul(lower, ((cos_id, 2),)): -c})
        return p

    # Pythagorean collection ----------------------------------------------------
    def _trig_pairs(self) -> list[tuple[int, int]]:
        by_arg: dict[tuple, dict[int, int]] = {}
        for i, key in enumerate(self.atoms):
            if key[0] == "call" and key[1] in (ca.OP_SIN, ca.OP_COS):
                by_arg.setdefault(key[2], {})[key[1]] = i
        return [(d[ca.OP_SIN], d[ca.OP_COS]) for d in by_arg.values() if len(d) == 2]

    def pythagorean(self, p: Poly) -> Poly:
        """Pass 3 on ``p``: pairs ``c sin(t)^2 m + c cos(t)^2 m`` become ``c m`` (repeatedly)."""
        pairs = self._trig_pairs()
        changed = bool(pairs)
        while changed:
            changed = False
            for sin_id, cos_id in pairs:
                for m in sorted(p):
                    exps = dict(m)
                    if exps.get(sin_id, 0) < 2 or m not in p:
                        continue
                    exps[sin_id] -= 2
                    rest = tuple(sorted((a, e) for a, e in exps.items() if e))
                    partner = _mono_mul(rest, ((cos_id, 2),))
                    if partner not in p:
                        continue
                    if p[m] != p[partner]:
                        continue  # c sin^2 + c' cos^2: rewriting keeps two terms, not done
                    c = p[m]
                    p = add_scaled(p, {m: c, partner: c}, Fraction(-1))
                    p = add_scaled(p, {rest: c})
                    changed = True
        return p

    # conversion from SX ---------------------------------------------------------
    def convert(self, exprs: Sequence[ca.SX], symbols: Sequence[ca.SX]) -> list[list[Poly]]:
        """Canonical values of the nonzeros (column-major) of each of ``exprs``, whose free
        symbols are among ``symbols``."""
        symbols = [ca.SX(s) for s in symbols]
        fn = ca.Function("canonical", symbols, [ca.densify(ca.SX(e)) for e in exprs])
        elements = [[ca.vec(s)[k] for k in range(s.numel())] for s in symbols]
        return self._from_function(fn, elements)

    def _from_function(self, fn: ca.Function, elements) -> list[list[Poly]]:
        version: dict[int, int] = {}
        reads: Counter = Counter()
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            if op not in (ca.OP_INPUT, ca.OP_CONST):
                for slot in fn.instruction_input(k):
                    reads[(slot, version.get(slot, 0))] += 1
            if op != ca.OP_OUTPUT:
                slot = fn.instruction_output(k)[0]
                version[slot] = version.get(slot, 0) + 1
        work: dict[int, Poly] = {}
        version.clear()
        outputs = [[{} for _ in range(fn.nnz_out(i))] for i in range(fn.n_out())]
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            ins, outs = fn.instruction_input(k), fn.instruction_output(k)
            if op == ca.OP_OUTPUT:
                outputs[outs[0]][outs[1]] = work[ins[0]]
                continue
            value = (self.input(elements[ins[0]][ins[1]]) if op == ca.OP_INPUT
                     else self._instruction(fn, k, op, ins, work))
            slot = outs[0]
            version[slot] = version.get(slot, 0) + 1
            if len(value) > self.options.share_terms and reads[(slot, version[slot])] > 1:
                value = self.as_factor(value)
            work[slot] = value
        return outputs

    def _instruction(self, fn, k, op, ins, work) -> Poly:
        if op == ca.OP_CONST:
            value = fn.instruction_constant(k)
            if value != value or value in (float("inf"), float("-inf")):
                raise SimplifyError(f"non-finite constant {value!r}")
            return _constant(value)
        a = work[ins[0]]
        b = work[ins[1]] if len(ins) > 1 else None
        if op == ca.OP_ASSIGN:
            return a
        if op == ca.OP_ADD:
            return add_scaled(a, b)
        if op == ca.OP_SUB:
            return add_scaled(a, b, Fraction(-1))
        if op == ca.OP_NEG:
            return _scale(a, Fraction(-1))
        if op == ca.OP_TWICE:
            return _scale(a, Fraction(2))
        if op == ca.OP_MUL:
            return self.mul(a, b)
        if op == ca.OP_SQ:
            return self.mul(a, a)
        if op == ca.OP_DIV:
            return self.mul(a, self.reciprocal(b))
        if op == ca.OP_INV:
            return self.reciprocal(a)
        if op == ca.OP_CONSTPOW and set(b) <= {_ONE}:
            exponent = b.get(_ONE, Fraction(0))
            if exponent.denominator == 1 and abs(exponent) <= self.options.max_power:
                return self.power(a, int(exponent)) if exponent else _constant(1)
        args = (a,) if b is None else (a, b)
        return self.call(op, args)

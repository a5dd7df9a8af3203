"""Readable text and LaTeX of collected polynomials (``polynomial.Poly``).

Each entry is grouped by its state part (powers of sin(alpha), cos(alpha), eta), and each
group's coefficient, a polynomial in the description's quantities, is factored greedily
(``polynomial.factor``), so that ``d^2 m_a + d^2 m_b + R^2 m_w`` prints as
``d^2 (m_a + m_b) + R^2 m_w``.
"""
from __future__ import annotations

import re
from fractions import Fraction

from mkrobot.model.mechanics.polynomial import (Factored, Monomial, Poly, factor,
                                                integer_content)

_STATE_ORDER = ("sin(alpha)", "cos(alpha)", "eta1", "eta2", "eta3")


class _Style:
    def atom(self, name: str) -> str:
        raise NotImplementedError

    def power(self, base: str, e: int, name: str) -> str:
        raise NotImplementedError

    def product(self, factors: list[str]) -> str:
        raise NotImplementedError

    def fraction(self, num: str, den: str) -> str:
        raise NotImplementedError

    def group(self, text: str) -> str:
        raise NotImplementedError


class _Text(_Style):
    def atom(self, name):
        return name

    def power(self, base, e, name):
        return base if e == 1 else f"{base}^{e}"

    def product(self, factors):
        return " ".join(factors)

    def fraction(self, num, den):
        return f"{num}/{den}" if " " not in den else f"{num}/({den})"

    def group(self, text):
        return f"({text})"


_GREEK = {"alpha": r"\alpha", "eta1": r"\eta_1", "eta2": r"\eta_2", "eta3": r"\eta_3"}


class _Latex(_Style):
    def atom(self, name):
        if name.startswith(("sin(", "cos(")):
            return "\\" + name[:3] + " " + _GREEK.get(name[4:-1], name[4:-1])
        if name in _GREEK:
            return _GREEK[name]
        base, _, sub = name.partition("_")
        if not sub:
            return name
        sub = sub if len(sub) == 1 else r"\mathrm{" + sub.replace("_", r"\_") + "}"
        return f"{base}_{{{sub}}}"

    def power(self, base, e, name):
        if e == 1:
            return base
        if name.startswith(("sin(", "cos(")):
            fn, _, arg = base.partition(" ")
            return f"{fn}^{{{e}}} {arg}"
        return f"{base}^{{{e}}}"

    def product(self, factors):
        return r" \, ".join(factors)

    def fraction(self, num, den):
        return rf"\frac{{{num}}}{{{den}}}"

    def group(self, text):
        return rf"\left({text}\right)"


def _atom_order(item):
    name, _ = item
    state = name in _STATE_ORDER
    return (state, _STATE_ORDER.index(name) if state else 0, name)


def _render_term(coef: Fraction, mono: Monomial, inner: Factored | None, style: _Style):
    """``(sign, text)`` of one term; text has no leading sign."""
    sign = -1 if coef < 0 else 1
    coef = abs(coef)
    num_atoms, den_atoms = [], []
    for name, e in sorted(mono, key=_atom_order):
        (num_atoms if e > 0 else den_atoms).append(style.power(style.atom(name), abs(e), name))
    factors = []
    if coef.numerator != 1 or (not num_atoms and inner is None):
        factors.append(str(coef.numerator))
    factors += num_atoms
    if inner is not None:
        factors.append(style.group(_render(inner, style)))
    num = style.product(factors) if factors else "1"
    den_parts = ([str(coef.denominator)] if coef.denominator != 1 else []) + den_atoms
    text = style.fraction(num, style.product(den_parts)) if den_parts else num
    return sign, text


def _render(f: Factored, style: _Style) -> str:
    if not f.terms:
        return "0"
    out = []
    for i, (c, m, inner) in enumerate(f.terms):
        sign, text = _render_term(c, m, inner, style)
        if i == 0:
            out.append(f"-{text}" if sign < 0 else text)
        else:
            out.append(f"{'-' if sign < 0 else '+'} {text}")
    return " ".join(out)


def _is_state(atom: str) -> bool:
    return atom in _STATE_ORDER or atom == "alpha"


def _grouped(poly: Poly, style: _Style) -> str:
    """Group by the state part, factor each coefficient, and render."""
    groups = poly.split(_is_state)
    if not groups:
        return "0"
    terms = []
    for state in sorted(groups, key=lambda m: (sum(e for _, e in m), sorted(m, key=_atom_order))):
        coefficient = groups[state]
        factored = factor(coefficient)
        if len(factored.terms) == 1:
            c, m, inner = factored.terms[0]
            terms.append((c, tuple(sorted(m + state)), inner))
        else:
            content = integer_content([c for c, _, _ in factored.terms])
            inner = Factored(tuple((c / content, m, sub) for c, m, sub in factored.terms))
            if state:
                terms.append((content, state, inner))
            else:
                terms.extend(factored.terms)
    return _render(Factored(tuple(terms)), style)


def _form(poly: Poly, style: _Style, by_state: bool) -> str:
    return _grouped(poly, style) if by_state else _render(factor(poly), style)


def text(poly: Poly, by_state: bool = True) -> str:
    """Plain text, e.g. ``d^2 (m_axle + m_body) + R^2 m_w + m_body z_body^2 sin^2(alpha)``.

    ``by_state`` groups by the state part first (inertia); otherwise the whole polynomial
    is factored greedily (forces, where a common ``m l sin(alpha)`` reads better).
    """
    return re.sub(r"(sin|cos)\(alpha\)\^(\d+)", r"\1^\2(alpha)",
                  _form(poly, _Text(), by_state))


def latex(poly: Poly, by_state: bool = True) -> str:
    """LaTeX of the same form as :func:`text`."""
    return _form(poly, _Latex(), by_state)

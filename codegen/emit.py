"""CasADi SX Functions to straight-line C, deterministic and float-clean.

Each Function becomes one C function ``void NAME(const T *in0, ..., T *out0, ...)`` over
dense inputs and outputs, one statement per SX instruction, work values in local scalars
(no work arrays, no malloc, no global state). With precision f32 every literal is a float
literal and every math call the float variant (``sinf``, ``sqrtf``): no double arithmetic.
There is no ``==`` or ``!=`` on floating point (``-Wfloat-equal``): equality is written as the
pair of ordered comparisons that IEEE 754 defines it by, ``(x <= y) && (x >= y)``, which is
false for NaN as ``==`` is. With ``EmitOptions.sincos`` every sine and cosine goes through the
sincos of :mod:`codegen.sincos`, emitted once before the kernels, one call for the sine and the
cosine of the same value. The text keeps to MISRA C:2012's required rules (one declaration per
line, every operand of ``&&``, ``||`` and ``?:`` parenthesized).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import casadi as ca
import numpy as np

from codegen.passes.fold import OP_SELECT
from codegen.options import EmitOptions, Precision

_BINARY = {ca.OP_ADD: "{a} + {b}", ca.OP_SUB: "{a} - {b}", ca.OP_MUL: "{a} * {b}",
           ca.OP_DIV: "{a} / {b}"}
_UNARY = {ca.OP_ASSIGN: "{a}", ca.OP_NEG: "-{a}", ca.OP_SQ: "{a} * {a}",
          ca.OP_TWICE: "{a} + {a}", ca.OP_INV: "{one} / {a}"}
_MATH1 = {ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan",
          ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_ASIN: "asin", ca.OP_ACOS: "acos",
          ca.OP_ATAN: "atan", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_TANH: "tanh",
          ca.OP_FABS: "fabs", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_ERF: "erf"}
_MATH2 = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMIN: "fmin",
          ca.OP_FMAX: "fmax", ca.OP_FMOD: "fmod", ca.OP_COPYSIGN: "copysign",
          ca.OP_HYPOT: "hypot"}
_ORDERED = {ca.OP_LT: "<", ca.OP_LE: "<="}
#: Equality tests as ordered comparisons ({eq} is ``a == b``, {za} ``a == 0``, {zb} ``b == 0``).
_EQUALITY = {ca.OP_EQ: "{eq} ? {one} : {zero}", ca.OP_NE: "{eq} ? {zero} : {one}",
             ca.OP_NOT: "{za} ? {one} : {zero}", ca.OP_AND: "({za} || {zb}) ? {zero} : {one}",
             ca.OP_OR: "({za} && {zb}) ? {zero} : {one}",
             ca.OP_IF_ELSE_ZERO: "{za} ? {zero} : {b}"}

#: Operation kinds reported by :func:`count_operations`.
_KIND = {ca.OP_ADD: "add", ca.OP_SUB: "add", ca.OP_NEG: "add", ca.OP_TWICE: "add",
         ca.OP_MUL: "mul", ca.OP_SQ: "mul", ca.OP_DIV: "div", ca.OP_INV: "div",
         ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin/cos", ca.OP_COS: "sin/cos"}
_FREE = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_ASSIGN, ca.OP_PARAMETER}


class EmitError(ValueError):
    """A Function that this emitter cannot write as C."""


def format_literal(value: float, real: Precision) -> str:
    """A C literal of ``real``'s type that rounds to the same value as ``value`` does.

    f32 literals are the shortest decimal of the float32 value with an ``f`` suffix.
    """
    if not np.isfinite(value):
        raise EmitError(f"non-finite constant {value!r} in the expression graph")
    if real.literal_suffix == "f":
        if not abs(value) <= float(np.finfo(np.float32).max):
            raise EmitError(f"constant {value!r} overflows float")
        text = str(np.float32(value))
    else:
        text = repr(float(value))
    if not any(ch in text for ch in ".en"):
        text += ".0"
    text += real.literal_suffix
    return f"({text})" if text.startswith("-") else text


def _check_dense(fn: ca.Function) -> None:
    for i in range(fn.n_in()):
        if not fn.sparsity_in(i).is_dense():
            raise EmitError(f"{fn.name()}: input {fn.name_in(i)} is not dense")
    for i in range(fn.n_out()):
        if not fn.sparsity_out(i).is_dense():
            raise EmitError(f"{fn.name()}: output {fn.name_out(i)} is not dense (densify it)")
    if not fn.is_a("SXFunction"):
        raise EmitError(f"{fn.name()}: only SX Functions can be emitted")


@dataclass(frozen=True)
class Instruction:
    """One statement of an emitted program: ``outs[0] = op(ins)`` over work slots."""

    op: int
    ins: tuple[int, ...]
    outs: tuple[int, ...]
    constant: float = 0.0   #: the value of OP_CONST; the reciprocal divisor for folded DIV


def program(fn: ca.Function, as_emitted: bool = True) -> list[Instruction]:
    """The SX algorithm of ``fn``; ``as_emitted`` rewrites it as it is emitted (exact up to
    rounding):

    1. sums, differences and constant multiples are re-expressed from their exact linear
       forms where that saves operations, a value whose exact linear form or monomial an
       earlier value has is read from that one (:mod:`codegen.passes.share`), sums ``x (a + b) +- y (a
       - b)`` over the same ``x, y`` written over ``x + y`` and ``x - y`` (:mod:`codegen.passes.pairs`),
       ``if_else`` becomes one selection
       (``fold.OP_SELECT``; :mod:`codegen.passes.fold`), the arguments of sin and cos computed in
       time for paired calls, the program ordered depth first for fewer live values
       (:mod:`codegen.passes.schedule`), work slots reassigned;
    2. a division by a constant becomes a multiplication by its reciprocal
       (``OP_MUL`` with ``ins = (a,)`` and the reciprocal in ``constant``);
    3. divisions by the same value share one reciprocal (``OP_INV``), held in a fresh slot;
    4. instructions whose result is never read are dropped.
    """
    raw = []
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        value = fn.instruction_constant(k) if op == ca.OP_CONST else 0.0
        raw.append(Instruction(op, tuple(fn.instruction_input(k)),
                               tuple(fn.instruction_output(k)), value))
    if not as_emitted:
        return raw
    from codegen.passes.fold import fold_linear, from_ssa, fuse_selects, to_ssa
    from codegen.passes.schedule import depth_first, hoist_trig_arguments
    from codegen.passes.pairs import collect_pairs
    from codegen.passes.share import share_equal_forms

    nodes = fuse_selects(collect_pairs(share_equal_forms(fold_linear(to_ssa(raw)))))
    nodes = depth_first(hoist_trig_arguments(nodes))
    folded = from_ssa(nodes, Instruction)
    slots = 1 + max((ins.outs[0] for ins in folded if ins.op != ca.OP_OUTPUT), default=-1)
    return _drop_dead(_share_reciprocals(_fold_constant_divisions(folded), slots))


def _fold_constant_divisions(program: list[Instruction]) -> list[Instruction]:
    constants: dict[int, float] = {}
    result = []
    for ins in program:
        if ins.op == ca.OP_DIV and constants.get(ins.ins[1], 0.0) != 0.0:
            result.append(Instruction(ca.OP_MUL, ins.ins[:1], ins.outs,
                                       1.0 / constants[ins.ins[1]]))
        else:
            result.append(ins)
        if ins.op != ca.OP_OUTPUT:
            constants.pop(ins.outs[0], None)
            if ins.op == ca.OP_CONST:
                constants[ins.outs[0]] = ins.constant
    return result


def _share_reciprocals(program: list[Instruction], first_free_slot: int) -> list[Instruction]:
    version: dict[int, int] = {}
    keys = []  # the (slot, version) of each division's denominator
    for ins in program:
        keys.append((ins.ins[1], version.get(ins.ins[1], 0)) if ins.op == ca.OP_DIV else None)
        if ins.op != ca.OP_OUTPUT:
            version[ins.outs[0]] = version.get(ins.outs[0], 0) + 1
    uses = Counter(k for k in keys if k is not None)
    reciprocal: dict[tuple[int, int], int] = {}
    result = []
    for ins, key in zip(program, keys):
        if key is None or uses[key] < 2:
            result.append(ins)
            continue
        if key not in reciprocal:
            reciprocal[key] = first_free_slot + len(reciprocal)
            result.append(Instruction(ca.OP_INV, (key[0],), (reciprocal[key],)))
        result.append(Instruction(ca.OP_MUL, (ins.ins[0], reciprocal[key]), ins.outs))
    return result


def _drop_dead(program: list[Instruction]) -> list[Instruction]:
    live: set[int] = set()
    kept = []
    for ins in reversed(program):
        if ins.op == ca.OP_OUTPUT:
            live.add(ins.ins[0])
        elif ins.outs[0] in live:
            live.discard(ins.outs[0])
            if ins.op not in (ca.OP_INPUT, ca.OP_CONST):
                live.update(ins.ins)
        else:
            continue
        kept.append(ins)
    return kept[::-1]


def _equal(a: str, b: str) -> str:
    """``a == b`` in C without ``==`` on floating point (same result for NaN and signed zeros)."""
    return f"(({a} <= {b}) && ({a} >= {b}))"


def _statement(fn: ca.Function, ins: Instruction, real: Precision) -> str:
    op, outs = ins.op, ins.outs
    if op == ca.OP_INPUT:
        return f"w{outs[0]} = in{ins.ins[0]}[{ins.ins[1]}];"
    if op == ca.OP_OUTPUT:
        return f"out{outs[0]}[{outs[1]}] = w{ins.ins[0]};"
    if op == ca.OP_CONST:
        return f"w{outs[0]} = {format_literal(ins.constant, real)};"
    a = f"w{ins.ins[0]}" if ins.ins else ""
    b = f"w{ins.ins[1]}" if len(ins.ins) > 1 else format_literal(ins.constant, real)
    one, zero = format_literal(1.0, real), format_literal(0.0, real)
    if op in _BINARY:
        rhs = _BINARY[op].format(a=a, b=b)
    elif op in _UNARY:
        rhs = _UNARY[op].format(a=a, one=one)
    elif op in _MATH1:
        rhs = f"{_MATH1[op]}{real.math_suffix}({a})"
    elif op in _MATH2:
        rhs = f"{_MATH2[op]}{real.math_suffix}({a}, {b})"
    elif op in _ORDERED:
        rhs = f"({a} {_ORDERED[op]} {b}) ? {one} : {zero}"
    elif op in _EQUALITY:
        rhs = _EQUALITY[op].format(eq=_equal(a, b), za=_equal(a, zero), zb=_equal(b, zero),
                                   b=b, one=one, zero=zero)
    elif op == ca.OP_SIGN:
        rhs = f"({a} > {zero}) ? {one} : (({a} < {zero}) ? -{one} : {zero})"
    elif op == OP_SELECT:
        rhs = f"{_equal(a, zero)} ? w{ins.ins[2]} : {b}"
    else:
        raise EmitError(f"{fn.name()}: SX operation {op} has no C form here")
    return f"w{outs[0]} = {rhs};"


def sincos_name(options: EmitOptions, pair: bool = False) -> str:
    """The name of the sincos that kernels emitted with ``options.sincos`` call (``pair``:
    the one for two arguments)."""
    return f"{options.prefix}sincos{'2' if pair else ''}_{options.precision}"


def _trig_calls(instructions: list[Instruction]):
    """Where the sincos calls go: ``(calls, groups)``, ``calls`` instruction index -> the
    groups that a call there computes (one or two), ``groups`` (slot, value) -> group number,
    one group per value that a SIN or COS reads. Groups are paired in order of first use
    where the second's argument is computed before the first's first use."""
    version: dict[int, int] = {}
    defined_at: dict[int, int] = {}
    first: dict[tuple[int, int], int] = {}
    source: dict[tuple[int, int], int] = {}
    for k, ins in enumerate(instructions):
        if ins.op in (ca.OP_SIN, ca.OP_COS):
            key = (ins.ins[0], version.get(ins.ins[0], 0))
            if key not in first:
                first[key], source[key] = k, defined_at.get(ins.ins[0], -1)
        if ins.op != ca.OP_OUTPUT:
            version[ins.outs[0]] = version.get(ins.outs[0], 0) + 1
            defined_at[ins.outs[0]] = k
    keys = sorted(first, key=first.get)
    calls: dict[int, tuple[int, ...]] = {}
    g = 0
    while g < len(keys):
        if g + 1 < len(keys) and source[keys[g + 1]] < first[keys[g]]:
            calls[first[keys[g]]] = (g, g + 1)
            g += 2
        else:
            calls[first[keys[g]]] = (g,)
            g += 1
    return calls, {key: n for n, key in enumerate(keys)}


def emit_function(fn: ca.Function, name: str, options: EmitOptions) -> str:
    """C definition of ``fn`` named ``options.prefix + name``.

    The signature lists the inputs (``const T *in0 ...``) then the outputs (``T *out0 ...``),
    each dense, column-major; a comment maps them to the Function's names and sizes.
    """
    _check_dense(fn)
    real = options.real
    T = real.c_type
    params = [f"const {T} *in{i}" for i in range(fn.n_in())]
    params += [f"{T} *out{i}" for i in range(fn.n_out())]
    doc = ", ".join(f"in{i} = {fn.name_in(i)}[{fn.nnz_in(i)}]" for i in range(fn.n_in()))
    doc += "; " + ", ".join(f"out{i} = {fn.name_out(i)}[{fn.nnz_out(i)}]"
                            for i in range(fn.n_out()))
    body = []
    used = set()
    instructions = program(fn)
    calls, groups = _trig_calls(instructions) if options.sincos else ({}, {})
    version: dict[int, int] = {}
    for k, ins in enumerate(instructions):
        if ins.op != ca.OP_OUTPUT:
            used.add(ins.outs[0])
        if k in calls:
            members = calls[k]
            args = {n: slot for (slot, _), n in groups.items() if n in members}
            if len(members) == 2:
                a, b = members
                body.append(f"  {sincos_name(options, pair=True)}(w{args[a]}, w{args[b]}, "
                            f"&s{a}, &c{a}, &s{b}, &c{b});")
            else:
                body.append(f"  {sincos_name(options)}(w{args[members[0]]}, &s{members[0]}, "
                            f"&c{members[0]});")
        if ins.op in (ca.OP_SIN, ca.OP_COS) and options.sincos:
            g = groups[(ins.ins[0], version.get(ins.ins[0], 0))]
            body.append(f"  w{ins.outs[0]} = {'s' if ins.op == ca.OP_SIN else 'c'}{g};")
        else:
            body.append("  " + _statement(fn, ins, real))
        if ins.op != ca.OP_OUTPUT:
            version[ins.outs[0]] = version.get(ins.outs[0], 0) + 1
    called = sorted(groups.values())
    decl = [f"  {T} w{i};" for i in sorted(used)]
    decl += [f"  {T} {v}{g};" for g in called for v in "sc"]
    storage = "static " if options.static else ""
    return (f"/* {fn.name()}: {doc} */\n"
            f"{storage}void {options.prefix}{name}({', '.join(params)})\n{{\n"
            + "\n".join(decl + body) + "\n}\n")


def _uses(fn: ca.Function, ops) -> bool:
    return any(fn.instruction_id(k) in ops for k in range(fn.n_instructions()))


def includes(kernels: list["Kernel"], options: EmitOptions) -> tuple[str, ...]:
    """The standard headers that :func:`emit_kernels` text needs, e.g. ``("<math.h>",)``."""
    trig = any(_uses(k.function, (ca.OP_SIN, ca.OP_COS)) for k in kernels)
    other = set(_MATH1) - ({ca.OP_SIN, ca.OP_COS} if options.sincos else set())
    libm = any(_uses(k.function, other | set(_MATH2)) for k in kernels)
    headers = []
    if libm or (trig and options.sincos and options.precision == "f64"):
        headers.append("<math.h>")
    if trig and options.sincos:
        headers.append("<stdint.h>")
    return tuple(headers)


def count_operations(fn: ca.Function, as_emitted: bool = True) -> dict[str, int]:
    """Operations of ``fn`` by kind: add (incl. sub, neg), mul (incl. square), div (incl.
    reciprocal), sqrt, sin/cos, other; inputs, outputs, constants and copies are free.

    ``as_emitted`` counts the program this module writes (constant divisions folded,
    reciprocals shared, dead code dropped); otherwise CasADi's own algorithm.
    """
    counts = Counter({"add": 0, "mul": 0, "div": 0, "sqrt": 0, "sin/cos": 0, "other": 0})
    for ins in program(fn, as_emitted):
        if ins.op not in _FREE:
            counts[_KIND.get(ins.op, "other")] += 1
    return dict(counts)


@dataclass(frozen=True)
class Kernel:
    """A Function to emit under ``name``."""

    name: str
    function: ca.Function


def emit_kernels(kernels: list[Kernel], options: EmitOptions) -> str:
    """The C definitions of ``kernels`` in order, separated by blank lines; with
    ``options.sincos`` the sincos they call comes first (internal linkage)."""
    parts = [emit_function(k.function, k.name, options) for k in kernels]
    if options.sincos and any(_uses(k.function, (ca.OP_SIN, ca.OP_COS)) for k in kernels):
        from codegen.sincos import source_for

        paired = any(f"{sincos_name(options, pair=True)}(" in part for part in parts)
        parts.insert(0, source_for(options.real, sincos_name(options),
                                   sincos_name(options, pair=True) if paired else None))
    return "\n".join(parts)


#: Operations after which a NaN or +-inf operand always gives a NaN or +-inf result, for
#: every value of the other operand (position 0 only for DIV: x / inf = 0).
_PRESERVING = {ca.OP_ADD: (0, 1), ca.OP_SUB: (0, 1), ca.OP_MUL: (0, 1), ca.OP_DIV: (0,),
               ca.OP_NEG: (0,), ca.OP_SQ: (0,), ca.OP_TWICE: (0,), ca.OP_ASSIGN: (0,),
               ca.OP_SQRT: (0,), ca.OP_SIN: (0,), ca.OP_COS: (0,), ca.OP_TAN: (0,)}


def non_finite_propagation(fn: ca.Function, outputs=None) -> list[list[bool]]:
    """For each input nonzero of ``fn``: does a NaN or +-inf there always make some output
    non-finite, whatever the other inputs are?

    Proven along paths of operations in ``_PRESERVING`` in the emitted program; False means
    "not proven" (the caller should check that input explicitly). ``outputs`` (indices)
    limits "some output" to those the caller checks; default all.
    """
    checked = range(fn.n_out()) if outputs is None else set(outputs)
    offsets = np.cumsum([0] + [fn.nnz_in(i) for i in range(fn.n_in())])
    taint: dict[int, int] = {}
    reached = 0
    for ins in program(fn):
        if ins.op == ca.OP_INPUT:
            taint[ins.outs[0]] = 1 << int(offsets[ins.ins[0]] + ins.ins[1])
        elif ins.op == ca.OP_OUTPUT:
            if ins.outs[0] in checked:
                reached |= taint.get(ins.ins[0], 0)
        else:
            mask = 0
            for position in _PRESERVING.get(ins.op, ()):
                if position < len(ins.ins):
                    mask |= taint.get(ins.ins[position], 0)
            taint[ins.outs[0]] = mask
    return [[bool(reached >> int(offsets[i] + k) & 1) for k in range(fn.nnz_in(i))]
            for i in range(fn.n_in())]

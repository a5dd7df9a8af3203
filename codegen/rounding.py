"""First-order bounds of the rounding error of a straight-line program.

A program computes ``w_k = op_k(...)`` and, in floating point, ``w_k (1 + delta_k)``. To
first order in the unit roundoff ``u`` (``2**-53`` for double, ``2**-24`` for float), the
error of an output ``y`` is then bounded by

    |y_computed - y| <= u * sum_k f_k |dy/dw_k| |w_k|                                   (1)

with ``f_k`` the relative error of instruction k in units of u (:class:`RoundingModel`):
one for ``+ - * /``, reciprocal, square and sqrt (IEEE: correctly rounded); ``2 libm_ulps``
for sin, cos and the other library functions (one ulp is at most 2u of the value);
``constant`` for a literal (it is the rounded value of an exact constant); for sin and cos
emitted through :mod:`codegen.sincos`, its proven absolute error instead (:class:`TrigError`,
``|dy/dw_k|`` times that bound); zero for exact operations (negation, doubling, copies, fabs, comparisons, selections: a rounding that
flips a comparison is outside this first-order bound). A folded division
by a constant carries both its product's rounding and the rounding of the reciprocal.

One second-order term is kept: a sine or cosine whose argument carries the absolute error
``e`` (a first-order forward bound, accumulated like (1) from the inputs on) is off by up to
``|f'| e + e**2 / 2``, since ``|f''| <= 1``. Where ``f' = 0`` (a cosine near +-1) and the argument
is large (its rounding ``u |x|`` is then large), the second term is all there is.

:func:`error_bound` evaluates (1) at points by reverse mode: the sensitivities ``dy/dw_k``
are accumulated backwards through the program.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from codegen.emit import Instruction, program
from codegen.passes.fold import OP_SELECT
from codegen.interpret import as_inputs, run_program
from codegen.options import EmitOptions

_EXACT = {ca.OP_ASSIGN, ca.OP_NEG, ca.OP_TWICE, ca.OP_FABS, ca.OP_LT, ca.OP_LE, ca.OP_EQ,
          ca.OP_NE, ca.OP_NOT, ca.OP_IF_ELSE_ZERO, ca.OP_FMIN, ca.OP_FMAX, ca.OP_INPUT,
          OP_SELECT}
_ARITHMETIC = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_INV, ca.OP_SQ, ca.OP_SQRT}
_LIBM = {ca.OP_SIN, ca.OP_COS, ca.OP_TAN, ca.OP_EXP, ca.OP_LOG, ca.OP_POW, ca.OP_CONSTPOW,
         ca.OP_ATAN2}


@dataclass(frozen=True)
class TrigError:
    """The absolute error of an emitted sin and cos, in units of the unit roundoff.

    Attributes
    ----------
    fast : bound where ``|x| <= limit`` [u].
    limit : where the fast path ends.
    large : bound beyond ``limit`` [u]; None where libm's sin and cos answer there (their
        relative error, :attr:`RoundingModel.libm_ulps`).
    """

    fast: float
    limit: float
    large: float | None = None


@dataclass(frozen=True)
class RoundingModel:
    """Relative error of each kind of instruction, in units of the unit roundoff.

    Attributes
    ----------
    libm_ulps : error of sin, cos and the other library functions [ulp of the result].
    constant : error of a literal [u]: 1 when it is the correctly rounded value of the exact
        constant; more when the constant was itself computed in floating point.
    trig : the emitted sincos's absolute error (None: sin and cos from libm).
    """

    libm_ulps: float = 1.0
    constant: float = 1.0
    trig: TrigError | None = None

    def absolute(self, ins: Instruction, argument: np.ndarray, value: np.ndarray):
        """The absolute error [u] of a sin or cos through :attr:`trig` at ``argument``, or
        None for an instruction whose error is relative (:meth:`factor`)."""
        if self.trig is None or ins.op not in (ca.OP_SIN, ca.OP_COS):
            return None
        beyond = (2.0 * self.libm_ulps * np.abs(value) if self.trig.large is None
                  else self.trig.large)
        return np.where(np.abs(argument) <= self.trig.limit, self.trig.fast, beyond)

    def factor(self, ins: Instruction) -> float:
        """``f_k`` of instruction ``ins`` [u]."""
        if ins.op == ca.OP_CONST:
            return self.constant
        if ins.op == ca.OP_MUL and len(ins.ins) == 1:     # x * (1/c): product and reciprocal
            return 1.0 + self.constant
        if ins.op in _ARITHMETIC:
            return 1.0
        if ins.op in _LIBM:
            return 2.0 * self.libm_ulps
        if ins.op in _EXACT:
            return 0.0
        raise ValueError(f"SX operation {ins.op}: no rounding model")


def _partials(ins: Instruction, a, b, z):
    """``(dz/da, dz/db)`` (``db`` None for unary operations) at the values ``a, b, z``."""
    op = ins.op
    one = np.ones_like(a)
    le = (a <= b).astype(a.dtype) if b is not None else None
    if op == ca.OP_MUL and len(ins.ins) == 1:
        return one * ins.constant, None
    if op == OP_SELECT:      # (c, x, y): the value of x where c != 0, of y elsewhere
        taken = (a != 0).astype(a.dtype)
        return 0 * one, taken, 1 - taken
    table = {
        ca.OP_ASSIGN: lambda: (one, None), ca.OP_ADD: lambda: (one, one),
        ca.OP_SUB: lambda: (one, -one), ca.OP_MUL: lambda: (b, a),
        ca.OP_DIV: lambda: (1 / b, -z / b), ca.OP_NEG: lambda: (-one, None),
        ca.OP_SQ: lambda: (2 * a, None), ca.OP_TWICE: lambda: (2 * one, None),
        ca.OP_INV: lambda: (-z * z, None), ca.OP_SQRT: lambda: (0.5 / z, None),
        ca.OP_SIN: lambda: (np.cos(a), None), ca.OP_COS: lambda: (-np.sin(a), None),
        ca.OP_TAN: lambda: (1 + z * z, None), ca.OP_EXP: lambda: (z, None),
        ca.OP_LOG: lambda: (1 / a, None), ca.OP_FABS: lambda: (np.sign(a), None),
        ca.OP_IF_ELSE_ZERO: lambda: (0 * one, np.sign(np.fabs(a))),
        ca.OP_FMIN: lambda: (le, 1 - le), ca.OP_FMAX: lambda: (1 - le, le),
        ca.OP_ATAN2: lambda: (b / (a * a + b * b), -a / (a * a + b * b)),
        ca.OP_POW: lambda: (b * z / a, z * np.log(a)),
        ca.OP_CONSTPOW: lambda: (b * z / a, 0 * one),
    }
    if op in table:
        return table[op]()
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT):
        return 0 * one, (0 * one if b is not None else None)
    raise ValueError(f"SX operation {op}: no derivative here")


def error_bound(fn: ca.Function, args, unit_roundoff: float, model: RoundingModel = RoundingModel(),
                as_emitted: bool = True, dtype=np.float64, chunk: int = 4096) -> list[np.ndarray]:
    """Bound (1) on the rounding error of every output nonzero of ``fn``, at a batch of points.

    Parameters
    ----------
    fn : an SX Function.
    args : one array per input, ``(n, nnz)`` or ``(n,)`` (as :func:`codegen.interpret.evaluate`).
    unit_roundoff : ``u`` of the precision the program runs in (``np.finfo(T).eps / 2``).
    model : the relative error of each instruction kind.
    as_emitted : analyse the program :mod:`codegen.emit` writes (else CasADi's algorithm).
    dtype : the precision in which the bound itself is evaluated.

    Returns
    -------
    list of arrays ``(n, nnz_out)``, one per output, in the outputs' units; ``inf`` where the
    program has no finite first-order bound (an infinite sensitivity, e.g. at a 0 / 0).
    """
    instructions = program(fn, as_emitted)
    n_out = [fn.nnz_out(i) for i in range(fn.n_out())]
    offsets = np.cumsum([0] + n_out)
    inputs = as_inputs(fn, args, dtype)
    n = len(inputs[0])
    total = np.zeros((n, offsets[-1]), dtype=dtype)
    for start in range(0, n, chunk):
        part = [x[start:start + chunk] for x in inputs]
        total[start:start + chunk] = _reverse(fn.name(), instructions, part, n_out, offsets,
                                              model, dtype, unit_roundoff)
    total = np.where(np.isnan(total), np.inf, total)     # inf - inf: no finite bound
    return [total[:, offsets[i]:offsets[i + 1]] * unit_roundoff for i in range(len(n_out))]


def _local_error(ins: Instruction, model: RoundingModel, a, value):
    """The first-order error [u] that instruction ``ins`` itself adds, or None."""
    local = model.absolute(ins, a, value)
    if local is None:
        factor = model.factor(ins)
        local = factor * np.abs(value) if factor else None
    return local


def _forward_trig_terms(instructions, values, before, model, unit_roundoff) -> dict[int, np.ndarray]:
    """For each sin and cos (by its index in ``instructions``): ``e**2 / 2`` [u], with ``e``
    [u] a first-order bound of its argument's absolute error, accumulated forward."""
    trig = [k for k, ins in enumerate(instructions) if ins.op in (ca.OP_SIN, ca.OP_COS)]
    error: dict[int, np.ndarray] = {}        # slot -> first-order absolute error [u]
    terms: dict[int, np.ndarray] = {}
    if not trig:
        return terms
    with np.errstate(all="ignore"):            # forward only as far as the last sin or cos
        for k, (ins, value, seen) in enumerate(zip(instructions[:trig[-1] + 1], values, before)):
            if ins.op == ca.OP_OUTPUT:
                continue
            if ins.op in (ca.OP_INPUT, ca.OP_CONST):
                factor = model.factor(ins)
                error[ins.outs[0]] = factor * np.abs(value)
                continue
            a = seen[ins.ins[0]]
            b = seen[ins.ins[1]] if len(ins.ins) > 1 else None
            e = np.zeros_like(value)
            for source, partial in zip(ins.ins, _partials(ins, a, b, value)):
                if partial is not None:
                    e = e + np.where(error[source] == 0, 0, np.abs(partial) * error[source])
            if ins.op in (ca.OP_SIN, ca.OP_COS):
                terms[k] = 0.5 * unit_roundoff * error[ins.ins[0]] ** 2
                e = e + terms[k]
            local = _local_error(ins, model, a, value)
            error[ins.outs[0]] = e if local is None else e + local
    return terms


def _reverse(name, instructions, inputs, n_out, offsets, model, dtype, unit_roundoff) -> np.ndarray:
    _, values = run_program(name, instructions, inputs, n_out, dtype, keep=True)
    n, width = len(inputs[0]), int(offsets[-1])
    adjoint: dict[int, np.ndarray] = {}
    bound = np.zeros((n, width), dtype=dtype)
    # the value each slot holds before instruction k (needed for the partials)
    before = []
    work: dict[int, np.ndarray] = {}
    for ins, value in zip(instructions, values):
        before.append({slot: work.get(slot) for slot in ins.ins} if ins.op not in
                      (ca.OP_INPUT, ca.OP_CONST, ca.OP_OUTPUT) else {})
        if ins.op != ca.OP_OUTPUT:
            work[ins.outs[0]] = value
    second = _forward_trig_terms(instructions, values, before, model, unit_roundoff)
    last = len(instructions) - 1
    with np.errstate(all="ignore"):
        for back, (ins, value, seen) in enumerate(zip(reversed(instructions), reversed(values),
                                                      reversed(before))):
            if ins.op == ca.OP_OUTPUT:
                column = offsets[ins.outs[0]] + ins.outs[1]
                adj = adjoint.setdefault(ins.ins[0], np.zeros((n, width), dtype=dtype))
                adj[:, column] += 1
                continue
            slot = ins.outs[0]
            adj = adjoint.pop(slot, None)
            if adj is None:
                continue
            if ins.op in (ca.OP_INPUT, ca.OP_CONST):
                factor = model.factor(ins)
                if factor:
                    bound += factor * np.where(adj == 0, 0, np.abs(adj) * np.abs(value)[:, None])
                continue
            a = seen[ins.ins[0]]
            local = _local_error(ins, model, a, value)
            if last - back in second:
                local = second[last - back] if local is None else local + second[last - back]
            if local is not None:   # an unused infinite value (a branch not taken) adds nothing
                bound += np.where(adj == 0, 0, np.abs(adj) * local[:, None])
            b = seen[ins.ins[1]] if len(ins.ins) > 1 else None
            for source, partial in zip(ins.ins, _partials(ins, a, b, value)):
                if partial is None:
                    continue
                # 0 * inf = 0: a zero sensitivity through an infinite partial adds nothing
                term = np.where(adj == 0, 0, adj * partial[:, None])
                if source in adjoint:
                    adjoint[source] = adjoint[source] + term
                else:
                    adjoint[source] = term
    return bound


def emitted_model(options: EmitOptions, libm_ulps: float = 1.0,
                  constant: float = 1.0) -> RoundingModel:
    """The :class:`RoundingModel` of code emitted with ``options``: with ``options.sincos``,
    sin and cos carry the proven bound of :mod:`codegen.sincos` (``sincos.trig_error``)."""
    if not options.sincos:
        return RoundingModel(libm_ulps, constant)
    from codegen.sincos import trig_error

    return RoundingModel(libm_ulps, constant, trig_error(options.precision))

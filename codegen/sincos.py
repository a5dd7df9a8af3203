"""Sine and cosine in one C function, in float or in double, with a proven error bound.

``sincos_source()`` returns the C text of ``static void mk_sincosf(float x, float *s, float *c)``:
float arithmetic and 32/64-bit integers only (no libm, no double, no table in RAM), for every
float; it needs ``<stdint.h>``. The float's bits are read through a union (MISRA C:2012
advisory rule 19.2; no required or mandatory rule is touched). ``sincos_source_f64()`` returns
``mk_sincos`` in double: the same reduction and polynomials for ``|x| <= FAST_LIMIT_F64``,
libm's ``sin`` and ``cos`` beyond (and for inf and NaN). :func:`trig_error` gives either
function's bound in the form :mod:`codegen.rounding` uses.

Algorithm
---------
x = k pi/2 + r with an integer k and |r| <= R (R = 0.7862, see :func:`error_bound`);
sin x and cos x are then (+-sin r, +-cos r) swapped by k mod 4. sin r and cos r are their
Taylor polynomials of degree 9 and 10 (Horner in r^2; the sine as r (1 + r^2 p(r^2)),
which keeps the sign of a zero).

* Fast path, |x| <= 8192: k = round(x * 2/pi) (float, rounded by adding and subtracting
  1.5 * 2^23), r = ((x - k P1) - k P2) - k P3 with P1 + P2 + P3 = pi/2 to 2^-48 (Cody and
  Waite). P1 has 8 and P2 11 significant bits, so k P1 and k P2 are exact for |k| < 2^13,
  and both subtractions are exact: each operand is a multiple of ulp(x) (or of P2's last
  bit, when that is smaller) and the difference is below 2^24 of those units. Only k P3 and
  the last subtraction round.
* Large |x| (Payne and Hanek, a function of its own, off the fast path): x = m 2^E with a
  24-bit integer m; the 96 bits of 2/pi
  that matter (those of weight 2^(1-E) .. 2^(-94-E)) are read from a constant table of 2/pi's
  bits, multiplied by m modulo 2^96 in 32x32->64-bit integer steps; the top two bits give
  k mod 4, the next 64 the fraction (rounded to the nearest quadrant), converted to float
  through two 32-bit halves.
  Correct for every finite float (x up to 3.4e38); inf and NaN give NaN.

Double (``mk_sincos``): |x| <= 2^19 = FAST_LIMIT_F64, k = round(x * 2/pi) by 1.5 * 2^52,
|k| < 2^20; P1 has 33 significant bits and P2 20, so k P1 and k P2 are exact, and both
subtractions are exact by the same argument (for k != 0, |x| > pi/4 makes x a multiple of
2^-53, as are k P1 and k P2, and |r| < 1 is below 2^53 such units); P3 is the double nearest
the rest of pi/2. Taylor polynomials of degree 17 (sine) and 16 (cosine). Beyond the limit,
and for inf and NaN, libm's sin and cos (their own error, one ulp in the rounding model).

Error bound (proof)
-------------------
With u the unit roundoff (2^-24 float, 2^-53 double) and "|e|" the absolute error against
the exact sin x or cos x of the argument, every rounding satisfies fl(a o b) = (a o b)(1 + d),
|d| <= u (fused multiply-adds round once, which only tightens each step).

1. Reduction. Fast path: with rho = u + |fl(2/pi) - 2/pi| / (2/pi) (the product's rounding and
   2/pi's rounding), |x 2/pi - k| <= 1/2 + rho |x| 2/pi, so |r| <= R = pi/4 + rho LIMIT
   (float: < 0.7863 and |k| <= 5215; an fma rounds once and only tightens this). The computed
   r differs from x - k pi/2 by at most u |k P3| (rounding k P3) + u (R + 2 |k P3|) (the last
   subtraction) + |k| |pi/2 - P1 - P2 - P3| (the constants' truncation); large path: by the
   table's truncation and the dropped low bits (< 2^-62 quadrant), the low half's conversion
   (< 2^-55) and at most four float roundings of |r| (bounded by 4.5 u R).
2. Polynomials. The Taylor remainders are at most R^(n+2)/(n+2)! for a polynomial of degree
   n (Lagrange, |derivatives| <= 1); coefficient roundings and the roundings of the Horner
   steps are bounded by a running error analysis over |r| <= R: each step's value bound
   M and error bound E propagate as M_ab = M_a M_b, E_ab = M_a E_b + M_b E_a + E_a E_b
   + u (M_ab + ...), and likewise for sums.
3. sin and cos are 1-Lipschitz, so a reduction error adds to the polynomial error; the
   final sign changes and swaps are exact.

:func:`error_bound` and :func:`error_bound_f64` carry out 1-3 with the emitted constants, so
the bound follows the code; tests check every float of whole binades, strides through the
doubles and the arguments nearest to k pi/2 against a long-double reference. Assumed: IEEE
single and double precision, round to nearest, no -ffast-math; underflow in r^2, or flushing
subnormals to zero, costs at most the smallest normal number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, getcontext
from fractions import Fraction

import numpy as np

from codegen.emit import format_literal
from codegen.options import F32, F64, Precision

#: pi to 100 digits.
_PI = Decimal("3.14159265358979323846264338327950288419716939937510"
              "58209749445923078164062862089986280348253421170679")
FAST_LIMIT = 8192.0      #: |x| <= FAST_LIMIT takes the Cody-Waite path (float)
U = 2.0 ** -24           #: float's unit roundoff
_MAGIC = 12582912.0      #: 1.5 * 2^23: x + MAGIC - MAGIC rounds x to an integer (|x| < 2^22)
#: Taylor degrees of sin and cos before economization (float), and the economization budget:
#: the highest terms are traded for lower ones (Chebyshev) while that adds at most this
#: much approximation error [u].
SIN_DEGREE, COS_DEGREE = 9, 10
TABLE_WORDS = 9          #: 32 zero bits, then 256 bits of 2/pi

FAST_LIMIT_F64 = 2.0 ** 19   #: |x| <= FAST_LIMIT_F64 takes the Cody-Waite path (double)
U_F64 = 2.0 ** -53           #: double's unit roundoff
_MAGIC_F64 = 6755399441055744.0   #: 1.5 * 2^52
SIN_DEGREE_F64, COS_DEGREE_F64 = 17, 16
ECONOMIZATION_BUDGET = 0.05


def _f32(value) -> float:
    return float(np.float32(float(value)))


def _f64(value) -> float:
    return float(value)


def _half_pi() -> Fraction:
    getcontext().prec = 110
    return Fraction(_PI / 2)


def _round_to_bits(value: Fraction, bits: int) -> Fraction:
    exponent = math.floor(math.log2(value)) - bits + 1
    return Fraction(round(value / Fraction(2) ** exponent)) * Fraction(2) ** exponent


def reduction_constants() -> tuple[float, float, float]:
    """``(P1, P2, P3)``: pi/2 split into 8, 11 and 24 significant bits (float)."""
    half_pi = _half_pi()
    p1 = _round_to_bits(half_pi, 8)
    p2 = _round_to_bits(half_pi - p1, 11)
    p3 = Fraction(_f32(half_pi - p1 - p2))
    return float(p1), float(p2), float(p3)


def _truncate_to_bits(value: Fraction, bits: int) -> Fraction:
    exponent = math.floor(math.log2(value)) - bits + 1
    return Fraction(math.floor(value / Fraction(2) ** exponent)) * Fraction(2) ** exponent


def reduction_constants_f64() -> tuple[float, float, float]:
    """``(P1, P2, P3)``: pi/2 split into 33, 20 and 53 significant bits (double), each part
    truncated so that every part is positive (``x - k P`` keeps the sign of a zero)."""
    half_pi = _half_pi()
    p1 = _truncate_to_bits(half_pi, 33)
    p2 = _truncate_to_bits(half_pi - p1, 20)
    p3 = Fraction(float(half_pi - p1 - p2))
    return float(p1), float(p2), float(p3)


def two_over_pi_words() -> tuple[int, ...]:
    """2/pi's fractional bits in 32-bit words, after one zero word."""
    getcontext().prec = 110
    bits = int(Decimal(2) / _PI * (Decimal(2) ** (32 * (TABLE_WORDS - 1))))
    words = [(bits >> (32 * i)) & 0xFFFFFFFF for i in range(TABLE_WORDS - 1)][::-1]
    return (0, *words)


@dataclass(frozen=True)
class SincosBound:
    """Absolute error bounds of an emitted sincos (against sin x, cos x of its argument x).

    Attributes
    ----------
    reduced_range : R, the bound on |r| after reduction.
    fast : bound for |x| <= the fast path's limit.
    large : bound for larger finite |x| (None: libm's sin and cos there, see
        :class:`codegen.rounding.TrigError`).
    limit : the fast path's limit.
    """

    reduced_range: float
    fast: float
    large: float | None
    limit: float = FAST_LIMIT

    @property
    def worst(self) -> float:
        return max(self.fast, self.large if self.large is not None else 0.0)


def _mul(a, b, u):
    m = a[0] * b[0]
    e = a[0] * b[1] + b[0] * a[1] + a[1] * b[1]
    return m, e + u * (m + e)


def _add(a, b, u):
    m = a[0] + b[0]
    e = a[1] + b[1]
    return m, e + u * (m + e)


def _constant(value: Fraction, rounded):
    return float(abs(value)), abs(float(Fraction(rounded(value)) - value))


def _chebyshev(n: int) -> list[int]:
    """Coefficients of the Chebyshev polynomial T_n (index = power)."""
    t = [[1], [0, 1]]
    for k in range(2, n + 1):
        nxt = [0] * (k + 1)
        for i, c in enumerate(t[k - 1]):
            nxt[i + 1] += 2 * c
        for i, c in enumerate(t[k - 2]):
            nxt[i] -= c
        t.append(nxt)
    return t[n]


@dataclass(frozen=True)
class Polynomial:
    """An approximation of sin r (``odd``: r times a polynomial in r^2) or cos r on |r| <= R.

    Attributes
    ----------
    coefficients : b_0, b_1, ... of ``b_0 + b_1 r^2 + ...`` (sine: times r), exact.
    error : bound on |polynomial - sin| (or cos) over |r| <= R, before rounding: the Taylor
        remainder plus what the economization added.
    """

    coefficients: tuple[Fraction, ...]
    error: float
    odd: bool


def polynomial(odd: bool, degree: int, R: float, u: float) -> Polynomial:
    """The Taylor polynomial of sin (``odd``) or cos of ``degree``, economized: its highest
    term a_n r^n replaced by a_n (r^n - R^n T_n(r/R) / 2^(n-1)) (degree n - 2, error at most
    |a_n| R^n / 2^(n-1)) while the total added error stays within ECONOMIZATION_BUDGET u.
    The Taylor remainder is R^(degree+2) / (degree+2)! (Lagrange; |derivatives| <= 1)."""
    first = 1 if odd else 0
    a = {n: Fraction((-1) ** ((n - first) // 2), math.factorial(n))
         for n in range(first, degree + 1, 2)}
    rR = Fraction(R)
    added = Fraction(0)
    n = degree
    while n - 2 >= first + 2:
        cost = abs(a[n]) * rR ** n / 2 ** (n - 1)
        if added + cost > Fraction(ECONOMIZATION_BUDGET) * Fraction(u):
            break
        added += cost
        scale = a[n] * rR ** n / 2 ** (n - 1)
        for power, c in enumerate(_chebyshev(n)):
            if c:
                a[power] -= scale * c / rR ** power
        assert a[n] == 0
        del a[n]
        n -= 2
    coefficients = tuple(a[k] for k in range(first, n + 1, 2))
    tail = R ** (degree + 2) / math.factorial(degree + 2)
    return Polynomial(coefficients, tail + float(added), odd)


def _horner_error(poly: Polynomial, R: float, u: float, rounded) -> float:
    """Bound on |P~(r) - P(r)| over |r| <= R for P evaluated as emitted (coefficients rounded
    by ``rounded``, every operation rounded, Horner in r^2)."""
    r = (R, 0.0)
    r2 = _mul(r, r, u)
    p = _constant(poly.coefficients[-1], rounded)
    for coefficient in poly.coefficients[-2::-1]:
        p = _add(_constant(coefficient, rounded), _mul(r2, p, u), u)
    if poly.odd:
        p = _mul(r, p, u)
    return p[1]


def _polynomials_of(R: float, degrees, u: float) -> tuple[Polynomial, Polynomial]:
    return polynomial(True, degrees[0], R, u), polynomial(False, degrees[1], R, u)


def _polynomial_errors(R: float, polys, u, rounded) -> tuple[float, float]:
    """Bounds on |S(r~) - sin r~| and |C(r~) - cos r~| over |r~| <= R (the reduction error
    is added by Lipschitz)."""
    return tuple(_horner_error(p, R, u, rounded) + p.error for p in polys)


def _fast_reduction(limit, constants, u, rounded) -> tuple[float, float]:
    """``(R, bound on the reduction error)`` of the Cody-Waite path for |x| <= limit."""
    half_pi = _half_pi()
    p1, p2, p3 = constants
    two_over_pi = Fraction(rounded(1 / half_pi))
    rel = float(abs(two_over_pi - 1 / half_pi) * half_pi) + u  # |j - x 2/pi| / |x 2/pi|
    R = math.pi / 4 + rel * limit * (2 / math.pi) * (math.pi / 2)
    k_max = math.floor(limit * 2 / math.pi * (1 + rel) + 0.5)
    kp3 = k_max * abs(p3)
    truncation = k_max * float(abs(half_pi - Fraction(p1) - Fraction(p2) - Fraction(p3)))
    return R, u * kp3 + u * (R + 2 * kp3) + truncation


_SLACK = 1 + 2.0 ** -20


def reduced_range() -> float:
    """R of the float fast path (and of the large path, whose |r| is at most pi/4 + 2^-60)."""
    return _fast_reduction(FAST_LIMIT, reduction_constants(), U, _f32)[0]


def reduced_range_f64() -> float:
    """R of the double fast path."""
    return _fast_reduction(FAST_LIMIT_F64, reduction_constants_f64(), U_F64, _f64)[0]


def polynomials() -> tuple[Polynomial, Polynomial]:
    """The float sine and cosine polynomials on |r| <= :func:`reduced_range`."""
    return _polynomials_of(reduced_range(), (SIN_DEGREE, COS_DEGREE), U)


def polynomials_f64() -> tuple[Polynomial, Polynomial]:
    """The double sine and cosine polynomials on |r| <= :func:`reduced_range_f64`."""
    return _polynomials_of(reduced_range_f64(), (SIN_DEGREE_F64, COS_DEGREE_F64), U_F64)


def error_bound() -> SincosBound:
    """The error bound of the emitted float code, by the analysis in this module's docstring
    (bounds rounded up by a factor 1 + 2^-20 against the host's own rounding)."""
    R, fast_reduction = _fast_reduction(FAST_LIMIT, reduction_constants(), U, _f32)
    large_reduction = 2.0 ** -62 * math.pi / 2 + 4.5 * U * R + 2.0 ** -55
    sin_err, cos_err = _polynomial_errors(R, polynomials(), U, _f32)
    poly = max(sin_err, cos_err)
    return SincosBound(R, (fast_reduction + poly) * _SLACK, (large_reduction + poly) * _SLACK)


def error_bound_f64() -> SincosBound:
    """The error bound of the emitted double code on its fast path, |x| <= FAST_LIMIT_F64
    (beyond it libm's sin and cos answer: ``large`` is None)."""
    R, reduction = _fast_reduction(FAST_LIMIT_F64, reduction_constants_f64(), U_F64, _f64)
    sin_err, cos_err = _polynomial_errors(R, polynomials_f64(), U_F64, _f64)
    return SincosBound(R, (reduction + max(sin_err, cos_err)) * _SLACK, None, FAST_LIMIT_F64)


def _literal(value) -> str:
    return format_literal(_f32(value), F32)


def _literal_f64(value) -> str:
    return format_literal(float(value), F64)


def _polynomials(S: list[str], C: list[str]) -> str:
    """The Horner evaluation of sin r and cos r (coefficient literals S, C from b_0) and the
    quadrant's swap and signs."""
    ps = [f"  ps = {S[-1]};"] + [f"  ps = {c} + (r2 * ps);" for c in S[-2:0:-1]]
    pc = [f"  pc = {C[-1]};"] + [f"  pc = {c} + (r2 * pc);" for c in C[-2:0:-1]]
    return "\n".join([
        "  r2 = r * r;", *ps,
        f"  sr = r * ({S[0]} + (r2 * ps)); /* r times an even factor: sin(-0) = -0 */",
        *pc, f"  cr = {C[0]} + (r2 * pc);",
        "  if (quadrant == 0u) {", "    *s = sr;", "    *c = cr;",
        "  } else if (quadrant == 1u) {", "    *s = cr;", "    *c = -sr;",
        "  } else if (quadrant == 2u) {", "    *s = -sr;", "    *c = -cr;",
        "  } else {", "    *s = -cr;", "    *c = sr;", "  }"])


def sincos_source(name: str = "mk_sincosf", static: bool = True) -> str:
    """C99 text of ``void NAME(float x, float *s, float *c)``: *s = sin x, *c = cos x
    within :func:`error_bound` for every finite float x; NaN for inf and NaN. The large
    arguments' reduction is a function of its own, ``NAME_large`` (static), so that the
    fast path is small enough to inline."""
    p1, p2, p3 = reduction_constants()
    half_pi = _half_pi()
    S, C = ([_literal(c) for c in p.coefficients] for p in polynomials())
    words = ", ".join(f"0x{w:08x}u" for w in two_over_pi_words())
    scale = _literal(half_pi * Fraction(2) ** -64)
    storage = "static " if static else ""
    return f"""/* {name}_large: x - k pi/2 for a finite |x| > {FAST_LIMIT:g} (Payne and Hanek), and
 * k mod 4 in *quadrant. */
static float {name}_large(float x, float ax, uint32_t *quadrant)
{{
  static const uint32_t two_over_pi[{TABLE_WORDS}] = {{{words}}};
  union {{
    float f;
    uint32_t u;
  }} pun;
  float r;
  uint32_t bits;
  uint32_t position;
  uint32_t shift;
  uint32_t w0;
  uint32_t w1;
  uint32_t w2;
  uint32_t l0;
  uint32_t l1;
  uint32_t l2;
  uint32_t hi;
  uint32_t lo;
  uint32_t q;
  uint64_t p;
  uint64_t carry;
  uint64_t h;
  uint64_t mag;
  pun.f = ax;
  bits = pun.u;
  /* ax = m 2^E with E = exponent - 150; the window of 2/pi starts at its bit E - 1
   * (1-based), which is bit E + 30 = exponent - 120 of the table (one zero word first). */
  position = ((bits >> 23) & 0xffu) - 120u;
  shift = position & 31u;
  w0 = position >> 5;
  w2 = (two_over_pi[w0] << shift) | ((two_over_pi[w0 + 1u] >> 1) >> (31u - shift));
  w1 = (two_over_pi[w0 + 1u] << shift) | ((two_over_pi[w0 + 2u] >> 1) >> (31u - shift));
  w0 = (two_over_pi[w0 + 2u] << shift) | ((two_over_pi[w0 + 3u] >> 1) >> (31u - shift));
  bits = (bits & 0x7fffffu) | 0x800000u;
  p = (uint64_t)bits * w0;
  l0 = (uint32_t)p;
  carry = p >> 32;
  p = ((uint64_t)bits * w1) + carry;
  l1 = (uint32_t)p;
  carry = p >> 32;
  l2 = (uint32_t)(((uint64_t)bits * w2) + carry) + 0x20000000u; /* + 1/2: to nearest */
  q = l2 >> 30;
  l2 = l2 & 0x3fffffffu;
  h = ((uint64_t)l2 << 34) | ((uint64_t)l1 << 2) | ((uint64_t)l0 >> 30);
  if (h >= 0x8000000000000000u) {{ /* the fraction h 2^-64 - 1/2, as sign and magnitude */
    mag = h - 0x8000000000000000u;
  }} else {{
    mag = 0x8000000000000000u - h;
  }}
  hi = (uint32_t)(mag >> 32);
  lo = (uint32_t)mag;
  r = (((float)hi * 4294967296.0f) + (float)lo) * {scale};
  if (h < 0x8000000000000000u) {{
    r = -r;
  }}
  if (x < 0.0f) {{
    r = -r;
    q = (4u - q) & 3u;
  }}
  *quadrant = q;
  return r;
}}

/* {name}: *s = sin(x), *c = cos(x) in float arithmetic (and 32/64-bit integers) only.
 * Absolute error at most {error_bound().worst:.3g} for every finite x (codegen/sincos.py proves it);
 * NaN for NaN and +-inf. No loops. */
{storage}void {name}(float x, float *s, float *c)
{{
  float r;
  float r2;
  float sr;
  float cr;
  float ps;
  float pc;
  uint32_t quadrant;
  if ((x <= {_literal(FAST_LIMIT)}) && (x >= {_literal(-FAST_LIMIT)})) {{
    float kf = ((x * {_literal(1 / half_pi)}) + {_literal(_MAGIC)}) - {_literal(_MAGIC)};
    int32_t k = (int32_t)kf;
    r = ((x - (kf * {_literal(p1)})) - (kf * {_literal(p2)})) - (kf * {_literal(p3)});
    quadrant = (uint32_t)k & 3u;
  }} else if (!((x - x) >= 0.0f)) {{
    r = x - x; /* NaN for NaN and +-inf */
    quadrant = 0u;
  }} else {{
    r = {name}_large(x, (x < 0.0f) ? -x : x, &quadrant);
  }}
{_polynomials(S, C)}
}}
"""


def sincos_source_f64(name: str = "mk_sincos", static: bool = True) -> str:
    """C99 text of ``void NAME(double x, double *s, double *c)``: *s = sin x, *c = cos x
    within :func:`error_bound_f64` for |x| <= FAST_LIMIT_F64, libm's ``sin`` and ``cos``
    beyond (and for inf and NaN); needs ``<math.h>`` and ``<stdint.h>``."""
    p1, p2, p3 = reduction_constants_f64()
    half_pi = _half_pi()
    S, C = ([_literal_f64(c) for c in p.coefficients] for p in polynomials_f64())
    storage = "static " if static else ""
    return f"""/* {name}: *s = sin(x), *c = cos(x). For |x| <= {FAST_LIMIT_F64:g}: absolute error at most
 * {error_bound_f64().fast:.3g} (codegen/sincos.py proves it), no loops; beyond, and for inf
 * and NaN, libm's sin and cos. */
{storage}void {name}(double x, double *s, double *c)
{{
  if ((x <= {_literal_f64(FAST_LIMIT_F64)}) && (x >= {_literal_f64(-FAST_LIMIT_F64)})) {{
    double kf = ((x * {_literal_f64(1 / half_pi)}) + {_literal_f64(_MAGIC_F64)}) - {_literal_f64(_MAGIC_F64)};
    int32_t k = (int32_t)kf;
    uint32_t quadrant = (uint32_t)k & 3u;
    double r = ((x - (kf * {_literal_f64(p1)})) - (kf * {_literal_f64(p2)})) - (kf * {_literal_f64(p3)});
    double r2;
    double sr;
    double cr;
    double ps;
    double pc;
{_indent(_polynomials(S, C))}
  }} else {{
    *s = sin(x);
    *c = cos(x);
  }}
}}
"""


def _indent(text: str) -> str:
    return "\n".join("  " + line for line in text.splitlines())


def _select(quadrant: str, sr: str, cr: str, s: str, c: str, indent: str) -> list[str]:
    pairs = (("{sr}", "{cr}"), ("{cr}", "-{sr}"), ("-{sr}", "-{cr}"), ("-{cr}", "{sr}"))
    lines = []
    for q, (sv, cv) in enumerate(pairs):
        head = "if" if q == 0 else "} else if" if q < 3 else "} else"
        cond = f" ({quadrant} == {q}u)" if q < 3 else ""
        lines += [f"{indent}{head}{cond} {{", f"{indent}  {s} = {sv.format(sr=sr, cr=cr)};",
                  f"{indent}  {c} = {cv.format(sr=sr, cr=cr)};"]
    return lines + [f"{indent}}}"]


def pair_source(precision: Precision, name: str, single: str) -> str:
    """C99 text of ``static void NAME(T xa, T xb, T *sa, T *ca, T *sb, T *cb)``: the sincos
    ``single`` of both arguments. Where both are on the fast path it runs ``single``'s fast
    path for both, the two lanes' operations interleaved (one call, more independent work for
    the FPU's pipeline; the results are ``single``'s bit for bit); otherwise it calls
    ``single`` twice."""
    f32 = precision.name == "f32"
    T = precision.c_type
    lit = _literal if f32 else _literal_f64
    limit, magic = (FAST_LIMIT, _MAGIC) if f32 else (FAST_LIMIT_F64, _MAGIC_F64)
    p1, p2, p3 = reduction_constants() if f32 else reduction_constants_f64()
    S, C = ([lit(c) for c in q.coefficients] for q in (polynomials() if f32 else polynomials_f64()))
    half_pi = _half_pi()

    def lanes(*templates):
        return [f"    {t.format(l=l)}" for t in templates for l in "ab"]

    block = [*[f"    {T} {v}{l};" for v in ("kf", "r", "r2", "sr", "cr", "ps", "pc") for l in "ab"],
             "    int32_t ka;", "    int32_t kb;", "    uint32_t qa;", "    uint32_t qb;"]
    block += lanes(f"kf{{l}} = ((x{{l}} * {lit(1 / half_pi)}) + {lit(magic)}) - {lit(magic)};")
    block += lanes("k{l} = (int32_t)kf{l};", "q{l} = (uint32_t)k{l} & 3u;")
    block += lanes(f"r{{l}} = ((x{{l}} - (kf{{l}} * {lit(p1)})) - (kf{{l}} * {lit(p2)})) "
                   f"- (kf{{l}} * {lit(p3)});")
    block += lanes("r2{l} = r{l} * r{l};", f"ps{{l}} = {S[-1]};")
    block += [line for c in S[-2:0:-1] for line in lanes(f"ps{{l}} = {c} + (r2{{l}} * ps{{l}});")]
    block += lanes(f"sr{{l}} = r{{l}} * ({S[0]} + (r2{{l}} * ps{{l}}));", f"pc{{l}} = {C[-1]};")
    block += [line for c in C[-2:0:-1] for line in lanes(f"pc{{l}} = {c} + (r2{{l}} * pc{{l}});")]
    block += lanes(f"cr{{l}} = {C[0]} + (r2{{l}} * pc{{l}});")
    lines = [
        f"/* {name}: {single} of xa and of xb, the two fast paths interleaved. */",
        f"static void {name}({T} xa, {T} xb, {T} *sa, {T} *ca, {T} *sb, {T} *cb)", "{",
        f"  if ((xa <= {lit(limit)}) && (xa >= {lit(-limit)}) && (xb <= {lit(limit)}) "
        f"&& (xb >= {lit(-limit)})) {{",
        *block,
        *_select("qa", "sra", "cra", "*sa", "*ca", "    "),
        *_select("qb", "srb", "crb", "*sb", "*cb", "    "),
        "  } else {", f"    {single}(xa, sa, ca);", f"    {single}(xb, sb, cb);", "  }", "}"]
    return "\n".join(lines) + "\n"


def source_for(precision: Precision, name: str, pair: str | None = None) -> str:
    """The sincos of ``precision`` (:data:`codegen.options.F32` or ``F64``) named ``name``,
    with internal linkage; with ``pair``, also :func:`pair_source` under that name."""
    single = sincos_source(name) if precision.name == "f32" else sincos_source_f64(name)
    return single if pair is None else single + "\n" + pair_source(precision, pair, name)


def trig_error(precision: str):
    """The bound of the emitted sincos of ``precision`` (``"f32"`` or ``"f64"``) as a
    :class:`codegen.rounding.TrigError` (in units of that precision's unit roundoff)."""
    from codegen.rounding import TrigError

    if precision == "f32":
        bound = error_bound()
        return TrigError(bound.fast / U, FAST_LIMIT, bound.large / U)
    bound = error_bound_f64()
    return TrigError(bound.fast / U_F64, FAST_LIMIT_F64, None)

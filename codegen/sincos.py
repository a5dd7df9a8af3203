"""A single-precision sine and cosine in one C function: float arithmetic and 32/64-bit
integers only (no libm, no double, no table in RAM), with a proven error bound.

``sincos_source()`` returns the C text of ``static void mk_sincosf(float x, float *s, float *c)``
(the name and linkage are options); it needs ``<stdint.h>``. The float's bits are read through
a union (MISRA C:2012 advisory rule 19.2; no required or mandatory rule is touched).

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
* Large |x| (Payne and Hanek): x = m 2^E with a 24-bit integer m; the 96 bits of 2/pi
  that matter (those of weight 2^(1-E) .. 2^(-94-E)) are read from a constant table of 2/pi's
  bits, multiplied by m modulo 2^96 in 32x32->64-bit integer steps; the top two bits give
  k mod 4, the next 64 the fraction (rounded to the nearest quadrant), converted to float
  through two 32-bit halves.
  Correct for every finite float (x up to 3.4e38); inf and NaN give NaN.

Error bound (proof)
-------------------
With u = 2^-24 (float's unit roundoff) and "|e|" the absolute error against the exact sin x
or cos x of the float argument, every rounding satisfies fl(a o b) = (a o b)(1 + d),
|d| <= u (fused multiply-adds round once, which only tightens each step).

1. Reduction. Fast path: with rho = u + |fl(2/pi) - 2/pi| / (2/pi) (the product's rounding and
   2/pi's float error), |x 2/pi - k| <= 1/2 + rho |x| 2/pi, so |r| <= R = pi/4 + rho 8192
   < 0.7863 and |k| <= 5215 (an fma rounds once and only tightens this). The computed r
   differs from x - k pi/2 by at most u |k P3| (rounding k P3) + u (R + 2 |k P3|) (the last
   subtraction) + |k| |pi/2 - P1 - P2 - P3| (the constants' truncation); large path: by the
   table's truncation and the dropped low bits (< 2^-62 quadrant), the low half's conversion
   (< 2^-55) and at most four float roundings of |r| (bounded by 4.5 u R).
2. Polynomials. The Taylor remainders are at most R^11/11! (sine) and R^12/12! (cosine)
   (Lagrange, |derivatives| <= 1); coefficient roundings and the roundings of the Horner
   steps are bounded by a running error analysis over |r| <= R: each step's value bound
   M and error bound E propagate as M_ab = M_a M_b, E_ab = M_a E_b + M_b E_a + E_a E_b
   + u (M_ab + ...), and likewise for sums.
3. sin and cos are 1-Lipschitz, so a reduction error adds to the polynomial error; the
   final sign changes and swaps are exact.

:func:`error_bound` carries out 1-3 with the emitted constants, so the bound follows the
code; tests check every float of whole binades and the floats nearest to k pi/2 against a
long-double reference. Assumed: IEEE single precision, round to nearest, no -ffast-math;
underflow in r^2 (|r| < 2^-63), or flushing subnormals to zero, costs at most 2^-126.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, getcontext
from fractions import Fraction

import numpy as np

from codegen.emit import format_literal
from codegen.options import F32

#: pi to 100 digits.
_PI = Decimal("3.14159265358979323846264338327950288419716939937510"
              "58209749445923078164062862089986280348253421170679")
FAST_LIMIT = 8192.0      #: |x| <= FAST_LIMIT takes the Cody-Waite path
U = 2.0 ** -24           #: float's unit roundoff
_MAGIC = 12582912.0      #: 1.5 * 2^23: x + MAGIC - MAGIC rounds x to an integer (|x| < 2^22)
SIN_COEFFICIENTS = tuple(Fraction((-1) ** n, math.factorial(2 * n + 1)) for n in range(1, 5))
COS_COEFFICIENTS = tuple(Fraction((-1) ** n, math.factorial(2 * n)) for n in range(1, 6))
TABLE_WORDS = 9          #: 32 zero bits, then 256 bits of 2/pi


def _f32(value) -> float:
    return float(np.float32(float(value)))


def _half_pi() -> Fraction:
    getcontext().prec = 110
    return Fraction(_PI / 2)


def _round_to_bits(value: Fraction, bits: int) -> Fraction:
    exponent = math.floor(math.log2(value)) - bits + 1
    return Fraction(round(value / Fraction(2) ** exponent)) * Fraction(2) ** exponent


def reduction_constants() -> tuple[float, float, float]:
    """``(P1, P2, P3)``: pi/2 split into 8, 11 and 24 significant bits."""
    half_pi = _half_pi()
    p1 = _round_to_bits(half_pi, 8)
    p2 = _round_to_bits(half_pi - p1, 11)
    p3 = Fraction(_f32(half_pi - p1 - p2))
    return float(p1), float(p2), float(p3)


def two_over_pi_words() -> tuple[int, ...]:
    """2/pi's fractional bits in 32-bit words, after one zero word."""
    getcontext().prec = 110
    bits = int(Decimal(2) / _PI * (Decimal(2) ** (32 * (TABLE_WORDS - 1))))
    words = [(bits >> (32 * i)) & 0xFFFFFFFF for i in range(TABLE_WORDS - 1)][::-1]
    return (0, *words)


@dataclass(frozen=True)
class SincosBound:
    """Absolute error bounds of ``mk_sincosf`` (against sin x, cos x of the float x).

    Attributes
    ----------
    reduced_range : R, the bound on |r| after reduction.
    fast : bound for |x| <= FAST_LIMIT.
    large : bound for larger finite |x|.
    """

    reduced_range: float
    fast: float
    large: float

    @property
    def worst(self) -> float:
        return max(self.fast, self.large)


def _mul(a, b):
    m = a[0] * b[0]
    e = a[0] * b[1] + b[0] * a[1] + a[1] * b[1]
    return m, e + U * (m + e)


def _add(a, b):
    m = a[0] + b[0]
    e = a[1] + b[1]
    return m, e + U * (m + e)


def _constant(value: Fraction):
    return float(abs(value)), abs(float(Fraction(_f32(value)) - value))


def _polynomial_errors(R: float, r_error: float) -> tuple[float, float]:
    """Bounds on |S(r~) - sin r~| and |C(r~) - cos r~| over |r~| <= R (r_error: none here;
    the reduction error is added by Lipschitz)."""
    r = (R, r_error)
    r2 = _mul(r, r)
    p = _constant(SIN_COEFFICIENTS[-1])
    for coefficient in SIN_COEFFICIENTS[-2::-1]:
        p = _add(_constant(coefficient), _mul(r2, p))
    sin_value = _mul(r, _add((1.0, 0.0), _mul(r2, p)))
    q = _constant(COS_COEFFICIENTS[-1])
    for coefficient in COS_COEFFICIENTS[-2::-1]:
        q = _add(_constant(coefficient), _mul(r2, q))
    cos_value = _add((1.0, 0.0), _mul(r2, q))
    sin_tail = R ** 11 / math.factorial(11)
    cos_tail = R ** 12 / math.factorial(12)
    return sin_value[1] + sin_tail, cos_value[1] + cos_tail


def error_bound() -> SincosBound:
    """The error bound of the emitted code, by the analysis in this module's docstring
    (bounds rounded up by a factor 1 + 2^-20 against the host's own rounding)."""
    half_pi = _half_pi()
    p1, p2, p3 = reduction_constants()
    two_over_pi = Fraction(_f32(1 / half_pi))
    rel = float(abs(two_over_pi - 1 / half_pi) * half_pi) + U  # |j - x 2/pi| / |x 2/pi|
    R = math.pi / 4 + rel * FAST_LIMIT * (2 / math.pi) * (math.pi / 2)
    k_max = math.floor(FAST_LIMIT * 2 / math.pi * (1 + rel) + 0.5)
    kp3 = k_max * abs(p3)
    truncation = k_max * float(abs(half_pi - Fraction(p1) - Fraction(p2) - Fraction(p3)))
    fast_reduction = U * kp3 + U * (R + 2 * kp3) + truncation
    large_reduction = 2.0 ** -62 * math.pi / 2 + 4.5 * U * R + 2.0 ** -55
    sin_err, cos_err = _polynomial_errors(R, 0.0)
    poly = max(sin_err, cos_err)
    slack = 1 + 2.0 ** -20
    return SincosBound(R, (fast_reduction + poly) * slack, (large_reduction + poly) * slack)


def _literal(value) -> str:
    return format_literal(_f32(value), F32)


def sincos_source(name: str = "mk_sincosf", static: bool = True) -> str:
    """C99 text of ``void NAME(float x, float *s, float *c)``: *s = sin x, *c = cos x
    within :func:`error_bound` for every finite float x; NaN for inf and NaN."""
    p1, p2, p3 = reduction_constants()
    half_pi = _half_pi()
    S = [_literal(c) for c in SIN_COEFFICIENTS]
    C = [_literal(c) for c in COS_COEFFICIENTS]
    words = ", ".join(f"0x{w:08x}u" for w in two_over_pi_words())
    scale = _literal(half_pi * Fraction(2) ** -64)
    storage = "static " if static else ""
    return f"""/* {name}: *s = sin(x), *c = cos(x) in float arithmetic (and 32/64-bit integers) only.
 * Absolute error at most {error_bound().worst:.3g} for every finite x (codegen/sincos.py proves it);
 * NaN for NaN and +-inf. No loops. */
{storage}void {name}(float x, float *s, float *c)
{{
  static const uint32_t two_over_pi[{TABLE_WORDS}] = {{{words}}};
  float ax = (x < 0.0f) ? -x : x;
  float r;
  float r2;
  float sr;
  float cr;
  float ps;
  float pc;
  uint32_t quadrant;
  if (ax <= {_literal(FAST_LIMIT)}) {{
    float kf = ((x * {_literal(1 / half_pi)}) + {_literal(_MAGIC)}) - {_literal(_MAGIC)};
    int32_t k = (int32_t)kf;
    r = ((x - (kf * {_literal(p1)})) - (kf * {_literal(p2)})) - (kf * {_literal(p3)});
    quadrant = (uint32_t)k & 3u;
  }} else if (!(ax <= 3.40282347e38f)) {{
    r = x - x; /* NaN for NaN and +-inf */
    quadrant = 0u;
  }} else {{
    union {{
      float f;
      uint32_t u;
    }} pun;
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
    quadrant = l2 >> 30;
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
      quadrant = (4u - quadrant) & 3u;
    }}
  }}
  r2 = r * r;
  ps = {S[3]};
  ps = {S[2]} + (r2 * ps);
  ps = {S[1]} + (r2 * ps);
  ps = {S[0]} + (r2 * ps);
  sr = r * (1.0f + (r2 * ps)); /* r times an even factor: sin(-0) = -0 */
  pc = {C[4]};
  pc = {C[3]} + (r2 * pc);
  pc = {C[2]} + (r2 * pc);
  pc = {C[1]} + (r2 * pc);
  pc = {C[0]} + (r2 * pc);
  cr = 1.0f + (r2 * pc);
  if (quadrant == 0u) {{
    *s = sr;
    *c = cr;
  }} else if (quadrant == 1u) {{
    *s = cr;
    *c = -sr;
  }} else if (quadrant == 2u) {{
    *s = -sr;
    *c = -cr;
  }} else {{
    *s = -cr;
    *c = sr;
  }}
}}
"""

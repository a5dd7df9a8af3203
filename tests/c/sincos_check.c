/* Host check of codegen/sincos.py: the emitted mk_sincosf (in sincos_emitted.h) against
 * sinl/cosl in long double. Prints "worst_fast worst_large count" (absolute errors).
 *
 *   sincos_check binades E0 E1     every float with exponent field in [E0, E1), both signs
 *   sincos_check stride N          every N-th float of the whole finite range, both signs
 *   sincos_check near_half_pi K    the floats nearest k pi/2 (and 2 neighbours), |k| <= K
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sincos_emitted.h"

static long double worst_fast, worst_large;
static long long count;

static void check(float x)
{
  float s, c;
  long double es, ec, e;
  mk_sincosf(x, &s, &c);
  es = fabsl((long double)s - sinl((long double)x));
  ec = fabsl((long double)c - cosl((long double)x));
  e = es > ec ? es : ec;
  if (!(e == e)) {
    e = INFINITY;
  }
  if (fabsf(x) <= 8192.0f) {
    worst_fast = e > worst_fast ? e : worst_fast;
  } else {
    worst_large = e > worst_large ? e : worst_large;
  }
  count++;
}

static float from_bits(uint32_t b)
{
  float x;
  memcpy(&x, &b, sizeof x);
  return x;
}

int main(int argc, char **argv)
{
  uint32_t b;
  if (argc == 4 && strcmp(argv[1], "binades") == 0) {
    uint32_t e0 = (uint32_t)atoi(argv[2]), e1 = (uint32_t)atoi(argv[3]);
    for (b = e0 << 23; b < e1 << 23; ++b) {
      check(from_bits(b));
      check(from_bits(b | 0x80000000u));
    }
  } else if (argc == 3 && strcmp(argv[1], "stride") == 0) {
    uint32_t n = (uint32_t)atoi(argv[2]);
    for (b = 0; b < 0x7f800000u; b += n) {
      check(from_bits(b));
      check(from_bits(b | 0x80000000u));
    }
  } else if (argc == 3 && strcmp(argv[1], "near_half_pi") == 0) {
    long k, kmax = atol(argv[2]);
    for (k = -kmax; k <= kmax; ++k) {
      float x = (float)((long double)k * 1.57079632679489661923132169163975144L);
      check(x);
      check(nextafterf(x, INFINITY));
      check(nextafterf(x, -INFINITY));
    }
  } else {
    fprintf(stderr, "usage: see the comment at the top\n");
    return 2;
  }
  printf("%.6Le %.6Le %lld\n", worst_fast, worst_large, count);
  return 0;
}

/* Host check of codegen/sincos.py's double sincos (mk_sincos, in sincos_emitted.h) against
 * sinl/cosl in long double. Prints "worst_fast worst_beyond count" (absolute errors; "fast"
 * for |x| <= FAST, the rest is libm's).
 *
 *   sincos_check_f64 random N SEED     N doubles log-uniform in [2^-30, 2^21], both signs
 *   sincos_check_f64 near_half_pi K    the doubles nearest k pi/2 (and 4 neighbours), |k| <= K
 *   sincos_check_f64 binade E N        N consecutive doubles from 2^E, both signs
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sincos_emitted.h"

#define FAST 524288.0

static long double worst_fast, worst_beyond;
static long long count;

static void check(double x)
{
  double s, c;
  long double es, ec, e;
  mk_sincos(x, &s, &c);
  es = fabsl((long double)s - sinl((long double)x));
  ec = fabsl((long double)c - cosl((long double)x));
  e = es > ec ? es : ec;
  if (isnan(e)) {
    e = INFINITY;
  }
  if (fabs(x) <= FAST) {
    worst_fast = e > worst_fast ? e : worst_fast;
  } else {
    worst_beyond = e > worst_beyond ? e : worst_beyond;
  }
  count++;
}

static uint64_t state;

static uint64_t next(void) /* splitmix64 */
{
  uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

int main(int argc, char **argv)
{
  if (argc == 4 && strcmp(argv[1], "random") == 0) {
    long i, n = atol(argv[2]);
    state = (uint64_t)atol(argv[3]);
    for (i = 0; i < n; ++i) {
      double e = -30.0 + 51.0 * (double)(next() >> 11) * 0x1.0p-53;
      double x = exp2(e);
      check(x);
      check(-x);
    }
  } else if (argc == 3 && strcmp(argv[1], "near_half_pi") == 0) {
    long k, kmax = atol(argv[2]);
    for (k = -kmax; k <= kmax; ++k) {
      double x = (double)((long double)k * 1.57079632679489661923132169163975144L);
      check(x);
      check(nextafter(x, INFINITY));
      check(nextafter(x, -INFINITY));
      check(nextafter(nextafter(x, INFINITY), INFINITY));
      check(nextafter(nextafter(x, -INFINITY), -INFINITY));
    }
  } else if (argc == 4 && strcmp(argv[1], "binade") == 0) {
    long i, n = atol(argv[3]);
    double x = ldexp(1.0, atoi(argv[2]));
    for (i = 0; i < n; ++i) {
      check(x);
      check(-x);
      x = nextafter(x, INFINITY);
    }
  } else {
    fprintf(stderr, "usage: see the comment at the top\n");
    return 2;
  }
  printf("%.6Le %.6Le %lld\n", worst_fast, worst_beyond, count);
  return 0;
}

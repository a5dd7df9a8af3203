/* See mk_random.h. */
#include <math.h>

#include "mk_random.h"

static uint64_t splitmix64(uint64_t *x)
{
  uint64_t z = (*x += UINT64_C(0x9e3779b97f4a7c15));
  z = (z ^ (z >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
  z = (z ^ (z >> 27)) * UINT64_C(0x94d049bb133111eb);
  return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
  return (x << k) | (x >> (64 - k));
}

void mk_rng_seed(mk_rng *rng, uint64_t seed)
{
  int i;
  for (i = 0; i < 4; ++i) {
    rng->s[i] = splitmix64(&seed);
  }
  rng->spare = 0.0;
  rng->has_spare = 0;
}

uint64_t mk_rng_next(mk_rng *rng)
{
  uint64_t *s = rng->s;
  uint64_t result = rotl(s[1] * 5, 7) * 9;
  uint64_t t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return result;
}

double mk_rng_uniform(mk_rng *rng)
{
  return (double)(mk_rng_next(rng) >> 11) * 0x1.0p-53;
}

double mk_rng_normal(mk_rng *rng)
{
  double u, v, r2, f;
  if (rng->has_spare) {
    rng->has_spare = 0;
    return rng->spare;
  }
  do {
    u = 2.0 * mk_rng_uniform(rng) - 1.0;
    v = 2.0 * mk_rng_uniform(rng) - 1.0;
    r2 = u * u + v * v;
  } while (r2 >= 1.0 || !(r2 > 0.0));
  f = sqrt(-2.0 * log(r2) / r2);
  rng->spare = v * f;
  rng->has_spare = 1;
  return u * f;
}

void mk_rng_fill_normal(uint64_t seed, int64_t n, double *out)
{
  mk_rng rng;
  int64_t i;
  mk_rng_seed(&rng, seed);
  for (i = 0; i < n; ++i) {
    out[i] = mk_rng_normal(&rng);
  }
}

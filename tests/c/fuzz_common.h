/* Shared by the fuzz harnesses (fuzz_api.c, fuzz_api_ext.c): their configuration and run
 * record, the seeded random stream, the hash of results, and the distance to the input map's
 * singular angles. Each harness defines N_FUNCTIONS, MAX_ANGLES and PI_L before including
 * it, and includes <math.h>, <stddef.h> and <stdint.h>. */
#ifndef FUZZ_COMMON_H
#define FUZZ_COMMON_H

struct config {
  uint64_t seed;
  long calls;
  int threads;
  int n_angles;
  double angles[MAX_ANGLES];
  double band_f64, band_f32;
  int guard_any_q; /* guard=any: the input map is refused whatever q is */
};

struct run {
  const struct config *config;
  uint64_t *hashes; /* N_FUNCTIONS * calls */
  long violations;
  long codes[N_FUNCTIONS][8];
  int check;
};

/* xoshiro256** (Blackman and Vigna), seeded by splitmix64. */
struct rng {
  uint64_t s[4];
};

static uint64_t splitmix64(uint64_t *x)
{
  uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

static void rng_seed(struct rng *r, uint64_t seed)
{
  int i;
  for (i = 0; i < 4; ++i) {
    r->s[i] = splitmix64(&seed);
  }
}

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t next_u64(struct rng *r)
{
  uint64_t *s = r->s;
  uint64_t result = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return result;
}

static double uniform(struct rng *r, double lo, double hi)
{
  return lo + (hi - lo) * (double)(next_u64(r) >> 11) * 0x1.0p-53;
}

static int chance(struct rng *r, double p) { return uniform(r, 0, 1) < p; }

static inline uint64_t fnv1a(uint64_t h, const void *data, size_t n)
{
  const unsigned char *p = data;
  size_t i;
  for (i = 0; i < n; ++i) {
    h = (h ^ p[i]) * 0x100000001B3ull;
  }
  return h;
}

/* Distance of alpha to the nearest singular angle + 2 pi k, reduced in long double; NaN
 * (unknown: no claim is checked) when |alpha| >= 1e6, where the reduction loses digits. */
static inline double singular_distance(const struct config *c, double alpha)
{
  long double best = HUGE_VALL, two_pi = 2 * PI_L;
  int i;
  if (!(fabs(alpha) < 1e6)) {
    return NAN;
  }
  for (i = 0; i < c->n_angles; ++i) {
    long double d = fmodl((long double)alpha - c->angles[i], two_pi);
    if (d < 0) {
      d += two_pi;
    }
    if (d > PI_L) {
      d = two_pi - d;
    }
    if (d < best) {
      best = d;
    }
  }
  return (double)best;
}

#endif /* FUZZ_COMMON_H */

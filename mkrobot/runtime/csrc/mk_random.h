/* Seeded pseudo-random numbers for the simulator: xoshiro256** (Blackman and Vigna) seeded
 * from one 64-bit integer by splitmix64, and standard normal deviates by Marsaglia's polar
 * method. A stream depends on its seed only. */
#ifndef MK_RANDOM_H
#define MK_RANDOM_H

#include <stdint.h>

typedef struct mk_rng {
  uint64_t s[4];
  double spare;   /* the second deviate of the last polar pair */
  int has_spare;
} mk_rng;

void mk_rng_seed(mk_rng *rng, uint64_t seed);
uint64_t mk_rng_next(mk_rng *rng);
/* Uniform in [0, 1), 53 random bits. */
double mk_rng_uniform(mk_rng *rng);
/* Standard normal. */
double mk_rng_normal(mk_rng *rng);
/* n standard normal deviates of the stream of seed (for tests). */
void mk_rng_fill_normal(uint64_t seed, int64_t n, double *out);

#endif /* MK_RANDOM_H */

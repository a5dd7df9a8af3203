/* Adversarial fuzz of the C API of an output with controller states of its own (the body
 * point: mk_controller_init, _decoupling, _rate, _step and mk_dynamics, both precisions),
 * driven by tests/test_outputs.py.
 *
 *   fuzz_state seed=S calls=N
 *
 * Inputs are drawn as an adversary would (log-uniform magnitudes over the whole range,
 * subnormals, +-0, NaN and +-inf at random positions, det D near zero at rest, extreme eps and
 * gains, ts of every sign) from a seeded xoshiro256** stream, and one call in eight passes a
 * NULL pointer. The contract (the header's documentation) is checked on every call:
 *   - the code is one of MK_OK .. MK_ERR_INPUT_MAP_SINGULAR;
 *   - MK_ERR_NULL exactly when a pointer is NULL;
 *   - MK_ERR_NONFINITE_INPUT exactly when an input (or a member of *state, or ts) is NaN or
 *     infinite;
 *   - MK_ERR_INVALID_EPS only for finite inputs with eps neither (0, 0) nor > 0;
 *   - every output is +0.0 on an error and finite on MK_OK; *state is unchanged on an error
 *     (mk_controller_step; zeroed by mk_controller_init); inputs are never written.
 * Prints "calls FUNCTION N code:count ..." per function and "violations V"; exits 1 on any
 * violation.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mk_controller.h"

#define MAX_ANGLES 1
#define N_FUNCTIONS 10
#define PI_L 3.14159265358979323846264338327950288L
#include "fuzz_common.h"

static const char *const FUNCTION_NAMES[N_FUNCTIONS] = {
    "mk_controller_init_f64", "mk_controller_decoupling_f64", "mk_controller_rate_f64",
    "mk_controller_step_f64", "mk_dynamics_f64", "mk_controller_init_f32",
    "mk_controller_decoupling_f32", "mk_controller_rate_f32", "mk_controller_step_f32",
    "mk_dynamics_f32"};
static long counts[N_FUNCTIONS][8];
static long violations;

static void fail(const char *fn, const char *what, int code)
{
  if (violations < 20) {
    fprintf(stderr, "%s: %s (code %d)\n", fn, what, code);
  }
  violations++;
}

static void tally(int f, int code)
{
  counts[f][code >= 0 && code < 8 ? code : 7]++;
}

#define T double
#define S f64
#define TLOG_LO (-310.0)
#define TLOG_HI 308.2
#define FIRST 0
#include "fuzz_state_body.h"
#undef T
#undef S
#undef TLOG_LO
#undef TLOG_HI
#undef FIRST

#define T float
#define S f32
#define TLOG_LO (-45.5)
#define TLOG_HI 38.5
#define FIRST 5
#include "fuzz_state_body.h"

int main(int argc, char **argv)
{
  struct rng r;
  unsigned long long seed = 1;
  long calls = 10000, k;
  int f, c, i;
  for (i = 1; i < argc; ++i) {
    if (strncmp(argv[i], "seed=", 5) == 0) {
      seed = strtoull(argv[i] + 5, NULL, 10);
    } else if (strncmp(argv[i], "calls=", 6) == 0) {
      calls = strtol(argv[i] + 6, NULL, 10);
    } else {
      fprintf(stderr, "unknown argument %s\n", argv[i]);
      return 2;
    }
  }
  rng_seed(&r, seed);
  for (k = 0; k < calls; ++k) {
    once_f64(&r);
    once_f32(&r);
  }
  for (f = 0; f < N_FUNCTIONS; ++f) {
    long n = 0;
    for (c = 0; c < 8; ++c) {
      n += counts[f][c];
    }
    printf("calls %s %ld codes", FUNCTION_NAMES[f], n);
    for (c = 0; c < 8; ++c) {
      if (counts[f][c]) {
        printf(" %d:%ld", c, counts[f][c]);
      }
    }
    printf("\n");
  }
  printf("violations %ld\n", violations);
  return violations ? 1 : 0;
}

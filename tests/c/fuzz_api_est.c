/* Adversarial fuzz of the state estimator's C API (mk_est_init, mk_est_step, mk_est_predict,
 * mk_est_readings in generated/mk_controller.h), driven by tests/test_estimation.py.
 *
 *   fuzz_api_est seed=S calls=N
 *
 * For each precision: N calls, in turn of the four functions, on inputs mixed as an adversary
 * would (moderate values, else log-uniform magnitudes over the whole range, +-0, subnormals,
 * NaN and +-inf at random positions of the readings, the state, the gains and the config;
 * counts_per_turn of either sign), from a seeded xoshiro256** stream, a NULL pointer in one
 * call of twenty. The contract (the header's documentation) is checked on every call:
 *   - the code is one the functions document; MK_ERR_NULL exactly for a NULL pointer, else
 *     MK_ERR_NONFINITE_INPUT exactly when an input read (every member of *state and *config)
 *     is NaN or infinite, else MK_ERR_INVALID_CONFIG exactly for counts_per_turn <= 0;
 *   - on an error every output is +-0 and *state unchanged (mk_est_init: zeroed);
 *   - on MK_OK every output and the new state are finite, s is the new estimate, and a step
 *     of ts <= 0 leaves the state as it was (every byte);
 *   - the inputs are never written.
 * Prints "calls FUNCTION N codes C:n ...", "violations V" and "digest D" (a hash of every
 * call's code and outputs); exits 1 on any violation.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mk_controller.h"

#define MAX_ANGLES 1
#define N_FUNCTIONS 8
#define PI_L 3.14159265358979323846264338327950288L

/* The harness's own run record: the shared one (fuzz_common.h) is named run too. */
#define run shared_run
#include "fuzz_common.h"
#undef run

struct run {
  const struct config *config;
  long violations;
  long codes[N_FUNCTIONS][8];
  uint64_t digest;
};

/* One broken promise: counted, and the first few named on stderr by the check's number. */
static void violation(struct run *run, int check)
{
  if (run->violations < 20) {
    fprintf(stderr, "violation of check %d\n", check);
  }
  run->violations += 1;
}

static const char *const FUNCTION_NAMES[N_FUNCTIONS] = {
    "mk_est_init_f64", "mk_est_step_f64", "mk_est_predict_f64", "mk_est_readings_f64",
    "mk_est_init_f32", "mk_est_step_f32", "mk_est_predict_f32", "mk_est_readings_f32"};

#define T double
#define S f64
#define TLOG_LO (-310.0)
#define TLOG_HI 308.2
#include "fuzz_api_est_body.h"
#undef T
#undef S
#undef TLOG_LO
#undef TLOG_HI

#define T float
#define S f32
#define TLOG_LO (-45.5)
#define TLOG_HI 38.5
#include "fuzz_api_est_body.h"

int main(int argc, char **argv)
{
  struct config config;
  struct run run;
  struct rng r;
  int i, f;
  memset(&config, 0, sizeof config);
  memset(&run, 0, sizeof run);
  config.calls = 1000;
  for (i = 1; i < argc; ++i) {
    if (strncmp(argv[i], "seed=", 5) == 0) {
      config.seed = strtoull(argv[i] + 5, NULL, 10);
    } else if (strncmp(argv[i], "calls=", 6) == 0) {
      config.calls = strtol(argv[i] + 6, NULL, 10);
    } else {
      fprintf(stderr, "fuzz_api_est: unknown argument %s\n", argv[i]);
      return 2;
    }
  }
  run.config = &config;
  run.digest = 0xcbf29ce484222325ull;
  rng_seed(&r, config.seed);
  run_f64(&run, &r, 0);
  run_f32(&run, &r, 4);
  for (f = 0; f < N_FUNCTIONS; ++f) {
    long n = 0;
    for (i = 0; i < 8; ++i) {
      n += run.codes[f][i];
    }
    printf("calls %s %ld codes", FUNCTION_NAMES[f], n);
    for (i = 0; i < 8; ++i) {
      if (run.codes[f][i] != 0) {
        printf(" %d:%ld", i, run.codes[f][i]);
      }
    }
    printf("\n");
  }
  printf("violations %ld\n", run.violations);
  printf("digest %016llx\n", (unsigned long long)run.digest);
  return run.violations == 0 ? 0 : 1;
}

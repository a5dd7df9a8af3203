/* Adversarial fuzz of the extended law's C API (mk_ext_init, mk_ext_step, mk_ext_rate in
 * generated/mk_controller.h), driven by tests/test_extended.py.
 *
 *   fuzz_api_ext seed=S calls=N threads=K alpha=A1,A2,... band_f64=W band_f32=W
 *
 * For each precision and function: N calls on inputs mixed as an adversary would (log-uniform
 * magnitudes over the whole range, subnormals, +-0, NaN and +-inf at random positions of the
 * measurement, the state, the reference and the config; eta123 within 1e-12 of zero; alpha
 * at and inside the guard band W about each singular angle A + 2 pi k; extreme eps, gains,
 * bandwidths, torque limits and sample times), from a seeded xoshiro256** stream, and one
 * call per call with a NULL pointer. The contract (the header's documentation) is checked on
 * every call:
 *   - the code is one the function documents; MK_ERR_NULL exactly for a NULL pointer;
 *   - MK_ERR_NONFINITE_INPUT exactly when an input (any member of the state and of the
 *     config included) is NaN or infinite;
 *   - MK_ERR_INVALID_EPS exactly when the inputs are finite and eps is neither (0, 0) nor > 0;
 *   - MK_ERR_SINGULAR exactly for finite inputs, eps = (0, 0) and |eta123| <= MK_SINGULAR_TOL;
 *   - MK_ERR_INPUT_MAP_SINGULAR only for state q != 0 within 1.1 W of a singular angle, and
 *     always within 0.9 W (finite inputs, valid eps, D not singular);
 *   - on an error u (and the rate) are +0.0 and the state is unchanged (mk_ext_init: +0.0);
 *     a step of ts <= 0 leaves the state unchanged (every byte) whatever the code;
 *     on MK_OK every output and the new state are finite; the inputs are never written.
 * Then K threads run the same stream concurrently; their results (a hash of each call's code,
 * outputs and state) must equal the single-threaded run's bit for bit.
 * Prints "calls FUNCTION N codes ...", "violations V", "digest D" (a hash of every call's
 * results: equal digests, bit-identical results), "threads K identical I"; exits 1 on any
 * violation or difference.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mk_controller.h"

#define MAX_ANGLES 8
#define N_FUNCTIONS 6
#define PI_L 3.14159265358979323846264338327950288L

#include "fuzz_common.h"

static const char *const FUNCTION_NAMES[N_FUNCTIONS] = {
    "mk_ext_init_f64", "mk_ext_step_f64", "mk_ext_rate_f64",
    "mk_ext_init_f32", "mk_ext_step_f32", "mk_ext_rate_f32"};

#define T double
#define S f64
#define U F64
#define TLOG_LO (-310.0)
#define TLOG_HI 308.2
#define BAND band_f64
#define TBIG 1.7976931348623157e308
#include "fuzz_api_ext_body.h"
#undef T
#undef S
#undef U
#undef TLOG_LO
#undef TLOG_HI
#undef BAND
#undef TBIG

#define T float
#define S f32
#define U F32
#define TLOG_LO (-45.5)
#define TLOG_HI 38.5
#define BAND band_f32
#define TBIG 3.4028234663852886e38
#include "fuzz_api_ext_body.h"

static void run_all(struct run *run)
{
  struct rng r;
  rng_seed(&r, run->config->seed);
  run_f64(run, &r);
  run_f32(run, &r);
}

static void *thread_main(void *arg)
{
  run_all(arg);
  return NULL;
}

static int parse(struct config *c, int argc, char **argv)
{
  int i;
  memset(c, 0, sizeof *c);
  c->calls = 100000;
  c->threads = 4;
  for (i = 1; i < argc; ++i) {
    char *value = strchr(argv[i], '=');
    if (!value) {
      return 0;
    }
    *value++ = '\0';
    if (!strcmp(argv[i], "seed")) {
      c->seed = strtoull(value, NULL, 10);
    } else if (!strcmp(argv[i], "calls")) {
      c->calls = strtol(value, NULL, 10);
    } else if (!strcmp(argv[i], "threads")) {
      c->threads = atoi(value);
    } else if (!strcmp(argv[i], "band_f64")) {
      c->band_f64 = strtod(value, NULL);
    } else if (!strcmp(argv[i], "band_f32")) {
      c->band_f32 = strtod(value, NULL);
    } else if (!strcmp(argv[i], "alpha")) {
      char *item = strtok(value, ",");
      while (item && c->n_angles < MAX_ANGLES) {
        c->angles[c->n_angles++] = strtod(item, NULL);
        item = strtok(NULL, ",");
      }
    } else {
      return 0;
    }
  }
  return c->calls > 0 && c->threads >= 0 && c->threads <= 64;
}

int main(int argc, char **argv)
{
  struct config config;
  struct run single, *runs;
  pthread_t *ids;
  long k, f, n;
  int t, identical = 1, code;
  if (!parse(&config, argc, argv)) {
    fprintf(stderr, "usage: fuzz_api_ext seed=S calls=N threads=K alpha=A1,A2 band_f64=W "
                    "band_f32=W\n");
    return 2;
  }
  n = N_FUNCTIONS * config.calls;
  memset(&single, 0, sizeof single);
  single.config = &config;
  single.check = 1;
  single.hashes = calloc((size_t)n, sizeof(uint64_t));
  runs = calloc((size_t)config.threads + 1, sizeof *runs);
  ids = calloc((size_t)config.threads + 1, sizeof *ids);
  if (!single.hashes || !runs || !ids) {
    fprintf(stderr, "out of memory\n");
    return 2;
  }
  run_all(&single);
  for (t = 0; t < config.threads; ++t) {
    runs[t].config = &config;
    runs[t].hashes = calloc((size_t)n, sizeof(uint64_t));
    if (!runs[t].hashes || pthread_create(&ids[t], NULL, thread_main, &runs[t]) != 0) {
      fprintf(stderr, "cannot start thread %d\n", t);
      return 2;
    }
  }
  for (t = 0; t < config.threads; ++t) {
    pthread_join(ids[t], NULL);
    for (k = 0; k < n; ++k) {
      if (runs[t].hashes[k] != single.hashes[k]) {
        if (identical) {
          fprintf(stderr, "thread %d differs from the single-threaded run at %s call %ld\n",
                  t, FUNCTION_NAMES[k / config.calls], k % config.calls);
        }
        identical = 0;
        break;
      }
    }
    free(runs[t].hashes);
  }
  for (f = 0; f < N_FUNCTIONS; ++f) {
    printf("calls %s %ld codes", FUNCTION_NAMES[f], config.calls);
    for (code = 0; code < 7; ++code) {
      printf(" %d:%ld", code, single.codes[f][code]);
    }
    printf("\n");
  }
  printf("violations %ld\n", single.violations);
  {
    uint64_t digest = 14695981039346656037ULL;
    for (k = 0; k < n; ++k) {
      digest = fnv1a(digest, &single.hashes[k], sizeof single.hashes[k]);
    }
    printf("digest %016llx\n", (unsigned long long)digest);
  }
  printf("threads %d identical %d\n", config.threads, identical);
  free(single.hashes);
  free(runs);
  free(ids);
  return single.violations == 0 && identical ? 0 : 1;
}

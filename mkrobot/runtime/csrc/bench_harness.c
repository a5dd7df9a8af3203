/* Benchmark harness for mkrobot bench: evaluates, times and runs (for callgrind) the entries
 * of bench_entries.c on the input rows of a file.
 *
 *   bench_harness eval  ROWS             every entry at every row: "name row v0 v1 ..."
 *   bench_harness time  ROWS CALLS NAME.. median ns per call (of 15 runs of CALLS calls,
 *                                          interleaved over the entries)
 *   bench_harness count ROWS CALLS NAME.. CALLS calls of each entry (under callgrind)
 *
 * ROWS: a count n, then n rows of 27 numbers: s[8] q ref[8] gains[6] eps[2] u[2]. Every
 * argument lives in its own 32-byte aligned array (8 slots a row), so an entry may read it as
 * a fixed-size Eigen vector.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bench_harness.h"

#define MAX_ROWS 256
#define N_ARGS 6
#define REPEATS 15
#define ALIGNED __attribute__((aligned(32)))

enum { ARG_S, ARG_Q, ARG_REF, ARG_GAINS, ARG_EPS, ARG_U };
static const int ARG_SIZE[N_ARGS] = {8, 1, 8, 6, 2, 2};
/* Inputs of each kind (-1 ends), and its output sizes (0 ends). */
static const int KIND_IN[4][6] = {{ARG_S, ARG_Q, -1},
                                  {ARG_S, ARG_Q, ARG_REF, ARG_GAINS, -1},
                                  {ARG_S, ARG_Q, ARG_REF, ARG_GAINS, ARG_EPS, -1},
                                  {ARG_S, ARG_U, -1}};
static const int KIND_OUT[4][3] = {{2, 4, 0}, {2, 1, 0}, {2, 1, 0}, {8, 0, 0}};

static double IN64[N_ARGS][MAX_ROWS][8] ALIGNED;
static float IN32[N_ARGS][MAX_ROWS][8] ALIGNED;
static double OUT64[2][8] ALIGNED;
static float OUT32[2][8] ALIGNED;
static int n_rows;
static volatile double sink;

static int read_rows(const char *path)
{
  FILE *f = fopen(path, "r");
  int r, a, k;
  if (!f || fscanf(f, "%d", &n_rows) != 1 || n_rows < 1 || n_rows > MAX_ROWS) {
    fprintf(stderr, "cannot read rows from %s\n", path);
    return 0;
  }
  for (r = 0; r < n_rows; ++r) {
    for (a = 0; a < N_ARGS; ++a) {
      for (k = 0; k < ARG_SIZE[a]; ++k) {
        if (fscanf(f, "%lf", &IN64[a][r][k]) != 1) {
          fprintf(stderr, "%s: row %d is short\n", path, r);
          fclose(f);
          return 0;
        }
        IN32[a][r][k] = (float)IN64[a][r][k];
      }
    }
  }
  fclose(f);
  return 1;
}

static void run(const struct bench_entry *e, int row)
{
  const void *in[N_ARGS];
  void *out[2];
  int i;
  for (i = 0; KIND_IN[e->kind][i] >= 0; ++i) {
    in[i] = e->is_f32 ? (const void *)IN32[KIND_IN[e->kind][i]][row]
                      : (const void *)IN64[KIND_IN[e->kind][i]][row];
  }
  out[0] = e->is_f32 ? (void *)OUT32[0] : (void *)OUT64[0];
  out[1] = e->is_f32 ? (void *)OUT32[1] : (void *)OUT64[1];
  e->run(in, out);
  sink += e->is_f32 ? (double)OUT32[0][0] : OUT64[0][0];
}

static const struct bench_entry *find(const char *name)
{
  int e;
  for (e = 0; e < BENCH_N_ENTRIES; ++e) {
    if (strcmp(BENCH_ENTRIES[e].name, name) == 0) {
      return &BENCH_ENTRIES[e];
    }
  }
  fprintf(stderr, "unknown entry %s\n", name);
  return NULL;
}

static void eval_all(void)
{
  int e, r, o, k;
  for (e = 0; e < BENCH_N_ENTRIES; ++e) {
    const struct bench_entry *entry = &BENCH_ENTRIES[e];
    for (r = 0; r < n_rows; ++r) {
      run(entry, r);
      printf("%s %d", entry->name, r);
      for (o = 0; KIND_OUT[entry->kind][o] > 0; ++o) {
        for (k = 0; k < KIND_OUT[entry->kind][o]; ++k) {
          printf(" %.17g", entry->is_f32 ? (double)OUT32[o][k] : OUT64[o][k]);
        }
      }
      printf("\n");
    }
  }
}

static double now(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int compare(const void *a, const void *b)
{
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double elapsed_ns(const struct bench_entry *e, int calls)
{
  double start = now();
  int k;
  for (k = 0; k < calls; ++k) {
    run(e, k % n_rows);
  }
  return (now() - start) / calls * 1e9;
}

#define MAX_TIMED 128

int main(int argc, char **argv)
{
  int i, k, calls;
  if (argc < 3 || !read_rows(argv[2])) {
    fprintf(stderr, "usage: %s eval|time|count ROWS [CALLS NAME...]\n", argv[0]);
    return 2;
  }
  if (strcmp(argv[1], "eval") == 0) {
    eval_all();
    return 0;
  }
  calls = argc > 3 ? atoi(argv[3]) : 0;
  if (calls < 1) {
    fprintf(stderr, "CALLS must be a positive number\n");
    return 2;
  }
  for (i = 4; i < argc; ++i) {
    if (!find(argv[i])) {
      return 2;
    }
  }
  if (strcmp(argv[1], "count") == 0) {
    for (i = 4; i < argc; ++i) {
      const struct bench_entry *e = find(argv[i]);
      for (k = 0; k < calls; ++k) {
        run(e, k % n_rows);
      }
    }
    return 0;
  }
  if (strcmp(argv[1], "time") != 0) {
    fprintf(stderr, "unknown mode %s\n", argv[1]);
    return 2;
  }
  if (argc - 4 > MAX_TIMED) {
    fprintf(stderr, "at most %d entries per run\n", MAX_TIMED);
    return 2;
  }
  for (k = 0; argc > 4 && k < 20 * calls; ++k) { /* warm up caches and the clock first */
    run(find(argv[4 + k % (argc - 4)]), k % n_rows);
  }
  { /* repeats interleaved over the entries, so a change of machine load hits all alike */
    static double t[MAX_TIMED][REPEATS];
    int r;
    for (r = 0; r < REPEATS; ++r) {
      for (i = 4; i < argc; ++i) {
        t[i - 4][r] = elapsed_ns(find(argv[i]), calls);
      }
    }
    for (i = 4; i < argc; ++i) {
      qsort(t[i - 4], REPEATS, sizeof t[0][0], compare);
      printf("%s %.2f\n", argv[i], t[i - 4][REPEATS / 2]);
    }
  }
  return 0;
}

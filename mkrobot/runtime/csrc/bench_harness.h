/* Benchmark harness: the table of entries that bench_entries.c (written by mkrobot bench)
 * defines, one per (contender, function, precision). */
#ifndef BENCH_HARNESS_H
#define BENCH_HARNESS_H

/* in[i] / out[i]: dense column-major arguments of the reference Function, double or float. */
typedef void (*bench_fn)(const void *const *in, void *const *out);

enum bench_kind { BENCH_DECOUPLING, BENCH_CONTROL_ORIGINAL, BENCH_CONTROL_ROBUST, BENCH_DYNAMICS };

struct bench_entry {
  const char *name;
  int kind;   /* enum bench_kind */
  int is_f32; /* float arguments, else double */
  bench_fn run;
};

extern const struct bench_entry BENCH_ENTRIES[];
extern const int BENCH_N_ENTRIES;

#endif /* BENCH_HARNESS_H */

/* Whole closed-loop runs for instruction counts and times (mkrobot bench): mkrobot's C loop
 * (mk_sim_start + mk_sim_advance, every row recorded as mkrobot simulate does) or, built with
 * -DMK_PEER and the CasADi mapaccum peer's generated C, the peer's mk_peer_run.
 *
 *   closed_loop_count INPUT            one run (callgrind counts it)
 *   closed_loop_count INPUT REPEATS    one run to touch every buffer, then REPEATS runs,
 *                                      each timed in CPU time of this thread; prints the
 *                                      seconds of each, one per line
 *
 * INPUT (doubles): mkrobot: n, h, divergence_limit, error_limit, metrics_after,
 * torque_limit, s0[8], q0, gains[6], eps[2], then the 2 n + 1 reference rows (8 each);
 * peer: n, z0[9], gains[6], eps[2], then the n columns of 24 stage references.
 * Prints the final state's x and y. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifdef MK_PEER
typedef long long int casadi_int;
int mk_peer_run(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int mk_peer_run_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                     casadi_int *sz_w);
#else
#include "mk_sim.h"
#endif

static double *read_all(const char *path, long *count)
{
  FILE *f = fopen(path, "rb");
  double *data;
  long size;
  if (!f || fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) <= 0 || fseek(f, 0, SEEK_SET) != 0) {
    return NULL;
  }
  data = malloc((size_t)size);
  if (!data || fread(data, 1, (size_t)size, f) != (size_t)size) {
    fclose(f);
    return NULL;
  }
  fclose(f);
  *count = size / (long)sizeof(double);
  return data;
}

static double cpu_seconds(void)
{
  struct timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
  long count, n, i, repeats = 0, r;
  double *in, start;
  if ((argc != 2 && argc != 3) || !(in = read_all(argv[1], &count))) {
    fprintf(stderr, "usage: closed_loop_count INPUT [REPEATS]\n");
    return 2;
  }
  if (argc == 3 && (repeats = strtol(argv[2], NULL, 10)) < 1) {
    return 2;
  }
  n = (long)in[0];
#ifdef MK_PEER
  {
    const double *arg[64];
    double *res[64], *gains, *eps, *z, *u, *w;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    if (count != 1 + 9 + 6 + 2 + 24 * n) {
      return 2;
    }
    gains = malloc(sizeof(double) * 6 * (size_t)n);
    eps = malloc(sizeof(double) * 2 * (size_t)n);
    z = malloc(sizeof(double) * 9 * (size_t)n);
    u = malloc(sizeof(double) * 2 * (size_t)n);
    mk_peer_run_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    w = malloc(sizeof(double) * (size_t)(sz_w + 1));
    if (!gains || !eps || !z || !u || !w || sz_arg > 64 || sz_res > 64 || sz_iw > 0) {
      return 2;
    }
    for (i = 0; i < 6 * n; ++i) {
      gains[i] = in[10 + i % 6];
    }
    for (i = 0; i < 2 * n; ++i) {
      eps[i] = in[16 + i % 2];
    }
    arg[0] = in + 1;
    arg[1] = in + 18;
    arg[2] = gains;
    arg[3] = eps;
    res[0] = z;
    res[1] = u;
    mk_peer_run(arg, res, NULL, w, 0);
    for (r = 0; r < repeats; ++r) {
      start = cpu_seconds();
      mk_peer_run(arg, res, NULL, w, 0);
      printf("%.9g\n", cpu_seconds() - start);
    }
    if (!repeats) {
      printf("%.17g %.17g\n", z[9 * (n - 1)], z[9 * (n - 1) + 1]);
    }
  }
#else
  {
    static mk_sim_config c;
    static mk_sim_state st;
    int64_t *k_out;
    double *s_out, *q_out, *u_out;
    if (count != 6 + 8 + 1 + 6 + 2 + 8 * (2 * n + 1)) {
      return 2;
    }
    c.n_steps = n;
    c.record_every = 1;
    c.substeps = 1;
    c.h = in[1];
    c.divergence_limit = in[2];
    c.error_limit = in[3];
    c.metrics_after = in[4];
    c.torque_limit = in[5];
    c.torque_rate_limit = INFINITY;
    for (i = 0; i < 8; ++i) {
      c.s0[i] = in[6 + i];
    }
    c.q0 = in[14];
    for (i = 0; i < 6; ++i) {
      c.gains[i] = in[15 + i];
    }
    c.eps[0] = in[21];
    c.eps[1] = in[22];
    k_out = malloc(sizeof(int64_t) * (size_t)(n + 2));
    s_out = malloc(sizeof(double) * 8 * (size_t)(n + 2));
    q_out = malloc(sizeof(double) * (size_t)(n + 2));
    u_out = malloc(sizeof(double) * 2 * (size_t)(n + 2));
    if (!k_out || !s_out || !q_out || !u_out || mk_sim_start(&c, &st) != 0) {
      return 1;
    }
    mk_sim_advance(&c, &st, in + 23, n, k_out, s_out, q_out, u_out, 0, 0, 0, n + 2);
    for (r = 0; r < repeats; ++r) {
      start = cpu_seconds();
      if (mk_sim_start(&c, &st) != 0) {
        return 1;
      }
      mk_sim_advance(&c, &st, in + 23, n, k_out, s_out, q_out, u_out, 0, 0, 0, n + 2);
      printf("%.9g\n", cpu_seconds() - start);
    }
    if (!repeats) {
      printf("%.17g %.17g\n", st.z[0], st.z[1]);
    }
    if (st.m.fail_code != 0) {
      return 1;
    }
  }
#endif
  return 0;
}

/* Benchmark harness: per-call time (median of repeated runs) and a counting mode for
 * callgrind, for the generated API and for CasADi's own code generation (the peer). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "mk_controller.h"

#define N_INPUTS 64
#define REPEATS 15

typedef long long int casadi_int;
int peer_control_robust_f64(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int peer_control_original_f64(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int peer_control_robust_f32(const float **arg, float **res, casadi_int *iw, float *w, int mem);

static double S[N_INPUTS][8], Q[N_INPUTS], REF[N_INPUTS][8];
static float SF[N_INPUTS][8], QF[N_INPUTS], REFF[N_INPUTS][8];
static const double GAINS[6] = {7, 20, 20, 7, 20, 20}, EPS[2] = {0.01, 0.01}, ZERO[2] = {0, 0};
static const float GAINSF[6] = {7, 20, 20, 7, 20, 20}, EPSF[2] = {0.01f, 0.01f};
static volatile double sink;
static double work[4096];
static float workf[4096];
static casadi_int iwork[64];

static void fill(void)
{
  unsigned long long x = 42u;
  int i, j;
  for (i = 0; i < N_INPUTS; ++i) {
    for (j = 0; j < 8; ++j) {
      x = x * 6364136223846793005ull + 1442695040888963407ull;
      S[i][j] = ((double)(x >> 11) / 9007199254740992.0 - 0.5) * 2.0;
      REF[i][j] = S[i][j] * 0.5;
      SF[i][j] = (float)S[i][j];
      REFF[i][j] = (float)REF[i][j];
    }
    S[i][5] = 0.2 + 0.1 * S[i][5];
    SF[i][5] = (float)S[i][5];
    Q[i] = S[i][0];
    QF[i] = (float)Q[i];
  }
}

static void run_control_f64(int i)
{
  double u[2], qdot;
  mk_control_f64(S[i], Q[i], REF[i], GAINS, EPS, u, &qdot);
  sink += u[0] + qdot;
}

static void run_control_original_f64(int i)
{
  double u[2], qdot;
  mk_control_f64(S[i], Q[i], REF[i], GAINS, ZERO, u, &qdot);
  sink += u[0] + qdot;
}

static void run_control_f32(int i)
{
  float u[2], qdot;
  mk_control_f32(SF[i], QF[i], REFF[i], GAINSF, EPSF, u, &qdot);
  sink += (double)(u[0] + qdot);
}

static void run_decoupling_f64(int i)
{
  double g[2], D[4];
  mk_decoupling_f64(S[i], Q[i], g, D);
  sink += g[0] + D[3];
}

static void run_dynamics_f64(int i)
{
  double sdot[8];
  const double u[2] = {0.1, -0.2};
  mk_dynamics_f64(S[i], u, sdot);
  sink += sdot[7];
}

static void run_peer_robust_f64(int i)
{
  double u[2], qdot;
  const double *arg[5] = {S[i], &Q[i], REF[i], GAINS, EPS};
  double *res[2] = {u, &qdot};
  peer_control_robust_f64(arg, res, iwork, work, 0);
  sink += u[0] + qdot;
}

static void run_peer_original_f64(int i)
{
  double u[2], qdot;
  const double *arg[4] = {S[i], &Q[i], REF[i], GAINS};
  double *res[2] = {u, &qdot};
  peer_control_original_f64(arg, res, iwork, work, 0);
  sink += u[0] + qdot;
}

static void run_peer_robust_f32(int i)
{
  float u[2], qdot;
  const float *arg[5] = {SF[i], &QF[i], REFF[i], GAINSF, EPSF};
  float *res[2] = {u, &qdot};
  peer_control_robust_f32(arg, res, iwork, workf, 0);
  sink += (double)(u[0] + qdot);
}

struct entry {
  const char *name;
  void (*run)(int);
};

static const struct entry ENTRIES[] = {
  {"mk_control_f64", run_control_f64},
  {"mk_control_f64_original", run_control_original_f64},
  {"mk_control_f32", run_control_f32},
  {"mk_decoupling_f64", run_decoupling_f64},
  {"mk_dynamics_f64", run_dynamics_f64},
  {"peer_control_robust_f64", run_peer_robust_f64},
  {"peer_control_original_f64", run_peer_original_f64},
  {"peer_control_robust_f32", run_peer_robust_f32},
};
#define N_ENTRIES ((int)(sizeof ENTRIES / sizeof ENTRIES[0]))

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

int main(int argc, char **argv)
{
  int e, r, k, calls;
  fill();
  if (argc == 4 && strcmp(argv[1], "count") == 0) {
    calls = atoi(argv[3]);
    for (e = 0; e < N_ENTRIES; ++e) {
      if (strcmp(ENTRIES[e].name, argv[2]) == 0) {
        for (k = 0; k < calls; ++k) {
          ENTRIES[e].run(k % N_INPUTS);
        }
        return 0;
      }
    }
    fprintf(stderr, "unknown function %s\n", argv[2]);
    return 2;
  }
  calls = argc == 3 && strcmp(argv[1], "time") == 0 ? atoi(argv[2]) : 20000;
  for (k = 0; k < 20 * calls; ++k) { /* warm up caches and the clock before the first entry */
    ENTRIES[k % N_ENTRIES].run(k % N_INPUTS);
  }
  for (e = 0; e < N_ENTRIES; ++e) {
    double t[REPEATS];
    for (r = 0; r < REPEATS; ++r) {
      double start = now();
      for (k = 0; k < calls; ++k) {
        ENTRIES[e].run(k % N_INPUTS);
      }
      t[r] = (now() - start) / calls * 1e9;
    }
    qsort(t, REPEATS, sizeof t[0], compare);
    printf("%s %.2f\n", ENTRIES[e].name, t[REPEATS / 2]);
  }
  return 0;
}
